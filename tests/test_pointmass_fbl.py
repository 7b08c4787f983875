"""Point-mass model [Me99], its feedback-linearising inverse, and the PointMassPlant.

The aircraft is the Aerosonde-class set of shared/notes/facts.md (Beard & McLain,
2nd-edition supplement), written to a TOML file by the fixture until the JSBSim
model's aircraft/<model>/params.toml exists; cl_max, thrust, bank, load-factor
and airspeed limits are the project's choices.

Frame: ENU, heading chi from +x (east) towards +y (north); bank > 0 turns towards +chi.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import ScenarioError, SimulationError
from cosim.flight import pointmass as pm
from cosim.flight.fbl import SATURATION_KINDS, AltitudeHold, FeedbackLinearisation, invert
from cosim.flight.params import G_MPS2, AircraftParams
from cosim.plants.base import Plant
from cosim.plants.pointmass import PointMassPlant, substeps_per_period

AEROSONDE = {
    "mass_kg": 11.0,
    "wing_area_m2": 0.55,
    "span_m": 2.8956,
    "cd0": 0.043,
    "oswald_e": 0.9,
    "cl0": 0.23,
    "cl_alpha_per_rad": 5.61,
    "cl_max": 1.4,
    "thrust_max_N": 40.0,
    "bank_max_rad": 1.0472,
    "load_factor_max": 2.5,
    "airspeed_min_mps": 20.0,
    "airspeed_max_mps": 40.0,
    "stall_speed_1g_mps": 15.2,   # sqrt(2 m g / (rho S CL_max)) = 15.198 m/s
    "rho_kgpm3": 1.213,
}


def _toml(values: dict) -> str:
    lines = []
    for k, v in values.items():
        if isinstance(v, str):
            lines.append(f'{k} = "{v}"')
        elif isinstance(v, bool):
            lines.append(f"{k} = {'true' if v else 'false'}")
        elif isinstance(v, list):
            lines.append(f"{k} = [{', '.join(repr(x) for x in v)}]")
        else:
            lines.append(f"{k} = {v!r}")
    return "\n".join(lines) + "\n"


@pytest.fixture
def params_path(tmp_path):
    path = tmp_path / "params.toml"
    path.write_text(_toml(AEROSONDE))
    return path


@pytest.fixture
def params(params_path) -> AircraftParams:
    return AircraftParams.from_toml(params_path)


# --------------------------------------------------------------------------- helpers
def newton_accel(state, controls, p: AircraftParams) -> np.ndarray:
    """Acceleration from the force balance in vector form, built independently of
    cosim.flight.pointmass: m a = (T - D) t + L (cos(phi) n + sin(phi) e) - m g z."""
    v, chi, gam = state[:, pm.IV], state[:, pm.ICHI], state[:, pm.IGAMMA]
    phi, lift, thrust = controls.T
    t = np.stack([np.cos(gam) * np.cos(chi), np.cos(gam) * np.sin(chi), np.sin(gam)], axis=1)
    e = np.stack([-np.sin(chi), np.cos(chi), np.zeros_like(chi)], axis=1)
    n = np.cross(t, e)
    q_s = 0.5 * p.rho_kgpm3 * v ** 2 * p.wing_area_m2
    cl = lift / q_s
    k = 1.0 / (math.pi * p.oswald_e * p.span_m ** 2 / p.wing_area_m2)
    drag = q_s * (p.cd0 + k * cl ** 2)
    f = ((thrust - drag)[:, None] * t
         + lift[:, None] * (np.cos(phi)[:, None] * n + np.sin(phi)[:, None] * e))
    return f / p.mass_kg - np.array([0.0, 0.0, G_MPS2])


def random_states(rng, n, p, v_lo=None, gamma_max=0.15, v_hi=None):
    v_lo = p.airspeed_min_mps + 5.0 if v_lo is None else v_lo
    v_hi = p.airspeed_max_mps if v_hi is None else v_hi
    return pm.make_state(rng.uniform(-500, 500, n), rng.uniform(-500, 500, n),
                         rng.uniform(50, 300, n), rng.uniform(v_lo, v_hi, n),
                         rng.uniform(-np.pi, np.pi, n), rng.uniform(-gamma_max, gamma_max, n))


def lift_limit(p, v):
    return np.minimum(p.load_factor_max * p.mass_kg * G_MPS2,
                      p.cl_max * 0.5 * p.rho_kgpm3 * v ** 2 * p.wing_area_m2)


def level_state(v=30.0, chi=0.3, gamma=0.0):
    return pm.make_state(0.0, 0.0, 100.0, v, chi, gamma)


def circle_radius_m(xy: np.ndarray) -> float:
    """Least-squares circle fit (Kasa): x^2 + y^2 = 2 a x + 2 b y + c."""
    a_mat = np.column_stack([2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))])
    sol, *_ = np.linalg.lstsq(a_mat, (xy ** 2).sum(axis=1), rcond=None)
    return float(np.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2))


# --------------------------------------------------------------------------- params
def test_params_load_and_derived(params):
    p = params
    assert p.mass_kg == 11.0 and p.bank_max_rad == 1.0472
    ar = 2.8956 ** 2 / 0.55
    assert p.aspect_ratio == pytest.approx(ar, rel=1e-12)
    assert p.induced_drag_factor == pytest.approx(1 / (math.pi * 0.9 * ar), rel=1e-12)
    v, lift = 27.0, 150.0
    q_s = 0.5 * 1.213 * v ** 2 * 0.55
    expect = q_s * (0.043 + p.induced_drag_factor * (lift / q_s) ** 2)
    assert float(p.drag_N(v, lift)) == pytest.approx(expect, rel=1e-12)
    assert p.stall_speed_1g_polar_mps == pytest.approx(15.198, abs=1e-3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass_kg = 12.0          # frozen


@pytest.mark.parametrize("edit, key", [
    ({"wingspan_m": 3.0}, "wingspan_m"),                      # unknown key
    ({"cd0": None}, "cd0"),                                   # missing key (None = remove)
    ({"mass_kg": "11"}, "mass_kg"),                           # string
    ({"oswald_e": True}, "oswald_e"),                         # boolean is not a number
    ({"cl_max": [1.4]}, "cl_max"),                            # array
    ({"thrust_max_N": -1.0}, "thrust_max_N"),                 # out of range
    ({"bank_max_rad": 1.6}, "bank_max_rad"),                  # >= pi/2
    ({"rho_kgpm3": float("nan")}, "rho_kgpm3"),               # not finite
    ({"airspeed_min_mps": 14.0}, "airspeed_min_mps"),         # below the stall speed
])
def test_params_reject_bad_toml_naming_the_key(tmp_path, edit, key):
    values = dict(AEROSONDE)
    for k, v in edit.items():
        if v is None:
            del values[k]
        else:
            values[k] = v
    path = tmp_path / "bad.toml"
    path.write_text(_toml(values))
    with pytest.raises(ValueError, match=f"'{key}'"):
        AircraftParams.from_toml(path)


def test_params_reject_tables_and_syntax(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(_toml(AEROSONDE) + "[engine]\nkind = 'electric'\n")
    with pytest.raises(ValueError, match="'engine'"):
        AircraftParams.from_toml(path)
    path.write_text("mass_kg = = 3\n")
    with pytest.raises(ValueError, match="TOML"):
        AircraftParams.from_toml(path)


def test_params_integer_values_accepted(tmp_path):
    values = dict(AEROSONDE, mass_kg=11, thrust_max_N=40)
    path = tmp_path / "ints.toml"
    path.write_text(_toml(values))
    assert "mass_kg = 11\n" in path.read_text()
    p = AircraftParams.from_toml(path)
    assert isinstance(p.mass_kg, float) and p.mass_kg == 11.0


_REPO_PARAMS = sorted((Path(__file__).resolve().parents[1] / "aircraft").glob("*/params.toml"))


@pytest.mark.skipif(not _REPO_PARAMS, reason="no aircraft/<model>/params.toml in the tree yet")
@pytest.mark.parametrize("path", _REPO_PARAMS, ids=lambda q: q.parent.name)
def test_repository_aircraft_params_load(path):
    """The JSBSim model's parameter file loads, and its stall speed agrees with its polar."""
    p = AircraftParams.from_toml(path)
    assert p.stall_speed_1g_mps == pytest.approx(p.stall_speed_1g_polar_mps, rel=0.05)


# --------------------------------------------------------------------------- model
def test_model_derivative_matches_vector_force_balance(params):
    rng = np.random.default_rng(1)
    n = 500
    x = random_states(rng, n, params, v_lo=15.0, gamma_max=1.2)
    u = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(0, 400, n), rng.uniform(0, 60, n)])
    a_model = pm.accel_enu_mps2(x, u, params)
    assert np.max(np.abs(a_model - newton_accel(x, u, params))) < 1e-10
    d = pm.derivative(x, u, params)
    assert np.allclose(d[:, :3], pm.velocity_enu_mps(x), rtol=0, atol=1e-12)


def test_rk4_converges_at_fourth_order(params):
    """Controls held: halving the step cuts the error ~16x (against a fine reference)."""
    x0 = pm.make_state([0.0], [0.0], [100.0], [30.0], [0.4], [0.05])
    u = np.array([[0.5, 160.0, 30.0]])

    def run(dt, t_end=4.0):
        x = x0.copy()
        for _ in range(round(t_end / dt)):
            x = pm.rk4_step(x, u, params, dt)
        return x

    ref = run(1e-3)
    e1 = np.max(np.abs(run(0.2) - ref))
    e2 = np.max(np.abs(run(0.1) - ref))
    assert 10.0 < e1 / e2 < 22.0


# ------------------------------------------------------------------- FBL inside the envelope
def test_fbl_exact_inside_envelope_1000_random(params):
    """Random states and flyable commands: the model reproduces the command to 1e-9.

    The commands are built from random controls strictly inside the limits
    (through the independent force balance above), so they are inside the
    envelope by construction; the layer must recover them exactly and count nothing.
    """
    p = params
    rng = np.random.default_rng(20240501)
    states, cmds, ctrls = [], [], []
    while sum(len(s) for s in states) < 1000:
        n = 400
        x = random_states(rng, n, p)
        v = x[:, pm.IV]
        u = np.column_stack([rng.uniform(-0.95, 0.95, n) * p.bank_max_rad,
                             rng.uniform(0.05, 0.95, n) * lift_limit(p, v),
                             rng.uniform(0.02, 0.98, n) * p.thrust_max_N])
        a = newton_accel(x, u, p)
        vdot = np.einsum("ij,ij->i", a, pm.path_axes(x)[0])
        ok = ((vdot > -(v - p.airspeed_min_mps) / 1.0 + 0.1)     # the guards' bounds, tau = 1 s
              & (vdot < (p.airspeed_max_mps - v) / 1.0 - 0.1))
        states.append(x[ok]), cmds.append(a[ok]), ctrls.append(u[ok])
    x = np.concatenate(states)[:1000]
    a = np.concatenate(cmds)[:1000]
    u = np.concatenate(ctrls)[:1000]

    fbl = FeedbackLinearisation(p, 1000)
    res = fbl.full(x, a)
    achieved = pm.accel_enu_mps2(x, res.controls, p)      # exact derivative, no differencing
    assert np.max(np.abs(achieved - a)) < 1e-9
    assert np.max(np.abs(res.accel_achieved_mps2 - a)) < 1e-9
    assert np.max(np.abs(res.controls - u) / np.array([1.0, 100.0, 10.0])) < 1e-9
    assert not res.any_saturated.any()
    assert all(sum(c) == 0 for c in fbl.counts().values())


def test_fbl_planar_mode_level_flight_inverse(params):
    """Planar mode at the reference altitude: a horizontal command is reproduced
    exactly and the vertical acceleration is zero."""
    rng = np.random.default_rng(7)
    n = 200
    # below V_max - 1.5 m/s: a 1 m/s^2 (x, y) demand stays clear of the overspeed guard
    x = random_states(rng, n, params, gamma_max=0.0, v_hi=params.airspeed_max_mps - 1.5)
    a_xy = rng.uniform(-1.0, 1.0, (n, 2))
    fbl = FeedbackLinearisation(params, n)
    res = fbl.planar(x, a_xy, alt_ref_m=x[:, pm.IH])
    achieved = pm.accel_enu_mps2(x, res.controls, params)
    assert not res.any_saturated.any()
    assert np.max(np.abs(achieved[:, :2] - a_xy)) < 1e-9
    assert np.max(np.abs(achieved[:, 2])) < 1e-9


def test_fbl_planar_vertical_demand_is_the_altitude_hold(params):
    """The planar mode's vertical demand (computed inside the compiled inverse) is
    AltitudeHold.accel_mps2 of the altitude error and the climb rate, clamp included."""
    rng = np.random.default_rng(11)
    n = 200
    x = random_states(rng, n, params)
    alt_ref = x[:, pm.IH] + rng.uniform(-8.0, 8.0, n)     # errors beyond the 3 m/s^2 clamp
    fbl = FeedbackLinearisation(params, n)
    res = fbl.planar(x, rng.uniform(-1.0, 1.0, (n, 2)), alt_ref_m=alt_ref)
    want = fbl.altitude_hold.accel_mps2(x[:, pm.IH], x[:, pm.IV] * np.sin(x[:, pm.IGAMMA]),
                                        alt_ref)
    assert np.max(np.abs(res.accel_desired_mps2[:, 2] - want)) < 1e-12
    assert np.any(np.abs(want) == fbl.altitude_hold.accel_max_mps2)


def test_altitude_hold_gains_documented():
    hold = AltitudeHold()
    assert (hold.kp_per_s2, hold.kd_per_s) == (1.0, 2.0)
    u = hold.accel_mps2(np.array([100.0, 100.0, 0.0]), np.array([0.0, 1.0, 0.0]), 101.0)
    assert u == pytest.approx([1.0, -1.0, 3.0])        # PD, then the 3 m/s^2 clamp


# --------------------------------------------------------------------------- saturation
def _check_saturated(p, x, a, kinds, fbl=None):
    fbl = fbl or FeedbackLinearisation(p, len(x))
    res = fbl.full(x, a)
    achieved = pm.accel_enu_mps2(x, res.controls, p)
    assert np.max(np.abs(res.accel_achieved_mps2 - achieved)) < 1e-12
    for k in SATURATION_KINDS:
        assert res.saturated[k].tolist() == [k in kinds] * len(x), k
        assert fbl.counts()[k] == [int(k in kinds)] * len(x), k
    assert np.all(np.linalg.norm(achieved - a, axis=1) > 1e-3)
    return res, achieved


def test_saturation_bank(params):
    p = params
    x = level_state()
    _, _, e = pm.path_axes(x)
    a = 2.0 * G_MPS2 * e                         # 2 g level turn: needs 63.4 deg, n = 2.24
    res, ach = _check_saturated(p, x, a, {"bank"})
    assert res.bank_rad[0] == pytest.approx(p.bank_max_rad, abs=1e-12)
    assert ach[0, 2] == pytest.approx(0.0, abs=1e-9)                  # altitude kept first
    assert ach[0] @ e[0] == pytest.approx(G_MPS2 * math.tan(p.bank_max_rad), rel=1e-9)
    t, _, _ = pm.path_axes(x)
    assert ach[0] @ t[0] == pytest.approx(0.0, abs=1e-9)      # thrust uses the flown lift's drag


def test_saturation_load_factor_and_cl_max(params):
    p = params
    # structural: V = 40 m/s (CL_max q S = 747 N > 2.5 m g = 270 N), pull-up of 2 g
    x = level_state(v=40.0)
    res, ach = _check_saturated(p, x, np.array([[0.0, 0.0, 2.0 * G_MPS2]]), {"load_factor"})
    assert res.lift_N[0] == pytest.approx(p.load_factor_max * p.mass_kg * G_MPS2, rel=1e-12)
    assert ach[0, 2] == pytest.approx((p.load_factor_max - 1.0) * G_MPS2, rel=1e-9)
    # aerodynamic: V = 21 m/s, CL_max q S = 206 N = 1.9 m g < 2.5 m g, pull-up of 1.2 g
    x = level_state(v=21.0)
    res, ach = _check_saturated(p, x, np.array([[0.0, 0.0, 1.2 * G_MPS2]]), {"load_factor"})
    l_aero = p.cl_max * 0.5 * p.rho_kgpm3 * 21.0 ** 2 * p.wing_area_m2
    assert res.lift_N[0] == pytest.approx(l_aero, rel=1e-12)
    # a turn beyond the load limit but inside the bank limit: the lateral part is cut
    x = level_state(v=40.0)
    _, _, e = pm.path_axes(x)
    a = 1.6 * G_MPS2 * e + np.array([[0.0, 0.0, 1.0 * G_MPS2]])   # B = 2g, C = 1.6g: n = 2.56
    res, ach = _check_saturated(p, x, a, {"load_factor"})
    assert ach[0, 2] == pytest.approx(G_MPS2, rel=1e-9)
    assert ach[0] @ e[0] == pytest.approx(G_MPS2 * math.sqrt(2.5 ** 2 - 4.0), rel=1e-9)
    assert ach[0] @ pm.path_axes(x)[0][0] == pytest.approx(0.0, abs=1e-9)


def test_saturation_thrust_max_and_min(params):
    p = params
    x = level_state(v=30.0)
    t, _, _ = pm.path_axes(x)
    res, ach = _check_saturated(p, x, 5.0 * t, {"thrust_max"})       # needs 55 N + drag
    assert res.thrust_N[0] == p.thrust_max_N
    x = level_state(v=35.0)
    t, _, _ = pm.path_axes(x)
    res, ach = _check_saturated(p, x, -3.0 * t, {"thrust_min"})      # needs T < 0
    assert res.thrust_N[0] == 0.0
    assert ach[0] @ t[0] == pytest.approx(-res.drag_N[0] / p.mass_kg, rel=1e-9)


def test_saturation_airspeed_min_guard(params):
    p = params
    x = level_state(v=20.5)
    t, _, _ = pm.path_axes(x)
    res, ach = _check_saturated(p, x, -1.0 * t, {"airspeed_min"})
    assert ach[0] @ t[0] == pytest.approx(-(20.5 - p.airspeed_min_mps) / 1.0, rel=1e-9)
    # below the minimum: a zero command is answered with an acceleration back up
    x = level_state(v=19.0)
    res, ach = _check_saturated(p, x, np.zeros((1, 3)), {"airspeed_min"})
    assert ach[0] @ pm.path_axes(x)[0][0] == pytest.approx(1.0, rel=1e-9)


def test_saturation_airspeed_max_guard(params):
    """Overspeed protection: near V_max a forward demand is cut to (V_max - V) / tau, and
    beyond it a zero command is answered with a deceleration back down."""
    p = params
    x = level_state(v=39.5)
    t, _, _ = pm.path_axes(x)
    res, ach = _check_saturated(p, x, 2.0 * t, {"airspeed_max"})
    assert ach[0] @ t[0] == pytest.approx((p.airspeed_max_mps - 39.5) / 1.0, rel=1e-9)
    x = level_state(v=41.0)
    res, ach = _check_saturated(p, x, np.zeros((1, 3)), {"airspeed_max"})
    assert ach[0] @ pm.path_axes(x)[0][0] == pytest.approx(-1.0, rel=1e-9)


def test_atan2_branch_push_over_is_saturated(params):
    """B < 0 (push-over, u_h < -g in level flight) would need |phi| > 90 deg with L >= 0:
    counted as a bank saturation, flown ballistic (L = 0, phi = 0)."""
    p = params
    x = level_state()
    _, _, e = pm.path_axes(x)
    a = np.array([[0.0, 0.0, -1.5 * G_MPS2]]) + 3.0 * e
    res, ach = _check_saturated(p, x, a, {"bank"})
    assert res.lift_N[0] == 0.0 and res.bank_rad[0] == 0.0
    assert ach[0, 2] == pytest.approx(-G_MPS2, rel=1e-12)        # free fall, no turn
    assert ach[0] @ e[0] == pytest.approx(0.0, abs=1e-12)
    assert res.thrust_N[0] == pytest.approx(res.drag_N[0], rel=1e-12)   # speed still held
    # B < 0 reached through the flight-path angle: steep climb, strong along-track push
    x = level_state(v=30.0, gamma=0.15)
    t, n, _ = pm.path_axes(x)
    a = 2.0 * t - 12.0 * n                                          # B = g cos(g) - 12 < 0
    res = invert(p, x, a)
    assert res.saturated["bank"][0] and res.lift_N[0] == 0.0


def test_atan2_sign_of_bank_matches_turn_direction(params):
    x = pm.make_state([0, 0], [0, 0], [100, 100], [30, 30], [0.3, 0.3], [0.0, 0.0])
    _, _, e = pm.path_axes(x)
    res = invert(params, x, np.array([2.0, -2.0])[:, None] * e)
    assert res.bank_rad[0] > 0 > res.bank_rad[1]
    chi_dot = pm.derivative(x, res.controls, params)[:, pm.ICHI]
    assert chi_dot[0] == pytest.approx(2.0 / 30.0) and chi_dot[1] == pytest.approx(-2.0 / 30.0)


def test_saturation_random_commands_consistent(params):
    """Any command, in or out of the envelope: controls inside the limits, achieved =
    the model's acceleration, achieved = desired exactly where nothing bit, counters =
    the number of bits."""
    p = params
    rng = np.random.default_rng(99)
    n = 2000
    x = random_states(rng, n, p, v_lo=17.0, gamma_max=0.4)
    a = rng.normal(0.0, 8.0, (n, 3))
    fbl = FeedbackLinearisation(p, n)
    res = fbl.full(x, a)
    v = x[:, pm.IV]
    assert np.all(np.abs(res.bank_rad) <= p.bank_max_rad + 1e-12)
    assert np.all((res.lift_N >= 0) & (res.lift_N <= lift_limit(p, v) * (1 + 1e-12)))
    assert np.all((res.thrust_N >= 0) & (res.thrust_N <= p.thrust_max_N))
    achieved = pm.accel_enu_mps2(x, res.controls, p)
    assert np.max(np.abs(res.accel_achieved_mps2 - achieved)) < 1e-12
    err = np.linalg.norm(achieved - a, axis=1)
    sat = res.any_saturated
    assert 0.2 < sat.mean() < 0.95                  # both populations are exercised
    assert np.max(err[~sat]) < 1e-9
    assert np.all(err[sat] > 0.0)
    for k in SATURATION_KINDS:
        assert res.saturated[k].any(), k
        assert fbl.counts()[k] == res.saturated[k].astype(int).tolist()
    vdot = np.einsum("ij,ij->i", achieved, pm.path_axes(x)[0])
    guard_ok = ~(res.saturated["thrust_min"] | res.saturated["thrust_max"])
    assert np.all(vdot[guard_ok] >= -(v[guard_ok] - p.airspeed_min_mps) - 1e-9)
    assert np.all(vdot[guard_ok] <= (p.airspeed_max_mps - v[guard_ok]) + 1e-9)


# --------------------------------------------------------------------------- plant
def _plant(params, n=3, **kw):
    rng = np.random.default_rng(3)
    args = dict(pos_m=rng.uniform(0, 50, (n, 2)), ground_speed_mps=rng.uniform(27, 35, n),
                heading_rad=rng.uniform(np.pi / 6, np.pi / 4, n), alt_m=100.0,
                dt_s=0.02, physics_rate_hz=100.0)
    args.update(kw)
    return PointMassPlant(params, **args)


def test_plant_protocol_and_state(params_path):
    plant = _plant(params_path, n=4)
    assert isinstance(plant, Plant) and plant.n_agents == 4 and plant.dim == 2
    assert plant.n_substeps == 2
    s = plant.state()
    assert s.pos_m.shape == (4, 2) and s.vel_mps.shape == (4, 2)
    for k in ("airspeed_mps", "bank_rad", "lift_N", "thrust_N", "alt_m", "gamma_rad",
              "heading_rad"):
        assert s.extra[k].shape == (4,), k
    assert np.allclose(np.hypot(*s.vel_mps.T), s.extra["airspeed_mps"])
    assert s.extra["lift_N"] == pytest.approx([11.0 * G_MPS2] * 4)
    c = plant.counters()
    assert set(c) == set(SATURATION_KINDS)
    assert all(isinstance(v, list) and v == [0] * 4 for v in c.values())
    s.pos_m[:] = 1e6                                   # a copy
    assert np.all(plant.state().pos_m < 1e3)
    plant.close()


def test_plant_refuses_non_integer_physics_ratio(params):
    with pytest.raises(ScenarioError, match="integer"):
        _plant(params, dt_s=0.02, physics_rate_hz=120.0)
    assert substeps_per_period(1 / 30, 120.0) == 4
    assert _plant(params, dt_s=1 / 30, physics_rate_hz=120.0).n_substeps == 4


def test_plant_refuses_bad_initial_conditions(params):
    with pytest.raises(ScenarioError, match="ground_speed_mps"):
        _plant(params, ground_speed_mps=[30.0, 45.0, 30.0])
    with pytest.raises(ScenarioError, match="pos_m"):
        _plant(params, pos_m=np.zeros((3, 3)))
    plant = _plant(params)
    with pytest.raises(SimulationError):
        plant.step(np.full((3, 2), np.nan))
    with pytest.raises(ValueError):
        plant.step(np.zeros((3, 3)))


def test_plant_straight_flight_holds_altitude(params):
    """Planar, 3 aircraft flying straight for 20 s, speeding up and slowing down
    (+-0.5 m/s^2 along track, switched every 5 s), starting with a small climb
    (gamma0 = 3 mrad, 0.09 m/s): the altitude hold keeps them within 0.1 m."""
    plant = _plant(params, flight_path_rad=0.003)
    h0 = plant.state().extra["alt_m"].copy()
    dev = 0.0
    for k in range(1000):
        s = plant.state()
        along = s.vel_mps / np.linalg.norm(s.vel_mps, axis=1, keepdims=True)
        sign = 1.0 if (k // 250) % 2 == 0 else -1.0
        plant.step(0.5 * sign * along)
        dev = max(dev, float(np.max(np.abs(plant.state().extra["alt_m"] - h0))))
    s = plant.state()
    assert plant.time_s == pytest.approx(20.0)
    assert dev < 0.1
    assert dev > 1e-3                      # the perturbation was really there
    assert np.max(np.abs(s.extra["gamma_rad"])) < 1e-4
    assert all(sum(v) == 0 for v in plant.counters().values())


def test_plant_altitude_step_converges(params):
    plant = _plant(params, n=2, alt_ref_m=[105.0, 95.0])
    for _ in range(500):
        plant.step(np.zeros((2, 2)))
    alt = plant.state().extra["alt_m"]
    assert alt == pytest.approx([105.0, 95.0], abs=0.1)
    for _ in range(500):
        plant.step(np.zeros((2, 2)))
    assert plant.state().extra["alt_m"] == pytest.approx([105.0, 95.0], abs=1e-3)


@pytest.mark.parametrize("every_substep, dt_s", [(True, 0.02), (True, 0.1), (False, 0.1)])
def test_plant_level_turn_radius(params, every_substep, dt_s):
    """A constant lateral acceleration of 2 m/s^2 (re-aimed at the left of the velocity
    every control period): a level turn of radius V^2 / a, bank atan(a / g)."""
    a_lat = 2.0
    plant = PointMassPlant(params, pos_m=[[0.0, 0.0]], ground_speed_mps=30.0, heading_rad=0.6,
                           alt_m=100.0, dt_s=dt_s, physics_rate_hz=100.0,
                           fbl_every_substep=every_substep)
    xy, v, h = [], [], []
    for _ in range(round(20.0 / dt_s)):                 # 20 s: 0.71 of a turn
        vel = plant.state().vel_mps[0]
        left = np.array([-vel[1], vel[0]]) / np.linalg.norm(vel)
        plant.step((a_lat * left)[None, :])
        s = plant.state()
        xy.append(s.pos_m[0]), v.append(s.extra["airspeed_mps"][0]), h.append(s.extra["alt_m"][0])
    radius = circle_radius_m(np.array(xy))
    expect = np.mean(v) ** 2 / a_lat
    assert abs(radius - expect) / expect < 0.01
    assert abs(radius - 30.0 ** 2 / a_lat) / (30.0 ** 2 / a_lat) < 0.01
    assert np.max(np.abs(np.array(h) - 100.0)) < 0.1
    assert plant.state().extra["bank_rad"][0] == pytest.approx(math.atan(a_lat / G_MPS2), rel=1e-3)


def _double_integrator_error(params, physics_rate_hz, every_substep, dt_s=0.02, t_end_s=5.0):
    """Max position error (m) of the planar plant against the ideal double integrator
    under the same random piecewise-constant commands (|a_i| <= 0.7 m/s^2, inside
    the envelope)."""
    n = 5
    plant = _plant(params, n=n, dt_s=dt_s, physics_rate_hz=physics_rate_hz,
                   fbl_every_substep=every_substep)
    rng = np.random.default_rng(11)
    s = plant.state()
    pos, vel = s.pos_m.copy(), s.vel_mps.copy()
    for _ in range(round(t_end_s / dt_s)):
        a = rng.uniform(-0.7, 0.7, (n, 2))
        plant.step(a)
        pos += vel * dt_s + 0.5 * a * dt_s * dt_s
        vel += a * dt_s
        if every_substep:
            assert np.max(np.abs(plant.state().extra["accel_achieved_mps2"] - a)) < 1e-3
    assert all(sum(v) == 0 for v in plant.counters().values())
    return float(np.max(np.abs(plant.state().pos_m - pos)))


def test_plant_matches_double_integrator_inside_envelope(params):
    """FBL at every substep realises the zero-order hold of the acceleration: the
    plant follows the ideal double integrator, with an error of first order in the
    physics step (bank, lift and thrust are held over one substep while the velocity
    frame turns). Evaluated once per control period instead, the error is set by the
    control period and does not shrink with the physics rate."""
    e100 = _double_integrator_error(params, 100.0, True)
    e1000 = _double_integrator_error(params, 1000.0, True)
    assert e1000 < 5e-5
    assert 8.0 < e100 / e1000 < 12.0
    once_100 = _double_integrator_error(params, 100.0, False, dt_s=0.1)
    once_1000 = _double_integrator_error(params, 1000.0, False, dt_s=0.1)
    assert once_1000 == pytest.approx(once_100, rel=0.05)
    assert once_1000 > 20.0 * _double_integrator_error(params, 1000.0, True, dt_s=0.1)


def test_plant_counts_saturation_per_control_period(params):
    """A 3 g level-turn demand for 10 periods: 10 bank (and load-factor) events per
    aircraft, not 10 x substeps;
    the achieved lateral acceleration is the bank-limited level turn's, g tan(60 deg)."""
    plant = _plant(params, n=2, physics_rate_hz=200.0)
    assert plant.n_substeps == 4
    for _ in range(10):
        s = plant.state()
        left = np.column_stack([-s.vel_mps[:, 1], s.vel_mps[:, 0]])
        left /= np.linalg.norm(left, axis=1, keepdims=True)
        plant.step(3.0 * G_MPS2 * left)
    c = plant.counters()
    assert c["bank"] == [10, 10]
    assert c["load_factor"] == [10, 10]          # the demand (n = 3.2) violates it too
    assert c["airspeed_min"] == [0, 0] and c["thrust_max"] == [0, 0]
    s = plant.state()
    ach = s.extra["accel_achieved_mps2"]
    assert np.linalg.norm(ach, axis=1) == pytest.approx(
        [G_MPS2 * math.tan(params.bank_max_rad)] * 2, rel=2e-3)
    assert np.abs(s.extra["bank_rad"]) == pytest.approx([params.bank_max_rad] * 2)


def test_plant_3d_mode_climb(params):
    """3-D mode: (N, 3) positions and commands; a 0.5 m/s^2 vertical command for 2 s
    gives h'' = 0.5 (h rises by 1 m, climbs at 1 m/s)."""
    plant = _plant(params, n=2, dim=3)
    s0 = plant.state()
    assert s0.pos_m.shape == (2, 3) and s0.vel_mps.shape == (2, 3)
    a = np.zeros((2, 3))
    a[:, 2] = 0.5
    for _ in range(100):
        plant.step(a)
    s = plant.state()
    assert s.pos_m[:, 2] - s0.pos_m[:, 2] == pytest.approx([1.0, 1.0], abs=1e-4)
    assert s.vel_mps[:, 2] == pytest.approx([1.0, 1.0], abs=1e-5)
    # horizontal velocity unchanged, up to the first-order hold error of the lift
    # (about g * gamma_dot * h / 2 * t = 9.8 * 0.017 * 0.005 * 2 = 1.6e-3 m/s)
    assert np.allclose(s.vel_mps[:, :2], s0.vel_mps[:, :2], rtol=0, atol=3e-3)

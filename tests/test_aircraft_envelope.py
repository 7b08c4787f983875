"""Envelope of the JSBSim Aerosonde-class UAV (aircraft/aerosonde_uav) and its inner loops.

Everything is loaded from the repository path alone (FGFDMExec(root=<repo>)),
flown through :class:`cosim.flight.jsbsim_uav.JsbsimUav` at 100 m, and
checked against aircraft/aerosonde_uav/params.toml, the numbers the
feedback-linearisation layer uses.

The physics rate is 120 Hz unless ``UAV_TEST_RATE_HZ`` says otherwise (used to
check that a lower rate still passes: ``UAV_TEST_RATE_HZ=60 pytest ...``).
Bank signs are JSBSim's (> 0 right wing down, turning towards -chi), as in
the wrapper; the point-mass/FBL phi is the negative.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

jsbsim = pytest.importorskip("jsbsim")

from cosim.flight.jsbsim_uav import PROP, JsbsimUav  # noqa: E402
from cosim.flight.params import G_MPS2, AircraftParams  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MODEL = "aerosonde_uav"
# the physics rate scenarios/flight_13uav.toml flies at (UAV_TEST_RATE_HZ to try others)
RATE_HZ = float(os.environ.get("UAV_TEST_RATE_HZ", "100"))
PARAMS = AircraftParams.from_toml(REPO / "aircraft" / MODEL / "params.toml")


def uav(**kw) -> JsbsimUav:
    kw.setdefault("rate_hz", RATE_HZ)
    kw.setdefault("alt_m", 100.0)
    return JsbsimUav(MODEL, **kw)


def polar_drag_N(airspeed_mps: float, load_factor: float) -> float:
    """Drag of the params.toml polar for lift = n m g at the given airspeed."""
    lift = load_factor * PARAMS.mass_kg * G_MPS2
    return float(PARAMS.drag_N(airspeed_mps, lift))


def fly(u: JsbsimUav, seconds: float, every_s: float = 0.05):
    """Step ``seconds``, sampling (t, pos, vel, airspeed, bank, n) every ``every_s``."""
    n = max(1, round(every_s * u.rate_hz))
    rows = []
    for _ in range(round(seconds * u.rate_hz / n)):
        u.step(n)
        s = u.state()
        rows.append((s.t_s, *s.pos_m, *s.vel_mps, s.airspeed_mps, s.bank_rad, s.load_factor))
    return np.array(rows)


T, X, Y, Z, VX, VY, VZ, VA, BANK, NZ = range(10)


# ------------------------------------------------------------------ model files
def test_model_loads_from_repository_path_alone():
    fdm = jsbsim.FGFDMExec(str(REPO))
    fdm.set_debug_level(0)
    assert fdm.load_model(MODEL)
    fdm.run_ic()
    assert fdm["inertia/weight-lbs"] * 0.45359237 == pytest.approx(PARAMS.mass_kg, rel=1e-5)
    assert fdm["metrics/Sw-sqft"] * 0.3048**2 == pytest.approx(PARAMS.wing_area_m2, rel=1e-5)
    assert fdm["metrics/bw-ft"] * 0.3048 == pytest.approx(PARAMS.span_m, rel=1e-5)
    # the autopilot system file was found and loaded (its interface exists)
    for name in (PROP.BANK_CMD, PROP.NZ_CMD, PROP.THRUST_CMD, PROP.NZ_MEAS, PROP.MU):
        assert fdm.get_property_manager().hasNode(name), name


def test_jsbsim_drag_is_the_params_polar():
    """In a turn and at low speed, JSBSim's drag equals 0.5 rho V^2 S (cd0 + k CL^2)."""
    for speed, bank in ((30.0, 0.0), (22.0, math.radians(40))):
        u = uav(speed_mps=speed)
        u.set_command(bank, 1.0 / math.cos(bank), u.trim_result.thrust_N)
        u.step(round(2 * u.rate_hz))
        v, lift = u.airspeed_mps, u.lift_N
        qs = 0.5 * u.rho_kgpm3 * v * v * PARAMS.wing_area_m2
        cl = lift / qs
        assert u.drag_N == pytest.approx(qs * (PARAMS.cd0 + PARAMS.induced_drag_factor * cl**2),
                                         rel=1e-6)
    assert u.rho_kgpm3 == pytest.approx(PARAMS.rho_kgpm3, abs=2e-4)  # at 100 m


# ------------------------------------------------------------------ trim and level flight
def test_trim_30mps_residuals_and_thrust():
    u = uav(speed_mps=30.0, chi_rad=0.4)
    tr = u.trim_result
    assert np.all(np.abs(tr.residual[:2]) < 1e-6)  # udot, wdot, m/s^2
    assert abs(tr.residual[2]) < 1e-6  # qdot, rad/s^2
    # thrust = drag of the polar at n = 1 (thrust sin(alpha) ~ 0.3 N of lift aside)
    assert tr.thrust_N == pytest.approx(polar_drag_N(30.0, 1.0), rel=0.01)
    s = u.state()
    assert s.airspeed_mps == pytest.approx(30.0, abs=1e-6)
    assert np.allclose(s.vel_mps, [30 * math.cos(0.4), 30 * math.sin(0.4), 0.0], atol=1e-6)
    assert s.yaw_rad == pytest.approx(0.4, abs=1e-9)
    assert np.allclose(s.pos_m, [0.0, 0.0, 100.0], atol=1e-6)


@pytest.mark.parametrize("speed", [30.0, 27.0, 35.0, PARAMS.airspeed_min_mps,
                                   PARAMS.airspeed_max_mps])
def test_level_flight_holds_for_20s(speed):
    """Bank 0, n = 1, trim thrust: altitude within 2 m and speed within 1 m/s for 20 s."""
    chi = 0.6
    u = uav(speed_mps=speed, chi_rad=chi, pos_enu_m=(100.0, -50.0))
    u.set_command(0.0, 1.0, u.trim_result.thrust_N)
    r = fly(u, 20.0)
    assert np.max(np.abs(r[:, Z] - 100.0)) < 2.0
    assert np.max(np.abs(r[:, VA] - speed)) < 1.0
    assert np.max(np.abs(r[:, BANK])) < math.radians(0.5)
    # ENU bookkeeping: the track is the requested course from the initial position
    # (Coriolis turns a wings-level path by ~1e-4 rad/s at 45.5 N: 0.1 deg tolerance)
    track = math.atan2(r[-1, Y] + 50.0, r[-1, X] - 100.0)
    assert track == pytest.approx(chi, abs=math.radians(0.1))
    assert math.hypot(r[-1, X] - 100.0, r[-1, Y] + 50.0) == pytest.approx(20.0 * speed, rel=0.01)


# ------------------------------------------------------------------ stall
def measure_stall_speed(rate_hz: float = RATE_HZ, decel_mps2: float = 0.5):
    """Decelerate at n = 1, wings level, until the load factor cannot be held.

    Thrust = polar drag - m * decel (so the airspeed falls by ~decel m/s^2);
    the 1-g stall speed is the airspeed at which the measured load factor first
    drops below 0.98 (after the 2-s transient of the thrust cut). Returns
    (stall speed m/s, lift coefficient there, elevator rad there).
    """
    u = uav(speed_mps=30.0, rate_hz=rate_hz)
    n = max(1, round(0.05 * u.rate_hz))
    while u.t_s < 80.0:
        drag = float(PARAMS.drag_N(u.airspeed_mps, u.lift_N))
        u.set_command(0.0, 1.0, max(0.0, drag - u.mass_kg * decel_mps2))
        u.step(n)
        if u.t_s > 2.0 and u.load_factor < 0.98:
            v = u.airspeed_mps
            cl = u.lift_N / (0.5 * u.rho_kgpm3 * v * v * PARAMS.wing_area_m2)
            return v, cl, u.fdm[PROP.ELEV_POS]
    raise AssertionError("the load factor held down to 80 s: no stall found")


def test_stall_speed_1g_below_20mps_and_as_in_params():
    v_stall, cl, elevator = measure_stall_speed()
    print(f"\n1-g stall: V = {v_stall:.2f} m/s, CL = {cl:.3f}, elevator = {elevator:.4f} rad")
    assert v_stall < 20.0
    assert v_stall == pytest.approx(PARAMS.stall_speed_1g_mps, abs=0.3)
    assert PARAMS.airspeed_min_mps > 1.2 * v_stall
    assert cl == pytest.approx(PARAMS.cl_max, rel=0.03)
    assert elevator == pytest.approx(-0.5236, abs=1e-3)  # elevator-limited, see params.toml


# ------------------------------------------------------------------ turns
@pytest.mark.parametrize("bank_deg", [45.0, -45.0])
def test_level_45deg_turn_sustained_30s(bank_deg):
    """n = 1/cos 45, thrust = polar drag: bank, altitude, speed and turn rate hold for 30 s."""
    bank = math.radians(bank_deg)
    n = 1.0 / math.cos(bank)
    u = uav(speed_mps=30.0, chi_rad=0.0)
    thrust = polar_drag_N(30.0, n)
    assert thrust < PARAMS.thrust_max_N and n < PARAMS.load_factor_max
    assert abs(bank) <= PARAMS.bank_max_rad
    u.set_command(bank, n, thrust)
    r = fly(u, 30.0)
    after = r[:, T] > 3.0
    assert np.max(np.abs(np.degrees(r[after, BANK]) - bank_deg)) < 2.0
    assert np.max(np.abs(r[:, Z] - 100.0)) < 3.0
    assert np.max(np.abs(r[:, VA] - 30.0)) < 2.0
    # a coordinated level turn: chi' = -g tan(bank) / V (bank > 0: right, towards -chi)
    chi = np.unwrap(np.arctan2(r[:, VY], r[:, VX]))
    rate = np.polyfit(r[after, T], chi[after], 1)[0]
    assert rate == pytest.approx(-G_MPS2 * math.tan(bank) / 30.0, rel=0.03)


def test_bank_step_response_30deg():
    u = uav(speed_mps=30.0)
    u.set_command(math.radians(30.0), 1.0 / math.cos(math.radians(30.0)),
                  polar_drag_N(30.0, 1.0 / math.cos(math.radians(30.0))))
    r = fly(u, 4.0, every_s=1.0 / u.rate_hz)
    bank = np.degrees(r[:, BANK])
    t90 = r[np.argmax(bank >= 27.0), T]
    print(f"\nbank step 30 deg: 90 % at {t90:.3f} s, peak {bank.max():.2f} deg")
    assert 0.1 < t90 < 1.5
    assert bank.max() < 33.0  # overshoot < 10 %
    assert np.all(np.abs(bank[r[:, T] > 2.0] - 30.0) < 1.0)


def test_load_factor_step_response():
    """Wings level, n 1 -> 1.2: within 5 % of the step after 0.6 s, overshoot < 25 %."""
    u = uav(speed_mps=30.0)
    u.set_command(0.0, 1.2, u.trim_result.thrust_N)
    r = fly(u, 1.5, every_s=1.0 / u.rate_hz)
    x = (r[:, NZ] - 1.0) / 0.2
    assert np.max(x) < 1.25
    assert np.all(np.abs(x[r[:, T] > 0.6] - 1.0) < 0.05)


# ------------------------------------------------------------------ wind, turbulence
def test_trim_in_wind_gives_requested_ground_velocity():
    wind_ned = (4.0, -3.0, 0.0)
    u = uav(speed_mps=30.0, chi_rad=0.7, wind_ned_mps=wind_ned)
    vg = np.array([30 * math.cos(0.7), 30 * math.sin(0.7), 0.0])
    assert np.allclose(u.vel_mps, vg, atol=1e-6)
    air = vg - np.array([wind_ned[1], wind_ned[0], 0.0])  # ENU wind = (east, north, up)
    assert u.airspeed_mps == pytest.approx(np.linalg.norm(air), abs=1e-6)
    u.set_command(0.0, 1.0, u.trim_result.thrust_N)
    r = fly(u, 10.0)
    assert np.max(np.abs(r[:, Z] - 100.0)) < 1.0
    assert np.allclose(r[-1, VX:VZ + 1], vg, atol=0.5)


def test_turbulence_is_repeatable_with_a_seed():
    def run(seed):
        u = uav(speed_mps=30.0, turb_severity=3, turb_wind20_mps=8.0, seed=seed)
        u.set_command(0.0, 1.0, u.trim_result.thrust_N)
        return fly(u, 5.0, every_s=0.5)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a, b)
    assert not np.allclose(a[:, VA], c[:, VA])
    assert np.ptp(a[:, VA]) > 0.1  # the turbulence does something
    assert np.max(np.abs(a[:, Z] - 100.0)) < 10.0


@pytest.mark.parametrize("speed", [15.0, 60.0])
def test_trim_outside_the_envelope_raises(speed):
    """Below the 1-g stall speed (elevator limit) or above full thrust there is no trim."""
    with pytest.raises(RuntimeError, match="cannot trim"):
        uav(speed_mps=speed)


def test_swarm_io_reads_and_commands_like_each_uav():
    """SwarmIO (the batched path the in-process plant uses) sets the same
    commands and reads the same states as the per-UAV interface."""
    from cosim.flight.jsbsim_uav import SwarmIO  # noqa: PLC0415

    def make():
        return [uav(pos_enu_m=(40.0 * i, -15.0 * i), chi_rad=0.4 * i, speed_mps=27.0 + 2 * i)
                for i in range(3)]

    a, b = make(), make()
    io = SwarmIO(b)
    bank = np.array([0.3, -0.2, 0.1])
    nz = np.array([1.2, 0.9, 1.05])
    thrust = np.array([12.0, 18.0, 9.0])
    for _ in range(20):
        for i, u in enumerate(a):
            u.set_command(bank[i], nz[i], thrust[i])
            u.step(3)
        io.command_and_step(bank, nz, thrust, 3)
    mo, att = io.motion(), io.attitude()
    for i, u in enumerate(a):
        # against the individual properties (each its own read and conversion)
        assert mo.pos_m[i] == pytest.approx(u.pos_m, abs=1e-9)
        assert mo.vel_mps[i] == pytest.approx(u.vel_mps, abs=1e-12)
        assert mo.airspeed_mps[i] == pytest.approx(u.airspeed_mps, rel=1e-12)
        assert att.beta_rad[i] == pytest.approx(u.fdm[PROP.BETA], rel=1e-12, abs=1e-12)
        for name in ("t_s", "roll_rad", "bank_rad", "pitch_rad", "yaw_rad",
                     "alpha_rad", "lift_N", "drag_N", "load_factor", "thrust_N"):
            assert getattr(att, name)[i] == pytest.approx(getattr(u, name), rel=1e-12,
                                                          abs=1e-12), name
        s = u.state()      # the one-UAV read-out goes through SwarmIO as well
        assert s.pos_m == pytest.approx(u.pos_m, abs=1e-9)
        assert s.load_factor == pytest.approx(u.load_factor, rel=1e-12)
        assert s.beta_rad == pytest.approx(att.beta_rad[i], rel=1e-12, abs=1e-12)
    # the two swarms were commanded alike: they flew alike (not merely both read alike)
    assert mo.pos_m[0] != pytest.approx(mo.pos_m[1])
    assert abs(att.bank_rad[0] - 0.3) < 0.1


def test_step_and_motion_equals_stepping_then_reading_to_the_bit():
    """SwarmIO.step_and_motion (each UAV read right after its own steps, the plant's
    period) flies and reads exactly what command_and_step followed by motion does."""
    from cosim.flight.jsbsim_uav import SwarmIO  # noqa: PLC0415

    def make():
        return SwarmIO([uav(pos_enu_m=(40.0 * i, -15.0 * i), chi_rad=0.4 * i,
                            speed_mps=27.0 + 2 * i) for i in range(3)])

    a, b = make(), make()
    rng = np.random.default_rng(3)
    for _ in range(25):
        bank, nz = rng.uniform(-0.4, 0.4, 3), rng.uniform(0.9, 1.3, 3)
        thrust = rng.uniform(8.0, 20.0, 3)
        a.command_and_step(bank, nz, thrust, 2)
        ma = a.motion()
        mb = b.step_and_motion(bank, nz, thrust, 2)
        for name in ("pos_m", "vel_mps", "airspeed_mps"):
            assert np.array_equal(getattr(ma, name), getattr(mb, name)), name
    assert not np.array_equal(ma.pos_m[0], ma.pos_m[1])   # they flew apart
    # set-points for fewer (or more) UAVs than the swarm has: refused before any is flown
    t0 = [u.fdm.get_sim_time() for u in b.uavs]
    for step in (b.step_and_motion, b.command_and_step):
        with pytest.raises(ValueError, match=r"load_factor must have shape \(3,\), got \(2,\)"):
            step(bank, nz[:2], thrust, 2)
        with pytest.raises(ValueError, match=r"thrust_N must have shape \(3,\), got \(3, 1\)"):
            step(bank, nz, thrust[:, None], 2)
    assert [u.fdm.get_sim_time() for u in b.uavs] == t0


def test_aircraft_root_from_the_environment_or_a_clear_error(tmp_path, monkeypatch):
    """A non-editable install has no repository next to the package: COSIM_AIRCRAFT_ROOT
    points at the directory holding aircraft/, and a wrong one is named in the error."""
    import shutil  # noqa: PLC0415

    from cosim.flight.params import aircraft_root  # noqa: PLC0415

    shutil.copytree(REPO / "aircraft", tmp_path / "aircraft")
    monkeypatch.setenv("COSIM_AIRCRAFT_ROOT", str(tmp_path))
    assert aircraft_root() == tmp_path
    u = JsbsimUav(MODEL, rate_hz=RATE_HZ, alt_m=100.0)      # loads from the copy
    assert u.root_dir == tmp_path and u.trim_result.airspeed_mps == pytest.approx(30.0, abs=0.1)
    monkeypatch.setenv("COSIM_AIRCRAFT_ROOT", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere.*COSIM_AIRCRAFT_ROOT"):
        aircraft_root()

"""The paper's 13-UAV swarm flown by aircraft at 50 Hz (scenarios/flight_13uav*.toml).

The gains are flight-feasible choices (k_r = 10 instead of 450000, see the
scenario file); the [outcome] thresholds are those of the task: containment
1 m, velocity spread 0.5 m/s, collision 3 m. flight_13uav runs once over its
default duration (60 s) on the point-mass plant and once on JSBSim, the
conventional baseline once on the point-mass plant. Measured: 30 s of CPU, 158 s
wall on a 2-core machine shared with other jobs.
"""
import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.flight.params import AircraftParams
from cosim.plants.flight import CommandLimiter, params_path
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario


@pytest.fixture(scope="module")
def flight_run(tmp_path_factory):
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    out = tmp_path_factory.mktemp("flight_13uav")
    s = run_scenario(sc, out, plant="pointmass")
    tel = pq.read_table(out / "telemetry.parquet", columns=["airspeed_mps", "alt_m"])
    return sc, s, {k: tel.column(k).to_numpy() for k in ("airspeed_mps", "alt_m")}


def test_flight_13uav_pointmass_is_contained(flight_run):
    sc, s, _ = flight_run
    assert s["exit_code"] == 0 and s["error"] is None
    assert s["plant"] == "pointmass" and s["control_rate_hz"] == 50
    assert s["duration_s"] >= 60.0 and s["sim_time_s"] == pytest.approx(s["duration_s"])
    assert s["outcome"] == "contained"
    assert s["final"]["containment_error_m"] < 1.0
    assert s["final"]["velocity_spread_mps"] < 0.5
    assert s["min_separation_m"] > 3.0
    assert s["final"]["malicious_neighbours"] == [2, 5, 7, 10]
    assert s["malicious_intrusion"]["steps"] == 0
    assert sc["outcome"]["containment_tol_m"] == 1.0
    assert sc["outcome"]["velocity_spread_tol_mps"] == 0.5
    assert sc["outcome"]["collision_distance_m"] == 3.0


def test_flight_13uav_pointmass_never_below_stall(flight_run):
    sc, s, tel = flight_run
    air = tel["airspeed_mps"]
    p = AircraftParams.from_toml(params_path(sc))
    assert air.size == 13 * (int(s["duration_s"] * sc["sim"]["output_rate_hz"]) + 1)
    assert np.all(np.isfinite(air))
    assert air.min() > p.stall_speed_1g_mps
    assert air.min() > p.airspeed_min_mps          # the FBL guard's limit, 20 m/s
    assert air.max() < p.airspeed_max_mps          # 40 m/s (measured 34.6)


def test_flight_13uav_conventional_pointmass_is_not_contained(tmp_path):
    s = run_scenario(load_scenario(SCENARIOS / "flight_13uav_conventional.toml"), tmp_path,
                     plant="pointmass")
    assert s["exit_code"] == 0 and s["controller"] == "conventional"
    assert s["outcome"] != "contained"
    # what happens: Layer-3 UAVs enter UAV 6's sensing disc and the cage never forms
    assert s["malicious_intrusion"]["steps"] > 0
    assert s["final"]["containment_error_m"] > 1.0


def test_flight_13uav_pointmass_holds_altitude(flight_run):
    """The planar metrics do not see altitude: check that no aircraft left it (a dive
    would still be 'contained' in the plane)."""
    sc, _, tel = flight_run
    alt = tel["alt_m"]
    assert np.all(np.abs(alt - sc["initial"]["altitude_m"]) < 1.0)


def test_command_limiter_clips_the_norm_and_counts():
    class Rec:
        n_agents, dim = 3, 2

        def step(self, a):
            self.a = a

        def counters(self):
            return {"bank": [0, 0, 0]}

        def close(self):
            pass

    lim = CommandLimiter(Rec(), 10.0)
    lim.step(np.array([[3.0, 4.0], [60.0, -80.0], [0.0, 0.0]]))
    np.testing.assert_allclose(lim.wrapped.a, [[3.0, 4.0], [6.0, -8.0], [0.0, 0.0]])
    assert lim.counters() == {"bank": [0, 0, 0], "accel_limit": [0, 1, 0]}
    # rows under the limit pass to the bit, a NaN row stays NaN (the plant refuses it),
    # and what is clipped has the limit's norm in the command's direction
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 2)) * [[1.0], [1e6], [1.0]]
    a[2, 0] = np.nan
    lim.step(a)
    out = lim.wrapped.a
    assert np.array_equal(out[0], a[0]) and np.isnan(out[2, 0])
    assert np.linalg.norm(out[1]) == pytest.approx(10.0, rel=1e-15)
    assert np.allclose(out[1] / np.linalg.norm(out[1]), a[1] / np.linalg.norm(a[1]), atol=1e-15)
    assert lim.counters()["accel_limit"] == [0, 2, 0]


def test_jsbsim_plant_turns_and_accelerates_as_commanded():
    """JsbsimPlant: a held lateral (left, +chi) or along-track acceleration is flown with the
    right sign and, after the inner loops' lag (~0.2 s), the right size; altitude is held."""
    pytest.importorskip("jsbsim")
    from cosim.plants.flight import JsbsimPlant

    p = AircraftParams.from_toml(SCENARIOS.parent / "aircraft" / "aerosonde_uav" / "params.toml")
    plant = JsbsimPlant(p, model="aerosonde_uav", pos_m=np.zeros((1, 2)), ground_speed_mps=30.0,
                        heading_rad=0.6, alt_m=100.0, dt_s=0.02, physics_rate_hz=100)
    try:
        for along, lateral in ((0.0, 3.0), (1.0, 0.0)):
            for _ in range(75):
                v = plant.state().vel_mps[0]
                t = v / np.linalg.norm(v)
                e = np.array([-t[1], t[0]])
                plant.step((along * t + lateral * e)[None])
                a = (plant.state().vel_mps[0] - v) / 0.02
            assert a @ t == pytest.approx(along, abs=0.1)
            assert a @ e == pytest.approx(lateral, abs=0.15)
        assert abs(plant.state().extra["alt_m"][0] - 100.0) < 0.5
        assert set(plant.counters()) >= {"bank", "load_factor", "thrust_max"}
    finally:
        plant.close()


def test_flight_13uav_jsbsim_is_contained(tmp_path):
    """The same scenario on the 6-DOF JSBSim aircraft (inner loops in aerosonde_uav's
    autopilot, the FBL layer per control period): contained within the task's thresholds."""
    pytest.importorskip("jsbsim")
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    s = run_scenario(sc, tmp_path, plant="jsbsim")
    assert s["exit_code"] == 0 and s["plant"] == "jsbsim"
    assert s["outcome"] == "contained"
    assert s["final"]["containment_error_m"] < 1.0
    assert s["final"]["velocity_spread_mps"] < 0.5
    assert s["min_separation_m"] > 3.0
    tel = pq.read_table(tmp_path / "telemetry.parquet", columns=["airspeed_mps", "alt_m"])
    p = AircraftParams.from_toml(params_path(sc))
    assert tel.column("airspeed_mps").to_numpy().min() > p.airspeed_min_mps
    assert np.all(np.abs(tel.column("alt_m").to_numpy() - 100.0) < 1.0)


def test_jsbsim_lateral_step_of_2mps2_tracked_within_10pct_in_2s_altitude_within_2m():
    """A 2 m/s^2 step in commanded lateral acceleration (straight level flight before):
    from 2 s after the step the flown lateral acceleration is within 10 %, and the
    altitude stays within 2 m of 100 m throughout."""
    pytest.importorskip("jsbsim")
    from cosim.plants.flight import JsbsimPlant

    p = AircraftParams.from_toml(SCENARIOS.parent / "aircraft" / "aerosonde_uav" / "params.toml")
    dt = 0.02
    plant = JsbsimPlant(p, model="aerosonde_uav", pos_m=np.zeros((1, 2)), ground_speed_mps=30.0,
                        heading_rad=0.3, alt_m=100.0, dt_s=dt, physics_rate_hz=100)
    try:
        lateral, alts = [], []
        for _ in range(int(4.0 / dt)):
            v = plant.state().vel_mps[0]
            t = v / np.linalg.norm(v)
            e = np.array([-t[1], t[0]])
            plant.step((2.0 * e)[None])
            st = plant.state()
            lateral.append(((st.vel_mps[0] - v) / dt) @ e)
            alts.append(st.extra["alt_m"][0])
        lateral = np.array(lateral)
        after_2s = lateral[int(2.0 / dt):]
        assert np.all(np.abs(after_2s - 2.0) < 0.2), (after_2s.min(), after_2s.max())
        assert lateral[0] < 1.8          # it is a step response: not instantaneous
        assert np.max(np.abs(np.array(alts) - 100.0)) < 2.0
    finally:
        plant.close()


def test_flight_13uav_conventional_jsbsim_is_not_contained(tmp_path):
    pytest.importorskip("jsbsim")
    s = run_scenario(load_scenario(SCENARIOS / "flight_13uav_conventional.toml"), tmp_path,
                     plant="jsbsim", record=False)
    assert s["exit_code"] == 0 and s["plant"] == "jsbsim"
    assert s["outcome"] != "contained"
    # Layer 3 closes in on UAV 6, as on the ideal plant
    assert s["malicious_intrusion"]["steps"] > 0


def test_altitude_rule_turns_a_planar_success_into_altitude_lost(tmp_path):
    """The outcome rules are planar; [outcome].altitude_tol_m adds the altitude. With a
    tolerance below what the JSBSim aircraft actually deviate (cm) the run that the
    planar rules judge is 'altitude_lost'; summary.json carries the figure."""
    pytest.importorskip("jsbsim")
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    sc.sections["outcome"] = dict(sc["outcome"], altitude_tol_m=1e-4)
    s = run_scenario(sc, tmp_path, plant="jsbsim", duration_s=4.0, record=False, report=False)
    dev = s["altitude_deviation_max_m"]
    assert dev is not None and 1e-4 < dev < 1.0
    assert s["outcome"] == "altitude_lost"
    # ...and the ideal plant (no altitude) has no figure and is not judged on it
    s2 = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path / "ideal",
                      duration_s=0.5)
    assert s2["altitude_deviation_max_m"] is None


def test_altitude_deviation_and_classify():
    from cosim.measure.metrics import altitude_deviation, classify  # noqa: PLC0415

    alt = np.array([[100.0, 120.0], [100.5, 108.0], [97.0, 121.0]])
    assert altitude_deviation(alt) == pytest.approx(12.0)
    base = dict(diverged=False, min_sep_m=10.0, malicious_nbrs_final=[1, 2], layer2=[1, 2],
                containment_m=0.0, spread_mps=0.0)
    th = {"collision_distance_m": 3.0, "containment_tol_m": 1.0,
          "velocity_spread_tol_mps": 0.5, "altitude_tol_m": 10.0}
    assert classify(**base, thresholds=th, altitude_dev_m=12.0) == "altitude_lost"
    assert classify(**base, thresholds=th, altitude_dev_m=9.0) == "contained"
    assert classify(**base, thresholds=th, altitude_dev_m=float("nan")) == "altitude_lost"
    assert classify(**base, thresholds=dict(th, altitude_tol_m=None),
                    altitude_dev_m=12.0) == "contained"


def test_turbulence_follows_the_run_seed_and_the_uav_id():
    """--seed sets the JSBSim gusts (same seed, same gusts; another seed, others), and a
    plant of one UAV k (what a plant process builds) gets UAV k's gusts of the swarm."""
    pytest.importorskip("jsbsim")
    from cosim.config.initial import InitialState, initial_state  # noqa: PLC0415
    from cosim.plants.flight import make_plant  # noqa: PLC0415

    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    sc.sections["flight"] = dict(sc["flight"], turbulence="light")
    sc.sections["sim"] = dict(sc["sim"])
    init = initial_state(sc, 1)
    k = 4
    one = InitialState(init.pos_m[k:k + 1], init.vel_mps[k:k + 1], init.speed_mps[k:k + 1],
                       init.heading_rad[k:k + 1], [])

    def fly(init_, seed, uav_ids=None):
        p = make_plant("jsbsim", sc, init_, 0.02, seed=seed, uav_ids=uav_ids)
        try:
            for _ in range(50):
                p.step(np.zeros((p.n_agents, 2)))
            return p.state().extra["airspeed_mps"].copy()
        finally:
            p.close()

    a, b, c = fly(init, 2), fly(init, 2), fly(init, 3)
    assert np.array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    assert np.array_equal(fly(one, 2, uav_ids=[k]), a[k:k + 1])


@pytest.mark.parametrize("kind", ["pointmass", "jsbsim"])
def test_state_without_extras_is_the_same_motion(kind):
    """state(extra=False), what the run loop asks between telemetry samples, gives the same
    positions and velocities as state() and no extras."""
    if kind == "jsbsim":
        pytest.importorskip("jsbsim")
    from cosim.config.initial import initial_state  # noqa: PLC0415
    from cosim.plants.flight import make_plant  # noqa: PLC0415

    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    p = make_plant(kind, sc, initial_state(sc, 1), 0.02)
    try:
        for _ in range(10):
            p.step(np.tile([1.0, -2.0], (sc.n, 1)))
        full, bare = p.state(), p.state(extra=False)
        assert np.array_equal(full.pos_m, bare.pos_m)
        assert np.array_equal(full.vel_mps, bare.vel_mps)
        assert bare.extra == {} and "alt_m" in full.extra and "airspeed_mps" in full.extra
    finally:
        p.close()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_jsbsim_plants_compiled_flight_computer_is_the_fbl_layer(dim):
    """cosim.plants.flight._flight_computer (the JSBSim plant's period in one call) against
    FeedbackLinearisation.planar / full with count=True on random states and commands,
    saturating ones among them: the same bank, load factor, thrust and counts, to the bit;
    a non-finite command (status 1) and a state outside the domain (status 2) refused."""
    from cosim.flight.fbl import FeedbackLinearisation
    from cosim.flight.params import G_MPS2
    from cosim.plants.flight import _flight_computer, _point_mass_state

    p = AircraftParams.from_toml(SCENARIOS.parent / "aircraft" / "aerosonde_uav" / "params.toml")
    rng = np.random.default_rng(7)
    n = 13
    ref, fbl = FeedbackLinearisation(p, n), FeedbackLinearisation(p, n)
    planar = dim == 2
    k = fbl.constants(planar=planar)
    mg = p.mass_kg * G_MPS2
    alt_ref = np.full(n, 100.0)
    for _ in range(50):
        pos = np.column_stack([rng.normal(size=(n, 2)) * 100, 100 + rng.normal(size=n) * 5])
        speed = rng.uniform(15, 40, n)
        chi, gam = rng.uniform(-np.pi, np.pi, n), rng.normal(size=n) * 0.1
        vel = np.column_stack([speed * np.cos(gam) * np.cos(chi),
                               speed * np.cos(gam) * np.sin(chi), speed * np.sin(gam)])
        vt = speed + rng.normal(size=n)
        a = rng.normal(size=(n, dim)) * 10.0 ** rng.uniform(-1, 2, size=(n, 1))
        x, ok = _point_mass_state(pos, vel, vt)
        assert ok
        want = (ref.planar(x, a, alt_ref, count=True, achieved=False, checked=True) if planar
                else ref.full(x, a, count=True, achieved=False, checked=True))
        status, bank, nz, thrust = _flight_computer(a, pos, vel, vt, alt_ref if planar
                                                    else np.zeros(0), planar, k, mg, fbl._counts)
        assert status == 0
        assert np.array_equal(bank, want.bank_rad) and np.array_equal(thrust, want.thrust_N)
        assert np.array_equal(nz, want.lift_N / mg)
    assert np.array_equal(fbl._counts, ref._counts) and ref._counts.any()   # limits bit
    bad = a.copy()
    bad[3, 0] = np.nan
    assert _flight_computer(bad, pos, vel, vt, alt_ref, planar, k, mg, fbl._counts)[0] == 1
    vel[5] = [0.0, 0.0, 30.0]                                              # gamma = 90 deg
    assert _flight_computer(a, pos, vel, vt, alt_ref, planar, k, mg, fbl._counts)[0] == 2

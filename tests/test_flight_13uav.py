"""The paper's 13-UAV swarm flown by point-mass aircraft at 50 Hz (scenarios/flight_13uav*.toml).

The gains are flight-feasible choices (k_r = 10 instead of 450000, see the
scenario file); the [outcome] thresholds are those of the task: containment
1 m, velocity spread 0.5 m/s, collision 3 m. Each scenario is run once over
its default duration (60 s) on the point-mass plant.
"""
import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.flight.params import AircraftParams
from cosim.plants.flight import CommandLimiter, params_path
from cosim.scenario import load_scenario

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
    np.testing.assert_allclose(lim.plant.a, [[3.0, 4.0], [6.0, -8.0], [0.0, 0.0]])
    assert lim.counters() == {"bank": [0, 0, 0], "accel_limit": [0, 1, 0]}

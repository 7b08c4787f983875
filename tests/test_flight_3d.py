"""3-D aircraft flocks: the altitude channel on the point mass and on JSBSim, the climb damping.

::

    scenarios/flight_13uav_3d.toml (paper_13uav_3d's layout, flight_13uav's gains)

        Layer 3 (31 m out) ... Layer 2 (octahedron, 10.2-10.8 m) ... UAV 6 (malicious)
        each UAV at [initial].altitude_m + z, level; the flight computer inverts the
        full (N, 3) desired acceleration with the flight-path angle (no altitude hold)
        each normal UAV:  u_z -= climb_damping_per_s * v_z   (controllers/vertical.py)

A UAV asked to climb climbs on both plants (the flight-path angle leaves 0, z follows
a t^2 / 2) while the others fly level; positions are in the scenario's frame (z =
altitude - altitude_m) and the extra alt_m is the altitude; the damping term is checked
against a hand-computed value and refused in 2-D; a few seconds of the scenario run on
both plants.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from controllers.registry import preset
from controllers.swarm import SwarmController
from cosim.config.initial import initial_state
from cosim.plants.registry import make_plant
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, edited, inproc_and_udp

SC = SCENARIOS / "flight_13uav_3d.toml"
DT = 0.02            # the scenario's 50 Hz


@pytest.mark.parametrize("kind", ["pointmass", "jsbsim"])
def test_a_uav_asked_to_climb_climbs_and_the_others_fly_level(kind):
    """UAV 3 holds u = (0, 0, 1) m/s^2 for 1 s, the others 0: its z follows t^2 / 2 (0.5 m
    at 1 s; the point mass to 1e-6 m, JSBSim behind its inner loops' lag, 0.42 m
    measured), its flight-path angle is ~ v_z / V, the others stay within 1 cm."""
    sc = load_scenario(SC)
    init = initial_state(sc, 1)
    alt0 = sc["initial"]["altitude_m"]
    plant = make_plant(kind, sc, init, DT, seed=1)
    try:
        st0 = plant.state()
        np.testing.assert_allclose(st0.pos_m, init.pos_m, atol=1e-6)    # the scenario's frame
        np.testing.assert_allclose(st0.extra["alt_m"], alt0 + init.pos_m[:, 2], atol=1e-6)
        assert np.abs(st0.vel_mps[:, 2]).max() < 1e-3                   # level at the start
        a = np.zeros((13, 3))
        a[3, 2] = 1.0
        for _ in range(50):
            plant.step(a)
        st = plant.state()
    finally:
        plant.close()
    dz = st.pos_m[:, 2] - st0.pos_m[:, 2]
    vz = st.vel_mps[:, 2]
    gamma = np.arctan2(vz, np.hypot(st.vel_mps[:, 0], st.vel_mps[:, 1]))
    if kind == "pointmass":
        assert dz[3] == pytest.approx(0.5, abs=1e-6) and vz[3] == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(st.extra["gamma_rad"], gamma, atol=1e-12)
    else:
        assert 0.35 < dz[3] < 0.5 and 0.85 < vz[3] < 1.0
    assert gamma[3] == pytest.approx(vz[3] / st.extra["airspeed_mps"][3], rel=0.01)
    assert gamma[3] > 0.025
    assert np.abs(np.delete(dz, 3)).max() < 0.01
    np.testing.assert_allclose(st.extra["alt_m"], alt0 + st.pos_m[:, 2], atol=1e-9)


def test_the_climb_damping_is_minus_k_times_the_climb_rate_on_the_normal_agents_only():
    """One sample with climb rates -2..+2 m/s: the commands with and without
    [swarm].climb_damping_per_s = 1.0 (the scenario's) differ by -1.0 v_z in z (UAV 0,
    v_z = -2 m/s: +2.0 m/s^2; UAV 12, +2 m/s: -2.0 m/s^2), by nothing in x and y, and
    not at all for the malicious UAV 6."""
    sc = load_scenario(SC)
    assert sc["swarm"]["climb_damping_per_s"] == 1.0
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper")
    vel = init.vel_mps.copy()
    vel[:, 2] = np.linspace(-2.0, 2.0, 13)
    u_on = SwarmController(cfg, init.pos_m, init.vel_mps).step(init.pos_m, vel, DT).u_mps2
    off = replace(cfg, climb_damping_per_s=None)
    u_off = SwarmController(off, init.pos_m, init.vel_mps).step(init.pos_m, vel, DT).u_mps2
    d = u_on - u_off
    assert d[0, 2] == pytest.approx(2.0, abs=1e-12) and d[12, 2] == pytest.approx(-2.0, abs=1e-12)
    assert d[6, 2] == 0.0
    normal = np.arange(13) != 6
    np.testing.assert_allclose(d[normal, 2], -1.0 * vel[normal, 2], atol=1e-12)
    assert np.all(d[:, :2] == 0.0)


def test_the_climb_damping_is_refused_in_2d():
    """On load, in one line naming the key (and by the controller, for a caller that builds
    its configuration by hand)."""
    from cosim.errors import ScenarioError

    with pytest.raises(ScenarioError) as exc:
        edited("flight_13uav.toml", potential_E="10000.0\nclimb_damping_per_s = 0.5")
    msg = str(exc.value)
    assert "[swarm].climb_damping_per_s" in msg and "dim = 2" in msg and "\n" not in msg
    with pytest.raises(ValueError, match="3-D"):
        SwarmController(replace(preset(load_scenario(SCENARIOS / "flight_13uav.toml")
                                       .flocking_config(), "paper"), climb_damping_per_s=0.5),
                        np.zeros((13, 2)), np.ones((13, 2)))


@pytest.mark.parametrize("kind", ["pointmass", "jsbsim"])
def test_a_short_3d_flight_moves_the_heights_and_keeps_uav_6_in_the_hull(kind, tmp_path):
    """2 s of flight_13uav_3d: the heights move with the cage (the altitude channel is a
    flocking coordinate), the telemetry's z_m plus altitude_m is its alt_m, UAV 6 stays
    inside the hull of Layer 2, nobody closer than 5 m."""
    sc = load_scenario(SC)
    summary, code = execute(sc, RunOptions(plant=kind, duration_s=2.0, out_dir=tmp_path / "r",
                                           record=False, report=False))
    assert code == 0 and summary["outcome"] != "diverged", summary.get("error")
    assert summary["final"]["malicious_in_hull"] is True
    assert summary["min_separation_m"] > 5.0
    tel = pq.read_table(tmp_path / "r" / "telemetry.parquet").to_pydict()
    t_s, z, alt, uz = (np.asarray(tel[k]) for k in ("t_s", "z_m", "alt_m", "uz_mps2"))
    np.testing.assert_allclose(alt, sc["initial"]["altitude_m"] + z, atol=1e-9)
    z0, z1 = z[t_s == 0.0], z[t_s == t_s.max()]
    np.testing.assert_allclose(z0, np.asarray(summary["initial"]["positions_m"])[:, 2],
                               atol=1e-6)
    assert np.abs(z1 - z0).max() > 0.5 and np.abs(uz).max() > 0.1


def test_a_3d_aircraft_flock_over_udp_lock_step_is_the_in_process_one(tmp_path):
    """27 processes: the same final states to the bit, and the altitude extra rebuilt from
    the wire's z (the scenario's frame) plus [initial].altitude_m, so the altitude rule
    reads the same altitudes as in process."""
    ref, udp = inproc_and_udp(load_scenario(SC), tmp_path, plant="pointmass", duration_s=0.4,
                              record=False, report=False)
    assert udp["final"]["positions_m"] == ref["final"]["positions_m"]
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    dev = ref["altitude_deviation_max_m"]
    assert dev is not None and dev > 0.0
    assert udp["altitude_deviation_max_m"] == pytest.approx(dev, rel=1e-9)
    tel = {k: pq.read_table(tmp_path / k / "telemetry.parquet").to_pydict()
           for k in ("inproc", "udp")}
    np.testing.assert_allclose(tel["udp"]["alt_m"], tel["inproc"]["alt_m"], rtol=0, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_flight_13uav_3d_on_jsbsim_is_contained_for_60_s(seed, tmp_path):
    """The 3-D aircraft flock on JSBSim (altitude the third flocking axis), seeds 1-5, the
    scenario's 60 s: contained in 3-D (UAV 6 strictly inside the hull of Layer 2), every UAV
    within the scenario's altitude band, nobody closer than 5 m, and the flock at its
    initial speed (not a runaway)."""
    sc = load_scenario(SC)
    summary, code = execute(sc, RunOptions(plant="jsbsim", seed=seed, out_dir=tmp_path / "r",
                                           record=False, report=False))
    assert code == 0 and summary["outcome"] == "contained", (summary["outcome"],
                                                             summary.get("error"))
    assert summary["final"]["malicious_in_hull"] is True
    assert summary["final"]["velocity_spread_mps"] < 0.05
    assert summary["min_separation_m"] > 5.0
    assert 0.8 < summary["final"]["group_speed_ratio"] < 1.25

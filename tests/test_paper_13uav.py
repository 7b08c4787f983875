"""The paper's 13-UAV experiment on the ideal plant, and its conventional baseline.

          3     1
      4           0        Layer 3: ring of 8 at ~30 m
           5  2            Layer 2: 2, 5, 7, 10 around UAV 6
      8      6     12      Layer 1: UAV 6 (k_a = 0, k_r = 450000, k_v = 0.8)
           7  10
      9           11
"""
import numpy as np

from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario


def test_paper_13uav_is_contained(paper_runs):
    s = paper_runs[500]
    assert s["exit_code"] == 0
    assert s["outcome"] == "contained"
    assert s["final"]["containment_error_m"] < 0.1
    assert s["final"]["velocity_spread_mps"] < 0.05
    assert s["min_separation_m"] > 1.0
    assert s["layer2"] == [2, 5, 7, 10] and s["malicious"] == [6]
    assert s["edges_lost"] == 0
    assert s["malicious_intrusion"]["steps"] == 0      # N(6) stayed Layer 2 throughout
    assert s["energy_bound"]["E"] > s["energy_bound"]["Q_bar"]


def test_H_is_non_increasing_within_integration_error(paper_runs):
    """Theorem 1: dH/dt <= 0. In discrete time H may rise by the integration
    error only: that rise is tiny against H, and it shrinks when the step is halved."""
    coarse, fine = paper_runs[500]["lyapunov"], paper_runs[1000]["lyapunov"]
    assert coarse["max_increase"] < 1e-3 * coarse["H0"]
    assert fine["max_increase"] < 0.7 * coarse["max_increase"]
    assert coarse["H_final"] < coarse["H0"] + coarse["max_increase"] + 1e-9


def test_halving_the_step_changes_the_final_metrics_by_less_than_1e_3(paper_runs):
    a, b = paper_runs[500]["final"], paper_runs[1000]["final"]
    assert abs(a["containment_error_m"] - b["containment_error_m"]) < 1e-3
    assert abs(a["velocity_spread_mps"] - b["velocity_spread_mps"]) < 1e-3


def test_conventional_baseline_is_not_contained(tmp_path):
    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav_conventional.toml"), tmp_path)
    assert s["outcome"] != "contained"
    # what happens: Layer-3 UAVs join UAV 6's neighbourhood, whose 4.5e5-times
    # repulsion then throws it out of the swarm.
    assert s["outcome"] == "escaped"
    assert s["final"]["malicious_neighbours"] == []
    assert s["malicious_intrusion"]["steps"] > 0


def test_same_seed_same_result(tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    a = run_scenario(sc, tmp_path / "a", duration_s=2.0)
    b = run_scenario(sc, tmp_path / "b", duration_s=2.0)
    c = run_scenario(sc, tmp_path / "c", duration_s=2.0, seed=2)
    assert a["final"]["positions_m"] == b["final"]["positions_m"]
    assert not np.allclose(a["final"]["positions_m"], c["final"]["positions_m"])

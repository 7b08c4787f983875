"""The numbers and marks a user reads, each against a value worked out by hand.

Headline metrics (cosim.measure.metrics), the outcome rules, Fig. 6's malicious marker,
the point-mass plant's saturation counter per control period and the run
loop's float32 set-point rounding.
"""
from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from cosim.measure.metrics import (
    altitude_deviation,
    classify,
    containment_error,
    normal_components,
    sample_checks,
    velocity_spread,
)
from cosim.loop.runloop import run_loop

from .conftest import SCENARIOS, run_scenario

THRESH = {"containment_tol_m": 0.1, "velocity_spread_tol_mps": 0.05,
          "collision_distance_m": 1.0, "divergence_speed_mps": 1e4, "altitude_tol_m": None}


# --- headline metrics ----------------------------------------------------------------

def test_velocity_spread_is_the_largest_distance_to_the_mean_velocity():
    # mean (1, 1); distances sqrt(2), sqrt(2), 2. (max - min of the speeds would be sqrt(10).)
    vel = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, 3.0]])
    assert velocity_spread(vel) == pytest.approx(2.0, rel=1e-15)
    # equal speeds, different directions: spread 1, not 0
    assert velocity_spread(np.array([[1.0, 0.0], [-1.0, 0.0]])) == pytest.approx(1.0)


def test_containment_error_is_the_worst_layer2_distance_error():
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 13.0], [-12.0, 0.0], [50.0, 50.0]])
    # UAV 0 malicious; Layer 2 = 1, 2, 3 at 10, 13, 12 m from it; cage 12 m -> 2, 1, 0
    assert containment_error(pos, 0, [1, 2, 3], 12.0) == pytest.approx(2.0, rel=1e-15)
    assert containment_error(pos, 0, [2, 3], 12.0) == pytest.approx(1.0, rel=1e-15)


def test_sample_checks_by_hand():
    pos = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 7.0], [0.0, 20.0]])
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    adj = (d > 0) & (d < 10.0)
    initial = adj.copy()
    initial[2, 3] = initial[3, 2] = True      # an edge of t = 0 that is gone now
    broken = np.zeros_like(adj)
    not_l2 = np.array([False, False, True, True])   # 0 malicious, 1 Layer 2
    vel = np.array([[3.0, 4.0], [0.0, 1.0], [6.0, 8.0], [0.0, 0.0]])
    u = np.zeros((4, 2))
    sep, intruded, finite, vmax = sample_checks(d, adj, initial, broken, 0, not_l2, u, vel)
    assert sep == pytest.approx(3.0 * math.sqrt(2.0), rel=1e-15)   # |x_1 - x_2|; 0-1 is 5 m
    assert intruded                                  # 0 senses 2 (7 m), not in Layer 2
    assert finite and vmax == pytest.approx(10.0)
    assert broken[2, 3] and broken.sum() == 2
    u[3, 1] = np.inf
    assert not sample_checks(d, adj, initial, broken, 0, not_l2, u, vel)[2]
    only_l2 = adj.copy()
    only_l2[0, 2] = only_l2[2, 0] = False     # 0 now senses Layer 2 (UAV 1) only
    assert not sample_checks(d, only_l2, initial, broken, 0, not_l2, u, vel)[1]


def test_altitude_deviation_from_the_first_sample():
    alt = np.array([[100.0, 50.0], [103.0, 49.0], [98.5, 50.5]])
    assert altitude_deviation(alt) == pytest.approx(3.0)


def test_normal_components_are_uav_ids():
    # 5 UAVs, 2 malicious; edges 0-1, 3-4 and each to 2: without 2 the graph splits
    adj = np.zeros((5, 5), dtype=bool)
    for i, j in ((0, 1), (3, 4), (0, 2), (1, 2), (3, 2), (4, 2)):
        adj[i, j] = adj[j, i] = True
    assert normal_components(adj, 2) == [[0, 1], [3, 4]]
    adj[1, 3] = adj[3, 1] = True
    assert normal_components(adj, 2) == [[0, 1, 3, 4]]


def test_outcome_rules_in_order():
    base = {"diverged": False, "min_sep_m": 5.0, "malicious_nbrs_final": [1, 2],
            "layer2": [1, 2], "containment_m": 0.01, "spread_mps": 0.01, "thresholds": THRESH,
            "components": [[0, 1, 2, 4]]}
    assert classify(**base) == "contained"
    assert classify(**{**base, "spread_mps": 0.06}) == "not_converged"
    assert classify(**{**base, "containment_m": 0.2}) == "not_converged"
    # the tolerances are strict: at the tolerance itself the cage has not closed
    assert classify(**{**base, "containment_m": 0.1}) == "not_converged"
    assert classify(**{**base, "spread_mps": 0.05}) == "not_converged"
    assert classify(**{**base, "min_sep_m": 1.0}) == "contained"   # collision: below 1 m
    assert classify(**{**base, "components": [[0, 1], [2, 4]]}) == "fragmented"
    assert classify(**{**base, "malicious_nbrs_final": [1]}) == "escaped"
    assert classify(**{**base, "malicious_nbrs_final": [1], "components": [[0], [1]]}) \
        == "escaped"
    assert classify(**{**base, "min_sep_m": 0.5, "components": [[0], [1]]}) == "collision"
    assert classify(**{**base, "diverged": True, "min_sep_m": 0.5}) == "diverged"
    alt = {**THRESH, "altitude_tol_m": 10.0}
    assert classify(**{**base, "thresholds": alt, "altitude_dev_m": 10.5}) == "altitude_lost"
    assert classify(**{**base, "thresholds": alt, "altitude_dev_m": 9.5}) == "contained"


def test_summary_components_name_uav_ids_and_a_split_swarm_is_fragmented(tmp_path):
    """Before: indices of the graph without UAV 6 (0..11, so UAV 12 seemed gone)."""
    from cosim.config.scenario import load_scenario, parse_scenario

    s = run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path / "a",
                     duration_s=0.1, record=False)
    assert s["final"]["components"] == [[0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]]
    # UAV 0 (Layer 3) 1 km away: the normal agents' graph has two components
    text = (SCENARIOS / "paper_13uav.toml").read_text().replace(
        "[  28.559,    5.036],  # 0", "[ 1000.0,    5.036],  # 0")
    sc = parse_scenario(text, "far.toml")
    s = run_scenario(sc, tmp_path / "b", duration_s=0.1, record=False, allow_violations=True,
                     )
    assert s["final"]["components"] == [[0], [1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]]
    assert s["outcome"] == "fragmented"
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["outcome"] == "fragmented"


# --- Fig. 6: the malicious marker at the malicious UAV ----------------------------------

def test_fig6_draws_the_malicious_marker_at_the_malicious_uav(tmp_path):
    pytest.importorskip("matplotlib")
    from matplotlib.figure import Figure

    from cosim.output.recording import LAYER_COLORS
    from cosim.output.report import SNAPSHOT_T_S, _neighbour_pairs, _pattern_axes
    from cosim.output.rundir import load_run
    from cosim.config.scenario import load_scenario

    run_scenario(load_scenario(SCENARIOS / "paper_13uav.toml"), tmp_path, duration_s=0.1,
                 record=False)
    s, a = load_run(tmp_path)
    adj, _ = _neighbour_pairs(s, a)
    k = int(np.argmin(np.abs(a["t_s"] - SNAPSHOT_T_S)))
    ax = Figure().subplots()
    _pattern_axes(ax, s, a, adj, k)
    pos = a["pos_m"][k]
    by_colour: dict[tuple, list] = {}
    for coll in ax.collections:
        fc = coll.get_facecolor()
        if len(fc) != 1 or len(coll.get_offsets()) != 1:
            continue   # the quiver and the cage vertices
        key = tuple(np.round(fc[0][:3] * 255).astype(int))
        by_colour.setdefault(key, []).append((np.asarray(coll.get_offsets())[0],
                                              float(coll.get_sizes()[0])))
    mal = by_colour[LAYER_COLORS[1]]
    assert len(mal) == 1
    np.testing.assert_allclose(mal[0][0], pos[6], rtol=0, atol=1e-12)
    assert mal[0][1] > max(sz for _, sz in by_colour[LAYER_COLORS[2]])
    l2 = sorted(map(tuple, (p for p, _ in by_colour[LAYER_COLORS[2]])))
    assert l2 == sorted(map(tuple, pos[[2, 5, 7, 10]]))
    assert len(by_colour[LAYER_COLORS[3]]) == 8


# --- the point-mass plant counts a saturation once per period, at any substep ------------

def test_pointmass_counts_a_saturation_that_bit_at_an_earlier_substep():
    from cosim.flight.fbl import SATURATION_KINDS
    from cosim.plants.flight import params_path
    from cosim.plants.pointmass import PointMassPlant
    from cosim.config.scenario import load_scenario

    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    plant = PointMassPlant(params_path(sc), pos_m=[[0.0, 0.0], [100.0, 0.0]],
                           ground_speed_mps=30.0, heading_rad=0.0, alt_m=100.0, dt_s=0.02,
                           physics_rate_hz=200.0)
    assert plant.n_substeps == 4
    real = plant._evaluate
    calls = []

    def evaluate(a):
        res = real(a)
        k = len(calls) % 4
        calls.append(k)
        sat = {kind: np.zeros(2, dtype=bool) for kind in SATURATION_KINDS}
        sat["bank"][0] = k == 0          # UAV 0: only at the first substep
        sat["thrust_max"][1] = True      # UAV 1: at every substep
        return dataclasses.replace(res, saturated=sat)

    plant._evaluate = evaluate
    for _ in range(3):
        plant.step(np.zeros((2, 2)))
    c = plant.counters()
    assert c["bank"] == [3, 0]           # once per period, though only substep 0 bit
    assert c["thrust_max"] == [0, 3]     # once per period, not once per substep
    assert all(c[k] == [0, 0] for k in SATURATION_KINDS if k not in ("bank", "thrust_max"))


# --- the in-process run loop rounds the command to float32 ------------------------------

class _Geo:
    def __init__(self, n):
        self.adj = np.zeros((n, n), dtype=bool)
        self.adj[0, 1:] = self.adj[1:, 0] = True
        self.dist_m = np.full((n, n), 5.0) - 5.0 * np.eye(n)


class _Ctrl:
    """Commands that float32 cannot hold exactly."""

    def __init__(self, n):
        self.n = n
        self.roles = np.array([1] + [2] * (n - 1), dtype=np.int8)
        self.sent = []

    def step(self, pos, vel, dt, want_H=True):
        from controllers.swarm import StepInfo

        k = len(self.sent)
        u = np.full((self.n, 2), 0.1) * (k + 1) + np.arange(self.n)[:, None] * math.pi / 7
        self.sent.append(u.copy())
        return StepInfo(geo=_Geo(self.n), u_mps2=u, H=1.0)


class _Plant:
    n_agents, dim = 3, 2

    def __init__(self):
        self.got = []

    def state(self, extra=True):
        from cosim.plants.base import PlantState

        return PlantState(pos_m=np.zeros((3, 2)), vel_mps=np.ones((3, 2)))

    def step(self, u):
        self.got.append(np.array(u))


def test_run_loop_holds_the_float32_setpoint():
    plant, ctrl = _Plant(), _Ctrl(3)
    run_loop(plant, ctrl, n_steps=4, dt_s=0.01, output_every=1, malicious=0, layer2=[1, 2],
             cage_radius_m=5.0, divergence_speed_mps=1e4)
    assert len(plant.got) == 4
    for sent, got in zip(ctrl.sent, plant.got):
        want = sent.astype(np.float32).astype(np.float64)
        assert got.dtype == np.float64
        np.testing.assert_array_equal(got, want)
        assert not np.array_equal(got, sent)    # the rounding did something

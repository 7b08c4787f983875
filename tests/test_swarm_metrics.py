"""The swarm metrics (cosim.measure.swarm_metrics) against examples worked by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.measure import swarm_metrics as sm


def one(x):
    """A single sample as a series of length 1."""
    return np.asarray(x)[None]


def adj_of(n, edges):
    a = np.zeros((n, n), dtype=bool)
    for i, j in edges:
        a[i, j] = a[j, i] = True
    return a


def test_order_is_the_mean_cosine_over_neighbour_pairs():
    vel = one([[1.0, 0.0], [0.0, 2.0], [3.0, 0.0]])
    # all three pairs: cos(0,1) = 0, cos(0,2) = 1, cos(1,2) = 0 -> 1/3
    assert sm.order(vel, one(adj_of(3, [(0, 1), (0, 2), (1, 2)])))[0] == pytest.approx(1 / 3)
    # only 0-1 are neighbours: perpendicular -> 0
    assert sm.order(vel, one(adj_of(3, [(0, 1)])))[0] == pytest.approx(0.0)
    # opposite headings -> -1
    assert sm.order(one([[1.0, 1.0], [-2.0, -2.0]]), one(adj_of(2, [(0, 1)])))[0] == \
        pytest.approx(-1.0)
    # no pair: undefined
    assert math.isnan(sm.order(vel, one(adj_of(3, [])))[0])


def test_order_leaves_out_a_standing_agent():
    vel = one([[1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    assert sm.order(vel, one(adj_of(3, [(0, 1), (1, 2), (0, 2)])))[0] == pytest.approx(1.0)


def test_safety_counts_pairs_closer_than_the_collision_distance():
    pos = one([[0.0, 0.0], [0.5, 0.0], [3.0, 0.0], [10.0, 0.0]])
    d = sm.pair_distances(pos)
    assert d[0, 0, 3] == pytest.approx(10.0)
    # 6 pairs, one (0-1, 0.5 m) closer than 1 m
    assert sm.safety(d, 1.0)[0] == pytest.approx(1 - 1 / 6)
    # below 3.5 m: 0-1, 0-2, 1-2 -> 1 - 3/6
    assert sm.safety(d, 3.5)[0] == pytest.approx(0.5)


def test_union_is_n_minus_components_over_n_minus_one():
    a = adj_of(5, [(0, 1), (3, 4)])          # {0,1}, {2}, {3,4}: 3 components
    assert sm.union(one(a))[0] == pytest.approx((5 - 3) / 4)
    assert sm.union(one(adj_of(5, [(0, 1), (1, 2), (2, 3), (3, 4)])))[0] == 1.0
    assert sm.union(one(adj_of(5, [])))[0] == 0.0


def test_algebraic_connectivity_of_known_graphs():
    # path 0-1-2: Laplacian eigenvalues 0, 1, 3 -> lambda_2 / N = 1/3
    assert sm.algebraic_connectivity(one(adj_of(3, [(0, 1), (1, 2)])))[0] == \
        pytest.approx(1 / 3)
    # complete graph K4: lambda_2 = N -> 1
    k4 = adj_of(4, [(i, j) for i in range(4) for j in range(i + 1, 4)])
    assert sm.algebraic_connectivity(one(k4))[0] == pytest.approx(1.0)
    # two components: 0
    assert sm.algebraic_connectivity(one(adj_of(4, [(0, 1), (2, 3)])))[0] == \
        pytest.approx(0.0, abs=1e-12)
    # cycle C4: eigenvalues 0, 2, 2, 4 -> 2/4
    c4 = adj_of(4, [(0, 1), (1, 2), (2, 3), (3, 0)])
    assert sm.algebraic_connectivity(one(c4))[0] == pytest.approx(0.5)


def test_neighbours_are_strictly_inside_R():
    d = sm.pair_distances(one([[0.0, 0.0], [5.0, 0.0], [0.0, 4.0]]))
    a = sm.neighbours(d, 5.0)[0]
    assert a.tolist() == [[False, False, True], [False, False, False], [True, False, False]]


def test_time_to_containment_is_when_the_error_stays_below():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    err = np.array([1.0, 0.05, 0.2, 0.05, 0.01])
    assert sm.time_to_containment(t, err, 0.1) == 3.0      # not 1.0: it left again at 2 s
    assert sm.time_to_containment(t, np.full(5, 0.01), 0.1) == 0.0
    assert math.isnan(sm.time_to_containment(t, np.array([0, 0, 0, 0, 0.5]), 0.1))
    assert math.isnan(sm.time_to_containment(t, np.array([0, 0, 0, 0, np.nan]), 0.1))


def test_time_to_order_is_when_order_stays_above_099():
    t = np.array([0.0, 0.5, 1.0, 1.5])
    assert sm.time_to_order(t, np.array([0.2, 0.995, 0.98, 0.999])) == 1.5
    assert sm.time_to_order(t, np.array([0.991, 0.995, 0.993, 0.999])) == 0.0
    assert math.isnan(sm.time_to_order(t, np.array([0.2, 0.995, 0.98, 0.99])))


def test_summarise_leaves_the_malicious_agent_out():
    """Four agents on a line, agent 1 malicious between 0 and 2; 3 far away.

        0 ---- 1(m) ---- 2            3
        x=0    x=6       x=12         x=40      (R = 10 m)

    Over all four, 0-1-2 is connected through 1; over the normal agents 0, 2, 3
    nobody is a neighbour (0-2 are 12 m apart): union 0, lambda_2 0.
    The malicious agent flies the other way; the normal agents all east.
    """
    pos = np.array([[[0.0, 0.0], [6.0, 0.0], [12.0, 0.0], [40.0, 0.0]]] * 2)
    vel = np.array([[[30.0, 0.0], [-30.0, 0.0], [30.0, 0.0], [30.0, 0.0]]] * 2)
    t = np.array([0.0, 0.02])
    m = sm.summarise(t, pos, vel, malicious=1, R_m=10.0, collision_distance_m=7.0,
                     containment_error_m=np.array([0.5, 0.05]), containment_tol_m=0.1)
    assert m["union_final"] == 0.0 and m["lambda2_norm_final"] == 0.0
    assert math.isnan(m["order_final"])           # no neighbour pair among the normal agents
    assert m["safety_min"] == 1.0                 # 0-1 (6 m) would collide, but 1 is malicious
    assert m["t_containment_s"] == 0.02
    # with R = 13 m, 0-2 are neighbours and fly alike
    m = sm.summarise(t, pos, vel, malicious=1, R_m=13.0, collision_distance_m=7.0)
    assert m["order_final"] == pytest.approx(1.0) and m["t_order_s"] == 0.0
    assert m["union_final"] == pytest.approx((3 - 2) / 2)
    assert math.isnan(m["t_containment_s"])
    assert sm.normal_agents(4, 1).tolist() == [0, 2, 3]


def test_one_sample_equals_the_series():
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 40, size=(5, 7, 2))
    vel = rng.normal(30, 3, size=(5, 7, 2))
    d = sm.pair_distances(pos)
    adj = sm.neighbours(d, 20.0)
    keep = sm.normal_agents(7, 4)
    for s in range(5):
        one_ = sm.sample_metrics(d[s], adj[s], vel[s], malicious=4, collision_distance_m=5.0)
        sub = np.ix_(keep, keep)
        assert one_["order"] == sm.order(vel[s][keep][None], adj[s][sub][None])[0]
        assert one_["safety"] == sm.safety(d[s][sub][None], 5.0)[0]
        assert one_["union"] == sm.union(adj[s][sub][None])[0]
        assert one_["lambda2_norm"] == sm.algebraic_connectivity(adj[s][sub][None])[0]


def test_union_counts_components_like_a_graph_search():
    from controllers.graph import components

    rng = np.random.default_rng(5)
    for _ in range(30):
        n = int(rng.integers(2, 14))
        a = rng.random((n, n)) < rng.uniform(0.05, 0.4)
        a = np.triu(a, 1)
        a = a | a.T
        assert sm.union(one(a))[0] == pytest.approx((n - len(components(a))) / (n - 1))


def test_the_run_loops_compiled_sample_metrics_are_the_metrics_modules():
    """cosim.loop.runloop.sample_numbers (the telemetry row's spread, containment and max |u|
    in one call) against cosim.measure.metrics.velocity_spread, containment_error and numpy's
    max of row norms: equal to the bit on random states of 2-D and 3-D swarms of 5 to 1000
    agents at scales from 1 to 1e5; NaN where a NaN is."""
    from cosim.measure.metrics import containment_error, velocity_spread
    from cosim.loop.runloop import sample_numbers

    rng = np.random.default_rng(11)
    for _ in range(400):
        n, m = int(rng.choice([5, 13, 28, 100, 1000])), int(rng.choice([2, 3]))
        scale = float(rng.choice([1.0, 100.0, 1e5]))
        pos, vel = rng.normal(size=(n, m)) * scale, rng.normal(size=(n, m)) * 30 + 20
        u = rng.normal(size=(n, m)) * scale
        l2 = rng.choice(np.arange(1, n), size=min(6, n - 1), replace=False).astype(np.intp)
        got = sample_numbers(pos, vel, u, 0, l2, np.full(len(l2), 12.0))
        assert got == (velocity_spread(vel), containment_error(pos, 0, list(l2), 12.0),
                       float(np.max(np.linalg.norm(u, axis=1))))
        each = rng.uniform(5.0, 15.0, len(l2))   # a cage held at its start: one distance each
        assert sample_numbers(pos, vel, u, 0, l2, each)[1] == \
            containment_error(pos, 0, list(l2), {0: each})
    vel[2, 1] = np.nan
    assert np.isnan(sample_numbers(pos, vel, u, 0, l2, np.full(len(l2), 12.0))[0])

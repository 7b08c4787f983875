"""The compiled pair sums of each law against the numpy formulation kept beside it
(``*_reference`` in the same module, controllers/_jit.py), at random swarm states, for
every option of the laws."""
from __future__ import annotations

import numpy as np
import pytest

from controllers.adaptive import layer3_accel, layer3_accel_reference
from controllers.cage import layer2_accel, layer2_accel_reference, make_cage
from controllers.graph import geometry, geometry_reference

R, E = 30.0, 10.0


def _states(seed: int, n: int = 13, m: int = 2, count: int = 20):
    """Swarms of n agents in a disc a little wider than R (every distance from 0 to ~2R,
    edges, non-edges and the hysteresis band), velocities of a few m/s."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        pos = rng.uniform(-25.0, 25.0, (n, m))
        vel = rng.normal(0.0, 2.0, (n, m)) + 30.0 * np.eye(m)[0]
        yield pos, vel


def _close(a, b, rtol=1e-12):
    scale = max(1.0, float(np.max(np.abs(b))))
    return np.allclose(a, b, rtol=rtol, atol=rtol * scale)


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("hysteresis", [False, True])
def test_geometry_equals_the_numpy_formulation(m, hysteresis):
    rng = np.random.default_rng(7)
    edges_differ = 0
    for pos, vel in _states(1, m=m):
        prev = rng.random((13, 13)) < 0.5 if hysteresis else None
        prev = None if prev is None else prev | prev.T
        geo = geometry(pos, vel, R, prev, 22.0 if hysteresis else None, E)
        want = geometry_reference(pos, vel, R, prev, 22.0 if hysteresis else None, E)
        assert np.array_equal(geo.x_ij, want[0]) and np.array_equal(geo.v_ij, want[1])
        assert _close(geo.dist_m, want[2], 1e-15)
        assert np.array_equal(geo.adj, want[3])
        assert _close(geo.factors(R, E)[0], want[4]) and _close(geo.factors(R, E)[1], want[5])
        edges_differ += int(np.sum(want[3] != ((want[2] < R) & (want[2] > 0))))
    # the states exercise the hysteresis (some pairs inside R are not edges)
    assert (edges_differ > 0) == hysteresis


@pytest.mark.parametrize("include_malicious", [True, False])
def test_cage_controller_equals_the_numpy_formulation(include_malicious):
    seen_masked = 0
    for pos, vel in _states(2):
        geo = geometry(pos, vel, R, E=E)
        members = [int(j) for j in np.flatnonzero(geo.adj[0])]
        if len(members) < 2:
            continue
        cage = make_cage(pos, 0, members, 12.0)
        ff = np.array([0.3, -1.1])
        got = layer2_accel(geo, cage, 6.0, 2.0, R, 50.0, 1.0, ff, include_malicious)
        want = layer2_accel_reference(geo, cage, 6.0, 2.0, R, 50.0, 1.0, ff, include_malicious)
        assert got.shape == (len(members), 2) and _close(got, want)
        # one member at a time gives that member's row, to the bit
        for k in range(len(members)):
            one = layer2_accel(geo, cage, 6.0, 2.0, R, 50.0, 1.0, ff, include_malicious,
                               members=[k])
            assert np.array_equal(one[0], got[k])
        J, P = cage.pairs()[:2]
        seen_masked += int(np.sum(~geo.adj[J, P]))
    assert seen_masked > 0, "the states include cage pairs that are not edges"


@pytest.mark.parametrize("switch", ["sat", "sign", "sat-sampled"])
@pytest.mark.parametrize("guard", [None, (0, 45.0, 1.5)])
@pytest.mark.parametrize("alpha_max", [None, 0.8])
def test_adaptive_controller_equals_the_numpy_formulation(switch, guard, alpha_max):
    rng = np.random.default_rng(3)
    clipped = 0
    for pos, vel in _states(4):
        geo = geometry(pos, vel, R, E=E)
        rows = np.array([3, 5, 6, 9, 12])
        cols = np.ones(13, dtype=bool)
        if guard is not None:
            cols[guard[0]] = False
        alpha0 = rng.uniform(0.0, 1.0, (13, 13))
        alpha = alpha0.copy()
        got = layer3_accel(geo, rows, cols, alpha, 0.7, R, E, switch, 0.05, 0.02, alpha_max,
                           guard)
        want_u, want_alpha = layer3_accel_reference(geo, rows, cols, alpha0, 0.7, R, E, switch,
                                                    0.05, 0.02, alpha_max, guard)
        assert _close(got, want_u)
        assert _close(alpha[rows], want_alpha)
        others = np.setdiff1d(np.arange(13), rows)
        assert np.array_equal(alpha[others], alpha0[others]), "only the rows' gains move"
        if alpha_max is not None:
            clipped += int(np.sum(alpha[rows] == alpha_max))
    assert (clipped > 0) == (alpha_max is not None)


def test_a_sampled_boundary_layer_keeps_each_row_stable():
    """switch="sat-sampled": agent k's boundary layer is w_k = max(w, 2 dt sum_p alpha_kp),
    so that its linear gain sum_p alpha_kp / w_k stays at most 1 / (2 dt) whatever the gains
    (with "sat" it is sum alpha / w); with small gains it is "sat" to the bit; with the
    degree weight the weighted gains count."""
    pos, vel = next(iter(_states(1)))
    vel = 30.0 + 0.1 * np.random.default_rng(8).normal(size=vel.shape)   # near consensus
    geo = geometry(pos, vel, R, E=E)
    rows, cols, dt = np.array([3, 5, 6, 9, 12]), np.ones(13, dtype=bool), 0.002
    m = geo.adj & cols
    small = np.full((13, 13), 1e-3)
    assert np.array_equal(layer3_accel(geo, rows, cols, small.copy(), 0.7, R, E, "sat-sampled",
                                       0.05, dt), layer3_accel(geo, rows, cols, small.copy(), 0.7,
                                                               R, E, "sat", 0.05, dt))
    big = np.full((13, 13), 60.0)
    a = layer3_accel(geo, rows, cols, big.copy(), 0.0, R, E, "sat-sampled", 0.05, dt)
    b = layer3_accel(geo, rows, cols, big.copy(), 0.0, R, E, "sat", 0.05, dt)
    pot = layer3_accel(geo, rows, cols, np.zeros((13, 13)), 0.0, R, E, "sat", 0.05, dt)
    inside = 0
    for q, k in enumerate(rows):    # the switch part alone, against v_ij linearly
        width = max(0.05, 2.0 * dt * 60.0 * m[k].sum())
        assert width > 0.05 and m[k].sum() > 0
        if np.all(np.abs(geo.v_ij[k][m[k]]) < width):
            inside += 1
            lin = -(60.0 / width) * (geo.v_ij[k] * m[k][:, None]).sum(axis=0)
            assert _close(a[q] - pot[q], lin)
            assert np.sum(60.0 * m[k]) / width * dt <= 0.5 + 1e-12   # the row's gain x dt
        assert np.abs(a[q] - pot[q]).max() <= np.abs(b[q] - pot[q]).max() + 1e-12
    assert inside == len(rows)


@pytest.mark.parametrize("guard", [None, (0, 45.0, 1.5)])
def test_degree_weighted_adaptive_controller_equals_the_numpy_formulation(guard):
    """[layer3].degree_normalised_ref: each pair term of (k, p) times 2 s / (d_k + d_p);
    the gains' law is not weighted, and a high-degree pair is pulled less than unweighted."""
    rng = np.random.default_rng(5)
    for pos, vel in _states(6):
        geo = geometry(pos, vel, R, E=E)
        rows = np.array([2, 4, 7, 11])
        cols = np.ones(13, dtype=bool)
        if guard is not None:
            cols[guard[0]] = False
        deg0 = rng.integers(1, 9, 13).astype(float)
        alpha0 = rng.uniform(0.0, 1.0, (13, 13))
        alpha, plain_alpha = alpha0.copy(), alpha0.copy()
        got = layer3_accel(geo, rows, cols, alpha, 0.7, R, E, "sat", 0.05, 0.02, 0.8, guard,
                           pair_weight=(3.0, deg0))
        want_u, want_alpha = layer3_accel_reference(geo, rows, cols, alpha0, 0.7, R, E, "sat",
                                                    0.05, 0.02, 0.8, guard, (3.0, deg0))
        plain = layer3_accel(geo, rows, cols, plain_alpha, 0.7, R, E, "sat", 0.05, 0.02, 0.8,
                             guard)
        assert _close(got, want_u)
        assert not _close(got, plain)
        assert np.array_equal(alpha, plain_alpha), "the gains advance as without the weight"
    # every degree equal to s: the weight is 1 and the law is the unweighted one
    geo = geometry(pos, vel, R, E=E)
    one = layer3_accel(geo, rows, cols, alpha0.copy(), 0.7, R, E, "sat", 0.05, 0.02, 0.8,
                       guard, pair_weight=(3.0, np.full(13, 3.0)))
    assert np.array_equal(one, layer3_accel(geo, rows, cols, alpha0.copy(), 0.7, R, E, "sat",
                                            0.05, 0.02, 0.8, guard))


def test_degree_weighted_sparse_path_is_bit_equal():
    """The weight on a generated 100-UAV lattice: all-pairs and candidate-pairs kernels
    agree to the bit at every step (as tests/test_neighbours.py checks unweighted)."""
    from cosim.config.generate import generate
    from cosim.config.scenario import parse_scenario

    from .conftest import SCENARIOS
    from .test_neighbours import _lockstep
    sc = parse_scenario(generate(100, layout="lattice", seed=1,
                                 base_scenario_path=SCENARIOS / "flight_13uav.toml"), "lattice")
    ctrl = _lockstep(sc, 1.0, degree_normalised_ref=3.0)
    assert ctrl.law._pair_weight is not None and ctrl.law._pair_weight[1].max() >= 6


def test_guard_pushes_out_of_the_sensing_disc():
    """An agent just outside R of the malicious agent is pushed away from it, one beyond
    rho feels nothing, and one inside R (a step that jumped the barrier) is pushed out."""
    pos = np.array([[0.0, 0.0], [30.5, 0.0], [0.0, 50.0], [20.0, 0.0]])
    vel = np.zeros((4, 2))
    geo = geometry(pos, vel, R, E=E)
    cols = np.array([False, True, True, True])
    u = layer3_accel(geo, np.array([1, 2, 3]), cols, np.zeros((4, 4)), 1.0, R, E, "sat", 0.05,
                     0.02, None, (0, 45.0, 1.0))
    no_guard = layer3_accel(geo, np.array([1, 2, 3]), cols, np.zeros((4, 4)), 1.0, R, E, "sat",
                            0.05, 0.02, None, None)
    push = u - no_guard
    assert push[0, 0] > 10.0 and push[0, 1] == 0.0        # away from agent 0, along +x
    assert np.array_equal(push[1], [0.0, 0.0])             # d = 50 > rho: W = 0
    assert push[2, 0] > 0.0                                # inside R: pushed outwards


def test_unknown_switch_is_refused():
    geo = geometry(np.zeros((2, 2)) + [[0, 0], [10, 0]], np.zeros((2, 2)), R, E=E)
    with pytest.raises(ValueError, match="unknown switch"):
        layer3_accel(geo, np.array([0]), np.ones(2, bool), np.zeros((2, 2)), 1.0, R, E, "tanh",
                     0.05, 0.02)


@pytest.mark.parametrize("sign", ["proof", "printed"])
def test_regressor_estimator_and_H_equal_the_numpy_formulation(sign):
    from controllers.cage import lyapunov_H, lyapunov_H_reference
    from controllers.estimator import EstimatorConfig, ParameterEstimator, estimator_step_reference
    from controllers.malicious import regressor, regressor_reference

    rng = np.random.default_rng(5)
    gamma = np.diag([2.0, 0.5, 3e4]) + 0.1 * (np.ones((3, 3)) - np.eye(3))
    cfg = EstimatorConfig(a=1.5, gamma=gamma, k_hat0=np.array([0.5, 2.0, -3.0]), sign=sign)
    est = ParameterEstimator(cfg, np.array([30.0, 1.0]))
    v_F, C_F, k_hat = est.v_F.copy(), est.C_F.copy(), est.k_hat.copy()
    checked_H = 0
    for pos, vel in _states(6):
        geo = geometry(pos, vel, R, E=E)
        nbr = geo.adj[0] & (rng.random(13) < 0.8)
        C = regressor(geo, 0, nbr, R, E)
        assert _close(C, regressor_reference(geo, 0, nbr, R, E))
        sum_dv = -C[:, 0]
        est.step(C, vel[0], sum_dv, 0.02)
        v_F, C_F, k_hat = estimator_step_reference(v_F, C_F, k_hat, C, vel[0], sum_dv, 1.5,
                                                   gamma, sign, 0.02)
        assert _close(est.v_F, v_F) and _close(est.C_F, C_F) and _close(est.k_hat, k_hat)
        members = [int(j) for j in np.flatnonzero(geo.adj[0])]
        if len(members) >= 2:
            cage = make_cage(pos, 0, members, 12.0)
            got = lyapunov_H(geo, cage, 2.0, R, 50.0, 1.0, 0.25)
            want = lyapunov_H_reference(geo, cage, 2.0, R, 50.0, 1.0, 0.25)
            assert got == pytest.approx(want, rel=1e-12)
            checked_H += 1
    assert checked_H > 5
    assert np.abs(k_hat - cfg.k_hat0).max() > 1e-3, "the estimate moved"


def test_sample_checks_equal_the_numpy_bookkeeping():
    """The run loop's compiled per-sample pass (cosim.measure.metrics.sample_checks) against the
    numpy expressions it replaces, and its non-finite detection."""
    from cosim.measure.metrics import sample_checks

    rng = np.random.default_rng(8)
    initial = None
    broken = want_broken = None
    for pos, vel in _states(9):
        geo = geometry(pos, vel, R, E=E)
        if initial is None:
            initial = geo.adj.copy()
            broken, want_broken = np.zeros_like(initial), np.zeros_like(initial)
        u = rng.normal(0.0, 5.0, (13, 2))
        not_l2 = rng.random(13) < 0.5
        sep, intruded, finite, vmax = sample_checks(geo.dist_m, geo.adj, initial, broken, 4,
                                                    not_l2, u, vel)
        want_broken |= initial & ~geo.adj
        assert sep == geo.dist_m[np.triu_indices(13, 1)].min()
        assert intruded == bool((geo.adj[4] & not_l2).any())
        assert finite and vmax == pytest.approx(np.linalg.norm(vel, axis=1).max(), rel=1e-15)
        assert np.array_equal(broken, want_broken)
    assert want_broken.any(), "some initial edges broke over the states"
    for bad in (np.nan, np.inf, -np.inf):
        u[3, 1] = bad
        assert not sample_checks(geo.dist_m, geo.adj, initial, broken, 4, not_l2, u, vel)[2]


def test_bad_indices_and_shapes_are_refused_not_read_out_of_bounds():
    """The kernels do not check their indices: the wrappers do, with a clear error."""
    pos, vel = next(_states(10))
    with pytest.raises(ValueError, match="prev_adj must be"):
        geometry(pos, vel, R, np.zeros((12, 12), dtype=bool), 22.0, E)
    geo = geometry(pos, vel, R, E=E)
    alpha = np.zeros((13, 13))
    cols = np.ones(13, dtype=bool)
    with pytest.raises(ValueError, match="rows must be agent ids"):
        layer3_accel(geo, np.array([3, 13]), cols, alpha, 1.0, R, E, "sat", 0.05, 0.02)
    with pytest.raises(ValueError, match="alpha must be"):
        layer3_accel(geo, np.array([3]), cols, np.zeros((12, 13)), 1.0, R, E, "sat", 0.05, 0.02)
    with pytest.raises(ValueError, match="cols must be"):
        layer3_accel(geo, np.array([3]), cols[:12], alpha, 1.0, R, E, "sat", 0.05, 0.02)
    members = [int(j) for j in np.flatnonzero(geo.adj[0])]
    cage = make_cage(pos, 0, members, 12.0)
    with pytest.raises(ValueError, match="members must be positions"):
        layer2_accel(geo, cage, 6.0, 2.0, R, 50.0, 1.0, np.zeros(2), members=[len(members)])

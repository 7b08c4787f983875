"""The potentials (E1) and hat-V: values, gradients against finite differences, Lemma 1."""
import numpy as np
import pytest

from controllers.cage import make_cage
from controllers.graph import geometry
from controllers.malicious import MaliciousGains, malicious_accel, regressor
from controllers.potentials import (
    bounded_gradient_factors,
    bounded_potential,
    bounded_potential_split,
    cage_gradient,
    cage_potential,
    optimal_distance,
)

R = 18 * np.sqrt(2)
E = 1.0e4


def test_bounded_potential_equals_E_at_0_and_R_and_is_minimal_at_delta():
    assert bounded_potential(0.0, R, E) == pytest.approx(E)
    assert bounded_potential(R, R, E) == pytest.approx(E)
    r = np.linspace(0.01, R - 0.01, 20001)
    v = bounded_potential(r, R, E)
    assert r[np.argmin(v)] == pytest.approx(optimal_distance(R), abs=2e-3)
    assert optimal_distance(R) == pytest.approx(18.0)


@pytest.mark.parametrize("part", [0, 1])
def test_bounded_gradient_matches_finite_differences(part):
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.uniform(-R, R, 2)
        r = np.linalg.norm(x)
        if not 0.5 < r < R - 0.5:
            continue
        phi = bounded_gradient_factors(r, R, E)[part]
        grad = phi * x
        h = 1e-6
        fd = np.array([(bounded_potential_split(np.linalg.norm(x + h * e), R, E)[part]
                        - bounded_potential_split(np.linalg.norm(x - h * e), R, E)[part])
                       / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-7)


def test_attraction_and_repulsion_balance_at_delta():
    phi_r, phi_a = bounded_gradient_factors(18.0, R, E)
    assert phi_r + phi_a == pytest.approx(0.0, abs=1e-12)
    assert phi_r < 0 < phi_a


def test_cage_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    H_bar, imath = 1.0e6, 1.0
    for _ in range(200):
        x = rng.uniform(-20, 20, 3)
        xs = rng.uniform(-12, 12, 3)
        if not (1.0 < np.linalg.norm(x) < R - 1.0 and 1.0 < np.linalg.norm(xs) < R - 1.0):
            continue
        g = cage_gradient(x, xs, R, H_bar, imath)
        h = 1e-6
        fd = np.array([(cage_potential(x + h * e, xs, R, H_bar, imath)
                        - cage_potential(x - h * e, xs, R, H_bar, imath)) / (2 * h)
                       for e in np.eye(3)])
        np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)


def test_cage_potential_property_2_exceeds_H_bar_at_0_and_R():
    H_bar, imath = 500.0, 1.0
    xs = np.array([12.0, 0.0])
    for direction in (np.array([1.0, 0.0]), np.array([0.6, 0.8]), np.array([-1.0, 0.0])):
        assert cage_potential(1e-9 * direction, xs, R, H_bar, imath) > H_bar
        assert cage_potential(R * direction, xs, R, H_bar, imath) > H_bar
    assert cage_potential(xs, xs, R, H_bar, imath) == 0.0


@pytest.mark.parametrize("s", [2, 3, 4, 6])
def test_lemma1_regular_polygon_cage_gives_zero_malicious_control(s):
    """Lemma 1: (bb1)-(b1) with equal velocities => u_if = 0, whatever k."""
    rng = np.random.default_rng(s)
    bearings = np.sort(rng.uniform(-np.pi, np.pi, s))
    pos = np.zeros((s + 1, 2))
    pos[1:] = 11.0 * np.c_[np.cos(bearings), np.sin(bearings)]
    cage = make_cage(pos, 0, range(1, s + 1), 12.0)
    np.testing.assert_allclose(np.linalg.norm(cage.offsets_m, axis=1), 12.0)
    np.testing.assert_allclose(cage.offsets_m.sum(axis=0), 0.0, atol=1e-12)
    caged = np.vstack([[0.0, 0.0], cage.offsets_m]) + np.array([100.0, -50.0])
    vel = np.tile([30.0, 10.0], (s + 1, 1))
    geo = geometry(caged, vel, R)
    C = regressor(geo, 0, geo.adj[0], R, E)
    for k in ([0.8, 0.0, 450000.0], [-1.0, 5.0, 0.0], [1.0, 1.0, 1.0]):
        u = malicious_accel(C, np.array(k))
        assert np.linalg.norm(u) < 1e-9 * max(k[2], 1.0)
    # and off the polygon it does not vanish
    caged[1] += [0.5, 0.0]
    geo = geometry(caged, vel, R)
    u = malicious_accel(regressor(geo, 0, geo.adj[0], R, E), MaliciousGains(0.8, 0, 4.5e5).vector())
    assert np.linalg.norm(u) > 100.0


def test_cage_vertices_follow_initial_bearings():
    pos = np.array([[0.0, 0.0], [10.0, 1.0], [-1.0, 10.0], [-10.0, -1.0], [1.0, -10.0]])
    cage = make_cage(pos, 0, [1, 2, 3, 4], 12.0)
    for j, off in zip(cage.members, cage.offsets_m):
        b_actual = np.arctan2(pos[j, 1], pos[j, 0])
        b_cage = np.arctan2(off[1], off[0])
        assert abs(np.angle(np.exp(1j * (b_actual - b_cage)))) < np.radians(10)

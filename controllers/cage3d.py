"""The desired cage in R^3: Lemma 1's regular configuration generalised to three dimensions.

Lemma 1 asks only for (bb1) :math:`|x^*_{i_fj}| = \\bar\\delta` and (b1)
:math:`\\sum_j x^*_{i_fj} = 0`; the paper (Remark 1) draws it as a regular polygon
because its experiment is planar. In R^3 a polygon is the wrong choice: its plane
passes through the malicious agent, and the repulsion of (a3)-(aa3) has a negative
curvature across that plane (for :math:`V_r \\approx R^2/r^2` the second derivative
along the normal at the centre is :math:`-2R^2/\\rho^4` per neighbour at in-plane
distance :math:`\\rho`), so the balance point the cage makes is a saddle and the
malicious agent leaves it along the normal (README, "Notes on the paper", note 9).
The same holds for the start: with k_a = 0 the malicious agent begins at the balance
point of its neighbours' repulsion, which in 3-D is a minimum only for a Layer 2 close
to a regular polytope (:func:`controllers.balance.stiffness` says which; the octahedron tolerates
far more irregularity than the tetrahedron).

The configuration used here for s neighbours (unit vectors :math:`p_k`, scaled by
:math:`\\bar\\delta`; each set sums to zero, so (b1) holds to rounding):

* s = 4: the regular tetrahedron; s = 6: the regular octahedron (both spherical
  2-designs, so the malicious agent's stiffness at the centre is isotropic);
* s = 2: two antipodal points; s = 3: an equilateral triangle (a plane through
  the centre: such a cage cannot hold the malicious agent in 3-D, see above);
* any other s: a Fibonacci (golden-angle) set on the sphere, balanced by repeated
  re-centring and re-projection onto the sphere until its sum vanishes.

For s >= 4 the points span R^3 and their mean is the centre, so the malicious agent
is strictly inside their convex hull. The set is then fitted to the neighbours'
initial offsets :math:`y_k = x_k(0) - x_{i_f}(0)`: a rotation Q and an assignment
:math:`\\pi` of vertices to members that minimise the total squared displacement
:math:`\\sum_k |y_k - \\bar\\delta Q p_{\\pi(k)}|^2`, alternating the assignment
(:func:`scipy.optimize.linear_sum_assignment`) with the optimal rotation for it
(Kabsch / orthogonal Procrustes by an SVD), from the 60 rotations of the icosahedral
group as starts (deterministic), keeping the best.

Paper conditions in 3-D. Assumption 4 (the members pairwise neighbours) must hold in
the desired configuration too, since hat-V of (b3) needs :math:`|x^*_{jp}| < R`: the
largest desired member distance is :math:`2\\bar\\delta` for the octahedron and the
antipodal pair, :math:`\\sqrt{8/3}\\,\\bar\\delta` for the tetrahedron, at most
:math:`2\\bar\\delta` for any set on the sphere; the paper's
:math:`\\bar\\delta < R/2` therefore still suffices in 3-D, and
:func:`make_cage_3d` checks the exact condition for the set it builds.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.transform import Rotation

__all__ = ["fit_rotation", "make_cage_3d", "max_member_distance",
           "template_3d"]


def _fibonacci_balanced(s: int) -> np.ndarray:
    """(s, 3) unit vectors on a golden-angle spiral, re-centred until they sum to zero."""
    k = np.arange(s) + 0.5
    z = 1.0 - 2.0 * k / s
    rho = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * np.arange(s)
    p = np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])
    for _ in range(10000):
        c = p.mean(axis=0)
        if np.max(np.abs(c)) < 1e-15:
            break
        p = p - c
        p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p


def template_3d(s: int) -> np.ndarray:
    """(s, 3) unit vectors of the cage for s neighbours, summing to zero (module docstring)."""
    if s < 2:
        raise ValueError("a cage needs at least two neighbours (Assumption 3)")
    if s == 2:
        return np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    if s == 3:
        a = 2.0 * math.pi * np.arange(3) / 3
        return np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    if s == 4:
        return np.array([[1.0, 1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0],
                         [-1.0, -1.0, 1.0]]) / math.sqrt(3.0)
    if s == 6:
        return np.vstack([np.eye(3), -np.eye(3)])
    return _fibonacci_balanced(s)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The rotation Q (3, 3), det +1, minimising sum_k |b_k - Q a_k|^2 for a, b (s, 3)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0.0 else -1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def fit_rotation(offsets_m: np.ndarray, vertices_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and assignment of ``vertices_m`` to ``offsets_m`` with the least displacement.

    Parameters
    ----------
    offsets_m : (s, 3) the members' initial offsets from the malicious agent, m.
    vertices_m : (s, 3) the cage's vertices around the origin, m.

    Returns
    -------
    (Q, perm): Q (3, 3) a rotation, perm (s,) ints such that member k's desired
    offset is ``Q @ vertices_m[perm[k]]``; the pair minimises
    :math:`\\sum_k |y_k - Q v_{\\pi(k)}|^2` among the local minima reached from the
    60 icosahedral rotations (alternating assignment and Kabsch rotation).
    """
    y = np.asarray(offsets_m, dtype=float)
    v = np.asarray(vertices_m, dtype=float)
    best = (math.inf, np.eye(3), np.arange(len(y)))
    for q in Rotation.create_group("I").as_matrix():
        perm = None
        for _ in range(100):
            w = v @ q.T
            cost = np.sum((y[:, None, :] - w[None, :, :]) ** 2, axis=-1)
            _, new = linear_sum_assignment(cost)
            if perm is not None and np.array_equal(new, perm):
                break
            perm = new
            q = _kabsch(v[perm], y)
        total = float(np.sum((y - v[perm] @ q.T) ** 2))
        if total < best[0] - 1e-9:
            best = (total, q, perm)
    return best[1], best[2]


def max_member_distance(offsets_m: np.ndarray) -> float:
    """Largest distance between two desired member positions, m ((s, m) offsets)."""
    d = np.linalg.norm(offsets_m[:, None, :] - offsets_m[None, :, :], axis=-1)
    return float(d.max())


def make_cage_3d(pos_m: np.ndarray, malicious: int, members, radius_m: float,
                 R_m: float | None = None):
    """The desired cage of Lemma 1 in R^3, fitted to the initial offsets.

    Parameters
    ----------
    pos_m : (N, 3) initial positions, m (ENU).
    members : ids of N(i_f) at t = 0 (at least 2, Assumption 3).
    radius_m : delta_bar, m.
    R_m : the sensing radius, m; when given, the desired members must be pairwise
        closer than R (hat-V of (b3) is finite only there), else ValueError.

    Returns
    -------
    :class:`controllers.cage.Cage` with ``members`` in ascending id order and
    ``offsets_m`` (s, 3) = delta_bar Q p_perm(k): (bb1) and (b1) hold.
    """
    from .cage import Cage

    members = sorted(int(j) for j in members)
    if pos_m.shape[1] != 3:
        raise ValueError(f"make_cage_3d needs (N, 3) positions, got {pos_m.shape}")
    p = radius_m * template_3d(len(members))
    y = pos_m[members] - pos_m[malicious]
    q, perm = fit_rotation(y, p)
    offsets = p[perm] @ q.T
    if R_m is not None and not max_member_distance(offsets) < R_m:
        raise ValueError(f"the desired cage of radius {radius_m:g} m puts two Layer-2 agents "
                         f"{max_member_distance(offsets):.3f} m apart, not below R = {R_m:g} m "
                         "(Assumption 4 in the desired configuration): lower cage_radius_m")
    return Cage(int(malicious), tuple(members), offsets, float(radius_m))

"""The sensing graph: pairwise geometry and neighbour sets.

Two agents are neighbours when ``0 < |x_ij| < R`` (Section II-A); the sets are
recomputed from positions at every evaluation.

Optional hysteresis: with ``R_add < R`` an edge that did not exist at the
previous evaluation is created only once ``|x_ij| < R_add``, and an existing
edge is kept while ``|x_ij| < R``. Without it (``R_add = R``, the paper's
literal sensing model) a new edge appears at ``|x_ij|`` just below R, where
the bounded potential (E1) equals E and its gradient is at its steepest: the
new neighbour is pulled in with an acceleration of order E/R (see
docs/paper_notes.md).

This module computes every pair, O(N^2) per evaluation; above 64 agents the
controllers use the candidate pairs of :mod:`controllers.neighbours` instead
(the same edges and pair values, to the bit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import jit
from .potentials import bounded_gradient_factors

__all__ = [
    "Geometry",
    "components",
    "connected",
    "geometry",
    "geometry_reference",
    "pair_geometry",
]


@dataclass
class Geometry:
    """Pairwise quantities of one swarm state.

    Attributes
    ----------
    x_ij : (N, N, m) relative positions x_i - x_j, m.
    v_ij : (N, N, m) relative velocities v_i - v_j, m/s.
    dist_m : (N, N) distances |x_ij|, m (0 on the diagonal).
    adj : (N, N) bool, True where 0 < |x_ij| < R.
    """

    x_ij: np.ndarray
    v_ij: np.ndarray
    dist_m: np.ndarray
    adj: np.ndarray
    _factors: tuple | None = None

    def adj_row(self, i: int) -> np.ndarray:
        """(N,) bool, the edges of agent i (a view of ``adj``)."""
        return self.adj[i]

    def factors(self, R_m: float, E: float):
        """(phi_r, phi_a), each (N, N), of (E1) at ``dist_m`` (computed once)."""
        if self._factors is None or self._factors[0] != (R_m, E):
            self._factors = ((R_m, E), bounded_gradient_factors(self.dist_m, R_m, E))
        return self._factors[1]


def geometry(pos_m: np.ndarray, vel_mps: np.ndarray, R_m: float,
             prev_adj: np.ndarray | None = None, R_add_m: float | None = None,
             E: float | None = None) -> Geometry:
    """Pairwise geometry of positions and velocities, both (N, m).

    ``prev_adj`` (N, N) bool and ``R_add_m`` enable the edge hysteresis
    described in the module docstring; without ``prev_adj`` every pair
    closer than R is an edge. With ``E`` the (E1) gradient factors for
    (R_m, E) are computed in the same pass (see :meth:`Geometry.factors`).
    Computed by the kernel :func:`pair_geometry`.
    """
    pos = np.ascontiguousarray(pos_m, dtype=float)
    vel = np.ascontiguousarray(vel_mps, dtype=float)
    if pos.ndim != 2 or vel.shape != pos.shape:
        raise ValueError(f"pos_m and vel_mps must both be (N, m) arrays, got shapes "
                         f"{np.shape(pos_m)} and {np.shape(vel_mps)}")
    hysteresis = prev_adj is not None and R_add_m is not None and R_add_m < R_m
    prev = _NO_EDGES
    if hysteresis:
        n = pos.shape[0]
        prev = np.ascontiguousarray(prev_adj, dtype=bool)
        if prev.shape != (n, n):   # the kernel does not check its indices
            raise ValueError(f"prev_adj must be ({n}, {n}), got {prev.shape}")
    x_ij, v_ij, dist, adj, phi_r, phi_a = pair_geometry(
        pos, vel, float(R_m), 1.0 if E is None else float(E), prev,
        float(R_m if R_add_m is None else R_add_m), hysteresis)
    factors = None if E is None else ((R_m, E), (phi_r, phi_a))
    return Geometry(x_ij, v_ij, dist, adj, factors)


_NO_EDGES = np.zeros((1, 1), dtype=bool)


@jit
def pair_geometry(pos_m, vel_mps, R_m, E, prev_adj, R_add_m, hysteresis):
    """Kernel of :func:`geometry`: pairwise geometry and the (E1) gradient factors.

    Parameters
    ----------
    pos_m, vel_mps : (N, m) float64.
    R_m, E : sensing radius (m) and the constant of (E1).
    prev_adj : (N, N) bool, the previous evaluation's edges (read only when
        ``hysteresis``). R_add_m : edge-creation radius, m.

    Returns
    -------
    x_ij (N, N, m), v_ij (N, N, m), dist_m (N, N), adj (N, N) bool,
    phi_r (N, N), phi_a (N, N): as in :class:`Geometry` and
    :func:`controllers.potentials.bounded_gradient_factors`.
    """
    n, m = pos_m.shape
    x = np.empty((n, n, m))
    v = np.empty((n, n, m))
    dist = np.empty((n, n))
    adj = np.empty((n, n), dtype=np.bool_)
    phi_r = np.empty((n, n))
    phi_a = np.empty((n, n))
    c = R_m * R_m / E
    num = 2.0 * (R_m * R_m + c)
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(m):
                d = pos_m[i, k] - pos_m[j, k]
                x[i, j, k] = d
                v[i, j, k] = vel_mps[i, k] - vel_mps[j, k]
                s += d * d
            r = math.sqrt(s)
            dist[i, j] = r
            e = r < R_m and r > 0.0
            if hysteresis:
                e = e and (prev_adj[i, j] or r < R_add_m)
            adj[i, j] = e
            r2 = r * r
            a = r2 + c
            b = R_m * R_m - r2 + c
            phi_r[i, j] = -num / (a * a)
            phi_a[i, j] = num / (b * b)
    return x, v, dist, adj, phi_r, phi_a


def geometry_reference(pos_m, vel_mps, R_m, prev_adj=None, R_add_m=None, E=1.0):
    """The numpy formulation of :func:`pair_geometry` (same arguments as :func:`geometry`).

    Returns (x_ij, v_ij, dist, adj, phi_r, phi_a) as :func:`pair_geometry` does.
    """
    x_ij = pos_m[:, None, :] - pos_m[None, :, :]
    v_ij = vel_mps[:, None, :] - vel_mps[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", x_ij, x_ij))
    adj = (dist < R_m) & (dist > 0.0)
    if prev_adj is not None and R_add_m is not None and R_add_m < R_m:
        adj &= prev_adj | (dist < R_add_m)
    phi_r, phi_a = bounded_gradient_factors(dist, R_m, E)
    return x_ij, v_ij, dist, adj, phi_r, phi_a


def components(adj: np.ndarray) -> list[list[int]]:
    """Connected components of an undirected graph given by a bool (N, N) matrix."""
    n = adj.shape[0]
    seen = np.zeros(n, dtype=bool)
    out = []
    for start in range(n):
        if seen[start]:
            continue
        stack, comp = [start], []
        seen[start] = True
        while stack:
            i = stack.pop()
            comp.append(i)
            for j in np.flatnonzero(adj[i] & ~seen):
                seen[j] = True
                stack.append(int(j))
        out.append(sorted(comp))
    return out


def connected(adj: np.ndarray) -> bool:
    """True when the undirected graph ``adj`` has one component (or no vertex)."""
    return adj.shape[0] == 0 or len(components(adj)) == 1

"""The sensing graph: pairwise geometry and neighbour sets.

Two agents are neighbours when ``0 < |x_ij| < R`` (Section II-A); the sets are
recomputed from positions at every evaluation.

Optional hysteresis: with ``R_add < R`` an edge that did not exist at the
previous evaluation is created only once ``|x_ij| < R_add``, and an existing
edge is kept while ``|x_ij| < R``. Without it (``R_add = R``, the paper's
literal sensing model) a new edge appears at ``|x_ij|`` just below R, where
the bounded potential (E1) equals E and its gradient is at its steepest: the
new neighbour is pulled in with an acceleration of order E/R (see README,
"Notes on the paper").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kernels import pair_geometry

__all__ = ["Geometry", "geometry", "connected", "components"]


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

    def factors(self, R_m: float, E: float):
        """(phi_r, phi_a), each (N, N), of (E1) at ``dist_m`` (computed once)."""
        if self._factors is None or self._factors[0] != (R_m, E):
            from .potentials import bounded_gradient_factors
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
    Computed by :func:`controllers.kernels.pair_geometry`.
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

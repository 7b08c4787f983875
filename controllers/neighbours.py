"""The sparse sensing graph: candidate pairs from a k-d tree, pair geometry over them.

The all-pairs geometry (:func:`controllers.graph.geometry`) costs O(N^2) per
evaluation in time and memory ((N, N, m) arrays). Above :data:`SPARSE_ABOVE_N`
agents :class:`NeighbourSearch` keeps instead a list of *candidate pairs*, every
ordered pair (i, j), i != j, closer than R + skin when the list was built
(``scipy.spatial.cKDTree.query_pairs``), as a CSR structure: the candidates of
agent i are ``indices[indptr[i]:indptr[i + 1]]``, in increasing index order.
The list is rebuilt when the agents have moved, relative to one another, enough
that a pair outside it could have come within R:

.. math::
    |d_{ij}(t) - d_{ij}(t_0)| \\le |\\Delta_i - \\Delta_j|
      \\le 2 \\max_k |\\Delta_k - \\bar\\Delta| < \\text{skin}

(:math:`\\Delta_k` the displacement of agent k since the build, :math:`\\bar\\Delta`
their mean; a common translation of the flock costs no rebuild). So every pair with
:math:`d_{ij} \\le R` is a candidate, and the edges ``0 < d < R`` (with the edge
hysteresis of :mod:`controllers.graph`) are computed over the candidates only,
each pair with exactly the arithmetic of :func:`controllers.graph.pair_geometry`.

Every law's pair sums run over a row's candidates in increasing index order, the
order of the all-pairs kernels, and a non-edge adds nothing: the results are the
same to the last bit (tests/test_neighbours.py). :class:`SparseGeometry` can also
give every (N, N) array of :class:`controllers.graph.Geometry` (computed on first
use), so a consumer without a sparse kernel (W-MSR, the conventional law, the
delay predictor) gets the same values, at the all-pairs cost.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ._jit import jit
from .graph import Geometry, pair_geometry

__all__ = [
    "FORCE",
    "MODES",
    "SPARSE_ABOVE_N",
    "NeighbourSearch",
    "SparseGeometry",
    "group_view",
    "local_cage",
    "row_view",
    "use_sparse",
]

#: the all-pairs geometry up to this many agents, the candidate pairs above
SPARSE_ABOVE_N = 64

#: None: choose by N; "dense" or "sparse": force one for every controller built
#: afterwards (for tests and benchmarks)
FORCE: str | None = None

#: the neighbour modes :func:`use_sparse` takes
MODES = ("auto", "dense", "sparse")


def use_sparse(n_agents: int, mode: str | None = None) -> bool:
    """Whether a swarm of ``n_agents`` uses the candidate pairs.

    ``mode`` "dense" or "sparse" forces one; None or "auto" defers to :data:`FORCE`,
    then to ``n_agents > SPARSE_ABOVE_N``.
    """
    if mode is None or mode == "auto":
        mode = FORCE or "auto"
    if mode not in MODES:
        raise ValueError(f"neighbour mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "auto":
        return n_agents > SPARSE_ABOVE_N
    return mode == "sparse"


@dataclasses.dataclass(eq=False)
class SparseGeometry:
    """Pairwise quantities of one swarm state over the candidate pairs.

    Attributes
    ----------
    pos_m, vel_mps : (N, m) the state, m and m/s, ENU.
    indptr : (N + 1,) int, indices : (nnz,) int, the candidate pairs (CSR, each row
        in increasing index order, both (i, j) and (j, i)).
    x, v : (nnz, m) x_i - x_j (m) and v_i - v_j (m/s) of candidate q = (i, j).
    dist : (nnz,) |x_i - x_j|, m. edge : (nnz,) bool, the sensing graph's edges.
    phi_r, phi_a : (nnz,) the (E1) gradient factors at ``dist`` for (R_m, E).

    ``x_ij``, ``v_ij``, ``dist_m``, ``adj`` and :meth:`factors` are those of
    :class:`controllers.graph.Geometry`, (N, N) arrays built on first use.
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    x: np.ndarray
    v: np.ndarray
    dist: np.ndarray
    edge: np.ndarray
    phi_r: np.ndarray
    phi_a: np.ndarray
    R_m: float
    E: float
    _dense: Geometry | None = None
    _adj: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.pos_m.shape[0]

    def adj_row(self, i: int) -> np.ndarray:
        """(N,) bool, the edges of agent i."""
        out = np.zeros(self.n, dtype=bool)
        lo, hi = self.indptr[i], self.indptr[i + 1]
        out[self.indices[lo:hi]] = self.edge[lo:hi]
        return out

    def candidates(self, i: int) -> np.ndarray:
        """Agent i's candidate neighbours, increasing ids."""
        return self.indices[self.indptr[i]:self.indptr[i + 1]]

    @property
    def adj(self) -> np.ndarray:
        """(N, N) bool, the sensing graph (built once)."""
        if self._adj is None:
            a = np.zeros((self.n, self.n), dtype=bool)
            rows = np.repeat(np.arange(self.n), np.diff(self.indptr))
            a[rows, self.indices] = self.edge
            self._adj = a
        return self._adj

    def dense(self) -> Geometry:
        """The all-pairs :class:`controllers.graph.Geometry` of this state (built once)."""
        if self._dense is None:
            x, v, dist, _, phi_r, phi_a = pair_geometry(self.pos_m, self.vel_mps, self.R_m,
                                                        self.E, _NO_EDGES, self.R_m, False)
            self._dense = Geometry(x, v, dist, self.adj, ((self.R_m, self.E), (phi_r, phi_a)))
        return self._dense

    @property
    def x_ij(self) -> np.ndarray:
        return self.dense().x_ij

    @property
    def v_ij(self) -> np.ndarray:
        return self.dense().v_ij

    @property
    def dist_m(self) -> np.ndarray:
        return self.dense().dist_m

    def factors(self, R_m: float, E: float):
        """(phi_r, phi_a), each (N, N), as :meth:`controllers.graph.Geometry.factors`."""
        return self.dense().factors(R_m, E)

    def subgeometry(self, ids) -> Geometry:
        """The all-pairs Geometry of the agents ``ids`` (k,), in that order, with this
        state's edges: entry (a, b) is pair (ids[a], ids[b]), the same values to the bit."""
        ids = np.ascontiguousarray(ids, dtype=np.intp)
        x, v, dist, _, phi_r, phi_a = pair_geometry(
            np.ascontiguousarray(self.pos_m[ids]), np.ascontiguousarray(self.vel_mps[ids]),
            self.R_m, self.E, _NO_EDGES, self.R_m, False)
        adj = edges_among(self.indptr, self.indices, self.edge, ids)
        return Geometry(x, v, dist, adj, ((self.R_m, self.E), (phi_r, phi_a)))


_NO_EDGES = np.zeros((1, 1), dtype=bool)


def row_view(geo, i: int):
    """(geometry, local id of i, ids) for a sum over agent i's neighbours.

    For an all-pairs Geometry: ``(geo, i, None)``. For a SparseGeometry: the all-pairs
    geometry of i and its candidates (increasing ids, so a sum in index order keeps its
    order), i's position in it, and the ids (index an (N,) mask with them).
    """
    if not isinstance(geo, SparseGeometry):
        return geo, i, None
    ids = np.union1d(geo.candidates(i), [i]).astype(np.intp)
    return geo.subgeometry(ids), int(np.searchsorted(ids, i)), ids


def local_cage(cage):
    """The cage with its agents renumbered 0 (the malicious one), 1..s (the members in
    vertex order): the cage of :func:`group_view`'s geometry."""
    return dataclasses.replace(cage, malicious=0,
                               members=tuple(range(1, len(cage.members) + 1)))


def group_view(geo, cage, cage_local):
    """(geometry, cage) for the pair sums of Layers 1-2 (:mod:`controllers.cage`).

    An all-pairs Geometry comes back with ``cage``; a SparseGeometry as the all-pairs
    geometry of ``cage.group`` with ``cage_local`` (:func:`local_cage`).
    """
    if not isinstance(geo, SparseGeometry):
        return geo, cage
    return geo.subgeometry(cage.group), cage_local


class NeighbourSearch:
    """The candidate pairs of a moving swarm and the sensing graph's previous edges.

    Parameters
    ----------
    R_m : sensing radius, m.
    skin_m : the margin of the candidate list, m (default R / 10): pairs within
        R + skin are listed, and the list is rebuilt once the agents have moved
        relative to one another by more than skin (module docstring).

    Attributes
    ----------
    builds : how many times the list was built.
    """

    def __init__(self, R_m: float, skin_m: float | None = None):
        self.R_m = float(R_m)
        self.skin_m = 0.1 * self.R_m if skin_m is None else float(skin_m)
        if not (self.R_m > 0.0 and self.skin_m > 0.0):
            raise ValueError(f"R_m and skin_m must be > 0, got {R_m!r}, {skin_m!r}")
        self.builds = 0
        self._ref = None
        self._indptr = self._indices = None
        self._edge = None   # the previous evaluation's edges, over the current candidates

    def _build(self, pos: np.ndarray) -> None:
        from scipy.spatial import cKDTree   # here: a swarm of <= 64 never imports it

        n = pos.shape[0]
        pairs = cKDTree(pos).query_pairs(self.R_m + self.skin_m * 1.000001,
                                         output_type="ndarray")
        rows = np.concatenate([pairs[:, 0], pairs[:, 1]]).astype(np.intp)
        cols = np.concatenate([pairs[:, 1], pairs[:, 0]]).astype(np.intp)
        order = np.lexsort((cols, rows))
        indices = np.ascontiguousarray(cols[order])
        indptr = np.zeros(n + 1, dtype=np.intp)
        np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
        if self._edge is not None:
            self._edge = remap(self._indptr, self._indices, self._edge, indptr, indices)
        self._indptr, self._indices = indptr, indices
        self._ref = pos.copy()
        self.builds += 1

    def geometry(self, pos_m: np.ndarray, vel_mps: np.ndarray, R_add_m: float | None,
                 E: float) -> SparseGeometry:
        """The sparse geometry of this state, positions and velocities (N, m); the edge
        hysteresis (``R_add_m`` < R) against the previous call's edges, none at the first."""
        pos = np.array(pos_m, dtype=float, order="C")   # copies: the geometry keeps them
        vel = np.array(vel_mps, dtype=float, order="C")
        if pos.ndim != 2 or vel.shape != pos.shape:
            raise ValueError(f"pos_m and vel_mps must both be (N, m) arrays, got shapes "
                             f"{np.shape(pos_m)} and {np.shape(vel_mps)}")
        if self._ref is None or self._ref.shape != pos.shape:
            self._edge = None
            self._build(pos)
        elif moved_apart(pos, self._ref, 0.45 * self.skin_m):
            self._build(pos)
        hysteresis = self._edge is not None and R_add_m is not None and R_add_m < self.R_m
        prev = self._edge if hysteresis else _NO_PREV
        x, v, dist, edge, phi_r, phi_a = sparse_pair_geometry(
            pos, vel, self._indptr, self._indices, self.R_m, float(E), prev,
            float(self.R_m if R_add_m is None else R_add_m), hysteresis)
        self._edge = edge
        return SparseGeometry(pos, vel, self._indptr, self._indices, x, v, dist, edge,
                              phi_r, phi_a, self.R_m, float(E))


_NO_PREV = np.zeros(1, dtype=bool)


# ---------------------------------------------------------------- kernels
@jit
def moved_apart(pos, ref, limit_m):
    """True when some agent's displacement since ``ref`` differs from the mean one by
    more than ``limit_m`` (NaN never does: a non-finite state keeps the list)."""
    n, m = pos.shape
    mean = np.zeros(m)
    for i in range(n):
        for c in range(m):
            mean[c] += pos[i, c] - ref[i, c]
    for c in range(m):
        mean[c] /= n
    lim2 = limit_m * limit_m
    for i in range(n):
        s = 0.0
        for c in range(m):
            d = pos[i, c] - ref[i, c] - mean[c]
            s += d * d
        if s > lim2:
            return True
    return False


@jit
def sparse_pair_geometry(pos_m, vel_mps, indptr, indices, R_m, E, prev_edge, R_add_m,
                         hysteresis):
    """:func:`controllers.graph.pair_geometry` over the candidate pairs (CSR).

    Returns x (nnz, m), v (nnz, m), dist (nnz,), edge (nnz,) bool, phi_r, phi_a
    (nnz,); ``prev_edge`` (nnz,) bool the previous edges over the same candidates
    (read only when ``hysteresis``).
    """
    n, m = pos_m.shape
    nnz = indices.shape[0]
    x = np.empty((nnz, m))
    v = np.empty((nnz, m))
    dist = np.empty(nnz)
    edge = np.empty(nnz, dtype=np.bool_)
    phi_r = np.empty(nnz)
    phi_a = np.empty(nnz)
    c = R_m * R_m / E
    num = 2.0 * (R_m * R_m + c)
    for i in range(n):
        for q in range(indptr[i], indptr[i + 1]):
            j = indices[q]
            s = 0.0
            for k in range(m):
                d = pos_m[i, k] - pos_m[j, k]
                x[q, k] = d
                v[q, k] = vel_mps[i, k] - vel_mps[j, k]
                s += d * d
            r = math.sqrt(s)
            dist[q] = r
            e = r < R_m and r > 0.0
            if hysteresis:
                e = e and (prev_edge[q] or r < R_add_m)
            edge[q] = e
            r2 = r * r
            a = r2 + c
            b = R_m * R_m - r2 + c
            phi_r[q] = -num / (a * a)
            phi_a[q] = num / (b * b)
    return x, v, dist, edge, phi_r, phi_a


@jit
def remap(old_indptr, old_indices, old_vals, new_indptr, new_indices):
    """Values (nnz_new,) bool of pairs in the new CSR, from the old one (False if absent)."""
    n = new_indptr.shape[0] - 1
    out = np.zeros(new_indices.shape[0], dtype=np.bool_)
    for i in range(n):
        p = old_indptr[i]
        pe = old_indptr[i + 1]
        for q in range(new_indptr[i], new_indptr[i + 1]):
            j = new_indices[q]
            while p < pe and old_indices[p] < j:
                p += 1
            if p < pe and old_indices[p] == j:
                out[q] = old_vals[p]
    return out


@jit
def find_pair(indptr, indices, i, j):
    """Position q of pair (i, j) in the CSR, or -1 (binary search in row i)."""
    lo = indptr[i]
    hi = indptr[i + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if indices[mid] < j:
            lo = mid + 1
        else:
            hi = mid
    if lo < indptr[i + 1] and indices[lo] == j:
        return lo
    return -1


@jit
def edges_among(indptr, indices, edge, ids):
    """(k, k) bool, the edges among the agents ``ids`` (k,)."""
    k = ids.shape[0]
    out = np.zeros((k, k), dtype=np.bool_)
    for a in range(k):
        for b in range(k):
            q = find_pair(indptr, indices, ids[a], ids[b])
            if q >= 0:
                out[a, b] = edge[q]
    return out


@jit
def min_separation(pos_m, indptr, indices, dist, R_m):
    """The smallest distance between two agents, m, exact: over the candidate pairs
    when one is within R (then every closer pair is a candidate), else over all pairs
    (the distances computed as :func:`controllers.graph.pair_geometry` does)."""
    n, m = pos_m.shape
    sep = math.inf
    for i in range(n):
        for q in range(indptr[i], indptr[i + 1]):
            if indices[q] > i and dist[q] < sep:
                sep = dist[q]
    if sep <= R_m:
        return sep
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.0
            for k in range(m):
                d = pos_m[i, k] - pos_m[j, k]
                s += d * d
            r = math.sqrt(s)
            if r < sep:
                sep = r
    return sep


@jit
def lose_edges(indptr, indices, edge, e_indptr, e_indices, broken):
    """Marks in ``broken`` (nnz0,) bool the initial edges (CSR ``e_indptr``,
    ``e_indices``) that are not edges now (candidates ``indptr``, ``indices``, ``edge``)."""
    n = e_indptr.shape[0] - 1
    for i in range(n):
        q = indptr[i]
        qe = indptr[i + 1]
        for p in range(e_indptr[i], e_indptr[i + 1]):
            j = e_indices[p]
            while q < qe and indices[q] < j:
                q += 1
            if not (q < qe and indices[q] == j and edge[q]):
                broken[p] = True

"""The swarm metrics researchers report, over the normal agents.

Definitions follow SwarmLab (Soria, Schiano, Floreano, 2020,
``compute_swarm_performance.m``) and Vasarhelyi et al., *Science Robotics* 3(20),
2018 (order parameter, time to order). Every function is pure and works on a
time series of S samples of N agents in m dimensions (local ENU frame):

* positions ``pos_m`` (S, N, m), m; velocities ``vel_mps`` (S, N, m), m/s;
* distances ``dist_m`` (S, N, N), m; neighbour sets ``adj`` (S, N, N) bool,
  symmetric, False on the diagonal.

"Over the normal agents" means the malicious agent's rows and columns are
removed first (:func:`normal_agents`); the neighbour graph is then the graph
among the normal agents only, so a flock held together only through the
malicious agent counts as split.

The neighbour sets are recomputed here from positions as ``0 < d_ij < R``
(the paper's sensing model, Section II-A): the run's own sets also carry the
edge hysteresis (``[swarm].edge_add_radius_m``), which a sampled trace cannot
replay exactly. The two differ only for pairs between R_add and R that were
not neighbours before.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "algebraic_connectivity",
    "neighbours",
    "neighbours_with_hysteresis",
    "normal_agents",
    "order",
    "pair_distances",
    "safety",
    "sample_metrics",
    "series",
    "summarise",
    "time_settled",
    "time_to_containment",
    "time_to_order",
    "union",
]

ORDER_LEVEL = 0.99   # "time for order > 0.99" (Vasarhelyi et al. 2018 use order as fitness)


def normal_agents(n_agents: int, malicious) -> np.ndarray:
    """Indices (K,) of the agents that are not malicious, ascending."""
    bad = {int(m) for m in np.atleast_1d(malicious)}
    return np.array([i for i in range(n_agents) if i not in bad], dtype=np.int64)


def pair_distances(pos_m: np.ndarray) -> np.ndarray:
    """|x_i - x_j| for positions (S, N, m): distances (S, N, N), m; NaN for a UAV whose
    position went non-finite, without a warning for it. The one definition the metrics,
    the recording and the figures use."""
    p = np.asarray(pos_m, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        d = p[:, :, None, :] - p[:, None, :, :]
        return np.sqrt(np.sum(d * d, axis=-1))


def neighbours(dist_m: np.ndarray, R_m: float) -> np.ndarray:
    """Neighbour sets ``0 < d_ij < R`` (S, N, N) bool from distances (S, N, N), m."""
    d = np.asarray(dist_m, dtype=float)
    return (d > 0.0) & (d < R_m)


def neighbours_with_hysteresis(dist_m: np.ndarray, R_m: float, R_add_m: float | None,
                               prev=None) -> np.ndarray:
    """The run's own neighbour sets (S, N, N) bool over samples: :func:`neighbours`, but
    with ``[swarm].edge_add_radius_m`` = ``R_add_m`` < R a pair that was not neighbours at
    the sample before becomes one only within R_add (an edge kept until R, added at
    R_add). ``prev`` (N, N): the sets of the sample before ``dist_m``'s first (None: the
    first sample starts the run, every pair within R a neighbour)."""
    adj = neighbours(dist_m, R_m)
    if R_add_m is not None and R_add_m < R_m:
        for k in range(len(adj)):
            before = adj[k - 1] if k else prev
            if before is not None:
                adj[k] &= before | (dist_m[k] < R_add_m)
    return adj


def order(vel_mps: np.ndarray, adj: np.ndarray) -> np.ndarray:
    """Order: the mean cosine similarity of neighbours' velocities, (S,).

    .. math:: \\phi(t) = \\frac{1}{|P(t)|} \\sum_{(i, j) \\in P(t)}
        \\frac{v_i \\cdot v_j}{|v_i| |v_j|}

    over the ordered neighbour pairs P(t) = {(i, j): adj_ij} with both speeds
    non-zero (each unordered pair counts once: the cosine is symmetric). 1 when
    every neighbour flies the same heading. NaN at a sample without a pair.
    ``vel_mps`` (S, N, m), m/s; ``adj`` (S, N, N) bool.
    """
    v = np.asarray(vel_mps, dtype=float)
    speed = np.linalg.norm(v, axis=-1)                        # (S, N)
    unit = np.divide(v, speed[..., None], out=np.zeros_like(v), where=speed[..., None] > 0)
    cos = np.einsum("sim,sjm->sij", unit, unit)               # (S, N, N)
    pairs = np.asarray(adj, dtype=bool) & (speed[:, :, None] > 0) & (speed[:, None, :] > 0)
    count = pairs.sum(axis=(1, 2))
    total = np.where(pairs, cos, 0.0).sum(axis=(1, 2))
    return np.divide(total, count, out=np.full(count.shape, np.nan), where=count > 0)


def safety(dist_m: np.ndarray, collision_distance_m: float) -> np.ndarray:
    """Safety: 1 - (pairs closer than the collision distance) / (all pairs), (S,).

    .. math:: s(t) = 1 - \\frac{|\\{i < j: d_{ij}(t) < d_c\\}|}{N (N - 1) / 2}

    ``dist_m`` (S, N, N), m; ``collision_distance_m`` d_c, m ([outcome] of the scenario).
    1 for a single agent.
    """
    d = np.asarray(dist_m, dtype=float)
    n = d.shape[1]
    if n < 2:
        return np.ones(d.shape[0])
    iu = np.triu_indices(n, 1)
    close = (d[:, iu[0], iu[1]] < collision_distance_m).sum(axis=1)
    return 1.0 - close / (n * (n - 1) / 2)


def _laplacian_eigenvalues(adj: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues (S, N) of L = D - A for unit-weight graphs ``adj`` (S, N, N)."""
    a = np.asarray(adj, dtype=float)
    lap = -a
    idx = np.arange(a.shape[1])
    lap[:, idx, idx] = a.sum(axis=2)
    return np.linalg.eigvalsh(lap)


ZERO_EIG = 1e-6   # a connected graph of N <= 1000 unit edges has lambda_2 >= 4/N^2 > 4e-6


def union(adj: np.ndarray) -> np.ndarray:
    """Union: (N - number of connected components) / (N - 1), (S,).

    1 when the neighbour graph is connected, 0 when no agent has a neighbour.
    The components are counted as the multiplicity of the Laplacian's zero
    eigenvalue (below ``ZERO_EIG``; lambda_2 of a connected graph is at
    least 4 / (N diam) >= 4 / N^2, Mohar 1991). ``adj`` (S, N, N) bool. 1 for a
    single agent.
    """
    a = np.asarray(adj, dtype=bool)
    n = a.shape[1]
    if n < 2:
        return np.ones(a.shape[0])
    components = (_laplacian_eigenvalues(a) < ZERO_EIG).sum(axis=1)
    return (n - components) / (n - 1)


def algebraic_connectivity(adj: np.ndarray) -> np.ndarray:
    """Normalised algebraic connectivity lambda_2(L) / N of the neighbour graph, (S,).

    .. math:: L = D - A, \\quad D = \\mathrm{diag}(A \\mathbf 1), \\qquad
        c(t) = \\lambda_2(L(t)) / N

    with unit edge weights and lambda_2 the second-smallest eigenvalue of the
    graph Laplacian (Fiedler value): > 0 exactly when the graph is connected,
    1 for the complete graph (lambda_2 = N). ``adj`` (S, N, N) bool. 0 for N < 2.
    """
    n = np.shape(adj)[1]
    if n < 2:
        return np.zeros(np.shape(adj)[0])
    lam = _laplacian_eigenvalues(adj)                          # ascending, (S, N)
    return np.clip(lam[:, 1], 0.0, None) / n


def time_settled(t_s: np.ndarray, ok: np.ndarray) -> float:
    """The first sample time from which ``ok`` holds at every later sample, s.

    ``t_s`` (S,) increasing, ``ok`` (S,) bool. NaN when ``ok`` is False at the
    last sample (never settled) or there is no sample.
    """
    ok = np.asarray(ok, dtype=bool)
    if ok.size == 0 or not ok[-1]:
        return math.nan
    bad = np.flatnonzero(~ok)
    return float(np.asarray(t_s)[0 if bad.size == 0 else bad[-1] + 1])


def time_to_containment(t_s: np.ndarray, containment_error_m: np.ndarray,
                        tol_m: float) -> float:
    """First time the containment error stays below ``tol_m`` to the end of the run, s.

    ``containment_error_m`` (S,): max over Layer 2 of ||x_j - x_m| - delta_bar|
    (:func:`cosim.measure.metrics.containment_error`) at each sample; a NaN sample
    (UAV 6 gone) counts as not contained. NaN if never settled.
    """
    e = np.asarray(containment_error_m, dtype=float)
    return time_settled(t_s, e < tol_m)


def time_to_order(t_s: np.ndarray, order_t: np.ndarray, level: float = ORDER_LEVEL) -> float:
    """First time the order stays above ``level`` (default 0.99) to the end of the run, s.

    ``order_t`` (S,) from :func:`order`; a NaN sample counts as below. NaN if
    never settled.
    """
    return time_settled(t_s, np.asarray(order_t, dtype=float) > level)


def sample_metrics(dist_m, adj, vel_mps, *, malicious, collision_distance_m: float) -> dict:
    """One sample's order, safety, union and lambda_2/N over the normal agents.

    For the run loop's per-sample swarm telemetry: ``dist_m`` (N, N) distances,
    m, and ``adj`` (N, N) bool the run's own neighbour sets at this sample;
    ``vel_mps`` (N, m), m/s. Same definitions as the series functions above.
    """
    keep = normal_agents(np.shape(dist_m)[0], malicious)
    sub = np.ix_(keep, keep)
    d = np.asarray(dist_m, dtype=float)[sub][None]
    a = np.asarray(adj, dtype=bool)[sub][None]
    return {"order": float(order(np.asarray(vel_mps, dtype=float)[keep][None], a)[0]),
            "safety": float(safety(d, collision_distance_m)[0]),
            "union": float(union(a)[0]),
            "lambda2_norm": float(algebraic_connectivity(a)[0])}


#: the per-sample series of :func:`series`, as columns of swarm.parquet
SERIES = ("order", "safety", "union", "lambda2_norm")


def series(pos_m, vel_mps, *, malicious, R_m: float, collision_distance_m: float) -> dict:
    """The per-sample order, safety, union and lambda_2/N over the normal agents.

    ``pos_m``, ``vel_mps`` (S, N, m) every agent's positions (m) and velocities (m/s);
    neighbours are the pairs closer than ``R_m`` at each sample. Returns a dict of (S,)
    arrays keyed by :data:`SERIES` (the columns of swarm.parquet).
    """
    keep = normal_agents(np.shape(pos_m)[1], malicious)
    pos = np.asarray(pos_m, dtype=float)[:, keep]
    vel = np.asarray(vel_mps, dtype=float)[:, keep]
    dist = pair_distances(pos)
    adj = neighbours(dist, R_m)
    return {"order": order(vel, adj), "safety": safety(dist, collision_distance_m),
            "union": union(adj), "lambda2_norm": algebraic_connectivity(adj)}


def summarise(t_s, pos_m, vel_mps, *, malicious, R_m: float, collision_distance_m: float,
              containment_error_m=None, containment_tol_m: float | None = None,
              per_sample: dict | None = None) -> dict:
    """The run's scalar swarm metrics over the normal agents.

    Parameters
    ----------
    t_s : (S,) sample times, s.
    pos_m, vel_mps : (S, N, m) every agent's positions (m) and velocities (m/s).
    malicious : the malicious agent's index (or indices), left out.
    R_m : sensing radius, m; collision_distance_m : d_c of :func:`safety`, m.
    containment_error_m : (S,) per-sample containment error, m, and
        ``containment_tol_m`` its tolerance; without them the time to
        containment is NaN.

    Returns
    -------
    dict of floats: ``order_final``, ``order_mean`` (over the samples),
    ``safety_min``, ``union_final``,
    ``union_min``, ``lambda2_norm_final``, ``lambda2_norm_min``,
    ``t_containment_s``, ``t_order_s``.

    ``per_sample``: the :func:`series` of these samples when already computed.
    """
    t = np.asarray(t_s, dtype=float)
    if per_sample is None:
        per_sample = series(pos_m, vel_mps, malicious=malicious, R_m=R_m,
                            collision_distance_m=collision_distance_m)
    phi, uni, lam = per_sample["order"], per_sample["union"], per_sample["lambda2_norm"]
    t_cont = math.nan
    if containment_error_m is not None and containment_tol_m is not None:
        t_cont = time_to_containment(t, containment_error_m, containment_tol_m)
    t_ord = time_to_order(t, phi)

    def last(x):
        return float(x[-1]) if x.size else math.nan

    def low(x):
        return float(np.nanmin(x)) if x.size and np.isfinite(x).any() else math.nan

    return {
        "order_final": last(phi),
        "order_mean": float(np.nanmean(phi)) if np.isfinite(phi).any() else math.nan,
        "safety_min": low(per_sample["safety"]),
        "union_final": last(uni), "union_min": low(uni),
        "lambda2_norm_final": last(lam), "lambda2_norm_min": low(lam),
        "t_containment_s": t_cont, "t_order_s": t_ord,
    }

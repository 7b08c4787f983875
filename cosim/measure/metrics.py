"""Swarm metrics and the run's outcome.

Outcome rules (first that applies), thresholds from the scenario's [outcome]:

* ``diverged``: a non-finite state or command, a speed above
  ``divergence_speed_mps``, or a run that ended on an error;
* ``collision``: the minimum separation over the run fell below
  ``collision_distance_m``;
* ``altitude_lost``: an aircraft plant (point mass, JSBSim) and
  ``altitude_tol_m`` is set: some UAV was, at some output sample, more than
  that far above or below its initial altitude (the other rules are planar:
  without this one a diving aircraft could be "contained");
* ``escaped``: at the end the malicious agent has no neighbour, or a Layer-2
  agent is no longer its neighbour;
* ``fragmented``: at the end the normal agents' sensing graph (the malicious
  agent left out) has more than one connected component;
* ``runaway``: at the end the normal agents' group speed (:func:`group_speed_ratio`) is more
  than ``runaway_speed_ratio`` (1.5) times their mean initial speed, or less than its
  inverse: the swarm flocked away from the speed it started at (Theorem 1 fixes no common
  velocity, and the cage's transient can set it anywhere from 0.2x to 5x while the cage
  error stays small: docs/generality.md), which a fixed-wing envelope does not allow;
* ``contained``: at the end the containment error is below
  ``containment_tol_m`` and the velocity spread below ``velocity_spread_tol_mps``,
  and, in 3-D, the malicious agent is strictly inside the convex hull of Layer 2
  (:func:`malicious_in_hull`; in 3-D equal distances alone allow a flat Layer 2
  through the malicious agent, which does not hold it);
* ``not_converged``: anything else (the swarm may still be settling).

An interrupted run (Ctrl-C, SIGTERM) has no outcome of its own: cosim.run
reports ``interrupted`` and keeps these rules' verdict at the stop as
``outcome_estimate``.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "altitude_deviation",
    "classify",
    "containment_error",
    "desired_distance",
    "final_verdict",
    "finite_or_none",
    "group_speed_ratio",
    "max_increase",
    "malicious_in_hull",
    "normal_components",
    "per_malicious",
    "worst_malicious",
    "sample_checks",
    "velocity_spread",
]


def altitude_deviation(alt_m: np.ndarray) -> float:
    """Largest |altitude - initial altitude| over samples and UAVs, m.

    ``alt_m``: (S, N) altitudes, m, sample 0 the initial one. NaN if any is NaN
    (``max`` propagates it).
    """
    alt = np.asarray(alt_m, dtype=float)
    return float(np.abs(alt - alt[0]).max())


def velocity_spread(vel_mps: np.ndarray) -> float:
    """max_i |v_i - mean(v)|, m/s, for velocities (N, m)."""
    dv = vel_mps - vel_mps.mean(axis=0)
    return float(np.sqrt(np.max(np.sum(dv * dv, axis=1))))


def desired_distance(radius_m, malicious: int):
    """The desired distances of one malicious agent's Layer 2 from ``radius_m``: a float
    (delta_bar, every agent's) or a mapping {malicious id: float or (s,) array in its
    Layer 2's order} (a cage held at its start, controllers.cage.Cage.desired_distances)."""
    return radius_m[int(malicious)] if isinstance(radius_m, dict) else radius_m


def containment_error(pos_m: np.ndarray, malicious: int, layer2, radius_m) -> float:
    """max over Layer 2 of | |x_j - x_m| - d*_j |, m: d*_j = delta_bar (a float) for the
    regular cage, else ``radius_m`` (len(layer2),) in Layer 2's order or a mapping
    (:func:`desired_distance`)."""
    radius_m = desired_distance(radius_m, malicious)
    d = np.linalg.norm(pos_m[list(layer2)] - pos_m[malicious], axis=1)
    return float(np.max(np.abs(d - radius_m)))


def malicious_in_hull(pos_m: np.ndarray, malicious: int, layer2, rel_tol: float = 1e-9) -> bool:
    """Whether the malicious agent is strictly inside the convex hull of Layer 2.

    ``pos_m`` (N, m) positions, m (any m >= 2). A Layer 2 that does not span R^m
    (fewer than m + 1 agents, or all on one hyperplane: a flat cage in 3-D) has no
    interior, so the answer is False; so is a malicious agent on a face (within
    ``rel_tol`` times the hull's extent) or outside. Uses the facets of
    :class:`scipy.spatial.ConvexHull` (``equations``: outward normal n and offset b
    with n.x + b <= 0 inside).
    """
    from scipy.spatial import ConvexHull, QhullError

    pts = np.asarray(pos_m, dtype=float)[list(layer2)]
    x = np.asarray(pos_m, dtype=float)[malicious]
    m = pts.shape[1]
    if len(pts) < m + 1:
        return False
    centred = pts - pts.mean(axis=0)
    extent = float(np.max(np.abs(centred))) if centred.size else 0.0
    if extent == 0.0 or not np.all(np.isfinite(pts)) or not np.all(np.isfinite(x)):
        return False
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[-1] <= rel_tol * sv[0]:
        return False
    try:
        eq = ConvexHull(pts).equations
    except QhullError:
        return False
    return bool(np.max(eq[:, :m] @ x + eq[:, m]) < -rel_tol * extent)


def normal_components(adj: np.ndarray, malicious) -> list[list[int]]:
    """Connected components of the normal agents' graph, as UAV ids (sorted).

    ``adj``: (N, N) bool sensing graph; the malicious agent's (an id, or a sequence of
    ids: every malicious agent's) rows and columns are left out, the other agents keep
    their own ids.
    """
    from controllers.graph import components

    bad = {int(m) for m in np.atleast_1d(malicious)}
    ids = np.array([i for i in range(adj.shape[0]) if i not in bad])
    sub = np.asarray(adj, dtype=bool)[np.ix_(ids, ids)]
    return [[int(ids[k]) for k in comp] for comp in components(sub)]


@numba.njit(cache=True, nogil=True)
def sample_checks(dist_m, adj, initial_adj, broken, malicious, not_layer2, u_mps2, vel_mps):
    """The run loop's bookkeeping of one control sample, in one compiled pass.

    Parameters
    ----------
    dist_m, adj : (N, N) distances (m) and edges of this sample.
    initial_adj, broken : (N, N) bool, the edges at t = 0 and the running set of
        those broken so far (``broken |= initial_adj & ~adj``, in place).
    malicious : id of the malicious agent; not_layer2 : (N,) bool.
    u_mps2, vel_mps : (N, m) the command and the velocities.

    Returns
    -------
    (min_sep_m, intruded, finite, speed_max_mps): the smallest off-diagonal
    distance, m; whether the malicious agent senses an agent outside Layer 2;
    whether every command and velocity is finite; the largest speed, m/s.
    """
    n = dist_m.shape[0]
    sep = math.inf
    for i in range(n):
        for j in range(n):
            if j > i and dist_m[i, j] < sep:
                sep = dist_m[i, j]
            if initial_adj[i, j] and not adj[i, j]:
                broken[i, j] = True
    intruded = False
    for j in range(n):
        if adj[malicious, j] and not_layer2[j]:
            intruded = True
    total = 0.0
    v2max = 0.0
    for i in range(n):
        v2 = 0.0
        for c in range(vel_mps.shape[1]):
            total += u_mps2[i, c] + vel_mps[i, c]
            v2 += vel_mps[i, c] * vel_mps[i, c]
        v2max = max(v2max, v2)
    return sep, intruded, math.isfinite(total), math.sqrt(v2max)


def classify(*, diverged: bool, min_sep_m: float, malicious_nbrs_final, layer2,
             containment_m: float, spread_mps: float, thresholds: dict,
             altitude_dev_m: float | None = None,
             components: list[list[int]] | None = None,
             enclosed: bool | None = None, speed_ratio: float | None = None) -> str:
    """The run's outcome by the rules in the module docstring.

    ``altitude_dev_m``: the run's largest |altitude - initial altitude| over all
    UAVs, m, or None for a plant without altitude. ``components``: the normal
    agents' connected components at the end (:func:`normal_components`), or None
    not to check fragmentation. ``enclosed``: whether the malicious agent is strictly
    inside the convex hull of Layer 2 at the end (:func:`malicious_in_hull`; the run
    computes it in 3-D), or None not to check it (2-D: the paper's distance rule only).
    ``speed_ratio``: :func:`group_speed_ratio` of the run, or None not to check runaway.
    """
    if diverged:
        return "diverged"
    if min_sep_m < thresholds["collision_distance_m"]:
        return "collision"
    alt_tol = thresholds.get("altitude_tol_m")
    if alt_tol is not None and altitude_dev_m is not None and not altitude_dev_m <= alt_tol:
        return "altitude_lost"
    nbrs = set(int(j) for j in malicious_nbrs_final)
    if not nbrs or not set(layer2) <= nbrs:
        return "escaped"
    if components is not None and len(components) > 1:
        return "fragmented"
    limit = thresholds.get("runaway_speed_ratio")
    if limit is not None and speed_ratio is not None and \
            not 1.0 / limit <= speed_ratio <= limit:
        return "runaway"
    if (containment_m < thresholds["containment_tol_m"]
            and spread_mps < thresholds["velocity_spread_tol_mps"] and enclosed is not False):
        return "contained"
    return "not_converged"


def group_speed_ratio(vel0_mps: np.ndarray, vel_mps: np.ndarray, normal) -> float:
    """The normal agents' group speed at the end over their mean initial speed.

    ``vel0_mps``, ``vel_mps``: (N, m) initial and final velocities, m/s; ``normal``: ids
    of the normal agents. The group speed is |mean velocity|, the initial one the mean of
    |v_i(0)| (the speeds the scenario draws); NaN for a swarm that started at rest.
    """
    ids = list(normal)
    v0 = float(np.mean(np.linalg.norm(vel0_mps[ids], axis=1)))
    v1 = float(np.linalg.norm(np.mean(vel_mps[ids], axis=0)))
    return v1 / v0 if v0 > 0.0 else math.nan


def per_malicious(pos_m: np.ndarray, adj: np.ndarray, groups, radius_m,
                  containment_tol_m: float) -> list[dict]:
    """Each malicious agent's cage at the end, one dict per ``(i_f, layer2)`` of ``groups``.

    ``pos_m``: (N, m) final positions, m; ``adj``: (N, N) bool final sensing graph. Keys:
    ``id``, ``layer2``, ``containment_error_m`` (:func:`containment_error`), ``in_hull``
    (3-D: :func:`malicious_in_hull`; None in 2-D), ``malicious_neighbours``, ``escaped``
    (no neighbour left, or one of its Layer 2 lost) and ``contained``: not escaped, the
    containment error below ``containment_tol_m`` and, in 3-D, inside the hull.
    """
    out = []
    for i_f, layer2 in groups:
        l2 = [int(j) for j in layer2]
        cont = containment_error(pos_m, i_f, l2, radius_m)
        nbrs = [int(j) for j in np.flatnonzero(adj[i_f])]
        enclosed = malicious_in_hull(pos_m, i_f, l2) if pos_m.shape[1] == 3 else None
        escaped = not nbrs or not set(l2) <= set(nbrs)
        out.append({"id": int(i_f), "layer2": l2, "containment_error_m": cont,
                    "in_hull": enclosed, "malicious_neighbours": nbrs, "escaped": escaped,
                    "contained": bool(not escaped and cont < containment_tol_m
                                      and enclosed is not False)})
    return out


def final_verdict(each: list[dict], pos_m: np.ndarray, vel_mps: np.ndarray, adj: np.ndarray,
                  malicious_ids, vel0_mps: np.ndarray, *, diverged: bool, min_sep_m: float,
                  altitude_dev_m: float | None, thresholds: dict) -> dict:
    """The outcome of a run's last sample and the figures it is ruled on.

    ``each``: :func:`per_malicious` at that sample; ``pos_m``, ``vel_mps`` (N, m) the last
    sample, ``adj`` (N, N) its sensing graph, ``vel0_mps`` (N, m) the initial velocities.
    Returns ``worst`` (:func:`worst_malicious`), ``velocity_spread``, ``components``,
    ``enclosed`` (3-D: every malicious agent inside its hull; None in 2-D),
    ``group_speed_ratio`` and ``outcome`` (:func:`classify`).
    """
    ids = [int(i) for i in malicious_ids]
    worst = worst_malicious(each)
    spread = velocity_spread(vel_mps)
    comps = normal_components(adj, ids[0] if len(ids) == 1 else ids)
    enclosed = None if pos_m.shape[1] != 3 else all(e["in_hull"] for e in each)
    normal = [i for i in range(len(pos_m)) if i not in set(ids)]
    ratio = group_speed_ratio(vel0_mps, vel_mps, normal)
    outcome = classify(diverged=diverged, min_sep_m=min_sep_m,
                       malicious_nbrs_final=np.array(worst["malicious_neighbours"],
                                                     dtype=np.intp),
                       layer2=worst["layer2"], containment_m=worst["containment_error_m"],
                       spread_mps=spread, thresholds=thresholds,
                       altitude_dev_m=altitude_dev_m, components=comps, enclosed=enclosed,
                       speed_ratio=ratio)
    return {"worst": worst, "velocity_spread": spread, "components": comps,
            "enclosed": enclosed, "group_speed_ratio": ratio, "outcome": outcome}


def worst_malicious(entries: list[dict]) -> dict:
    """The entry of :func:`per_malicious` that decides the outcome: the first that escaped,
    else the largest containment error (with one malicious agent, its own)."""
    escaped = [e for e in entries if e["escaped"]]
    if escaped:
        return escaped[0]
    return max(entries, key=lambda e: e["containment_error_m"])


def max_increase(H) -> float:
    """The largest rise of a series over its running minimum (the Lyapunov function H over
    the samples: Theorem 1 says it never rises); its non-finite values left out, NaN when
    none is finite."""
    h = np.asarray([x for x in H if math.isfinite(x)])
    if h.size == 0:
        return float("nan")
    return float(np.max(h - np.minimum.accumulate(h)))


def finite_or_none(x):
    """``x`` as a float for summary.json, None when it is None or not finite."""
    return None if x is None or not math.isfinite(x) else float(x)

"""A W-MSR baseline: the conventional law (a2) with its velocity consensus trimmed.

An adaptation, not a law of the paper. The weighted mean-subsequence-reduced (W-MSR)
rule of LeBlanc, Zhang, Koutsoukos and Sundaram (IEEE JSAC 31(4) 2013, "Resilient
asymptotic consensus in robust networks") and its second-order form of Dibaji and Ishii
(Automatica 2017, "Resilient consensus of second-order agent networks: asynchronous
update rules with delays") let each normal agent, knowing no identities, discard the
values of its neighbours that lie furthest from its own before it averages. Here it is
applied to the velocity consensus of the flocking law (a2), per component c of the
velocity (local ENU):

.. math::
    u_{i,c} = -\\sum_{j\\in\\mathcal N(i)\\setminus\\mathcal T_{i,c}} (v_{i,c} - v_{j,c})
              - \\sum_{j\\in\\mathcal N(i)} \\big[\\nabla_{x_i} V_{ij}(|x_{ij}|)\\big]_c

:math:`\\mathcal N(i)` is the sensing set (every sensed agent, the malicious one
included: the rule is not told who it is), :math:`V_{ij}` the bounded potential (E1) of
the normal law, kept over every neighbour and untrimmed so that the agents do not
collide, and :math:`\\mathcal T_{i,c}` the trimmed set of the W-MSR rule:

* of the neighbours with :math:`v_{j,c} > v_{i,c}`, the F with the largest
  :math:`v_{j,c}` (all of them when there are at most F);
* of the neighbours with :math:`v_{j,c} < v_{i,c}`, the F with the smallest
  :math:`v_{j,c}` (all of them when there are at most F);
* a neighbour with :math:`v_{j,c} = v_{i,c}` is never trimmed (its term is zero).

Ties among the values trimmed do not matter: equal values have equal terms. With F = 0
the law is (a2) (``tests/test_wmsr.py``).

Departures from the cited rules, all of them the project's choice:

* unit weights and a sum over the kept neighbours, as in (a2), instead of the convex
  weights of W-MSR (the consensus gain then grows with the number of neighbours kept);
* the consensus is on velocities (flocking: a common velocity), not on positions
  (rendezvous) as in Dibaji and Ishii; the positions enter only through the separation
  potential, which is not trimmed;
* continuous time, sampled with a zero-order hold at the control rate, no delays.

Parameters: F (``[wmsr].F``, an integer >= 0, default 1), the number of agents the rule
tolerates among each agent's neighbours on each side (F-local model); the potential's R
and E are the scenario's. The network conditions under which W-MSR is proved to reach
consensus ((2F+1)-robustness) are not checked: the 13-UAV swarm is far from them (at
t = 0 each Layer-3 UAV of paper_13uav has 3 neighbours, a Layer-2 UAV 6), which is part
of what the comparison (docs/results.md) shows.
"""
from __future__ import annotations

import numpy as np

from .conventional import potential_force
from .graph import Geometry
from .law import LawSample, LawSetup

__all__ = ["kept_mask", "trimmed_consensus", "wmsr_accel", "wmsr_law"]


def _first_f(key: np.ndarray, side: np.ndarray, F: int) -> np.ndarray:
    """(N, N, m) bool: per (i, c), the F entries j of ``side`` with the largest ``key``."""
    if F == 0:
        return np.zeros_like(side)
    k = np.where(side, key, -np.inf)
    order = np.argsort(-k, axis=1, kind="stable")          # largest first along j
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(k.shape[1])[None, :, None], axis=1)
    return side & (rank < F)


def kept_mask(geo: Geometry, adj: np.ndarray, F: int) -> np.ndarray:
    """The neighbours each agent keeps per component after W-MSR trimming.

    Parameters
    ----------
    geo : the pairwise geometry (``geo.v_ij`` (N, N, m), v_i - v_j, m/s).
    adj : (N, N) bool, the neighbour sets :math:`\\mathcal N(i)` (normally ``geo.adj``).
    F : the number of values trimmed on each side (>= 0).

    Returns
    -------
    (N, N, m) bool: ``adj[i, j]`` and j not in :math:`\\mathcal T_{i,c}` (module docstring).
    """
    if F < 0:
        raise ValueError(f"F must be >= 0, got {F}")
    rel = -geo.v_ij                                         # v_j - v_i, (N, N, m)
    nbr = np.broadcast_to(adj[:, :, None], rel.shape)
    above = nbr & (rel > 0.0)
    below = nbr & (rel < 0.0)
    trimmed = _first_f(rel, above, F) | _first_f(-rel, below, F)
    return nbr & ~trimmed


def trimmed_consensus(geo: Geometry, adj: np.ndarray, F: int) -> np.ndarray:
    """:math:`\\sum_{j\\in\\mathcal N(i)\\setminus\\mathcal T_{i,c}} (v_{j,c} - v_{i,c})`,
    (N, m) m/s, the velocity consensus after trimming.

    Computed by sorting, not from :func:`kept_mask` (the same sum, ``tests/test_wmsr.py``):
    per (i, c) the values :math:`v_{j,c} - v_{i,c}` over all N columns (0 for a
    non-neighbour) in increasing order; the negative ones except the first F, and the
    positive ones except the last F, are summed. Zeros (non-neighbours, values equal to
    v_i) add nothing.
    """
    if F < 0:
        raise ValueError(f"F must be >= 0, got {F}")
    n = adj.shape[0]
    rel = np.sort(np.where(adj[:, :, None], -geo.v_ij, 0.0), axis=1)   # v_j - v_i, increasing
    kept_below = np.minimum(rel[:, F:], 0.0).sum(axis=1)       # all but the F smallest
    kept_above = np.maximum(rel[:, :max(n - F, 0)], 0.0).sum(axis=1)   # all but the F largest
    return kept_below + kept_above


def wmsr_accel(geo: Geometry, adj: np.ndarray, R_m: float, E: float, F: int) -> np.ndarray:
    """The W-MSR flocking law (module docstring) for every agent, (N, m) m/s^2.

    ``adj`` (N, N) bool are the neighbour sets; R_m (m) and E the constants of (E1).
    """
    return trimmed_consensus(geo, adj, F) - potential_force(geo, adj, R_m, E)


def wmsr_law(setup: LawSetup):
    """The law of :mod:`controllers.law` that runs W-MSR on every normal agent
    (F = ``setup.cfg.wmsr_F``)."""
    R_m, E, F = setup.cfg.R_m, setup.cfg.E, int(setup.cfg.wmsr_F)
    if F < 0:
        raise ValueError(f"[wmsr].F must be >= 0, got {F}")

    def law(s: LawSample, u: np.ndarray) -> None:
        if s.normal.any():
            u[s.normal] = wmsr_accel(s.geo, s.geo.adj, R_m, E, F)[s.normal]

    return law

"""Layer assignment and the initial-state Assumptions 2-4 of the paper.

Layer 1 is the malicious agent i_f, Layer 2 its neighbours at t = 0, Layer 3
everyone else. With several malicious agents each has its own Layer 2 (its
neighbours at t = 0) and Layer 3 is every other normal agent; the method covers
that only when the groups are apart: no normal agent senses two malicious agents
and no malicious agent senses another at t = 0 (:func:`layer_conflicts`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .graph import components

__all__ = ["AssumptionViolation", "Layers", "assign_layers", "check_assumptions",
           "layer_conflicts", "neighbour_assumptions", "online_group_refusals"]


class AssumptionViolation(ValueError):
    """An initial state that violates one of Assumptions 2-4 (the message names it)."""


@dataclass(frozen=True)
class Layers:
    """Ids per layer, each sorted.

    ``malicious`` is the first malicious agent; ``groups`` is ``((i_f, layer2), ...)``,
    one per malicious agent in the order given (empty: the one group ``(malicious,
    layer2)``). With several, ``layer2`` is the union of the groups' Layer 2.
    """

    malicious: int
    layer2: tuple[int, ...]
    layer3: tuple[int, ...]
    groups: tuple = ()

    def all_groups(self) -> tuple[tuple[int, tuple[int, ...]], ...]:
        """((i_f, its Layer 2), ...), one per malicious agent, the first first."""
        return self.groups or ((self.malicious, self.layer2),)

    def malicious_ids(self) -> tuple[int, ...]:
        return tuple(i for i, _ in self.all_groups())

    def roles(self, n: int) -> np.ndarray:
        """(N,) int role codes: 1 malicious, 2 Layer 2, 3 Layer 3."""
        r = np.full(n, 3, dtype=int)
        r[list(self.layer2)] = 2
        r[list(self.malicious_ids())] = 1
        return r


def _adjacency(pos_m: np.ndarray, R_m: float) -> np.ndarray:
    d = np.linalg.norm(pos_m[:, None, :] - pos_m[None, :, :], axis=-1)
    return (d < R_m) & (d > 0.0)


def _ids(malicious) -> list[int]:
    return [int(malicious)] if np.isscalar(malicious) else [int(i) for i in malicious]


def layer_conflicts(pos_m: np.ndarray, malicious: int | Sequence[int], R_m: float) -> list[str]:
    """What the layer construction does not cover at t = 0, each a sentence naming the agents.

    ``malicious``: one id or a sequence of ids; positions (N, m), m. Refused: a malicious
    agent within R of another, a normal agent within R of two malicious agents.
    """
    ids = _ids(malicious)
    adj = _adjacency(pos_m, R_m)
    out = []
    pairs = [(a, b) for ia, a in enumerate(ids) for b in ids[ia + 1:] if adj[a, b]]
    if pairs:
        out.append(f"malicious agents sense each other at t = 0: {pairs} (each malicious "
                   "agent needs a Layer 2 of normal agents only)")
    shared = {}
    for j in range(len(pos_m)):
        if j not in ids:
            near = [i for i in ids if adj[i, j]]
            if len(near) > 1:
                shared[j] = near
    if shared:
        text = ", ".join(f"agent {j} senses {near}" for j, near in shared.items())
        out.append(f"normal agents in two malicious agents' sensing ranges at t = 0: {text} "
                   "(the layers need each Layer-2 agent to sense one malicious agent)")
    return out


def assign_layers(pos_m: np.ndarray, malicious: int | Sequence[int], R_m: float) -> Layers:
    """Layers from the initial positions (N, m) and the sensing radius R.

    ``malicious``: one id, or a sequence of ids (each its own Layer 2). Raises
    AssumptionViolation with :func:`layer_conflicts`' sentences when the groups overlap.
    """
    adj = _adjacency(pos_m, R_m)
    if np.isscalar(malicious) or len(malicious) == 1:
        i_f = _ids(malicious)[0]
        l2 = tuple(int(j) for j in np.flatnonzero(adj[i_f]))
        l3 = tuple(i for i in range(len(pos_m)) if i != i_f and i not in l2)
        return Layers(i_f, l2, l3)
    conflicts = layer_conflicts(pos_m, malicious, R_m)
    if conflicts:
        raise AssumptionViolation("; ".join(conflicts))
    ids = _ids(malicious)
    groups = tuple((i, tuple(int(j) for j in np.flatnonzero(adj[i]))) for i in ids)
    l2_all = sorted(j for _, l2 in groups for j in l2)
    l3 = tuple(i for i in range(len(pos_m)) if i not in ids and i not in set(l2_all))
    return Layers(ids[0], tuple(l2_all), l3, groups)


def check_assumptions(pos_m: np.ndarray, malicious: int | Sequence[int],
                      R_m: float) -> list[str]:
    """Violations of Assumptions 2-4 at t = 0, each a sentence naming the agents.

    * Assumption 2: the graph G' without the malicious agent(s) is connected.
    * Assumption 3: each malicious agent has at least two neighbours.
    * Assumption 4: any two neighbours of a malicious agent are neighbours.

    ``malicious``: one id or a sequence of ids (Assumptions 3-4 checked for each).
    """
    ids = _ids(malicious)
    adj = _adjacency(pos_m, R_m)
    out = []
    normal = [i for i in range(len(pos_m)) if i not in ids]
    comps = components(adj[np.ix_(normal, normal)])
    if len(comps) > 1:
        groups = "; ".join(str([normal[i] for i in c]) for c in comps)
        who = f"agent {ids[0]}" if len(ids) == 1 else f"agents {ids}"
        out.append(f"Assumption 2 violated: the graph without {who} "
                   f"is not connected (components {groups})")
    for i_f in ids:
        out += _assumptions_3_4(adj, i_f)
    return out


def neighbour_assumptions(adj: np.ndarray, malicious: int) -> list[str]:
    """Violations of Assumptions 3-4 for agent ``malicious`` on the sensing graph ``adj``
    (N, N) bool, each a sentence naming the agents."""
    return _assumptions_3_4(adj, malicious)


def _assumptions_3_4(adj: np.ndarray, malicious: int) -> list[str]:
    out = []
    nbrs = [int(j) for j in np.flatnonzero(adj[malicious])]
    if len(nbrs) < 2:
        out.append(f"Assumption 3 violated: malicious agent {malicious} has "
                   f"{len(nbrs)} neighbour(s) {nbrs}, needs at least 2")
    missing = [(a, b) for ia, a in enumerate(nbrs) for b in nbrs[ia + 1:] if not adj[a, b]]
    if missing:
        out.append(f"Assumption 4 violated: neighbours of agent {malicious} that are not "
                   f"neighbours of each other: {missing}")
    return out


def online_group_refusals(adj: np.ndarray, i_f: int, groups) -> list[str]:
    """Why a group cannot be built around agent ``i_f`` during the run, each a sentence.

    ``adj``: (N, N) bool, the sensing graph at this sample; ``groups``: ``((i_g, layer2),
    ...)`` the groups already built. The same cases :func:`layer_conflicts` and
    Assumptions 3-4 refuse at t = 0, on the current graph: ``i_f`` in another group's
    Layer 2 or sensing another malicious agent, a neighbour of ``i_f`` in another group
    or sensing its malicious agent, fewer than two neighbours (Assumption 3: the cage needs
    two). Empty: Layer 2 = ``i_f``'s neighbours can be built. Assumption 4 (its neighbours
    pairwise neighbours) is not required here: Remark 4 relaxes it, and (b3) sums only over
    the pairs that sense each other (:func:`check_assumptions` reports it).
    """
    out = []
    nbrs = [int(j) for j in np.flatnonzero(adj[i_f])]
    for i_g, l2 in groups:
        if i_f in l2 or adj[i_f, i_g]:
            out.append(f"agent {i_f} is in agent {i_g}'s Layer 2 or senses it (each "
                       "malicious agent needs a Layer 2 of normal agents only)")
        shared = [j for j in nbrs if j in l2 or adj[j, i_g]]
        if shared:
            out.append(f"neighbours {shared} of agent {i_f} are in agent {i_g}'s group (the "
                       "layers need each Layer-2 agent to sense one malicious agent)")
    return out + [v for v in _assumptions_3_4(adj, i_f) if v.startswith("Assumption 3")]

"""Layer assignment and the initial-state Assumptions 2-4 of the paper.

Layer 1 is the malicious agent i_f, Layer 2 its neighbours at t = 0, Layer 3
everyone else.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import components

__all__ = ["AssumptionViolation", "Layers", "assign_layers", "check_assumptions"]


class AssumptionViolation(ValueError):
    """An initial state that violates one of Assumptions 2-4 (the message names it)."""


@dataclass(frozen=True)
class Layers:
    """Ids per layer, each sorted."""

    malicious: int
    layer2: tuple[int, ...]
    layer3: tuple[int, ...]

    def roles(self, n: int) -> np.ndarray:
        """(N,) int role codes: 1 malicious, 2 Layer 2, 3 Layer 3."""
        r = np.full(n, 3, dtype=int)
        r[list(self.layer2)] = 2
        r[self.malicious] = 1
        return r


def _adjacency(pos_m: np.ndarray, R_m: float) -> np.ndarray:
    d = np.linalg.norm(pos_m[:, None, :] - pos_m[None, :, :], axis=-1)
    return (d < R_m) & (d > 0.0)


def assign_layers(pos_m: np.ndarray, malicious: int, R_m: float) -> Layers:
    """Layers from the initial positions (N, m) and the sensing radius R."""
    adj = _adjacency(pos_m, R_m)
    l2 = tuple(int(j) for j in np.flatnonzero(adj[malicious]))
    l3 = tuple(i for i in range(len(pos_m)) if i != malicious and i not in l2)
    return Layers(int(malicious), l2, l3)


def check_assumptions(pos_m: np.ndarray, malicious: int, R_m: float) -> list[str]:
    """Violations of Assumptions 2-4 at t = 0, each a sentence naming the agents.

    * Assumption 2: the graph G' without the malicious agent is connected.
    * Assumption 3: the malicious agent has at least two neighbours.
    * Assumption 4: any two neighbours of the malicious agent are neighbours.
    """
    adj = _adjacency(pos_m, R_m)
    out = []
    normal = [i for i in range(len(pos_m)) if i != malicious]
    comps = components(adj[np.ix_(normal, normal)])
    if len(comps) > 1:
        groups = "; ".join(str([normal[i] for i in c]) for c in comps)
        out.append(f"Assumption 2 violated: the graph without agent {malicious} "
                   f"is not connected (components {groups})")
    nbrs = [int(j) for j in np.flatnonzero(adj[malicious])]
    if len(nbrs) < 2:
        out.append(f"Assumption 3 violated: malicious agent {malicious} has "
                   f"{len(nbrs)} neighbour(s) {nbrs}, needs at least 2")
    missing = [(a, b) for ia, a in enumerate(nbrs) for b in nbrs[ia + 1:] if not adj[a, b]]
    if missing:
        out.append(f"Assumption 4 violated: neighbours of agent {malicious} that are not "
                   f"neighbours of each other: {missing}")
    return out

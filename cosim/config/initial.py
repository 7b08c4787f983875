"""The initial state of a scenario: positions from the file, seeded speeds and headings."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.layers import check_assumptions, layer_conflicts
from controllers.malicious import balance_point

from cosim.errors import ScenarioError
from cosim.config.scenario import Scenario

__all__ = ["InitialState", "initial_state"]


@dataclass
class InitialState:
    """pos_m, vel_mps: (N, dim) ENU; speed_mps, heading_rad: (N,); violations: list of str."""

    pos_m: np.ndarray
    vel_mps: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    violations: list[str]


def initial_state(sc: Scenario, seed: int, allow_violations: bool = False) -> InitialState:
    """Build the initial state and check Assumptions 2-4.

    Speeds and headings are drawn uniformly from the scenario's ranges with
    ``numpy.random.default_rng(seed)`` (speeds first, then headings), flight-path
    angle 0, so the same seed gives the same state.

    Raises
    ------
    ScenarioError naming the assumption and agents, unless ``allow_violations``.
    """
    ini, sw = sc["initial"], sc["swarm"]
    pos = sc.positions_m()
    agents = sc.malicious_agents()
    ids = [a.id for a in agents]
    R = sc.R_m
    if ini["malicious_position"] == "balance":
        for a in agents:
            d = np.linalg.norm(pos - pos[a.id], axis=1)
            nbrs = [j for j in range(sc.n) if j != a.id and d[j] < R]
            if len(nbrs) >= 2:
                pos[a.id] = balance_point(pos, a.id, nbrs, R, sw["potential_E"], a.gains)
    rng = np.random.default_rng(seed)
    lo, hi = ini["speed_range_mps"]
    speed = rng.uniform(lo, hi, sc.n)
    lo, hi = ini["heading_range_rad"]
    heading = rng.uniform(lo, hi, sc.n)
    vel = np.zeros_like(pos)
    vel[:, 0] = speed * np.cos(heading)
    vel[:, 1] = speed * np.sin(heading)
    if len(ids) > 1:
        conflicts = layer_conflicts(pos, ids, R)
        if conflicts:   # not an assumption to waive: the layers are undefined
            raise ScenarioError(f"{sc.path}: [swarm].malicious: " + "; ".join(conflicts))
    violations = check_assumptions(pos, ids[0] if len(ids) == 1 else ids, R)
    expected = sw["layer2"]
    if expected is not None:
        actual = set()
        for i_f in ids:
            d = np.linalg.norm(pos - pos[i_f], axis=1)
            actual |= {j for j in range(sc.n) if j not in ids and d[j] < R}
        actual = sorted(actual)
        if sorted(expected) != actual:
            who = f"agent {ids[0]}" if len(ids) == 1 else f"agents {ids}"
            violations.append(f"[swarm].layer2 lists {sorted(expected)} but the neighbours of "
                              f"{who} at t = 0 are {actual}")
    if violations and not allow_violations:
        raise ScenarioError(f"{sc.path}: " + "; ".join(violations)
                            + " (pass --allow-assumption-violations to run it anyway)")
    return InitialState(pos, vel, speed, heading, violations)

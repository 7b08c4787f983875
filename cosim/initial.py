"""The initial state of a scenario: positions from the file, seeded speeds and headings."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.layers import check_assumptions
from controllers.malicious import MaliciousGains, balance_point

from .errors import ScenarioError
from .scenario import Scenario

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
    ini, sw, mal = sc["initial"], sc["swarm"], sc["malicious"]
    pos = sc.positions_m()
    i_f = sw["malicious"]
    R = sc.R_m
    if ini["malicious_position"] == "balance":
        d = np.linalg.norm(pos - pos[i_f], axis=1)
        nbrs = [j for j in range(sc.n) if j != i_f and d[j] < R]
        if len(nbrs) >= 2:
            gains = MaliciousGains(mal["k_v"], mal["k_a"], mal["k_r"])
            pos[i_f] = balance_point(pos, i_f, nbrs, R, sw["potential_E"], gains)
    rng = np.random.default_rng(seed)
    lo, hi = ini["speed_range_mps"]
    speed = rng.uniform(lo, hi, sc.n)
    lo, hi = ini["heading_range_rad"]
    heading = rng.uniform(lo, hi, sc.n)
    vel = np.zeros_like(pos)
    vel[:, 0] = speed * np.cos(heading)
    vel[:, 1] = speed * np.sin(heading)
    violations = check_assumptions(pos, i_f, R)
    expected = sw["layer2"]
    if expected is not None:
        d = np.linalg.norm(pos - pos[i_f], axis=1)
        actual = sorted(j for j in range(sc.n) if j != i_f and d[j] < R)
        if sorted(expected) != actual:
            violations.append(f"[swarm].layer2 lists {sorted(expected)} but the neighbours of "
                              f"agent {i_f} at t = 0 are {actual}")
    if violations and not allow_violations:
        raise ScenarioError(f"{sc.path}: " + "; ".join(violations)
                            + " (pass --allow-assumption-violations to run it anyway)")
    return InitialState(pos, vel, speed, heading, violations)

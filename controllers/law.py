"""What a control law of the normal agents is: built once from the initial state, then
called at every sample.

A law is any callable ``law(sample, u_mps2)`` returned by its builder
``build(setup)`` (:class:`LawSetup` -> :class:`Law`); it lives in its own module and
is named in :data:`controllers.registry.LAWS`. :class:`controllers.swarm.SwarmController`
does the rest for every law: the sensing graph, the malicious agent's (a3), and,
when the law's spec asks for it, Layer 2's estimator of the malicious gains and H.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .cage import Cage
from .config import FlockingConfig
from .graph import Geometry
from .layers import Layers

__all__ = ["Law", "LawBuilder", "LawSample", "LawSetup"]


@dataclass(frozen=True)
class LawSetup:
    """What a law is built from, at t = 0.

    Attributes
    ----------
    cfg : the configuration (after the law's own ``configure``).
    pos0_m, vel0_mps : (N, m) initial positions (m) and velocities (m/s), ENU.
    layers : Layer 1 (the malicious agent), Layer 2 (its neighbours at t = 0), Layer 3.
    cage : the desired configuration of Layers 1-2 (:func:`controllers.cage.make_cage`).
    H_bar : the bound of (barH) when the law runs the estimator, else ``cfg.H_bar``.
    cages, H_bars : one per malicious agent (``layers.all_groups()`` order), the first
        being ``cage`` and ``H_bar``; empty: the one ``cage``.
    """

    cfg: FlockingConfig
    pos0_m: np.ndarray
    vel0_mps: np.ndarray
    layers: Layers
    cage: Cage
    H_bar: float | None
    cages: tuple = ()
    H_bars: tuple = ()


@dataclass(slots=True)
class LawSample:
    """One sample as a law sees it (no copies: read, do not write, the arrays).

    Attributes
    ----------
    geo : the pairwise geometry of the measured state (``geo.adj`` the sensing graph).
    vel_mps : (N, m) measured velocities, m/s, ENU.
    dt_s : the sample period the command is held for, s (for the law's own states).
    rows : (N,) bool, the agents to evaluate; None: every agent.
    normal : (N,) bool, the normal agents to evaluate (``rows`` without the malicious agent).
    feedforward : (m,) :math:`C_{i_f}\\hat k` of the estimator, m/s^2, when the law's spec
        has ``estimator`` and a Layer-2 agent is evaluated; else None. It is the first
        malicious agent's.
    feedforwards : with several malicious agents, one such (m,) array or None per agent
        (``LawSetup.cages`` order); None with one.
    """

    geo: Geometry
    vel_mps: np.ndarray
    dt_s: float
    rows: np.ndarray | None
    normal: np.ndarray
    feedforward: np.ndarray | None = None
    feedforwards: list | None = None


class Law(Protocol):
    def __call__(self, sample: LawSample, u_mps2: np.ndarray) -> None:
        """Write the accelerations (m/s^2) of the agents ``sample.normal`` into their rows
        of ``u_mps2`` (N, m), and advance the law's own states of those agents only
        (their rows must not depend on which other rows are evaluated: one controller
        process per UAV evaluates its own row)."""


class LawBuilder(Protocol):
    def __call__(self, setup: LawSetup) -> Law: ...


@dataclass
class StepInfo:
    """What one evaluation computed, for metrics and telemetry (no copies made).

    ``H``, ``k_hat`` and ``malicious_nbrs`` are the first malicious agent's;
    ``H_each`` and ``k_hat_each`` map every malicious id whose estimator was advanced
    to its H and k_hat.
    """

    geo: Geometry
    u_mps2: np.ndarray
    H: float = float("nan")
    k_hat: np.ndarray | None = None
    malicious_nbrs: np.ndarray | None = None
    H_each: dict = field(default_factory=dict)
    k_hat_each: dict = field(default_factory=dict)

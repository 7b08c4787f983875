"""The whole swarm's control: each agent's law by its role, in one evaluation.

Roles ("paper" controller): the malicious agent runs (a3)-(aa3); Layer 2 runs
(b3) with the estimator (estimate); Layer 3 runs (u3). With the
"conventional" controller every normal agent runs (a2) instead.

The controller is sampled: :meth:`SwarmController.step` takes the measured
state at one sample, returns the accelerations to hold until the next, and
advances its internal states (adaptive gains, filters, estimate) by forward
Euler over the sample period. It never touches files, sockets or clocks.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .adaptive import layer3_accel
from .cage import Cage, cage_bound_H_bar, layer2_accel, lyapunov_H, make_cage
from .conventional import conventional_accel
from .estimator import EstimatorConfig, ParameterEstimator
from .graph import Geometry, geometry
from .layers import Layers, assign_layers
from .malicious import MaliciousGains, malicious_accel, regressor

__all__ = ["FlockingConfig", "SwarmController", "StepInfo", "CONTROLLERS", "preset"]

CONTROLLERS = ("paper", "paper-literal", "conventional")


@dataclass(frozen=True)
class FlockingConfig:
    """Every constant of the swarm's control laws (SI units).

    ``law`` is "paper" or "conventional". The three ``*_literal``-style
    switches select the paper's printed equations where they differ from its
    proof (see README, "Notes on the paper").
    """

    R_m: float
    E: float
    malicious: int
    gains: MaliciousGains
    law: str = "paper"
    R_add_m: float | None = None        # edge-creation radius; None: R (literal)
    # Layer 2, (b3)
    kappa_v: float = 6.0
    kappa_x: float = 2.0
    cage_radius_m: float = 12.0
    H_bar: float | None = None          # None: computed from (barH) at t = 0
    imath: float = 1.0
    layer2_include_malicious: bool = True   # False: (b3) as printed (V_l)
    estimator: EstimatorConfig = field(default=None)  # type: ignore[assignment]
    k_bound: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # Layer 3, (u3)
    gamma_kp: float = 1.0
    alpha0: float = 0.0
    switch: str = "sat"
    switch_width_mps: float = 0.05
    alpha_max_mps2: float | None = None  # projection of the gains alpha; None: unbounded (literal)
    guard_rho_m: float | None = None    # None: no guard (literal)
    guard_weight: float = 1.0


def preset(cfg: FlockingConfig, controller: str) -> FlockingConfig:
    """The configuration for a ``--controller`` choice.

    * ``paper``: the scenario's settings (proof-consistent by default).
    * ``paper-literal``: the equations exactly as printed: (estimate) with its
      printed sign, (b3) summing over V_l only, sgn in (u3) with unbounded gains,
      no guard.
    * ``conventional``: every normal agent on (a2).
    """
    if controller == "paper":
        return replace(cfg, law="paper")
    if controller == "paper-literal":
        return replace(cfg, law="paper", layer2_include_malicious=False, switch="sign",
                       guard_rho_m=None, R_add_m=None, alpha_max_mps2=None,
                       estimator=replace(cfg.estimator, sign="printed"))
    if controller == "conventional":
        return replace(cfg, law="conventional")
    raise ValueError(f"unknown controller {controller!r}; choose one of {', '.join(CONTROLLERS)}")


@dataclass
class StepInfo:
    """What one evaluation computed, for metrics and telemetry (no copies made)."""

    geo: Geometry
    u_mps2: np.ndarray
    H: float = float("nan")
    k_hat: np.ndarray | None = None
    malicious_nbrs: np.ndarray | None = None


class SwarmController:
    """All N agents' controllers (vectorised), built from the initial state.

    Parameters
    ----------
    cfg : FlockingConfig.
    pos0_m, vel0_mps : (N, m) initial state; it fixes the layers (Layer 2 =
        neighbours of the malicious agent at t = 0), the cage and H_bar.
    """

    def __init__(self, cfg: FlockingConfig, pos0_m: np.ndarray, vel0_mps: np.ndarray):
        self.cfg = cfg
        n, m = pos0_m.shape
        self.n, self.m = n, m
        self.k_true = cfg.gains.vector()
        self.layers: Layers = assign_layers(pos0_m, cfg.malicious, cfg.R_m)
        self.roles = self.layers.roles(n)
        self.cage: Cage = make_cage(pos0_m, cfg.malicious, self.layers.layer2,
                                    cfg.cage_radius_m)
        self._l2 = np.zeros(n, dtype=bool)
        self._l2[list(self.layers.layer2)] = True
        self._l3 = np.array(self.layers.layer3, dtype=np.intp)
        self._members = np.array(self.cage.members, dtype=np.intp)
        self._not_l2 = ~self._l2
        # columns Layer 3 may use: all but the malicious agent when the guard is on
        self._l3_cols = np.ones(n, dtype=bool)
        self._guard = None
        if cfg.guard_rho_m is not None:
            self._l3_cols[cfg.malicious] = False
            self._guard = (cfg.malicious, cfg.guard_rho_m, cfg.guard_weight)
        self.alpha = np.full((n, n), float(cfg.alpha0))
        self.estimator = None
        self.H_bar = cfg.H_bar
        if cfg.law == "paper":
            self.estimator = ParameterEstimator(cfg.estimator, vel0_mps[cfg.malicious])
            if self.H_bar is None:
                geo0 = geometry(pos0_m, vel0_mps, cfg.R_m)
                lam = float(np.max(np.linalg.eigvalsh(np.linalg.inv(cfg.estimator.gamma))))
                self.H_bar = cage_bound_H_bar(pos0_m, vel0_mps, self.cage, geo0.adj, cfg.R_m,
                                              cfg.kappa_x, lam, cfg.k_bound,
                                              cfg.estimator.k_hat0)
        self._adj = None

    # ------------------------------------------------------------------ laws
    def _malicious(self, geo: Geometry):
        """u of the malicious agent from its true neighbour set, and that regressor."""
        i_f = self.cfg.malicious
        C_true = regressor(geo, i_f, geo.adj[i_f], self.cfg.R_m, self.cfg.E)
        return malicious_accel(C_true, self.k_true), C_true

    def step(self, pos_m: np.ndarray, vel_mps: np.ndarray, dt_s: float,
             want_H: bool = True, rows=None) -> StepInfo:
        """Accelerations (N, m) for the sample at this state; advances internal states.

        Parameters
        ----------
        pos_m, vel_mps : (N, m) measured positions (m) and velocities (m/s), ENU.
        dt_s : the sample period the command will be held for, s.
        want_H : evaluate the energy function (H) at this sample (costs time;
            the run loop asks for it at the telemetry rate).
        rows : optional agent ids to evaluate (default: every agent). The
            other rows of ``u_mps2`` are zero, and only the internal states
            those agents own are advanced: the Layer-3 gains alpha of their
            rows, and the parameter estimator when one of them is in Layer 2
            (every Layer-2 agent runs the same estimator). For the agents it
            evaluates the result equals the whole-swarm evaluation to the last
            bit (tests/test_controller_rows.py), which is what lets one controller
            process per UAV (cosim.net) reproduce the in-process run. H and
            k_hat are reported only when the estimator was advanced.
        """
        cfg = self.cfg
        geo = geometry(pos_m, vel_mps, cfg.R_m, self._adj, cfg.R_add_m, cfg.E)
        self._adj = geo.adj
        i_f = cfg.malicious
        u = np.zeros((self.n, self.m))
        info = StepInfo(geo=geo, u_mps2=u, malicious_nbrs=geo.adj[i_f])
        if rows is None:
            sel = None
        else:
            sel = np.zeros(self.n, dtype=bool)
            sel[np.asarray(rows, dtype=np.intp)] = True
        if cfg.law == "conventional":
            normal = np.ones(self.n, dtype=bool) if sel is None else sel.copy()
            normal[i_f] = False
            if normal.any():
                u[normal] = conventional_accel(geo, geo.adj, cfg.R_m, cfg.E)[normal]
            if sel is None or sel[i_f]:
                u[i_f] = self._malicious(geo)[0]
            return info
        if sel is None:
            l2_pos = None                       # every member of the cage
            l2_ids = self._members
            l3_ids = self._l3
        else:
            l2_pos = np.flatnonzero(sel[self._members])
            l2_ids = self._members[l2_pos]
            l3_ids = self._l3[sel[self._l3]]
        run_estimator = sel is None or len(l2_ids) > 0
        if sel is None or sel[i_f] or run_estimator:
            u_f, C_true = self._malicious(geo)
            if sel is None or sel[i_f]:
                u[i_f] = u_f
        est = self.estimator
        if run_estimator:
            # Layer 2: the regressor over the neighbours of i_f that Layer 2 knows
            # (the true one exactly when N(i_f) is Layer 2 only).
            nbr_f = geo.adj[i_f]
            known = nbr_f & self._l2
            if (nbr_f & self._not_l2).any():
                C_hat = regressor(geo, i_f, known, cfg.R_m, cfg.E)
            else:
                C_hat = C_true
            ff = C_hat @ est.k_hat
            if len(l2_ids):
                u[l2_ids] = layer2_accel(geo, self.cage, cfg.kappa_v, cfg.kappa_x, cfg.R_m,
                                         self.H_bar, cfg.imath, ff,
                                         cfg.layer2_include_malicious, members=l2_pos)
        # Layer 3 (advances the gains alpha of its rows)
        if len(l3_ids):
            u[l3_ids] = layer3_accel(geo, l3_ids, self._l3_cols, self.alpha, cfg.gamma_kp,
                                     cfg.R_m, cfg.E, cfg.switch, cfg.switch_width_mps, dt_s,
                                     cfg.alpha_max_mps2, self._guard)
        if run_estimator:
            # H at this sample (before the internal states move)
            if want_H:
                info.H = lyapunov_H(geo, self.cage, cfg.kappa_x, cfg.R_m, self.H_bar,
                                    cfg.imath, est.lyapunov_term(self.k_true))
            info.k_hat = est.k_hat.copy()
            # advance internal states
            sum_dv = -C_hat[:, 0]   # sum_j (v_j - v_if) over known: C_hat's first column
            est.step(C_hat, vel_mps[i_f], sum_dv, dt_s)
        return info

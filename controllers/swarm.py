"""The whole swarm's control: each agent's law by its role, in one evaluation.

Roles: the malicious agent runs (a3)-(aa3); the normal agents run the law
``cfg.law`` names in :data:`controllers.registry.LAWS` ("paper": Layer 2 on
(b3) with the estimator (estimate), Layer 3 on (u3); "conventional": (a2) on
every normal agent; ...).

The controller is sampled: :meth:`SwarmController.step` takes the measured
state at one sample, returns the accelerations to hold until the next, and
advances its internal states (the law's, the estimator) by forward Euler over
the sample period. It never touches files, sockets or clocks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import Cage, cage_bound_H_bar, lyapunov_H, make_cage
from .config import FlockingConfig
from .estimator import ParameterEstimator
from .graph import Geometry, geometry
from .law import LawSample, LawSetup
from .layers import Layers, assign_layers
from .malicious import malicious_accel, regressor, scheduled_gains
from .neighbours import NeighbourSearch, group_view, local_cage, row_view, use_sparse
from .registry import get_law, law_names, preset

__all__ = ["CONTROLLERS", "FlockingConfig", "StepInfo", "SwarmController", "preset"]

#: the registered laws' names (:func:`controllers.registry.law_names` at import)
CONTROLLERS = law_names()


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
    cfg : FlockingConfig; ``cfg.law`` names the normal agents' law
        (:func:`controllers.registry.get_law`).
    pos0_m, vel0_mps : (N, m) initial state; it fixes the layers (Layer 2 =
        neighbours of the malicious agent at t = 0), the cage and H_bar.

    Attributes
    ----------
    spec : the law's :class:`controllers.registry.LawSpec`; ``law`` the law built from it.
    estimator : the Layer-2 estimator (None unless ``spec.estimator``).
    neighbours : "dense" (the all-pairs :func:`controllers.graph.geometry`), "sparse"
        (the candidate pairs of :class:`controllers.neighbours.NeighbourSearch`, O(N k)
        per evaluation, the same results to the bit) or None/"auto": by N
        (:func:`controllers.neighbours.use_sparse`).
    """

    def __init__(self, cfg: FlockingConfig, pos0_m: np.ndarray, vel0_mps: np.ndarray,
                 neighbours: str | None = None):
        self.spec = get_law(cfg.law)
        self.cfg = cfg
        n, m = pos0_m.shape
        self.n, self.m = n, m
        self.k_true = cfg.gains.vector()   # the malicious agent's gains at this sample
        self._steps = 0                      # samples evaluated: the time is _steps x dt_s
        self.layers: Layers = assign_layers(pos0_m, cfg.malicious, cfg.R_m)
        self.roles = self.layers.roles(n)
        self.cage: Cage = make_cage(pos0_m, cfg.malicious, self.layers.layer2,
                                    cfg.cage_radius_m)
        self._l2 = np.zeros(n, dtype=bool)
        self._l2[list(self.layers.layer2)] = True
        self._members = np.array(self.cage.members, dtype=np.intp)
        self._not_l2 = ~self._l2
        self._all_normal = np.ones(n, dtype=bool)
        self._all_normal[cfg.malicious] = False
        self.estimator = None
        self.H_bar = cfg.H_bar
        if self.spec.estimator:
            self._make_estimator(pos0_m, vel0_mps)
        self.law = self.spec.build(LawSetup(cfg, pos0_m, vel0_mps, self.layers, self.cage,
                                            self.H_bar))
        self._adj = None
        self._search = NeighbourSearch(cfg.R_m) if use_sparse(n, neighbours) else None
        self._cage_local = local_cage(self.cage)

    def _make_estimator(self, pos0_m, vel0_mps) -> None:
        cfg = self.cfg
        self.estimator = ParameterEstimator(cfg.estimator, vel0_mps[cfg.malicious])
        if self.H_bar is None:
            geo0 = geometry(pos0_m, vel0_mps, cfg.R_m)
            lam = float(np.max(np.linalg.eigvalsh(np.linalg.inv(cfg.estimator.gamma))))
            self.H_bar = cage_bound_H_bar(pos0_m, vel0_mps, self.cage, geo0.adj, cfg.R_m,
                                          cfg.kappa_x, lam, cfg.k_bound, cfg.estimator.k_hat0)

    # ------------------------------------------------------------------ laws
    def _malicious(self, geo: Geometry):
        """u of the malicious agent from its true neighbour set, and that regressor."""
        i_f = self.cfg.malicious
        C_true = self._regressor(geo, geo.adj_row(i_f))
        return malicious_accel(C_true, self.k_true), C_true

    def _regressor(self, geo, nbr: np.ndarray) -> np.ndarray:
        """The malicious agent's regressor over the agents ``nbr`` (N,) bool."""
        g, i_loc, ids = row_view(geo, self.cfg.malicious)
        return regressor(g, i_loc, nbr if ids is None else nbr[ids], self.cfg.R_m, self.cfg.E)

    def _regressor_known(self, geo: Geometry, C_true: np.ndarray) -> np.ndarray:
        """The regressor over the neighbours of i_f that Layer 2 knows (the true one
        exactly when N(i_f) is Layer 2 only)."""
        cfg = self.cfg
        nbr_f = geo.adj_row(cfg.malicious)
        if (nbr_f & self._not_l2).any():
            return self._regressor(geo, nbr_f & self._l2)
        return C_true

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
            those agents own are advanced: the law's states of their rows
            (the Layer-3 gains alpha of the paper's law), and the parameter
            estimator when one of them is in Layer 2 (every Layer-2 agent runs
            the same estimator). For the agents it evaluates the result equals
            the whole-swarm evaluation to the last bit
            (tests/test_controller_rows.py), which is what lets one controller
            process per UAV (cosim.net) reproduce the in-process run. H and
            k_hat are reported only when the estimator was advanced.
        """
        cfg = self.cfg
        if cfg.gains_schedule:  # half a period early: the sample nearest each change
            t_s = self._steps * dt_s + 0.5 * dt_s
            self.k_true = scheduled_gains(cfg.gains, cfg.gains_schedule, t_s).vector()
        self._steps += 1
        if self._search is None:
            geo = geometry(pos_m, vel_mps, cfg.R_m, self._adj, cfg.R_add_m, cfg.E)
            self._adj = geo.adj
        else:
            geo = self._search.geometry(pos_m, vel_mps, cfg.R_add_m, cfg.E)
        i_f = cfg.malicious
        u = np.zeros((self.n, self.m))
        info = StepInfo(geo=geo, u_mps2=u, malicious_nbrs=geo.adj_row(i_f))
        if rows is None:
            sel, normal = None, self._all_normal
        else:
            sel = np.zeros(self.n, dtype=bool)
            sel[np.asarray(rows, dtype=np.intp)] = True
            normal = sel.copy()
            normal[i_f] = False
        run_estimator = self.spec.estimator and (sel is None or sel[self._members].any())
        own_row = sel is None or sel[i_f]
        C_true = None
        if own_row or run_estimator:
            u_f, C_true = self._malicious(geo)
            if own_row:
                u[i_f] = u_f
        sample = LawSample(geo, vel_mps, dt_s, sel, normal)
        if run_estimator:
            C_hat = self._regressor_known(geo, C_true)
            sample.feedforward = C_hat @ self.estimator.k_hat
        self.law(sample, u)
        if run_estimator:
            self._advance_estimator(info, geo, C_hat, vel_mps[i_f], dt_s, want_H)
        return info

    def _advance_estimator(self, info: StepInfo, geo: Geometry, C_hat: np.ndarray,
                           v_if_mps: np.ndarray, dt_s: float, want_H: bool) -> None:
        """H at this sample (before the internal states move), k_hat, then one estimator step."""
        cfg, est = self.cfg, self.estimator
        if want_H:
            geo_g, cage = group_view(geo, self.cage, self._cage_local)
            info.H = lyapunov_H(geo_g, cage, cfg.kappa_x, cfg.R_m, self.H_bar,
                                cfg.imath, est.lyapunov_term(self.k_true))
        info.k_hat = est.k_hat.copy()
        sum_dv = -C_hat[:, 0]   # sum_j (v_j - v_if) over known: C_hat's first column
        est.step(C_hat, v_if_mps, sum_dv, dt_s)

"""The paper's law for the whole swarm in one compiled call (:func:`fused_paper_step`).

:meth:`controllers.swarm.SwarmController.step` evaluates a sample in ~10 steps, each a
compiled kernel behind a Python function that checks and converts its arguments: the
pair geometry, the malicious agent's regressor and (a3), the regressor its Layer 2
knows, the feed-forward, (b3) for the cage, (u3) for Layer 3 and the estimator's step.
At 13 UAVs that Python between the kernels is most of the law's cost (131 us a sample,
54 us as one call: docs/performance.md), and on JSBSim the Python between the models'
physics steps also slows the steps themselves (docs/performance.md).
:func:`paper_step` runs the same kernels, with the same arguments in the same order, from
one compiled function, so the result is the same to the bit (tests/test_paper_fused.py
runs both and compares every sample).

It covers the common case and declines (``fused_paper_step`` returns None) everything
else, which the general path keeps: the law of :class:`controllers.paper.PaperLaw`
itself (not a subclass), one malicious agent without schedules, the all-pairs geometry
(:mod:`controllers.neighbours` chooses it up to 64 agents), no climb damping, a regular
cage (one held at its start subtracts its regressor at rest, C*). A call
with ``rows`` (one controller process per UAV) takes the general path too.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .adaptive import adaptive_rows, switch_code
from .cage import cage_energy, cage_rows
from .estimator import estimator_step
from .graph import Geometry, pair_geometry
from .law import StepInfo
from .malicious import regressor_sums, regressor_times

__all__ = ["FusedPaperStep", "fused_paper_step", "paper_step"]

_NO_EDGES = np.zeros((1, 1), dtype=bool)


@jit
def _known_regressor(x, v, phi_r, phi_a, i_f, nbr, not_l2, l2, C_true):
    """The regressor over the neighbours of ``i_f`` its Layer 2 knows: ``C_true`` when
    they are its Layer 2 only (SwarmController._regressor_known)."""
    for j in range(nbr.shape[0]):
        if nbr[j] and not_l2[j]:
            return regressor_sums(x, v, phi_r, phi_a, i_f, nbr & l2)
    return C_true


@jit
def paper_step(pos_m, vel_mps, R_m, E, prev_adj, R_add_m, hysteresis,
               i_f, k_true, not_l2, l2,
               J, P, xs, d_star, to_malicious, members_pos, members, s, kappa_v, kappa_x,
               scale, include_malicious, k_hat,
               l3, cols, alpha, gamma_kp, mode, inv_width, dt_s, alpha_max, guard, guard_i,
               rho_m, weight, s_ref, deg0,
               v_F, C_F, a, gamma, printed, want_H):
    """One sample of the paper's law for every agent, in place of SwarmController.step.

    Geometry as :func:`controllers.graph.pair_geometry`; the malicious agent ``i_f``'s
    (a3) from its true neighbours; the regressor its Layer 2 knows (``l2``, ``not_l2``
    (N,) bool); the feed-forward C k_hat; (b3) for the cage's members
    (:func:`controllers.cage.cage_rows`, the cage's pairs J, P, xs, d_star,
    to_malicious and its member positions ``members_pos`` / ids ``members``); (u3) for
    the Layer-3 ids ``l3`` (:func:`controllers.adaptive.adaptive_rows`, ``alpha``
    advanced in place); with ``want_H`` the potential and kinetic part of (H)
    (:func:`controllers.cage.cage_energy`, before the estimator moves); then the
    estimator's step (:func:`controllers.estimator.estimator_step`, ``v_F``, ``C_F``,
    ``k_hat`` in place). Returns (u (N, m), x_ij, v_ij, dist, adj, phi_r, phi_a,
    C_hat (m, 3), H without its estimator term (nan unless ``want_H``)).
    """
    x, v, dist, adj, phi_r, phi_a = pair_geometry(pos_m, vel_mps, R_m, E, prev_adj, R_add_m,
                                                  hysteresis)
    n, m = pos_m.shape
    u = np.zeros((n, m))
    nbr = adj[i_f].copy()
    C_true = regressor_sums(x, v, phi_r, phi_a, i_f, nbr)
    u_f = regressor_times(C_true, k_true)
    for c in range(m):
        u[i_f, c] = -u_f[c]
    C_hat = _known_regressor(x, v, phi_r, phi_a, i_f, nbr, not_l2, l2, C_true)
    ff = regressor_times(C_hat, k_hat)
    out2 = cage_rows(x, v, adj, J, P, xs, d_star, to_malicious, members_pos, s, kappa_v,
                     kappa_x, R_m, scale, include_malicious, ff)
    for q in range(members.shape[0]):
        for c in range(m):
            u[members[q], c] = out2[q, c]
    if l3.shape[0] > 0:
        out3 = adaptive_rows(x, v, dist, adj, cols, phi_r, phi_a, alpha, l3, gamma_kp, mode,
                             inv_width, dt_s, alpha_max, guard, guard_i, R_m, rho_m, weight,
                             s_ref, deg0)
        for q in range(l3.shape[0]):
            for c in range(m):
                u[l3[q], c] = out3[q, c]
    H = math.nan
    if want_H:
        H = cage_energy(x, v, adj, J, P, xs, d_star, to_malicious, i_f, kappa_x, R_m, scale)
    sum_dv = np.empty(m)
    for c in range(m):
        sum_dv[c] = -C_hat[c, 0]
    v_if = vel_mps[i_f].copy()
    estimator_step(v_F, C_F, k_hat, C_hat, v_if, sum_dv, a, gamma, printed, dt_s)
    return u, x, v, dist, adj, phi_r, phi_a, C_hat, H


class FusedPaperStep:
    """:meth:`SwarmController.step` of the paper's law, one compiled call a sample
    (:func:`paper_step`); built by :func:`fused_paper_step`. The controller's own
    objects (the law's alpha, the estimator's arrays, its previous edges) are the ones
    advanced, so the general path can take over at any sample."""

    def __init__(self, ctrl) -> None:
        self._StepInfo = StepInfo
        cfg, law, g = ctrl.cfg, ctrl.law, ctrl.groups[0]
        self.ctrl, self.law, self.group, self.est = ctrl, law, g, g.estimator
        cage, _, members, H_bar = law._cages[0]
        J, P, xs, d_star, to_malicious = cage.pairs()
        self._cage = (np.ascontiguousarray(J, dtype=np.intp),
                      np.ascontiguousarray(P, dtype=np.intp), np.ascontiguousarray(xs, float),
                      np.ascontiguousarray(d_star, float), np.ascontiguousarray(to_malicious),
                      np.arange(len(cage.members)), np.ascontiguousarray(members, np.intp),
                      len(cage.members), float(cfg.kappa_v), float(cfg.kappa_x),
                      float(H_bar + cfg.imath), bool(cfg.layer2_include_malicious))
        # what layer3_accel passes its kernel
        n = ctrl.n
        i_g, rho, weight = (0, math.inf, 0.0) if law._guard is None else law._guard
        s_ref, deg0 = (0.0, np.zeros(n)) if law._pair_weight is None else law._pair_weight
        self._l3 = (np.ascontiguousarray(law._l3, dtype=np.intp),
                    np.ascontiguousarray(law._l3_cols, dtype=bool), float(cfg.gamma_kp),
                    switch_code(cfg.switch), 1.0 / cfg.switch_width_mps,
                    math.inf if cfg.alpha_max_mps2 is None else float(cfg.alpha_max_mps2),
                    law._guard is not None, int(i_g), float(rho), float(weight), float(s_ref),
                    np.ascontiguousarray(deg0, dtype=np.float64))
        R_add = cfg.R_add_m
        self._geo = (float(cfg.R_m), 1.0 if cfg.E is None else float(cfg.E),
                     float(cfg.R_m if R_add is None else R_add),
                     R_add is not None and R_add < cfg.R_m)
        self._est = (float(self.est.config.a), self.est.config.gamma,
                     self.est.config.sign == "printed")

    def __call__(self, pos_m: np.ndarray, vel_mps: np.ndarray, dt_s: float, want_H: bool):
        ctrl, g, est, cfg = self.ctrl, self.group, self.est, self.est.config
        pos = np.ascontiguousarray(pos_m, dtype=float)
        vel = np.ascontiguousarray(vel_mps, dtype=float)
        n = ctrl.n
        if pos.shape != (n, ctrl.m) or vel.shape != pos.shape:
            raise ValueError(f"pos_m and vel_mps must both be ({n}, {ctrl.m}) arrays, got "
                             f"shapes {np.shape(pos_m)} and {np.shape(vel_mps)}")
        ctrl._steps += 1
        R_m, E, R_add, hyst = self._geo
        prev = ctrl._adj
        hysteresis = hyst and prev is not None
        # what the general path computes from k_hat before the estimator's step
        k_term = est.lyapunov_term(g.k_true) if want_H else 0.0
        k_hat = est.k_hat.copy()
        leak = None
        if cfg.leakage_per_s > 0.0:
            leak = dt_s * cfg.leakage_per_s * (cfg.gamma @ (est.k_hat - cfg.k_hat0))
        u, x, v, dist, adj, phi_r, phi_a, _, pot = paper_step(
            pos, vel, R_m, E, prev if hysteresis else _NO_EDGES, R_add, hysteresis,
            g.id, g.k_true, g.not_l2, g.l2, *self._cage, est.k_hat,
            self._l3[0], self._l3[1], self.law.alpha, *self._l3[2:5], float(dt_s),
            *self._l3[5:], est.v_F, est.C_F, *self._est, bool(want_H))
        if leak is not None:
            est.k_hat -= leak
        ctrl._adj = adj
        geo = Geometry(x, v, dist, adj, ((R_m, ctrl.cfg.E), (phi_r, phi_a)))
        H = pot + float(k_term) if want_H else float("nan")
        info = self._StepInfo(geo=geo, u_mps2=u, malicious_nbrs=adj[g.id], H=H, k_hat=k_hat)
        info.H_each[g.id], info.k_hat_each[g.id] = H, k_hat
        return info


def fused_paper_step(ctrl) -> FusedPaperStep | None:
    """The fused step of ``ctrl`` (a :class:`controllers.swarm.SwarmController`), or None
    where it does not cover the controller's case (the module docstring)."""
    from .paper import PaperLaw

    if (type(ctrl.law) is not PaperLaw or len(ctrl.groups) != 1 or ctrl._search is not None
            or ctrl._moves or ctrl.cfg.climb_damping_per_s is not None
            or ctrl.groups[0].estimator is None or len(ctrl.law._cages) != 1
            or ctrl.law._other_guards or ctrl.groups[0].agent.gains_schedule
            or ctrl.groups[0].C_star is not None):
        return None
    return FusedPaperStep(ctrl)

"""The filter-based estimator of the malicious gains: (filter1), (filter2), (estimate).

The filters

.. math::
    \\dot v^F = -a v^F + a v_{i_f},\\quad v^F(0) = v_{i_f}(0)
    \\qquad
    \\dot C^F = -a C^F + C_{i_f},\\quad C^F(0) = 0

make :math:`v_{i_f} - v^F = -C^F k` (filter3) hold for all time, so the
estimate can be driven by the measurable error :math:`C^F \\hat k + v_{i_f} - v^F
= -C^F \\tilde k`. The update law (estimate) as printed is

.. math::
    \\dot{\\hat k} = -\\Gamma_k C_{i_f}^T \\sum_j (v_j - v_{i_f})
                   - \\Gamma_k (C^F)^T (C^F \\hat k + v_{i_f} - v^F).

Differentiating H of (H) along (b3) gives the cross term
:math:`+\\tilde k^T C_{i_f}^T \\sum_j (v_j - v_{i_f})` from the velocity part;
the printed first term adds a second copy of it instead of cancelling it, so
(b7) does not follow. ``sign="proof"`` (the default) uses
:math:`+\\Gamma_k C_{i_f}^T \\sum_j (v_j - v_{i_f})`, which cancels it and gives
(b7); ``sign="printed"`` keeps the literal law. See docs/paper_notes.md.

``leakage_per_s`` (sigma > 0, opt-in; 0 is the law above, bit for bit) adds the
sigma-modification of robust adaptive control (Ioannou and Sun, *Robust Adaptive
Control*, 1996, Sec. 8.4.1) towards the initial estimate,

.. math::
    \\dot{\\hat k} = (\\text{above}) - \\sigma \\Gamma_k (\\hat k - \\hat k(0)),

so that what the transient integrates into :math:`\\hat k` (the cross term is
driven by the Layer-2 velocity errors, which inner-loop lag makes larger and
longer) leaks away once the cage has formed, instead of staying as a wrong
feed-forward (docs/scale.md, "The aircraft swarm at 100 UAVs").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._jit import jit

__all__ = ["EstimatorConfig", "ParameterEstimator", "estimator_step", "estimator_step_reference"]


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of the estimator.

    Attributes
    ----------
    a : filter gain a > 0, 1/s.
    gamma : (3, 3) positive-definite gain matrix Gamma_k (k_r may be 1e5 times k_v,
        so a diagonal with very different entries is the usual choice).
    k_hat0 : (3,) initial estimate of (k_v, k_a, k_r).
    sign : "proof" (consistent with (b7)) or "printed" (literal (estimate)).
    leakage_per_s : sigma >= 0 of the sigma-modification (module docstring), 1/s;
        0: none (the law as printed in the proof).
    """

    a: float
    gamma: np.ndarray
    k_hat0: np.ndarray
    sign: str = "proof"
    leakage_per_s: float = 0.0

    def __post_init__(self):
        g = np.asarray(self.gamma, dtype=float)
        if g.shape != (3, 3) or not np.allclose(g, g.T):
            raise ValueError("estimator gamma must be a symmetric 3x3 matrix")
        if np.min(np.linalg.eigvalsh(g)) <= 0.0:
            raise ValueError("estimator gamma must be positive definite")
        if self.a <= 0.0:
            raise ValueError("estimator filter gain a must be > 0")
        if not self.leakage_per_s >= 0.0:
            raise ValueError("estimator leakage_per_s must be >= 0")
        if self.sign not in ("proof", "printed"):
            raise ValueError(f"estimator sign must be 'proof' or 'printed', not {self.sign!r}")
        object.__setattr__(self, "gamma", g)
        object.__setattr__(self, "k_hat0", np.asarray(self.k_hat0, dtype=float).reshape(3))


class ParameterEstimator:
    """State (v^F, C^F, k_hat) of the estimator, advanced by forward Euler (:meth:`step`).

    Parameters
    ----------
    config : EstimatorConfig.
    v_if0_mps : (m,) the malicious agent's initial velocity, for v^F(0).
    """

    def __init__(self, config: EstimatorConfig, v_if0_mps: np.ndarray):
        self.config = config
        m = len(v_if0_mps)
        self.v_F = np.array(v_if0_mps, dtype=float)
        self.C_F = np.zeros((m, 3))
        self.k_hat = config.k_hat0.copy()
        self._gamma_inv = np.linalg.inv(config.gamma)

    def step(self, C: np.ndarray, v_if: np.ndarray, sum_vj_minus_vif: np.ndarray,
             dt_s: float) -> None:
        """One forward-Euler step of length dt_s of (filter1), (filter2) and (estimate).

        .. math::
            \\dot v^F = -a v^F + a v_{i_f},\\qquad
            \\dot C^F = -a C^F + C,\\qquad
            \\dot{\\hat k} = \\pm\\Gamma_k C^T \\textstyle\\sum_j (v_j - v_{i_f})
                - \\Gamma_k (C^F)^T (C^F \\hat k + v_{i_f} - v^F)

        with + for ``sign="proof"`` and - for ``"printed"`` (module docstring),
        and :math:`-\\sigma\\Gamma_k(\\hat k - \\hat k(0))` added when
        ``leakage_per_s`` is set, every right-hand side evaluated at the state before the step
        (the kernel :func:`estimator_step`; the arrays ``v_F``, ``C_F``
        and ``k_hat`` are updated in place).

        Parameters
        ----------
        C : (m, 3) regressor C_{i_f} as the Layer-2 agents compute it.
        v_if : (m,) malicious agent's velocity, m/s.
        sum_vj_minus_vif : (m,) :math:`\\sum_{j} (v_j - v_{i_f})` over Layer 2, m/s.
        """
        cfg = self.config
        leak = None
        if cfg.leakage_per_s > 0.0:   # from k_hat before the step (forward Euler)
            leak = dt_s * cfg.leakage_per_s * (cfg.gamma @ (self.k_hat - cfg.k_hat0))
        estimator_step(self.v_F, self.C_F, self.k_hat, np.ascontiguousarray(C, dtype=float),
                       np.ascontiguousarray(v_if, dtype=float),
                       np.ascontiguousarray(sum_vj_minus_vif, dtype=float), float(cfg.a),
                       cfg.gamma, cfg.sign == "printed", float(dt_s))
        if leak is not None:
            self.k_hat -= leak

    def lyapunov_term(self, k_true: np.ndarray) -> float:
        """:math:`\\frac12 \\tilde k^T \\Gamma_k^{-1} \\tilde k`, the last term of (H)."""
        kt = np.asarray(k_true, dtype=float) - self.k_hat
        return 0.5 * float(kt @ self._gamma_inv @ kt)


@jit
def estimator_step(v_F, C_F, k_hat, C, v_if, sum_dv, a, gamma, printed, dt_s):
    """Kernel of :meth:`ParameterEstimator.step`: one Euler step of (filter1), (filter2),
    (estimate), in place.

    v_F (m,), C_F (m, 3), k_hat (3,) the estimator's state; C (m, 3) the
    regressor, v_if (m,) the malicious agent's velocity, sum_dv (m,)
    sum_j (v_j - v_{i_f}); gamma (3, 3). The update law's cross term is
    +Gamma C^T sum_dv (the proof's sign) or its negative (``printed``).
    """
    m = v_F.shape[0]
    resid = np.empty(m)                        # C^F k_hat + v_if - v^F
    for c in range(m):
        acc = 0.0
        for q in range(3):
            acc += C_F[c, q] * k_hat[q]
        resid[c] = acc + v_if[c] - v_F[c]
    g_cross = np.zeros(3)                      # C^T sum_dv
    g_fit = np.zeros(3)                        # (C^F)^T resid
    for q in range(3):
        for c in range(m):
            g_cross[q] += C[c, q] * sum_dv[c]
            g_fit[q] += C_F[c, q] * resid[c]
    sgn = -1.0 if printed else 1.0
    dk = np.zeros(3)
    for r in range(3):
        cross = 0.0
        fit = 0.0
        for q in range(3):
            cross += gamma[r, q] * g_cross[q]
            fit += gamma[r, q] * g_fit[q]
        dk[r] = sgn * cross - fit
    for c in range(m):
        v_F[c] += dt_s * (-a * v_F[c] + a * v_if[c])
        for q in range(3):
            C_F[c, q] += dt_s * (-a * C_F[c, q] + C[c, q])
    for r in range(3):
        k_hat[r] += dt_s * dk[r]


def estimator_step_reference(v_F, C_F, k_hat, C, v_if, sum_dv, a, gamma, sign, dt_s):
    """The numpy formulation of :func:`estimator_step` (``sign`` "proof" or "printed"):
    returns the new (v_F, C_F, k_hat) and changes nothing."""
    dv_F = -a * v_F + a * v_if
    dC_F = -a * C_F + C
    cross = gamma @ (C.T @ sum_dv)
    if sign == "printed":
        cross = -cross
    fit = gamma @ (C_F.T @ (C_F @ k_hat + v_if - v_F))
    return v_F + dt_s * dv_F, C_F + dt_s * dC_F, k_hat + dt_s * (cross - fit)

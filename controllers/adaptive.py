"""The Layer-3 distributed adaptive controller (u3).

.. math::
    u_k = -\\sum_{p\\in\\mathcal N(k)} \\alpha_{kp}\\,\\mathrm{sgn}(v_k - v_p)
          - \\sum_{p\\in\\mathcal N(k)} \\nabla_{x_k} V_{kp}(|x_{kp}|),
    \\qquad \\dot\\alpha_{kp} = \\gamma_{kp} |v_k - v_p|_1

``sgn`` acts element-wise. Two implementation options, both documented in
README:

* ``switch="sign"`` is the literal discontinuous law; sampled at any finite
  rate it chatters, and since :math:`|v_k - v_p|_1` never reaches zero the
  gains :math:`\\alpha_{kp}` then grow without bound.
* ``switch="sat"`` replaces sgn(z) by sat(z / w) with a boundary layer of
  width w (m/s), the standard continuous approximation of sliding-mode
  control; outside the layer it equals the literal law.

``guard`` (radius rho > R, m, or None) keeps the proof's assumption that the
malicious agent's neighbour set stays Layer 2: Layer-3 agents then leave the
malicious agent out of their neighbour sums and are repelled from its
sensing disc by the barrier

.. math::
    W(d) = w_g \\frac{(\\rho - d)^2}{d - R},\\quad R < d < \\rho;
    \\qquad W = 0,\\ d \\ge \\rho

which is unbounded at d = R and C^1 at d = rho.
"""
from __future__ import annotations

import numpy as np

from .graph import Geometry

__all__ = ["switch_function", "layer3_accel", "guard_force"]


def switch_function(v_ij: np.ndarray, mode: str, width_mps: float) -> np.ndarray:
    """sgn (``mode="sign"``) or the boundary-layer sat(z / width) (``mode="sat"``)."""
    if mode == "sign":
        return np.sign(v_ij)
    return np.minimum(np.maximum(v_ij * (1.0 / width_mps), -1.0), 1.0)


def guard_force(geo: Geometry, rows: np.ndarray, i_f: int, R_m: float, rho_m: float,
                weight: float) -> np.ndarray:
    """:math:`\\nabla_{x_k} W(|x_k - x_{i_f}|)` for the agents ``rows``, (len(rows), m).

    Inside the sensing disc (d <= R, reachable only by a step that jumps the
    barrier) the force is that at d = R + 1e-3 m, pointing outwards. Evaluated
    for every row without branching: clipping d to [R + 1e-3, rho] makes the
    factor :math:`(\\rho - d)` vanish beyond rho, where W is zero.
    """
    d = geo.dist_m[rows, i_f]
    dc = np.minimum(np.maximum(d, R_m + 1e-3), rho_m)
    dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
    return (dW / np.maximum(d, 1e-9))[:, None] * geo.x_ij[rows, i_f]


def layer3_accel(geo: Geometry, rows: np.ndarray, mask: np.ndarray, alpha: np.ndarray,
                 gamma: float, R_m: float, E: float, switch: str, width_mps: float):
    """(u3) for the Layer-3 agents ``rows``.

    Parameters
    ----------
    rows : (n3,) int ids of Layer-3 agents.
    mask : (N, N) bool neighbour sets each agent uses.
    alpha : (N, N) adaptive gains alpha_kp (rows ``rows`` are used).

    Returns
    -------
    u : (n3, m) accelerations, m/s^2.
    dalpha : (n3, N) :math:`\\dot\\alpha_{kp}` (zero where p is not a neighbour).
    """
    m = mask[rows]
    v = geo.v_ij[rows]
    phi_r, phi_a = geo.factors(R_m, E)
    # weighted sums over each row's neighbours, summed in order along the neighbour
    # axis: a row's result does not depend on which other rows are evaluated with it
    w_sw = (alpha[rows] * m)[:, :, None] * switch_function(v, switch, width_mps)
    w_x = ((phi_r[rows] + phi_a[rows]) * m)[:, :, None] * geo.x_ij[rows]
    u = -(w_sw + w_x).sum(axis=1)
    dalpha = (gamma * m) * np.abs(v).sum(axis=-1)
    return u, dalpha

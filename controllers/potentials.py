"""The bounded flocking potential (E1) and the cage potential hat-V of (b3).

Both are functions of the relative position :math:`x_{ij} = x_i - x_j`; the
gradients are returned as the scalar factor ``phi`` with

.. math:: \\nabla_{x_i} V_{ij} = \\varphi(|x_{ij}|)\\, x_{ij}

for (E1), which is smooth at :math:`x_{ij} = 0`, and as full vectors for hat-V.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "bounded_gradient_factors",
    "bounded_potential",
    "bounded_potential_split",
    "barrier_potential",
    "barrier_stiffness",
    "cage_gradient",
    "cage_potential",
    "optimal_distance",
    "pair_stiffness",
    "stiff_band_start",
]


def _c(R_m: float, E: float) -> float:
    return R_m * R_m / E


def bounded_potential_split(r_m, R_m: float, E: float):
    """Repulsion and attraction parts of (E1).

    .. math::
        V_{r,ij} = \\frac{R^2 - r^2}{r^2 + R^2/E},\\qquad
        V_{a,ij} = \\frac{r^2}{R^2 - r^2 + R^2/E},\\qquad 0 \\le r \\le R

    Parameters
    ----------
    r_m : array of distances :math:`|x_{ij}|`, m.
    R_m : sensing radius R, m.
    E : the positive constant of (E1) (dimensionless); V = E at r = 0 and r = R.

    Returns
    -------
    (V_r, V_a), arrays shaped like ``r_m``.
    """
    r2 = np.asarray(r_m, dtype=float) ** 2
    c = _c(R_m, E)
    return (R_m**2 - r2) / (r2 + c), r2 / (R_m**2 - r2 + c)


def bounded_potential(r_m, R_m: float, E: float):
    """The bounded potential :math:`V_{ij} = V_{r,ij} + V_{a,ij}` of (E1)."""
    v_r, v_a = bounded_potential_split(r_m, R_m, E)
    return v_r + v_a


def bounded_gradient_factors(r_m, R_m: float, E: float):
    """Gradient factors of the two parts of (E1).

    .. math::
        \\nabla_{x_i} V_{r,ij} = -\\frac{2(R^2 + c)}{(r^2 + c)^2} x_{ij},\\qquad
        \\nabla_{x_i} V_{a,ij} = \\frac{2(R^2 + c)}{(R^2 - r^2 + c)^2} x_{ij},
        \\qquad c = R^2/E

    Returns
    -------
    (phi_r, phi_a), arrays shaped like ``r_m``, in 1/m^2 (the gradient is
    ``phi * x_ij``). Their sum vanishes at r = delta = R / sqrt(2).
    """
    r2 = np.asarray(r_m, dtype=float) ** 2
    c = _c(R_m, E)
    num = 2.0 * (R_m**2 + c)
    return -num / (r2 + c) ** 2, num / (R_m**2 - r2 + c) ** 2


def pair_stiffness(r_m, R_m: float, E: float):
    """The radial curvature :math:`d^2 V_{ij}/dr^2` of (E1) at distance ``r_m``, 1/s^2.

    With :math:`\\nabla V = \\varphi\\, x_{ij}` it is :math:`\\varphi + r^2 \\varphi'/r`,
    :math:`\\varphi_r'/r = 8(R^2 + c)/(r^2 + c)^3`,
    :math:`\\varphi_a'/r = 8(R^2 + c)/(R^2 - r^2 + c)^3`. Near R the attraction is steep:
    two agents r apart oscillate about each other at :math:`\\omega = \\sqrt{2 V''(r)}`.
    """
    r = np.asarray(r_m, dtype=float)
    r2 = r * r
    c = _c(R_m, E)
    phi_r, phi_a = bounded_gradient_factors(r, R_m, E)
    num = 8.0 * (R_m**2 + c)
    return phi_r + phi_a + r2 * (num / (r2 + c) ** 3 + num / (R_m**2 - r2 + c) ** 3)


def barrier_potential(d_m, R_m: float, rho_m: float, weight: float):
    """The barrier W that keeps a Layer-3 agent out of a malicious agent's sensing disc
    (``[layer3].guard = "barrier"``, controllers.adaptive), m^2/s^2, at distance ``d_m``:

    .. math:: W(d) = w \\frac{(\\rho - d)^2}{d - R},\\quad R < d < \\rho;\\qquad
              W = 0,\\ d \\ge \\rho

    (inf at d <= R). It is the energy a unit-mass agent started at d is flung out with.
    """
    d = np.asarray(d_m, dtype=float)
    s = np.where(d > R_m, d - R_m, np.nan)
    w = np.where(d >= rho_m, 0.0, weight * (rho_m - d) ** 2 / s)
    return np.where(d > R_m, w, np.inf)


def barrier_stiffness(d_m, R_m: float, rho_m: float, weight: float):
    """:math:`d^2 W/dd^2 = 2 w (\\rho - R)^2 / (d - R)^3` for R < d < rho (0 beyond), 1/s^2:
    an agent in the barrier alone (the malicious agent does not feel it) oscillates at
    :math:`\\omega = \\sqrt{W''}`; inf at d <= R."""
    d = np.asarray(d_m, dtype=float)
    s = np.where(d > R_m, d - R_m, np.nan)
    k = np.where(d >= rho_m, 0.0, 2.0 * weight * (rho_m - R_m) ** 2 / s**3)
    return np.where(d > R_m, k, np.inf)


def stiff_band_start(R_m: float, E: float, dt_s: float, omega_dt: float) -> float:
    """The distance below R above which a pair's :math:`\\omega\\,dt` exceeds ``omega_dt``, m.

    (:func:`pair_stiffness`; it grows monotonically from delta to R.) Semi-implicit Euler
    integrates such an oscillation stably only for :math:`\\omega\\,dt < 2`.
    """
    def excess(r):
        return math.sqrt(2.0 * float(pair_stiffness(r, R_m, E))) * dt_s - omega_dt

    lo, hi = optimal_distance(R_m), R_m
    if excess(lo) >= 0.0:
        return lo
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if excess(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    return hi


def optimal_distance(R_m: float) -> float:
    """delta = sqrt(2) R / 2, the unique minimiser of (E1)."""
    return float(np.sqrt(2.0) * R_m / 2.0)


def _cage_terms(x_ij, x_star_ij, R_m, H_bar, imath, d=None):
    x_ij = np.asarray(x_ij, dtype=float)
    x_star_ij = np.asarray(x_star_ij, dtype=float)
    err = x_ij - x_star_ij
    e2 = np.einsum("...k,...k->...", err, err)
    r = np.sqrt(np.einsum("...k,...k->...", x_ij, x_ij))
    if d is None:
        d = np.sqrt(np.einsum("...k,...k->...", x_star_ij, x_star_ij))
    scale = H_bar + imath
    d1 = R_m - r + (R_m - d) ** 2 / scale
    d2 = r + d**2 / scale
    return err, e2, r, d1, d2


def cage_potential(x_ij, x_star_ij, R_m: float, H_bar: float, imath: float):
    """The cage potential hat-V of the paper's example below (b3).

    .. math::
        \\hat V_{ij}(x_{ij}) = \\frac{|x_{ij} - x^*_{ij}|^2}
            {R - |x_{ij}| + \\frac{(R - \\delta_{ij})^2}{\\bar H + \\imath}}
          + \\frac{|x_{ij} - x^*_{ij}|^2}{|x_{ij}| + \\frac{\\delta_{ij}^2}{\\bar H + \\imath}},
        \\qquad \\delta_{ij} = |x^*_{ij}|

    It is zero only at :math:`x_{ij} = x^*_{ij}` and exceeds :math:`\\bar H`
    at :math:`|x_{ij}| = 0` and :math:`|x_{ij}| = R` (property 2).

    Parameters
    ----------
    x_ij, x_star_ij : (..., m) actual and desired relative positions, m.
    R_m : sensing radius, m. H_bar, imath : the constants of (barH).
    """
    _, e2, _, d1, d2 = _cage_terms(x_ij, x_star_ij, R_m, H_bar, imath)
    return e2 / d1 + e2 / d2


def cage_gradient(x_ij, x_star_ij, R_m: float, H_bar: float, imath: float, d=None):
    """:math:`\\nabla_{x_i} \\hat V_{ij}`, shape (..., m), in m.

    .. math::
        \\nabla_{x_i}\\hat V_{ij} = 2 e\\,(1/D_1 + 1/D_2)
          + |e|^2 \\hat x_{ij} (1/D_1^2 - 1/D_2^2)

    with :math:`e = x_{ij} - x^*_{ij}`, :math:`D_1, D_2` the two denominators
    and :math:`\\hat x_{ij} = x_{ij}/|x_{ij}|`. ``d`` optionally gives
    :math:`|x^*_{ij}|` (constant for a cage) to save recomputing it.
    """
    err, e2, r, d1, d2 = _cage_terms(x_ij, x_star_ij, R_m, H_bar, imath, d)
    i1, i2 = 1.0 / d1, 1.0 / d2
    radial = e2 * (i1 * i1 - i2 * i2) / np.maximum(r, 1e-12)   # times x_ij = |e|^2 x_hat (...)
    return (2.0 * (i1 + i2))[..., None] * err + radial[..., None] * np.asarray(x_ij, dtype=float)

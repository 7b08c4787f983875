"""The malicious agent's equilibrium among its neighbours: where (a3)-(aa3) holds it still.

With equal velocities, (a3)-(aa3) reduce to :math:`u_{i_f} = -\\nabla_{x_{i_f}}\\tilde V_{i_f}`,
the gradient of

.. math::
    \\tilde V_{i_f}(x) = \\sum_j k_a V_a(|x - x_j|) + k_r V_r(|x - x_j|)

over its neighbours j (the parts of (E1), :func:`controllers.potentials.bounded_potential_split`).
A *balance point* is a strict local minimum of :math:`\\tilde V_{i_f}` with every neighbour
within R: the malicious agent is at rest there and returns to it when pushed (its
stiffness, the Hessian :math:`K = \\nabla^2 \\tilde V_{i_f}`, is positive definite; a point
where the gradient vanishes but K has a negative eigenvalue is a saddle that it leaves
at the rate :math:`\\sqrt{-\\lambda}`).

:func:`balance_point` starts with Newton's method on the gradient from the neighbours'
centroid (finite-difference Jacobian; quadratic convergence where the centroid is near the
point, and the result the shipped scenarios have always started from) and *checks* what it
found: the gradient below a tolerance relative to the forces' scale, K positive definite,
every neighbour within R. Undamped, that iteration can end on a saddle, or jump out of the
cage to where the gradient also vanishes (far from every neighbour). When its end fails the
check, a damped Newton descent on :math:`\\tilde V_{i_f}` (Levenberg-Marquardt steps that
must lower it and keep every neighbour within R) starts again from the centroid; if that
does not end at a checked minimum either, :class:`NoBalancePoint` says what it found.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .potentials import bounded_gradient_factors, bounded_potential_split

__all__ = ["Balance", "NoBalancePoint", "balance_point", "malicious_potential", "not_at_rest",
           "stiffness"]


class NoBalancePoint(ValueError):
    """The malicious agent's potential has no balance point that the solver could find."""


@dataclass(frozen=True)
class Balance:
    """A balance point and how well it is one.

    Attributes
    ----------
    x_m : (m,) the position, m.
    residual_mps2 : |grad V~| there, m/s^2 (the malicious agent's acceleration at rest).
    stiffness_per_s2 : (m,) eigenvalues of K there, ascending, 1/s^2.
    max_distance_m : the farthest neighbour's distance, m (< R).
    """

    x_m: np.ndarray
    residual_mps2: float
    stiffness_per_s2: np.ndarray
    max_distance_m: float


def malicious_potential(x_m: np.ndarray, nbrs_m: np.ndarray, R_m: float, E: float,
                        k_a: float, k_r: float):
    """:math:`\\tilde V_{i_f}`, its gradient and Hessian at ``x_m`` (m,) among ``nbrs_m`` (s, m).

    Returns (V, grad (m,) in m/s^2, K (m, m) in 1/s^2); V is +inf where a neighbour is at
    or beyond R (the potential's domain ends there).
    """
    d = np.asarray(x_m, dtype=float)[None, :] - np.asarray(nbrs_m, dtype=float)
    r = np.sqrt(np.sum(d * d, axis=1))
    v_r, v_a = bounded_potential_split(r, R_m, E)
    value = float(np.sum(k_a * v_a + k_r * v_r)) if np.all(r < R_m) else np.inf
    phi_r, phi_a = bounded_gradient_factors(r, R_m, E)
    w = k_a * phi_a + k_r * phi_r
    grad = (w[:, None] * d).sum(axis=0)
    c = R_m * R_m / E
    num = 8.0 * (R_m * R_m + c)
    dw = k_a * num / (R_m * R_m - r * r + c) ** 3 + k_r * num / (r * r + c) ** 3
    K = np.eye(d.shape[1]) * float(np.sum(w)) + np.einsum("j,ja,jb->ab", dw, d, d)
    return value, grad, K


def stiffness(x_m, nbrs_m, R_m: float, E: float, k_a: float, k_r: float) -> np.ndarray:
    """Eigenvalues (m,) of the malicious agent's stiffness K at ``x_m``, 1/s^2, ascending."""
    return np.linalg.eigvalsh(malicious_potential(x_m, nbrs_m, R_m, E, k_a, k_r)[2])


def _newton(x, p, R_m, E, k_a, k_r, iters):
    """Damped Newton (Levenberg-Marquardt) descent on V~ from ``x``; returns the last x."""
    value, grad, K = malicious_potential(x, p, R_m, E, k_a, k_r)
    lam = 1e-3 * max(float(np.max(np.abs(np.diag(K)))), 1e-12)
    eye = np.eye(len(x))
    for _ in range(iters):
        step = np.linalg.solve(K + lam * eye, -grad)
        trial = x + step
        v_new, g_new, K_new = malicious_potential(trial, p, R_m, E, k_a, k_r)
        if v_new < value or (v_new == value and np.linalg.norm(g_new) < np.linalg.norm(grad)):
            x, value, grad, K = trial, v_new, g_new, K_new
            lam = max(lam / 10.0, 1e-300)
            if np.max(np.abs(step)) < 1e-13 * (1.0 + np.max(np.abs(x))):
                break
        else:
            lam *= 10.0
            if lam > 1e300:
                break
    return x


def _newton_root(p, R_m, E, k_a, k_r, iters=50):
    """Newton's method on the gradient from the centroid (finite-difference Jacobian)."""
    def force(x):
        return malicious_potential(x, p, R_m, E, k_a, k_r)[1]

    x = p.mean(axis=0)
    m = len(x)
    for _ in range(iters):
        f = force(x)
        h = 1e-6
        J = np.column_stack([(force(x + h * e) - force(x - h * e)) / (2 * h) for e in np.eye(m)])
        step = np.linalg.lstsq(J, f, rcond=None)[0]
        x = x - step
        if np.max(np.abs(step)) < 1e-12:
            break
    return x


def _failure(x, p, R_m, E, k_a, k_r, rel_tol):
    """Why ``x`` is not a balance point (a sentence), or None when it is one (anywhere
    within R when k_a = k_r = 0: no potential, at rest wherever the velocities agree)."""
    value, grad, K = malicious_potential(x, p, R_m, E, k_a, k_r)
    if k_a == 0.0 and k_r == 0.0 and np.isfinite(value):
        return None
    if not np.all(np.isfinite(x)):
        return "the iteration did not stay finite"
    d = np.linalg.norm(x[None, :] - p, axis=1)
    if not np.isfinite(value):
        return f"the descent reached a neighbour at {d.max():.3f} m >= R = {R_m:g} m"
    phi_r, phi_a = bounded_gradient_factors(d, R_m, E)
    scale = float(np.max((np.abs(k_a * phi_a) + np.abs(k_r * phi_r)) * d))
    residual = float(np.linalg.norm(grad))
    if residual > rel_tol * max(scale, 1e-300):
        if d.max() > 0.999 * R_m:
            return (f"its potential falls all the way to a neighbour's sensing radius: "
                    f"{d.max():.2f} m of R = {R_m:.2f} m, still accelerating at "
                    f"{residual:.3g} m/s^2")
        return (f"its acceleration there is still {residual:.3g} m/s^2, "
                f"neighbours {d.min():.2f}-{d.max():.2f} m away")
    lam = np.linalg.eigvalsh(K)
    if lam[0] <= 0.0:
        return f"the equilibrium found is a saddle (stiffness {lam[0]:.3g} 1/s^2)"
    return None


def not_at_rest(x_m, nbrs_m, R_m: float, E: float, gains, rel_tol: float = 1e-6) -> str | None:
    """Why the malicious agent at ``x_m`` (m,) among ``nbrs_m`` (s, m) is not at a balance
    point (a sentence: its acceleration, a saddle, a neighbour at R), or None when it is."""
    return _failure(np.asarray(x_m, dtype=float), np.asarray(nbrs_m, dtype=float), R_m, E,
                    gains.k_a, gains.k_r, rel_tol)


def balance_point(pos_m: np.ndarray, i_f: int, nbrs, R_m: float, E: float, gains,
                  iters: int = 500, rel_tol: float = 1e-9) -> Balance:
    """The malicious agent's balance point among ``nbrs`` (module docstring), checked.

    Parameters
    ----------
    pos_m : (N, m) positions, m; the malicious agent's own row is not used.
    i_f : its id (for messages).
    nbrs : ids of its neighbours (at least 2).
    gains : :class:`controllers.malicious.MaliciousGains` (k_a and k_r are used).
    rel_tol : the residual allowed, relative to the largest single neighbour's force
        there (forces of 1e5 m/s^2 cancel to ~1e-10 of that in double precision).

    Returns
    -------
    :class:`Balance`.

    Raises
    ------
    NoBalancePoint naming what the iteration ended at (a saddle, a point a neighbour
    leaves, a gradient that does not vanish).
    """
    p = np.asarray(pos_m, dtype=float)[list(nbrs)]
    if len(p) < 2:
        raise NoBalancePoint(f"malicious agent {i_f} has {len(p)} neighbour(s); a balance "
                             "point needs at least 2 (Assumption 3)")
    k_a, k_r = gains.k_a, gains.k_r
    if k_a == 0.0 and k_r == 0.0:   # no potential: the given position is as good as any
        x = np.asarray(pos_m, dtype=float)[i_f]
        return Balance(x.copy(), 0.0, np.zeros(len(x)),
                       float(np.max(np.linalg.norm(x[None, :] - p, axis=1))))
    x = _newton_root(p, R_m, E, k_a, k_r)
    if _failure(x, p, R_m, E, k_a, k_r, rel_tol) is not None:
        x = _newton(p.mean(axis=0), p, R_m, E, k_a, k_r, iters)
        why = _failure(x, p, R_m, E, k_a, k_r, rel_tol)
        if why is not None:
            raise NoBalancePoint(f"malicious agent {i_f}: no balance point among its {len(p)} "
                                 f"neighbours within R ({why})")
    _, grad, K = malicious_potential(x, p, R_m, E, k_a, k_r)
    d = np.linalg.norm(x[None, :] - p, axis=1)
    return Balance(x, float(np.linalg.norm(grad)), np.linalg.eigvalsh(K), float(d.max()))

"""Compiled inner loops of the flocking laws: the pair sums, one agent at a time.

The laws are sums over neighbour pairs. Written with numpy, one evaluation of
the 13-agent swarm is ~130 array operations on arrays of a few dozen
elements, and each costs a few microseconds of call overhead whatever its
size: the law was the largest part of a JSBSim control period (~415 of
~1440 us, bench/bench_flight.py on the 2-core machine). These kernels do the
same arithmetic as loops compiled by numba (nopython mode, no fastmath, so
IEEE arithmetic in a fixed order; compiled once and cached on disk next to
this file, or in numba's user-wide cache when that is not writable).

Two properties every kernel keeps:

* One row (agent) at a time, its terms summed in neighbour order: a row's
  result does not depend on which other rows are evaluated with it, to the
  last bit. One controller process per UAV (cosim.net) reproduces the
  in-process run on it (tests/test_controller_rows.py).
* The same equations as the numpy formulation they replace, which is kept as
  the reference in tests/reference_laws.py; tests/test_kernels.py checks them
  against it at random states, for every option.

The equations and their symbols are documented where they are used:
:func:`controllers.graph.geometry`, :func:`controllers.cage.layer2_accel`,
:func:`controllers.cage.lyapunov_H`, :func:`controllers.adaptive.layer3_accel`,
:func:`controllers.malicious.regressor`, :class:`controllers.estimator.ParameterEstimator`.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["pair_geometry", "cage_rows", "cage_energy", "adaptive_rows", "regressor",
           "estimator_step"]

_jit = numba.njit(cache=True, nogil=True)


@_jit
def pair_geometry(pos_m, vel_mps, R_m, E, prev_adj, R_add_m, hysteresis):
    """Pairwise geometry and the (E1) gradient factors of N agents.

    Parameters
    ----------
    pos_m, vel_mps : (N, m) float64.
    R_m, E : sensing radius (m) and the constant of (E1).
    prev_adj : (N, N) bool, the previous evaluation's edges (read only when
        ``hysteresis``). R_add_m : edge-creation radius, m.

    Returns
    -------
    x_ij (N, N, m), v_ij (N, N, m), dist_m (N, N), adj (N, N) bool,
    phi_r (N, N), phi_a (N, N): as in :class:`controllers.graph.Geometry` and
    :func:`controllers.potentials.bounded_gradient_factors`.
    """
    n, m = pos_m.shape
    x = np.empty((n, n, m))
    v = np.empty((n, n, m))
    dist = np.empty((n, n))
    adj = np.empty((n, n), dtype=np.bool_)
    phi_r = np.empty((n, n))
    phi_a = np.empty((n, n))
    c = R_m * R_m / E
    num = 2.0 * (R_m * R_m + c)
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(m):
                d = pos_m[i, k] - pos_m[j, k]
                x[i, j, k] = d
                v[i, j, k] = vel_mps[i, k] - vel_mps[j, k]
                s += d * d
            r = math.sqrt(s)
            dist[i, j] = r
            e = r < R_m and r > 0.0
            if hysteresis:
                e = e and (prev_adj[i, j] or r < R_add_m)
            adj[i, j] = e
            r2 = r * r
            a = r2 + c
            b = R_m * R_m - r2 + c
            phi_r[i, j] = -num / (a * a)
            phi_a[i, j] = num / (b * b)
    return x, v, dist, adj, phi_r, phi_a


@_jit
def _cage_pair(x_ij, xs, d_star, j, p, idx, R_m, scale):
    """hat-V's terms for cage pair ``idx`` = (j, p): |e|^2 with e = x_jp - x*_jp, r = |x_jp|,
    and the denominators D1 = R - r + (R - d)^2 / scale, D2 = r + d^2 / scale
    (d = |x*_jp|, scale = H_bar + imath; :func:`controllers.potentials.cage_potential`)."""
    e2 = 0.0
    r2 = 0.0
    for c in range(x_ij.shape[2]):
        err = x_ij[j, p, c] - xs[idx, c]
        e2 += err * err
        r2 += x_ij[j, p, c] * x_ij[j, p, c]
    r = math.sqrt(r2)
    d = d_star[idx]
    return e2, r, R_m - r + (R_m - d) * (R_m - d) / scale, r + d * d / scale


@_jit
def cage_rows(x_ij, v_ij, adj, J, P, xs, d_star, to_malicious, members, s, kappa_v,
              kappa_x, R_m, scale, include_malicious, feedforward):
    """(b3) for the cage members at positions ``members`` (0..s-1), (len(members), m).

    Member k owns the pairs k*s .. k*s + s - 1 of :meth:`controllers.cage.Cage.pairs`
    (global ids J, P; desired x*_jp ``xs`` (n_pairs, m) and |x*_jp| ``d_star``);
    a pair counts when it is an edge (and, unless ``include_malicious``, when p
    is not the malicious agent). ``scale`` is H_bar + imath.
    """
    m = x_ij.shape[2]
    out = np.zeros((members.shape[0], m))
    for a in range(members.shape[0]):
        k = members[a]
        for q in range(s):
            idx = k * s + q
            j = J[idx]
            p = P[idx]
            if not adj[j, p] or (not include_malicious and to_malicious[idx]):
                continue
            e2, r, d1, d2 = _cage_pair(x_ij, xs, d_star, j, p, idx, R_m, scale)
            i1 = 1.0 / d1
            i2 = 1.0 / d2
            radial = e2 * (i1 * i1 - i2 * i2) / max(r, 1e-12)
            g = 2.0 * (i1 + i2)
            for c in range(m):
                grad = g * (x_ij[j, p, c] - xs[idx, c]) + radial * x_ij[j, p, c]
                out[a, c] -= kappa_v * v_ij[j, p, c] + kappa_x * grad
        for c in range(m):
            out[a, c] -= feedforward[c]
    return out


@_jit
def adaptive_rows(x_ij, v_ij, dist, adj, cols, phi_r, phi_a, alpha, rows, gamma, sign,
                  inv_width, dt_s, alpha_max, guard, i_f, R_m, rho_m, weight):
    """(u3) for the Layer-3 agents ``rows``, (len(rows), m); advances their gains.

    A row k sums over p with ``adj[k, p] and cols[p]``. The switch is sgn
    (``sign``) or sat(z * inv_width). The gains ``alpha`` (N, N) are advanced
    in place by forward Euler over ``dt_s`` (alpha_kp += dt gamma |v_k - v_p|_1
    for its neighbours), then projected onto alpha <= ``alpha_max`` (pass inf
    for none). With ``guard`` the force of the barrier W (module docstring of
    :mod:`controllers.adaptive`) is subtracted.
    """
    n = x_ij.shape[0]
    m = x_ij.shape[2]
    out = np.zeros((rows.shape[0], m))
    for a in range(rows.shape[0]):
        k = rows[a]
        for p in range(n):
            al = alpha[k, p]
            if adj[k, p] and cols[p]:
                ph = phi_r[k, p] + phi_a[k, p]
                l1 = 0.0
                for c in range(m):
                    z = v_ij[k, p, c]
                    if sign:
                        sw = np.sign(z)
                    else:
                        sw = min(max(z * inv_width, -1.0), 1.0)
                    out[a, c] -= al * sw + ph * x_ij[k, p, c]
                    l1 += abs(z)
                al = al + dt_s * (gamma * l1)
            alpha[k, p] = min(al, alpha_max)
        if guard:
            d = dist[k, i_f]
            dc = min(max(d, R_m + 1e-3), rho_m)
            dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
            f = dW / max(d, 1e-9)
            for c in range(m):
                out[a, c] -= f * x_ij[k, i_f, c]
    return out


@_jit
def cage_energy(x_ij, v_ij, adj, J, P, xs, d_star, to_malicious, i_f, kappa_x, R_m, scale):
    """(H) of :func:`controllers.cage.lyapunov_H` without its last (estimator) term.

    Pair (j, p) of the cage weighs kappa_x when p is the malicious agent and
    kappa_x / 2 when p is a member that is j's neighbour; plus
    |v_j - v_{i_f}|^2 / 2 per member j. ``scale`` is H_bar + imath.
    """
    m = x_ij.shape[2]
    pot = 0.0
    kin = 0.0
    for idx in range(J.shape[0]):
        j = J[idx]
        p = P[idx]
        if to_malicious[idx]:
            w = kappa_x
            for c in range(m):
                kin += v_ij[j, i_f, c] * v_ij[j, i_f, c]
        elif adj[j, p]:
            w = 0.5 * kappa_x
        else:
            continue
        e2, _, d1, d2 = _cage_pair(x_ij, xs, d_star, j, p, idx, R_m, scale)
        pot += w * (e2 / d1 + e2 / d2)
    return pot + 0.5 * kin


@_jit
def regressor(x_ij, v_ij, phi_r, phi_a, i_f, nbr):
    """C_{i_f} (m, 3) of :func:`controllers.malicious.regressor` over the agents ``nbr`` (N,) bool."""
    n = x_ij.shape[0]
    m = x_ij.shape[2]
    C = np.zeros((m, 3))
    for j in range(n):
        if nbr[j]:
            for c in range(m):
                C[c, 0] += v_ij[i_f, j, c]
                C[c, 1] += phi_a[i_f, j] * x_ij[i_f, j, c]
                C[c, 2] += phi_r[i_f, j] * x_ij[i_f, j, c]
    return C


@_jit
def estimator_step(v_F, C_F, k_hat, C, v_if, sum_dv, a, gamma, printed, dt_s):
    """One forward-Euler step of (filter1), (filter2) and (estimate), in place.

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

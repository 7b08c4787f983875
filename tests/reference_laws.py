"""The numpy formulation of the pair sums that controllers.kernels compiles: the reference
tests/test_kernels.py checks the kernels against (whole-array operations, no loops; the code
the controllers ran before the kernels, unchanged in its arithmetic)."""
from __future__ import annotations

import numpy as np

from controllers.potentials import bounded_gradient_factors, cage_gradient, cage_potential


def geometry(pos_m, vel_mps, R_m, prev_adj=None, R_add_m=None, E=1.0):
    """(x_ij, v_ij, dist, adj, phi_r, phi_a) of controllers.graph.geometry."""
    x_ij = pos_m[:, None, :] - pos_m[None, :, :]
    v_ij = vel_mps[:, None, :] - vel_mps[None, :, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", x_ij, x_ij))
    adj = (dist < R_m) & (dist > 0.0)
    if prev_adj is not None and R_add_m is not None and R_add_m < R_m:
        adj &= prev_adj | (dist < R_add_m)
    phi_r, phi_a = bounded_gradient_factors(dist, R_m, E)
    return x_ij, v_ij, dist, adj, phi_r, phi_a


def layer2_accel(x_ij, v_ij, adj, cage, kappa_v, kappa_x, R_m, H_bar, imath, feedforward,
                 include_malicious=True):
    """(b3) for every member of ``cage``, (s, m)."""
    J, P, xs, d_star, to_malicious = cage.pairs()
    s = len(cage.members)
    mask = adj[J, P]
    if not include_malicious:
        mask = mask & ~to_malicious
    grad = cage_gradient(x_ij[J, P], xs, R_m, H_bar, imath, d_star)
    per_pair = (kappa_v * v_ij[J, P] + kappa_x * grad) * mask[:, None]
    return -per_pair.reshape(-1, s, per_pair.shape[1]).sum(axis=1) - feedforward[None, :]


def switch_function(v_ij, mode, width_mps):
    if mode == "sign":
        return np.sign(v_ij)
    return np.minimum(np.maximum(v_ij * (1.0 / width_mps), -1.0), 1.0)


def guard_force(x_ij, dist, rows, i_f, R_m, rho_m, weight):
    d = dist[rows, i_f]
    dc = np.minimum(np.maximum(d, R_m + 1e-3), rho_m)
    dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
    return (dW / np.maximum(d, 1e-9))[:, None] * x_ij[rows, i_f]


def layer3_accel(x_ij, v_ij, dist, adj, phi_r, phi_a, rows, cols, alpha, gamma, switch,
                 width_mps, dt_s, alpha_max=None, guard=None):
    """(u3) for ``rows`` and the advanced gains of those rows: (u (n3, m), alpha rows (n3, N))."""
    m = (adj & cols)[rows]
    v = v_ij[rows]
    w_sw = (alpha[rows] * m)[:, :, None] * switch_function(v, switch, width_mps)
    w_x = ((phi_r[rows] + phi_a[rows]) * m)[:, :, None] * x_ij[rows]
    u = -(w_sw + w_x).sum(axis=1)
    if guard is not None:
        i_f, rho_m, weight, R_m = guard
        u -= guard_force(x_ij, dist, rows, i_f, R_m, rho_m, weight)
    a = alpha[rows] + dt_s * ((gamma * m) * np.abs(v).sum(axis=-1))
    if alpha_max is not None:
        a = np.minimum(a, alpha_max)
    return u, a


def lyapunov_H(x_ij, v_ij, adj, cage, kappa_x, R_m, H_bar, imath, k_term):
    """(H) of controllers.cage.lyapunov_H."""
    J, P, xs, d_star, to_malicious = cage.pairs()
    w = kappa_x * (to_malicious + 0.5 * (adj[J, P] & ~to_malicious))
    pot = cage_potential(x_ij[J, P], xs, R_m, H_bar, imath)
    dv = v_ij[J[to_malicious], cage.malicious]
    return float(w @ pot + 0.5 * np.sum(dv * dv) + k_term)


def regressor(x_ij, v_ij, phi_r, phi_a, i_f, nbr):
    """C_{i_f} (m, 3) of controllers.malicious.regressor."""
    w = nbr.astype(float)
    x = x_ij[i_f]
    C = np.empty((x.shape[1], 3))
    C[:, 0] = w @ v_ij[i_f]
    C[:, 1] = (w * phi_a[i_f]) @ x
    C[:, 2] = (w * phi_r[i_f]) @ x
    return C


def estimator_step(v_F, C_F, k_hat, C, v_if, sum_dv, a, gamma, sign, dt_s):
    """One Euler step of (filter1), (filter2), (estimate): the new (v_F, C_F, k_hat)."""
    dv_F = -a * v_F + a * v_if
    dC_F = -a * C_F + C
    cross = gamma @ (C.T @ sum_dv)
    if sign == "printed":
        cross = -cross
    fit = gamma @ (C_F.T @ (C_F @ k_hat + v_if - v_F))
    return v_F + dt_s * dv_F, C_F + dt_s * dC_F, k_hat + dt_s * (cross - fit)

"""The Layer-3 distributed adaptive controller (u3).

.. math::
    u_k = -\\sum_{p\\in\\mathcal N(k)} \\alpha_{kp}\\,\\mathrm{sgn}(v_k - v_p)
          - \\sum_{p\\in\\mathcal N(k)} \\nabla_{x_k} V_{kp}(|x_{kp}|),
    \\qquad \\dot\\alpha_{kp} = \\gamma_{kp} |v_k - v_p|_1

``sgn`` acts element-wise. Two implementation options, both documented in
docs/paper_notes.md:

* ``switch="sign"`` is the literal discontinuous law; sampled at any finite
  rate it chatters, and since :math:`|v_k - v_p|_1` never reaches zero the
  gains :math:`\\alpha_{kp}` then grow without bound.
* ``switch="sat"`` replaces sgn(z) by sat(z / w) with a boundary layer of
  width w (m/s), the standard continuous approximation of sliding-mode
  control; outside the layer it equals the literal law.
* ``switch="sat-sampled"`` widens agent k's boundary layer with its gains,
  :math:`w_k = \\max(w, 2\\,dt \\sum_p \\alpha_{kp})`: inside the layer (u3) is the linear
  consensus :math:`-\\sum_p (\\alpha_{kp}/w_k)(v_k - v_p)`, and sampled at dt it is stable
  only while :math:`dt \\sum_p \\alpha_{kp}/w_k < 1` (Gershgorin; with the factor 2 each
  row of :math:`I - dt L` is nonnegative with its diagonal >= 1/2). With ``"sat"`` the
  gains grow (:math:`|v_k - v_p|_1` never reaches zero) until that fails, and the flock
  chatters apart: alpha 16 -> 58 m/s^2 and the velocity spread 0.07 -> 0.31 m/s over
  150 s on paper_13uav's Layer 2 turned and 10 % off regular (docs/generality.md). It
  needs only agent k's own gains. Outside the layer it is the literal law.

``guard`` (radius rho > R, m, or None) keeps the proof's assumption that the
malicious agent's neighbour set stays Layer 2: Layer-3 agents then leave the
malicious agent out of their neighbour sums and are repelled from its
sensing disc by the barrier

.. math::
    W(d) = w_g \\frac{(\\rho - d)^2}{d - R},\\quad R < d < \\rho;
    \\qquad W = 0,\\ d \\ge \\rho

which is unbounded at d = R and C^1 at d = rho.

``pair_weight`` (opt-in, ``[layer3].degree_normalised_ref``) scales both pair terms of
the pair (k, p) by the symmetric weight

.. math::
    w_{kp} = \\frac{2 s_{ref}}{|\\mathcal N_k(0)| + |\\mathcal N_p(0)|}

fixed from the degrees at t = 0, so that an agent's summed gain does not grow with its
neighbour count; w_kp = w_pk keeps the pair forces symmetric. The gains' law
:math:`\\dot\\alpha_{kp}` is not weighted.
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .graph import Geometry
from .neighbours import SparseGeometry

__all__ = ["SWITCHES", "adaptive_rows", "adaptive_rows_sparse", "guard_force", "layer3_accel",
           "layer3_accel_reference", "switch_code"]

#: the switch options of (u3), and their codes in the kernels
SWITCHES = ("sign", "sat", "sat-sampled")
_SWITCH_CODE = {"sat": 0, "sign": 1, "sat-sampled": 2}


def switch_code(switch: str) -> int:
    """The kernels' code of a switch option (:data:`SWITCHES`)."""
    if switch not in _SWITCH_CODE:
        raise ValueError(f"unknown switch {switch!r}; choose one of {', '.join(SWITCHES)}")
    return _SWITCH_CODE[switch]


def layer3_accel(geo: Geometry, rows: np.ndarray, cols: np.ndarray, alpha: np.ndarray,
                 gamma: float, R_m: float, E: float, switch: str, width_mps: float,
                 dt_s: float, alpha_max_mps2: float | None = None, guard=None,
                 clamped: np.ndarray | None = None, pair_weight=None) -> np.ndarray:
    r"""(u3) for the Layer-3 agents ``rows``; advances their gains alpha in place.

    Parameters
    ----------
    rows : (n3,) int ids of Layer-3 agents.
    cols : (N,) bool, the agents Layer 3 may count as neighbours (all but the
        malicious agent when the guard is on); agent k sums over
        ``geo.adj[k] & cols``.
    alpha : (N, N) adaptive gains alpha_kp. Rows ``rows`` are advanced by one
        forward-Euler step of :math:`\dot\alpha_{kp} = \gamma |v_k - v_p|_1`
        over ``dt_s`` (neighbours only), then projected onto
        :math:`\alpha_{kp} \le` ``alpha_max_mps2`` when it is set.
    switch : "sign", "sat" or "sat-sampled" (module docstring), ``width_mps`` the
        boundary layer (sat-sampled: its least width).
    guard : None, or (i_f, rho_m, weight) for the barrier W (module docstring);
        inside the sensing disc (d <= R, reachable only by a step that jumps the
        barrier) its force is that at d = R + 1e-3 m, pointing outwards.
    clamped : (N,) bool, for a :class:`controllers.neighbours.SparseGeometry` only: the
        rows of alpha already projected whole (set here; the caller keeps it from one
        call to the next). A row's first evaluation projects all its N gains, as the
        all-pairs kernel does at every evaluation; later ones only the candidates'
        (the others are unchanged since, so already projected). None: every row whole.
    pair_weight : None (w_kp = 1, the paper's law), or (s_ref, deg0) with deg0 (N,) the
        agents' neighbour counts at t = 0: both pair terms of (k, p) are multiplied by
        w_kp = 2 s_ref / (deg0[k] + deg0[p]) (module docstring).

    Returns
    -------
    (n3, m) accelerations, m/s^2, computed by the kernel :func:`adaptive_rows`
    with the gains before this step's update.
    """
    mode = switch_code(switch)
    n = geo.n if isinstance(geo, SparseGeometry) else geo.adj.shape[0]
    rows = np.asarray(rows, dtype=np.intp)
    # the kernel does not check its indices, nor alpha's writes
    if alpha.shape != (n, n) or alpha.dtype != np.float64 or not alpha.flags.c_contiguous:
        raise ValueError(f"alpha must be a C-contiguous float64 ({n}, {n}) array")
    if np.shape(cols) != (n,):
        raise ValueError(f"cols must be ({n},), got {np.shape(cols)}")
    if rows.size and not (0 <= rows.min() and rows.max() < n):
        raise ValueError(f"rows must be agent ids 0..{n - 1}, got {rows}")
    i_f, rho_m, weight = (0, math.inf, 0.0) if guard is None else guard
    a_max = math.inf if alpha_max_mps2 is None else float(alpha_max_mps2)
    s_ref, deg0 = (0.0, np.zeros(n)) if pair_weight is None else pair_weight
    deg0 = np.ascontiguousarray(deg0, dtype=np.float64)
    if deg0.shape != (n,):
        raise ValueError(f"pair_weight degrees must be ({n},), got {deg0.shape}")
    if isinstance(geo, SparseGeometry) and (geo.R_m, geo.E) == (R_m, E):
        if clamped is None:
            clamped = np.zeros(n, dtype=bool)
        elif np.shape(clamped) != (n,):
            raise ValueError(f"clamped must be ({n},), got {np.shape(clamped)}")
        return adaptive_rows_sparse(geo.pos_m, geo.indptr, geo.indices, geo.x, geo.v,
                                    geo.edge, np.ascontiguousarray(cols, dtype=bool),
                                    geo.phi_r, geo.phi_a, alpha, clamped, rows, float(gamma),
                                    mode, 1.0 / width_mps, float(dt_s), a_max,
                                    guard is not None, int(i_f), float(R_m), float(rho_m),
                                    float(weight), float(s_ref), deg0)
    phi_r, phi_a = geo.factors(R_m, E)
    return adaptive_rows(geo.x_ij, geo.v_ij, geo.dist_m, geo.adj,
                         np.ascontiguousarray(cols, dtype=bool), phi_r, phi_a, alpha,
                         rows, float(gamma), mode,
                         1.0 / width_mps, float(dt_s), a_max, guard is not None, int(i_f),
                         float(R_m), float(rho_m), float(weight), float(s_ref), deg0)


@jit
def _pair_weight(s_ref, deg_k, deg_p):
    """2 s_ref / (deg_k + deg_p); 1.0 (the unweighted law, to the bit) when s_ref <= 0."""
    if s_ref > 0.0:
        return 2.0 * s_ref / (deg_k + deg_p)
    return 1.0


@jit
def _sampled_inv_width(k, adj, cols, alpha, inv_width, dt_s, s_ref, deg0):
    """1 / w_k of ``switch="sat-sampled"``: w_k = max(w, 2 dt sum_p w_kp alpha_kp) over row
    k's neighbours, with its gains before the step (module docstring)."""
    gain = 0.0
    for p in range(adj.shape[0]):
        if adj[k, p] and cols[p]:
            gain += _pair_weight(s_ref, deg0[k], deg0[p]) * alpha[k, p]
    return 1.0 / max(1.0 / inv_width, 2.0 * dt_s * gain)


@jit
def _sampled_inv_width_sparse(k, q, qe, indices, edge, cols, alpha, inv_width, dt_s, s_ref,
                              deg0):
    """:func:`_sampled_inv_width` over row k's candidate pairs q .. qe - 1 (CSR)."""
    gain = 0.0
    for qq in range(q, qe):
        p = indices[qq]
        if edge[qq] and cols[p]:
            gain += _pair_weight(s_ref, deg0[k], deg0[p]) * alpha[k, p]
    return 1.0 / max(1.0 / inv_width, 2.0 * dt_s * gain)


@jit
def adaptive_rows(x_ij, v_ij, dist, adj, cols, phi_r, phi_a, alpha, rows, gamma, mode,
                  inv_width, dt_s, alpha_max, guard, i_f, R_m, rho_m, weight, s_ref, deg0):
    """Kernel of :func:`layer3_accel`: (u3) for the agents ``rows``; advances their gains.

    A row k sums over p with ``adj[k, p] and cols[p]``. The switch (``mode``, the code of
    :func:`switch_code`) is sat(z * inv_width) (0), sgn (1), or sat(z / w_k) with
    w_k = max(1 / inv_width, 2 dt sum_p w_kp alpha_kp) over the gains before the step
    (2). The gains ``alpha`` (N, N) are advanced
    in place by forward Euler over ``dt_s`` (alpha_kp += dt gamma |v_k - v_p|_1
    for its neighbours), then projected onto alpha <= ``alpha_max`` (pass inf
    for none). With ``guard`` the force of the barrier W (module docstring) is
    subtracted. With ``s_ref > 0`` the pair terms of (k, p) are multiplied by
    2 s_ref / (deg0[k] + deg0[p]). Returns (len(rows), m).
    """
    n = x_ij.shape[0]
    m = x_ij.shape[2]
    out = np.zeros((rows.shape[0], m))
    for a in range(rows.shape[0]):
        k = rows[a]
        iw = inv_width if mode != 2 else _sampled_inv_width(k, adj, cols, alpha, inv_width,
                                                            dt_s, s_ref, deg0)
        for p in range(n):
            al = alpha[k, p]
            if adj[k, p] and cols[p]:
                ph = phi_r[k, p] + phi_a[k, p]
                w = _pair_weight(s_ref, deg0[k], deg0[p])
                l1 = 0.0
                for c in range(m):
                    z = v_ij[k, p, c]
                    if mode == 1:
                        sw = np.sign(z)
                    else:
                        sw = min(max(z * iw, -1.0), 1.0)
                    out[a, c] -= w * (al * sw + ph * x_ij[k, p, c])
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


@jit
def adaptive_rows_sparse(pos_m, indptr, indices, x, v, edge, cols, phi_r, phi_a, alpha,
                         clamped, rows, gamma, mode, inv_width, dt_s, alpha_max, guard, i_f,
                         R_m, rho_m, weight, s_ref, deg0):
    """:func:`adaptive_rows` over the candidate pairs (CSR ``indptr``, ``indices``; per
    pair x, v (nnz, m), ``edge``, phi_r, phi_a (nnz,)); the same result to the bit.

    Row k sums its edges p with ``cols[p]`` in increasing p, as the all-pairs kernel
    does. Its gains alpha[k] are projected whole at its first evaluation
    (``clamped[k]`` False, then set True), afterwards only at its candidates.
    """
    n = alpha.shape[0]
    m = x.shape[1]
    out = np.zeros((rows.shape[0], m))
    for a in range(rows.shape[0]):
        k = rows[a]
        full = not clamped[k]
        q = indptr[k]
        qe = indptr[k + 1]
        iw = inv_width if mode != 2 else _sampled_inv_width_sparse(
            k, q, qe, indices, edge, cols, alpha, inv_width, dt_s, s_ref, deg0)
        for t in range(n if full else qe - q):
            if full:                      # every p, the candidates met on the way
                p = t
                cand = q < qe and indices[q] == p
            else:                         # the candidates only
                p = indices[q]
                cand = True
            al = alpha[k, p]
            if cand:
                if edge[q] and cols[p]:
                    ph = phi_r[q] + phi_a[q]
                    w = _pair_weight(s_ref, deg0[k], deg0[p])
                    l1 = 0.0
                    for c in range(m):
                        z = v[q, c]
                        if mode == 1:
                            sw = np.sign(z)
                        else:
                            sw = min(max(z * iw, -1.0), 1.0)
                        out[a, c] -= w * (al * sw + ph * x[q, c])
                        l1 += abs(z)
                    al = al + dt_s * (gamma * l1)
                q += 1
            alpha[k, p] = min(al, alpha_max)
        clamped[k] = True
        if guard:   # the barrier W, the pair (k, i_f) from positions as pair_geometry does
            d2 = 0.0
            for c in range(m):
                dx = pos_m[k, c] - pos_m[i_f, c]
                d2 += dx * dx
            d = math.sqrt(d2)
            dc = min(max(d, R_m + 1e-3), rho_m)
            dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
            f = dW / max(d, 1e-9)
            for c in range(m):
                out[a, c] -= f * (pos_m[k, c] - pos_m[i_f, c])
    return out


def guard_force(geo, rows: np.ndarray, i_f: int, R_m: float, rho_m: float,
                 weight: float) -> np.ndarray:
    """(len(rows), m) the barrier force of W on the agents ``rows`` from malicious agent
    ``i_f``, m/s^2, the kernel's formula (:func:`adaptive_rows`), to subtract from their
    (u3); for the malicious agents after the first, whose guard the kernel does not hold."""
    if isinstance(geo, SparseGeometry):
        x = geo.pos_m[rows] - geo.pos_m[i_f]
        d = np.sqrt(np.sum(x * x, axis=1))
    else:
        x, d = geo.x_ij[rows, i_f], geo.dist_m[rows, i_f]
    dc = np.minimum(np.maximum(d, R_m + 1e-3), rho_m)
    dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
    return (dW / np.maximum(d, 1e-9))[:, None] * x


def _switch_reference(v_ij, switch, width_mps, dt_s=None, gains=None):
    """sgn or sat of v_ij (n3, N, m); sat-sampled: each row's width from ``gains`` (n3,)."""
    if switch == "sign":
        return np.sign(v_ij)
    inv = 1.0 / width_mps
    if switch == "sat-sampled":
        inv = (1.0 / np.maximum(width_mps, 2.0 * dt_s * gains))[:, None, None]
    return np.minimum(np.maximum(v_ij * inv, -1.0), 1.0)


def _guard_force_reference(geo, rows, i_f, R_m, rho_m, weight):
    d = geo.dist_m[rows, i_f]
    dc = np.minimum(np.maximum(d, R_m + 1e-3), rho_m)
    dW = (-weight) * (rho_m - dc) * (rho_m + dc - 2.0 * R_m) / ((dc - R_m) * (dc - R_m))
    return (dW / np.maximum(d, 1e-9))[:, None] * geo.x_ij[rows, i_f]


def layer3_accel_reference(geo: Geometry, rows, cols, alpha, gamma, R_m, E, switch, width_mps,
                           dt_s, alpha_max_mps2=None, guard=None, pair_weight=None):
    """The numpy formulation of :func:`layer3_accel` (same arguments), without side effects.

    Returns (u (n3, m), the advanced gains of those rows (n3, N)); ``alpha`` is not changed.
    """
    rows = np.asarray(rows, dtype=np.intp)
    phi_r, phi_a = geo.factors(R_m, E)
    m = (geo.adj & cols)[rows]
    v = geo.v_ij[rows]
    if pair_weight is None:
        wp = np.ones_like(alpha[rows])
    else:
        s_ref, deg0 = pair_weight
        deg0 = np.asarray(deg0, dtype=np.float64)
        wp = 2.0 * s_ref / (deg0[rows][:, None] + deg0[None, :])
    gains = (wp * alpha[rows] * m).sum(axis=1)
    w_sw = (alpha[rows] * m)[:, :, None] * _switch_reference(v, switch, width_mps, dt_s, gains)
    w_x = ((phi_r[rows] + phi_a[rows]) * m)[:, :, None] * geo.x_ij[rows]
    if pair_weight is None:
        u = -(w_sw + w_x).sum(axis=1)
    else:
        s_ref, deg0 = pair_weight
        deg0 = np.asarray(deg0, dtype=np.float64)
        w = 2.0 * s_ref / (deg0[rows][:, None] + deg0[None, :])
        u = -(w[:, :, None] * (w_sw + w_x)).sum(axis=1)
    if guard is not None:
        i_f, rho_m, weight = guard
        u -= _guard_force_reference(geo, rows, i_f, R_m, rho_m, weight)
    a = alpha[rows] + dt_s * ((gamma * m) * np.abs(v).sum(axis=-1))
    if alpha_max_mps2 is not None:
        a = np.minimum(a, alpha_max_mps2)
    return u, a

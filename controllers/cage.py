"""The Layer-2 geometric "cage" controller (b3), its desired configuration
(Lemma 1: (bb1)-(b1)) and the energy function H of (H).

The desired cage (``shape="regular"``, the paper's) is a regular s-gon of radius
delta_bar centred on the malicious agent, in the horizontal plane, with its vertices
assigned to the neighbours in order of their initial bearing and rotated to fit those
bearings in the least-squares sense. ``shape="start"`` holds the cage where it starts
instead: the desired offsets are the members' offsets from the malicious agent at t = 0
(docs/generality.md: from a balance point among an irregular Layer 2, the regular cage
moves the malicious agent relative to Layer 2's centroid, and the non-reciprocal terms of
(b3) turn that into a common velocity change of the whole swarm).
In R^3 (positions (N, 3)) the regular shape is the configuration of
:mod:`controllers.cage3d` instead (a tetrahedron, an octahedron or a balanced set on the
sphere around the malicious agent, fitted to the initial offsets by a rotation and an
assignment); the 2-D construction and the kernels below are the same for every dimension.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._jit import jit
from .graph import Geometry
from .potentials import cage_gradient, cage_potential

__all__ = [
    "Cage",
    "cage_bound_H_bar",
    "cage_energy",
    "cage_rows",
    "layer2_accel",
    "layer2_accel_reference",
    "lyapunov_H",
    "lyapunov_H_reference",
    "make_cage",
    "SHAPES",
]

#: the desired configurations :func:`make_cage` builds
SHAPES = ("regular", "start")


@dataclass(frozen=True)
class Cage:
    """The desired configuration of Layers 1-2.

    Attributes
    ----------
    malicious : id of the malicious agent i_f.
    members : (s,) ids of its neighbours (Layer 2), in vertex order.
    offsets_m : (s, m) desired :math:`x^*_{j i_f} = x_j - x_{i_f}`, m (ENU).
    radius_m : delta_bar, m (``shape="start"``: the members' mean desired distance).
    shape : "regular" (Lemma 1's (bb1)-(b1)) or "start" (the offsets at t = 0).
    """

    malicious: int
    members: tuple[int, ...]
    offsets_m: np.ndarray
    radius_m: float
    shape: str = "regular"

    def regressor_at_rest(self, R_m: float, E: float) -> np.ndarray | None:
        """C* (m, 3): the regressor (dyif) of the malicious agent at the desired configuration
        with equal velocities, None for the regular shape (there every column vanishes,
        Lemma 1: C_v = 0 and C_a, C_r are multiples of sum_j x*_j = 0).

        For ``shape="start"`` only the true combination C* k vanishes (the malicious agent is
        at rest there); its Layer 2 then uses C - C* in place of C (controllers.swarm), the
        same malicious dynamics v_if' = -(C - C*) k, whose columns all vanish at the desired
        configuration, so that the feed-forward -(C - C*) k_hat is no force on the cage there
        whatever k_hat is.
        """
        if self.shape == "regular":
            return None
        from .potentials import bounded_gradient_factors

        d = -np.asarray(self.offsets_m, dtype=float)        # x_if - x_j at the desired place
        r = np.sqrt(np.sum(d * d, axis=1))
        phi_r, phi_a = bounded_gradient_factors(r, R_m, E)
        out = np.zeros((d.shape[1], 3))
        out[:, 1] = (phi_a[:, None] * d).sum(axis=0)
        out[:, 2] = (phi_r[:, None] * d).sum(axis=0)
        return out

    def desired_distances(self, ids) -> float | np.ndarray:
        """|x*_{j i_f}| of the members ``ids`` in that order, m: delta_bar itself for the
        regular shape (every member's, the float the containment error has always used),
        else an (len(ids),) array."""
        if self.shape == "regular":
            return float(self.radius_m)
        d = dict(zip(self.members, np.sqrt(np.sum(self.offsets_m ** 2, axis=1))))
        return np.array([d[int(j)] for j in ids])

    @property
    def group(self) -> list[int]:
        """V_g = {i_f} + N(i_f): the malicious agent first, then the members."""
        return [self.malicious, *self.members]

    def group_offsets(self) -> np.ndarray:
        """(s+1, m) desired positions of V_g relative to i_f (row 0 is zero)."""
        return np.vstack([np.zeros((1, self.offsets_m.shape[1])), self.offsets_m])

    def pairs(self):
        """Cached (j, p) pairs of (b3), p in V_g, p != j, for every member j.

        Returns (J, P, xs, d, to_malicious): global ids J, P (n_pairs,), member
        k's pairs at k*s .. k*s + s - 1; desired x*_jp (n_pairs, m); |x*_jp|
        (n_pairs,); whether p is the malicious agent.
        """
        cache = self.__dict__.get("_pairs")
        if cache is None:
            g = self.group
            xs_all = self.desired_relative()
            jl, pl = zip(*[(a, b) for a in range(1, len(g)) for b in range(len(g)) if a != b])
            jl, pl = np.array(jl), np.array(pl)
            xs = xs_all[jl, pl]
            cache = (np.array(g)[jl], np.array(g)[pl], xs,
                     np.sqrt(np.sum(xs * xs, axis=-1)), pl == 0)
            object.__setattr__(self, "_pairs", cache)
        return cache

    def desired_relative(self) -> np.ndarray:
        """(s+1, s+1, m) :math:`x^*_{ij} = x^*_i - x^*_j` over V_g."""
        off = self.group_offsets()
        return off[:, None, :] - off[None, :, :]


def make_cage(pos_m: np.ndarray, malicious: int, members, radius_m: float,
              shape: str = "regular") -> Cage:
    """Regular polygon of radius ``radius_m`` around ``malicious`` fitted to bearings.

    ``shape="start"``: the members' offsets in ``pos_m`` instead (any m; members in
    ascending id order; ``radius_m`` unused); the malicious agent must be at rest there
    for it to be a configuration that contains it (cosim checks it at load).

    Satisfies (bb1) :math:`|x^*_{i_fj}| = \\bar\\delta` and (b1)
    :math:`\\sum_j x^*_{i_fj} = 0` by construction. Vertex k of the sorted
    neighbours sits at angle :math:`\\theta_0 + 2\\pi k/s`, with
    :math:`\\theta_0` the circular mean of :math:`\\beta_k - 2\\pi k/s`
    (the rotation minimising the bearing misfit).

    Parameters
    ----------
    pos_m : (N, m) initial positions, m; m = 3 builds the cage of
        :func:`controllers.cage3d.make_cage_3d` instead.
    members : ids of N(i_f) at t = 0 (at least 2, Assumption 3).
    """
    if shape not in SHAPES:
        raise ValueError(f"cage shape must be one of {SHAPES}, got {shape!r}")
    if shape == "start":
        ids = sorted(int(j) for j in members)
        if len(ids) < 2:
            raise ValueError("a cage needs at least two neighbours (Assumption 3)")
        off = np.array(pos_m[ids] - pos_m[malicious], dtype=float)
        return Cage(int(malicious), tuple(ids), off,
                    float(np.mean(np.sqrt(np.sum(off * off, axis=1)))), "start")
    if pos_m.shape[1] == 3:
        from .cage3d import make_cage_3d

        return make_cage_3d(pos_m, malicious, members, radius_m)
    members = [int(j) for j in members]
    s = len(members)
    if s < 2:
        raise ValueError("a cage needs at least two neighbours (Assumption 3)")
    rel = pos_m[members] - pos_m[malicious]
    bearings = np.arctan2(rel[:, 1], rel[:, 0])
    order = np.argsort(bearings)
    slots = 2.0 * np.pi * np.arange(s) / s
    diff = bearings[order] - slots
    theta0 = np.arctan2(np.mean(np.sin(diff)), np.mean(np.cos(diff)))
    angles = theta0 + slots
    offsets = np.zeros((s, pos_m.shape[1]))
    offsets[:, 0] = radius_m * np.cos(angles)
    offsets[:, 1] = radius_m * np.sin(angles)
    return Cage(malicious, tuple(members[i] for i in order), offsets, float(radius_m))


def _bound_hatV(x_ij, x_star, R_m):
    """hat-V'(0) of (barH): hat-V without the H_bar-dependent terms (an upper bound)."""
    e2 = np.sum((x_ij - x_star) ** 2, axis=-1)
    r = np.linalg.norm(x_ij, axis=-1)
    return e2 / (R_m - r) + e2 / r


def cage_bound_H_bar(pos_m, vel_mps, cage: Cage, adj, R_m, kappa_x, gamma_inv_max,
                     k_bound, k_hat0) -> float:
    """The bound H_bar of (barH) from the initial state.

    .. math::
        \\bar H = \\sum_{j} \\Big(\\kappa_x \\hat V'_{ji_f}(0)
        + \\frac{\\kappa_x}{2}\\sum_{i} \\hat V'_{ji}(0)
        + \\tfrac12 |v_j(0) - v_{i_f}(0)|^2\\Big)
        + \\tfrac12 \\lambda_{\\max}(\\Gamma_k^{-1}) \\sum_q (\\bar k_q + |\\hat k_q(0)|)^2
    """
    g = cage.group
    xs = cage.desired_relative()
    x = pos_m[g][:, None, :] - pos_m[g][None, :, :]
    a = adj[np.ix_(g, g)]
    total = 0.0
    for jj in range(1, len(g)):
        total += kappa_x * _bound_hatV(x[jj, 0], xs[jj, 0], R_m)
        for ii in range(1, len(g)):
            if ii != jj and a[jj, ii]:
                total += 0.5 * kappa_x * _bound_hatV(x[jj, ii], xs[jj, ii], R_m)
        dv = vel_mps[g[jj]] - vel_mps[g[0]]
        total += 0.5 * float(dv @ dv)
    kb = np.asarray(k_bound, float) + np.abs(np.asarray(k_hat0, float))
    return float(total + 0.5 * gamma_inv_max * float(kb @ kb))


def layer2_accel(geo: Geometry, cage: Cage, kappa_v: float, kappa_x: float, R_m: float,
                 H_bar: float, imath: float, feedforward: np.ndarray,
                 include_malicious: bool = True, members=None) -> np.ndarray:
    """The geometric configuration controller (b3) for every Layer-2 agent.

    .. math::
        u_j = -\\kappa_v \\sum_{p} (v_j - v_p)
              - \\kappa_x \\sum_{p} \\nabla_{x_j} \\hat V_{jp}(x_{jp})
              - C_{i_f} \\hat k,
        \\qquad p \\in \\mathcal N(j) \\cap \\mathcal V_g

    The proof of Theorem 1 ((b5) and the end of Part A) sums over
    :math:`\\mathcal N(j) \\cap \\mathcal V_g`, which includes the malicious
    agent; (b3) as printed sums over :math:`\\mathcal V_l` (Layer 2 only).
    ``include_malicious=False`` gives the printed version.

    Parameters
    ----------
    feedforward : (m,) the compensation :math:`C_{i_f}\\hat k`, m/s^2.
    members : optional positions k (0..s-1) in ``cage.members`` to evaluate;
        default all. The result for a member does not depend on which others
        are evaluated with it, to the last bit (the kernel sums each member's own
        s pairs in order, :func:`cage_rows`): a controller process
        that evaluates only its own UAV gets what the whole-swarm evaluation gets.

    Returns
    -------
    (len(members), m) accelerations of those members in order (default: all
    of ``cage.members``), m/s^2.
    """
    J, P, xs, d_star, to_malicious = cage.pairs()
    s = len(cage.members)
    rows = np.arange(s) if members is None else np.asarray(members, dtype=np.intp)
    if rows.size and not (0 <= rows.min() and rows.max() < s):   # unchecked in the kernel
        raise ValueError(f"members must be positions 0..{s - 1} in cage.members, got {rows}")
    return cage_rows(geo.x_ij, geo.v_ij, geo.adj, J, P, xs, d_star, to_malicious, rows, s,
                     float(kappa_v), float(kappa_x), float(R_m), float(H_bar + imath),
                     bool(include_malicious), np.asarray(feedforward, dtype=float))


def lyapunov_H(geo: Geometry, cage: Cage, kappa_x: float, R_m: float, H_bar: float,
               imath: float, k_term: float) -> float:
    """The energy function (H) of Layers 1-2.

    .. math::
        H = \\kappa_x \\sum_j \\hat V_{j i_f}
          + \\frac{\\kappa_x}{2}\\sum_j
            \\sum_{i\\in\\mathcal N(i_f)\\cap\\mathcal N(j)} \\hat V_{ji}
          + \\tfrac12 \\sum_j |v_j - v_{i_f}|^2 + \\tfrac12 \\tilde k^T \\Gamma_k^{-1} \\tilde k

    ``k_term`` is the last term (from the estimator). Evaluated over the pairs
    (j, p) of :meth:`Cage.pairs` (the kernel :func:`cage_energy`):
    weight 1 for p = i_f, 1/2 for a member p that is j's neighbour, 0 otherwise.
    """
    J, P, xs, d_star, to_malicious = cage.pairs()
    return cage_energy(geo.x_ij, geo.v_ij, geo.adj, J, P, xs, d_star, to_malicious,
                       int(cage.malicious), float(kappa_x), float(R_m),
                       float(H_bar + imath)) + float(k_term)


# ---------------------------------------------------------------- kernels and their reference
@jit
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


@jit
def cage_rows(x_ij, v_ij, adj, J, P, xs, d_star, to_malicious, members, s, kappa_v,
              kappa_x, R_m, scale, include_malicious, feedforward):
    """Kernel of :func:`layer2_accel`: (b3) for the members at positions ``members`` (0..s-1).

    Member k owns the pairs k*s .. k*s + s - 1 of :meth:`Cage.pairs` (global
    ids J, P; desired x*_jp ``xs`` (n_pairs, m) and |x*_jp| ``d_star``); a pair
    counts when it is an edge (and, unless ``include_malicious``, when p is not
    the malicious agent). ``scale`` is H_bar + imath. Returns (len(members), m).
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


@jit
def cage_energy(x_ij, v_ij, adj, J, P, xs, d_star, to_malicious, i_f, kappa_x, R_m, scale):
    """Kernel of :func:`lyapunov_H`: (H) without its last (estimator) term.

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


def layer2_accel_reference(geo: Geometry, cage: Cage, kappa_v: float, kappa_x: float,
                           R_m: float, H_bar: float, imath: float, feedforward: np.ndarray,
                           include_malicious: bool = True) -> np.ndarray:
    """The numpy formulation of :func:`layer2_accel` (every member), (s, m)."""
    J, P, xs, d_star, to_malicious = cage.pairs()
    s = len(cage.members)
    mask = geo.adj[J, P]
    if not include_malicious:
        mask = mask & ~to_malicious
    grad = cage_gradient(geo.x_ij[J, P], xs, R_m, H_bar, imath, d_star)
    per_pair = (kappa_v * geo.v_ij[J, P] + kappa_x * grad) * mask[:, None]
    return -per_pair.reshape(-1, s, per_pair.shape[1]).sum(axis=1) - feedforward[None, :]


def lyapunov_H_reference(geo: Geometry, cage: Cage, kappa_x: float, R_m: float, H_bar: float,
                         imath: float, k_term: float) -> float:
    """The numpy formulation of :func:`lyapunov_H`."""
    J, P, xs, _, to_malicious = cage.pairs()
    w = kappa_x * (to_malicious + 0.5 * (geo.adj[J, P] & ~to_malicious))
    pot = cage_potential(geo.x_ij[J, P], xs, R_m, H_bar, imath)
    dv = geo.v_ij[J[to_malicious], cage.malicious]
    return float(w @ pot + 0.5 * np.sum(dv * dv) + k_term)

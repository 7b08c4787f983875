"""The paper's law on states predicted over a known control delay (``paper-predict``).

When the set-point computed from the state sampled at step n reaches the plant D control
periods later (``[sim].delay_steps``, :mod:`cosim.loop.delay`), the law of
:mod:`controllers.paper` acts on a state D periods old. This variant evaluates it on the
state predicted for the time its set-point will start to be applied, :math:`t_n + D T`
(T the control period): a state predictor over a known delay, the standard remedy.

Each normal agent i makes its own prediction (local ENU; positions m, velocities m/s):

- every other agent j (its neighbours, the malicious agent) at constant velocity, from
  its last measured state:

  .. math:: \\hat x_j = x_j + D T v_j, \\qquad \\hat v_j = v_j

- itself, from its measured state and the D set-points it has sent that are still in
  the pipe, :math:`a_0` (computed at step n - D, applied over [n, n+1)) to
  :math:`a_{D-1}` (computed at step n - 1), each held for one period (zero-order hold,
  exact for a double integrator):

  .. math:: \\hat v_i = v_i + T \\sum_{k=0}^{D-1} a_k, \\qquad
            \\hat x_i = x_i + D T v_i + T^2 \\sum_{k=0}^{D-1} (D - k - \\tfrac12)\\, a_k

  (:func:`predict_states`). The pipe starts with zero accelerations, as the delay line
  does, and holds the set-points as the link carries them (rounded to float32, as
  :func:`cosim.loop.runloop.setpoint_precision` does).

The paper's law, (b3) for Layer 2 and (u3) for Layer 3, is then evaluated for agent i's
row on agent i's predicted state: the pair geometry of the predicted positions and
velocities, its sensing graph recomputed there with the edge hysteresis of
:mod:`controllers.graph` taking the measured graph as the previous one (an edge
predicted at R or beyond is not used; a new one needs the edge-creation radius). Every
row has its own prediction, so the rows are its own: row i of the pair geometry the law reads is
agent i's view (:func:`predicted_geometry`; the laws' kernels read only their own row,
:func:`controllers.cage.cage_rows`, :func:`controllers.adaptive.adaptive_rows`), so
one evaluation serves every agent, and a row does not depend on which other rows are
evaluated. :func:`predicted_geometry_reference` builds each agent's whole predicted
geometry with :func:`controllers.graph.geometry` and keeps its row.

Not predicted: Layer 2's feed-forward :math:`C_{i_f}\\hat k` is the estimator's at the
measured state (the estimator runs in :class:`controllers.swarm.SwarmController`, on
measurements), the malicious agent keeps its own (a3) on the measured state, and a
flight computer's command limit or inner-loop lag is not modelled. The positions are
taken from the measured pair geometry (relative to agent 0; the law depends on
differences only).

D and T come from the configuration, ``cfg.delay_steps`` and ``cfg.control_period_s``
(a scenario's ``[sim].delay_steps`` and ``1 / [sim].control_rate_hz``). With D = 0 the
law is :class:`controllers.paper.PaperLaw` itself: the same result to the bit.
"""
from __future__ import annotations

import numpy as np

from .graph import Geometry, geometry
from .law import LawSample, LawSetup
from .paper import PaperLaw
from .potentials import bounded_gradient_factors

__all__ = ["PredictivePaperLaw", "predict_states", "predicted_geometry",
           "predicted_geometry_reference"]


def predict_states(pos_m: np.ndarray, vel_mps: np.ndarray, agent: int,
                   pipe_mps2: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Agent ``agent``'s prediction of the swarm's state D periods ahead (module docstring).

    Parameters
    ----------
    pos_m, vel_mps : (N, m) measured positions (m) and velocities (m/s), ENU.
    agent : the predicting agent i.
    pipe_mps2 : (D, m) agent i's set-points still in the pipe, m/s^2, oldest first
        (row k is applied over the period from n + k to n + k + 1); D = 0 rows: no delay.
    period_s : the control period T, s.

    Returns
    -------
    (N, m) predicted positions and (N, m) predicted velocities (new arrays).
    """
    pipe = np.asarray(pipe_mps2, dtype=float)
    d = pipe.shape[0]
    horizon_s = d * period_s
    pos = pos_m + horizon_s * vel_mps
    vel = np.array(vel_mps, dtype=float, copy=True)
    if d:
        weights = d - np.arange(d) - 0.5                     # (D,) D - k - 1/2
        vel[agent] += period_s * pipe.sum(axis=0)
        pos[agent] += period_s**2 * (weights @ pipe)
    return pos, vel


def _own_offsets(pipe_mps2: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's own position and velocity correction from its pipe (D, N, m):
    :math:`T^2 \\sum_k (D - k - 1/2) a_k` (m) and :math:`T \\sum_k a_k` (m/s), each (N, m)."""
    d = pipe_mps2.shape[0]
    weights = d - np.arange(d) - 0.5
    return (period_s**2 * np.tensordot(weights, pipe_mps2, axes=1),
            period_s * pipe_mps2.sum(axis=0))


def predicted_geometry(geo: Geometry, vel_mps: np.ndarray, pipe_mps2: np.ndarray,
                       period_s: float, R_m: float, R_add_m: float | None,
                       E: float) -> Geometry:
    """The pair geometry whose row i is agent i's prediction (module docstring).

    Parameters
    ----------
    geo : the measured geometry (its ``x_ij`` gives the positions, its ``adj`` the
        previous graph of the edge hysteresis).
    vel_mps : (N, m) measured velocities, m/s, ENU.
    pipe_mps2 : (D, N, m) every agent's set-points in the pipe, oldest first, m/s^2.
    period_s : T, s. R_m, R_add_m, E : the sensing radius, edge-creation radius (None:
        R) and the constant of (E1).

    Returns
    -------
    Geometry with, in row i: :math:`\\hat x_i - \\hat x_j`, :math:`\\hat v_i - \\hat v_j`
    of agent i's prediction, their distances, the edges and the (E1) factors. It is not
    antisymmetric (row j is agent j's view); only row i is agent i's.
    """
    d = pipe_mps2.shape[0]
    pos_cv = geo.x_ij[:, 0, :] + (d * period_s) * vel_mps      # constant velocity, (N, m)
    dx, dv = _own_offsets(pipe_mps2, period_s)
    x = (pos_cv + dx)[:, None, :] - pos_cv[None, :, :]
    v = (vel_mps + dv)[:, None, :] - vel_mps[None, :, :]
    n = len(vel_mps)
    x[np.arange(n), np.arange(n)] = 0.0
    v[np.arange(n), np.arange(n)] = 0.0
    dist = np.sqrt(np.einsum("ijk,ijk->ij", x, x))
    adj = (dist < R_m) & (dist > 0.0)
    if R_add_m is not None and R_add_m < R_m:
        adj &= geo.adj | (dist < R_add_m)
    factors = ((R_m, E), bounded_gradient_factors(dist, R_m, E))
    return Geometry(x, v, dist, adj, factors)


def predicted_geometry_reference(geo: Geometry, vel_mps, pipe_mps2, period_s, R_m, R_add_m,
                                 E) -> Geometry:
    """:func:`predicted_geometry` the long way: for each agent i its whole predicted state
    (:func:`predict_states`) through :func:`controllers.graph.geometry`, row i kept."""
    n = len(vel_mps)
    pos = geo.x_ij[:, 0, :]
    x, v = np.zeros_like(geo.x_ij), np.zeros_like(geo.v_ij)
    dist, adj = np.zeros((n, n)), np.zeros((n, n), dtype=bool)
    phi_r, phi_a = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        p_i, v_i = predict_states(pos, vel_mps, i, pipe_mps2[:, i], period_s)
        g = geometry(p_i, v_i, R_m, geo.adj, R_add_m, E)
        x[i], v[i], dist[i], adj[i] = g.x_ij[i], g.v_ij[i], g.dist_m[i], g.adj[i]
        fr, fa = g.factors(R_m, E)
        phi_r[i], phi_a[i] = fr[i], fa[i]
    return Geometry(x, v, dist, adj, ((R_m, E), (phi_r, phi_a)))


class PredictivePaperLaw:
    """:class:`controllers.paper.PaperLaw` evaluated on predicted states (module docstring).

    Attributes
    ----------
    delay_steps : D, the control periods a set-point waits before it is applied.
    period_s : T, the control period, s.
    paper : the wrapped :class:`controllers.paper.PaperLaw` (it owns the gains alpha).
    pipe_mps2 : (D, N, m) each agent's last D set-points, oldest first, m/s^2.
    """

    def __init__(self, setup: LawSetup):
        cfg = setup.cfg
        self.paper = PaperLaw(setup)
        self.delay_steps = int(cfg.delay_steps)
        if self.delay_steps < 0:
            raise ValueError(f"delay_steps must be >= 0, got {cfg.delay_steps!r}")
        if self.delay_steps and not (cfg.control_period_s or 0.0) > 0:
            raise ValueError("a delay-compensated law needs the control period "
                             f"(control_period_s > 0), got {cfg.control_period_s!r}")
        self.period_s = float(cfg.control_period_s or 0.0)
        n, m = setup.pos0_m.shape
        self.pipe_mps2 = np.zeros((self.delay_steps, n, m))
        self._R, self._R_add, self._E = cfg.R_m, cfg.R_add_m, cfg.E

    def __call__(self, s: LawSample, u: np.ndarray) -> None:
        if self.delay_steps == 0:
            self.paper(s, u)
            return
        geo_hat = predicted_geometry(s.geo, s.vel_mps, self.pipe_mps2, self.period_s,
                                     self._R, self._R_add, self._E)
        self.paper(LawSample(geo_hat, s.vel_mps, s.dt_s, s.rows, s.normal, s.feedforward,
                             s.feedforwards), u)
        rows = np.flatnonzero(s.normal)
        self.pipe_mps2[:-1] = self.pipe_mps2[1:]
        self.pipe_mps2[-1, rows] = np.asarray(u[rows], dtype=np.float32)

"""The whole swarm's control: each agent's law by its role, in one evaluation.

Roles: the malicious agent runs (a3)-(aa3); the normal agents run the law
``cfg.law`` names in :data:`controllers.registry.LAWS` ("paper": Layer 2 on
(b3) with the estimator (estimate), Layer 3 on (u3); "conventional": (a2) on
every normal agent; ...).

The controller is sampled: :meth:`SwarmController.step` takes the measured
state at one sample, returns the accelerations to hold until the next, and
advances its internal states (the law's, the estimator) by forward Euler over
the sample period. It never touches files, sockets or clocks.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cage import Cage, cage_bound_H_bar, lyapunov_H, make_cage
from .config import FlockingConfig
from .estimator import ParameterEstimator
from .graph import Geometry, geometry
from .law import LawSample, LawSetup, StepInfo
from .layers import Layers, assign_layers
from .conventional import conventional_accel
from .malicious import (MaliciousAgent, acting_agent, malicious_accel, regressor,
                        regressor_times, scheduled_gains)
from .neighbours import NeighbourSearch, group_view, local_cage, row_view, use_sparse
from .registry import get_law, law_names, preset
from .vertical import damp_climb

__all__ = ["CONTROLLERS", "FlockingConfig", "MaliciousGroup", "StepInfo", "SwarmController",
           "preset"]

#: the registered laws' names (:func:`controllers.registry.law_names` at import)
CONTROLLERS = law_names()


@dataclass
class MaliciousGroup:
    """One malicious agent with its Layer 2 (its neighbours at t = 0), cage and estimator.

    ``l2``, ``not_l2``: (N,) bool masks of its Layer 2; ``members``: the cage's ids;
    ``k_true``: (3,) its gains at this sample; ``acting``: the agent that runs its (a3) at
    this sample (``id`` unless the role has moved, ``agent.role_schedule``).
    """

    agent: MaliciousAgent
    layer2: tuple
    cage: Cage
    cage_local: object
    members: np.ndarray
    l2: np.ndarray
    not_l2: np.ndarray
    k_true: np.ndarray
    estimator: ParameterEstimator | None = None
    H_bar: float | None = None
    acting: int = -1
    #: the regressor at the desired configuration, subtracted from the one Layer 2 uses
    #: (controllers.cage.Cage.regressor_at_rest); None for a regular cage
    C_star: np.ndarray | None = None

    def __post_init__(self):
        if self.acting < 0:
            self.acting = self.agent.id

    @property
    def id(self) -> int:
        return self.agent.id


class SwarmController:
    """All N agents' controllers (vectorised), built from the initial state.

    Parameters
    ----------
    cfg : FlockingConfig; ``cfg.law`` names the normal agents' law
        (:func:`controllers.registry.get_law`).
    pos0_m, vel0_mps : (N, m) initial state; it fixes the layers (Layer 2 =
        neighbours of the malicious agent at t = 0), the cage and H_bar.

    Attributes
    ----------
    spec : the law's :class:`controllers.registry.LawSpec`; ``law`` the law built from it.
    groups : one :class:`MaliciousGroup` per malicious agent (``cfg.malicious_agents()``);
        ``cage``, ``estimator``, ``H_bar`` and ``k_true`` are the first group's.
    estimator : the Layer-2 estimator (None unless ``spec.estimator``).
    neighbours : "dense" (the all-pairs :func:`controllers.graph.geometry`), "sparse"
        (the candidate pairs of :class:`controllers.neighbours.NeighbourSearch`, O(N k)
        per evaluation, the same results to the bit) or None/"auto": by N
        (:func:`controllers.neighbours.use_sparse`).
    fused : use the law's fused step (:attr:`controllers.registry.LawSpec.fused`) where
        it covers this case, for the samples of every agent (``rows`` None); False: the
        general evaluation always (the same results to the bit, tests/test_paper_fused.py).
    """

    def __init__(self, cfg: FlockingConfig, pos0_m: np.ndarray, vel0_mps: np.ndarray,
                 neighbours: str | None = None, fused: bool = True):
        self.spec = get_law(cfg.law)
        self.cfg = cfg
        n, m = pos0_m.shape
        self.n, self.m = n, m
        if cfg.climb_damping_per_s is not None and m != 3:
            raise ValueError(f"climb_damping_per_s damps a 3-D flock's climb rate; the state "
                             f"is (N, {m})")
        self._steps = 0                      # samples evaluated: the time is _steps x dt_s
        agents = cfg.malicious_agents()
        self._mal_ids = np.array([a.id for a in agents], dtype=np.intp)
        self.layers: Layers = assign_layers(
            pos0_m, cfg.malicious if len(agents) == 1 else list(self._mal_ids), cfg.R_m)
        self.roles = self.layers.roles(n)
        self.groups = [self._make_group(a, l2, pos0_m, vel0_mps)
                       for a, (_, l2) in zip(agents, self.layers.all_groups())]
        g0 = self.groups[0]
        self.cage: Cage = g0.cage
        self._all_normal = np.ones(n, dtype=bool)
        self._all_normal[self._mal_ids] = False
        self._moves = any(a.role_schedule for a in agents)
        self.law = self.spec.build(LawSetup(
            cfg, pos0_m, vel0_mps, self.layers, self.cage, self.H_bar,
            cages=tuple(g.cage for g in self.groups), H_bars=tuple(g.H_bar for g in self.groups)))
        self._adj = None
        self._search = NeighbourSearch(cfg.R_m) if use_sparse(n, neighbours) else None
        # the whole sample in one compiled call where the law has one for this case
        self._fused = self.spec.fused(self) if fused and self.spec.fused else None

    @property
    def k_true(self) -> np.ndarray:
        """(3,) the first malicious agent's gains at this sample."""
        return self.groups[0].k_true

    @property
    def estimator(self) -> ParameterEstimator | None:
        return self.groups[0].estimator

    @property
    def H_bar(self) -> float | None:
        return self.groups[0].H_bar if self.groups else self.cfg.H_bar

    def _make_group(self, agent: MaliciousAgent, layer2, pos0_m, vel0_mps) -> MaliciousGroup:
        cfg, n = self.cfg, self.n
        cage = make_cage(pos0_m, agent.id, layer2, cfg.cage_radius_m, cfg.cage_shape)
        l2 = np.zeros(n, dtype=bool)
        l2[list(layer2)] = True
        g = MaliciousGroup(agent, tuple(layer2), cage, local_cage(cage),
                           np.array(cage.members, dtype=np.intp), l2, ~l2,
                           agent.gains.vector(), H_bar=cfg.H_bar,
                           C_star=cage.regressor_at_rest(cfg.R_m, cfg.E))
        if self.spec.estimator:
            g.estimator = ParameterEstimator(cfg.estimator, vel0_mps[agent.id])
            if g.H_bar is None:
                geo0 = geometry(pos0_m, vel0_mps, cfg.R_m)
                lam = float(np.max(np.linalg.eigvalsh(np.linalg.inv(cfg.estimator.gamma))))
                g.H_bar = cage_bound_H_bar(pos0_m, vel0_mps, cage, geo0.adj, cfg.R_m,
                                           cfg.kappa_x, lam, cfg.k_bound, cfg.estimator.k_hat0)
        return g

    # ------------------------------------------------------------------ laws
    def _malicious(self, geo: Geometry, g: MaliciousGroup):
        """u of the malicious agent from its true neighbour set, and that regressor."""
        C_true = self._regressor(geo, g.acting, geo.adj_row(g.acting))
        return malicious_accel(C_true, g.k_true), C_true

    def _regressor(self, geo, i_f: int, nbr: np.ndarray) -> np.ndarray:
        """The regressor of malicious agent ``i_f`` over the agents ``nbr`` (N,) bool."""
        g, i_loc, ids = row_view(geo, i_f)
        return regressor(g, i_loc, nbr if ids is None else nbr[ids], self.cfg.R_m, self.cfg.E)

    def _regressor_known(self, geo: Geometry, g: MaliciousGroup,
                         C_true: np.ndarray) -> np.ndarray:
        """The regressor over the neighbours of i_f that its Layer 2 knows (the true one
        exactly when N(i_f) is its Layer 2 only)."""
        nbr_f = geo.adj_row(g.id)
        if (nbr_f & g.not_l2).any():
            return self._regressor(geo, g.id, nbr_f & g.l2)
        return C_true

    def step(self, pos_m: np.ndarray, vel_mps: np.ndarray, dt_s: float,
             want_H: bool = True, rows=None) -> StepInfo:
        """Accelerations (N, m) for the sample at this state; advances internal states.

        Parameters
        ----------
        pos_m, vel_mps : (N, m) measured positions (m) and velocities (m/s), ENU.
        dt_s : the sample period the command will be held for, s.
        want_H : evaluate the energy function (H) at this sample (costs time;
            the run loop asks for it at the telemetry rate).
        rows : optional agent ids to evaluate (default: every agent). The
            other rows of ``u_mps2`` are zero, and only the internal states
            those agents own are advanced: the law's states of their rows
            (the Layer-3 gains alpha of the paper's law), and a malicious agent's
            estimator when one of its Layer-2 agents is evaluated (every agent of
            that Layer 2 runs the same estimator). For the agents it evaluates the
            result equals the whole-swarm evaluation to the last bit
            (tests/test_controller_rows.py), which is what lets one controller
            process per UAV (cosim.net) reproduce the in-process run. H and
            k_hat are reported only when the estimator was advanced.
        """
        if rows is None and self._fused is not None:
            return self._fused(pos_m, vel_mps, dt_s, want_H)
        cfg = self.cfg
        t_s = self._steps * dt_s + 0.5 * dt_s  # half a period early: the sample nearest a change
        self._follow_schedules(t_s)
        self._steps += 1
        if self._search is None:
            geo = geometry(pos_m, vel_mps, cfg.R_m, self._adj, cfg.R_add_m, cfg.E)
            self._adj = geo.adj
        else:
            geo = self._search.geometry(pos_m, vel_mps, cfg.R_add_m, cfg.E)
        u = np.zeros((self.n, self.m))
        info = StepInfo(geo=geo, u_mps2=u, malicious_nbrs=geo.adj_row(self.groups[0].id))
        sel, normal = self._masks(rows)
        c_hats = [self._group_sample(g, geo, u, sel) for g in self.groups]
        if self._moves:
            moved = self._moved_rows(geo, u, sel)
        ffs = [None if c is None else regressor_times(c, g.estimator.k_hat)
               for g, c in zip(self.groups, c_hats)]
        sample = LawSample(geo, vel_mps, dt_s, sel, normal, ffs[0],
                           ffs if len(ffs) > 1 else None)
        self.law(sample, u)
        if cfg.climb_damping_per_s is not None:   # opt-in, 3-D (controllers.vertical)
            damp_climb(u, vel_mps, normal, cfg.climb_damping_per_s)
        if self._moves:   # the acting agents' (a3) rows over whatever a law wrote there
            for i, u_f in moved:
                u[i] = u_f
        for g, c_hat in zip(self.groups, c_hats):
            if c_hat is not None:
                self._advance_estimator(info, geo, g, c_hat, vel_mps[g.id], dt_s, want_H)
        return info

    def _follow_schedules(self, t_s: float) -> None:
        """Each malicious group's gains and acting agent at time ``t_s`` (s)."""
        for g in self.groups:
            if g.agent.gains_schedule:
                g.k_true = scheduled_gains(g.agent.gains, g.agent.gains_schedule, t_s).vector()
            if g.agent.role_schedule:
                g.acting = acting_agent(g.agent, t_s)

    def _masks(self, rows):
        """(sel, normal): the rows asked for ((N,) bool, None: all) and the normal agents
        among them (every agent but those running (a3) at this sample)."""
        acting = [g.acting for g in self.groups] if self._moves else self._mal_ids
        if rows is None:
            if not self._moves:
                return None, self._all_normal
            normal = np.ones(self.n, dtype=bool)
            normal[acting] = False
            return None, normal
        sel = np.zeros(self.n, dtype=bool)
        sel[np.asarray(rows, dtype=np.intp)] = True
        normal = sel.copy()
        normal[acting] = False
        return sel, normal

    def _group_sample(self, g: MaliciousGroup, geo: Geometry, u: np.ndarray, sel):
        """The malicious agent's row of ``u`` when evaluated, and the regressor its Layer 2
        knows when its estimator runs at this sample (else None)."""
        run_estimator = self.spec.estimator and (sel is None or sel[g.members].any())
        own_row = sel is None or sel[g.acting]
        if not (own_row or run_estimator):
            return None
        u_f, C_true = self._malicious(geo, g)
        if own_row:
            u[g.acting] = u_f
        if not run_estimator:
            return None
        if g.acting != g.id:   # the role has moved: Layer 2 still estimates its Layer 1
            C_hat = self._regressor(geo, g.id, geo.adj_row(g.id) & g.l2)
        else:
            C_hat = self._regressor_known(geo, g, C_true)
        return C_hat if g.C_star is None else C_hat - g.C_star

    def _moved_rows(self, geo: Geometry, u: np.ndarray, sel) -> list:
        """After a role move: the (a2) row of each Layer-1 agent that is normal again (a law
        that covers it overwrites it) and the acting agents' (a3) rows, (id, (m,)) each."""
        out = []
        for g in self.groups:
            if g.acting != g.id and (sel is None or sel[g.id]):
                gv, i_loc, _ = row_view(geo, g.id)
                u[g.id] = conventional_accel(gv, gv.adj, self.cfg.R_m, self.cfg.E)[i_loc]
            if sel is None or sel[g.acting]:
                out.append((g.acting, u[g.acting].copy()))
        return out

    def _advance_estimator(self, info: StepInfo, geo: Geometry, g: MaliciousGroup,
                           C_hat: np.ndarray, v_if_mps: np.ndarray, dt_s: float,
                           want_H: bool) -> None:
        """H at this sample (before the internal states move), k_hat, then one estimator step."""
        cfg, est = self.cfg, g.estimator
        H = float("nan")
        if want_H:
            geo_g, cage = group_view(geo, g.cage, g.cage_local)
            H = lyapunov_H(geo_g, cage, cfg.kappa_x, cfg.R_m, g.H_bar,
                           cfg.imath, est.lyapunov_term(g.k_true))
        k_hat = est.k_hat.copy()
        if g is self.groups[0]:
            info.H, info.k_hat = (H if want_H else info.H), k_hat
        info.H_each[g.id], info.k_hat_each[g.id] = H, k_hat
        sum_dv = -C_hat[:, 0]   # sum_j (v_j - v_if) over known: C_hat's first column
        est.step(C_hat, v_if_mps, sum_dv, dt_s)

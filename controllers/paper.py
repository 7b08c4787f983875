"""The paper's law of the normal agents: Layer 2 on the cage controller (b3), Layer 3 on the
distributed adaptive controller (u3).

Layer 2's feed-forward :math:`C_{i_f}\\hat k` comes from the estimator of the malicious
gains, which :class:`controllers.swarm.SwarmController` runs for this law (its spec has
``estimator=True``, :mod:`controllers.registry`). The law owns the Layer-3 gains alpha.
"""
from __future__ import annotations

import numpy as np

from .adaptive import guard_force, layer3_accel
from .cage import layer2_accel
from .law import LawSample, LawSetup
from .neighbours import group_view, local_cage

__all__ = ["PaperLaw"]


class PaperLaw:
    """(b3) for Layer 2 and (u3) for Layer 3, built from the initial state.

    Attributes
    ----------
    alpha : (N, N) the adaptive gains alpha_kp of (u3), advanced by Layer 3's rows.

    On a :class:`controllers.neighbours.SparseGeometry` Layer 2 is evaluated on the
    all-pairs geometry of the cage's agents (:func:`controllers.neighbours.group_view`)
    and Layer 3 over the candidate pairs: the same result to the bit.
    """

    def __init__(self, setup: LawSetup):
        cfg = self.cfg = setup.cfg
        n = setup.pos0_m.shape[0]
        self.cage = setup.cage
        self.H_bar = setup.H_bar
        self._l3 = np.array(setup.layers.layer3, dtype=np.intp)
        # Layer 2 of each malicious agent: (cage, its local view, member ids, H_bar)
        cages = setup.cages or (setup.cage,)
        h_bars = setup.H_bars or (setup.H_bar,)
        self._cages = [(c, local_cage(c), np.array(c.members, dtype=np.intp), h)
                       for c, h in zip(cages, h_bars)]
        # columns Layer 3 may use: all but the malicious agent when the guard is on
        self._l3_cols = np.ones(n, dtype=bool)
        self._guard = None
        # the barrier of the malicious agents after the first (the kernel holds the first's)
        self._other_guards = [int(c.malicious) for c in cages[1:]]
        if cfg.guard_rho_m is not None:
            self._l3_cols[[int(c.malicious) for c in cages]] = False
            self._guard = (cfg.malicious, cfg.guard_rho_m, cfg.guard_weight)
        self.alpha = np.full((n, n), float(cfg.alpha0))
        self._clamped = np.zeros(n, dtype=bool)   # rows of alpha projected whole (sparse)
        self._pair_weight = None
        if cfg.degree_normalised_ref is not None:   # neighbour counts at t = 0, >= 1
            d = np.linalg.norm(setup.pos0_m[:, None] - setup.pos0_m[None, :], axis=-1)
            deg0 = (((d < cfg.R_m) & (d > 0.0)) & self._l3_cols[None, :]).sum(axis=1)
            self._pair_weight = (float(cfg.degree_normalised_ref),
                                 np.maximum(deg0, 1).astype(np.float64))

    def __call__(self, s: LawSample, u: np.ndarray) -> None:
        cfg, geo = self.cfg, s.geo
        for k, (cage_k, cage_local, members, H_bar) in enumerate(self._cages):
            if s.rows is None:
                l2_pos = None                       # every member of the cage
                l2_ids = members
            else:
                l2_pos = np.flatnonzero(s.rows[members])
                l2_ids = members[l2_pos]
            if len(l2_ids):
                ff = s.feedforward if s.feedforwards is None else s.feedforwards[k]
                geo_g, cage = group_view(geo, cage_k, cage_local)
                u[l2_ids] = layer2_accel(geo_g, cage, cfg.kappa_v, cfg.kappa_x, cfg.R_m,
                                         H_bar, cfg.imath, ff,
                                         cfg.layer2_include_malicious, members=l2_pos)
        l3_ids = self._l3 if s.rows is None else self._l3[s.rows[self._l3]]
        # Layer 3 (advances the gains alpha of its rows)
        if len(l3_ids):
            u[l3_ids] = layer3_accel(geo, l3_ids, self._l3_cols, self.alpha, cfg.gamma_kp,
                                     cfg.R_m, cfg.E, cfg.switch, cfg.switch_width_mps,
                                     s.dt_s, cfg.alpha_max_mps2, self._guard, self._clamped,
                                     self._pair_weight)
            if self._guard is not None:
                for i_f in self._other_guards:
                    u[l3_ids] -= guard_force(geo, l3_ids, i_f, cfg.R_m, cfg.guard_rho_m,
                                             cfg.guard_weight)

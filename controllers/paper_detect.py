"""The paper's laws with no identity given in advance: detect, then build the layers online.

Every agent starts on the conventional law (a2). At every sample the residual detector
(:mod:`controllers.detect`) compares each monitored agent's measured acceleration with the
command the law of its role predicts. When it flags agent j (and the configuration is one
the method covers, :func:`controllers.layers.online_group_refusals`), at that sample:

* Layer 1 = j; Layer 2 = j's sensing neighbours at that sample; Layer 3 = every other
  agent that is in no group;
* the desired cage (Lemma 1's regular configuration, :func:`controllers.cage.make_cage`)
  is fitted to the bearings of that sample, H_bar of (barH) is computed from that state
  (unless ``[layer2].H_bar`` gives it), and the estimator of j's gains starts from that
  state (v^F = v_j, C^F = 0, k_hat = k_hat0);
* Layer 2 switches to (b3) with the estimator's feed-forward, Layer 3 to (u3) (alpha from
  alpha0; the gains of an earlier group's Layer 3 are kept).

A later flag adds a group of its own (one per flagged agent) when it is apart from the
others; otherwise the layers stay as they are and the refusal is recorded with the flag. A
flagged agent that is in truth normal keeps flying (a2) (it does not know it is flagged).

The law ignores ``[swarm].malicious`` (the plant side still makes those agents malicious:
:class:`controllers.swarm.SwarmController` writes their rows). The detection is a decision
of the whole swarm, so every evaluation runs the detector and the laws of every agent on
the whole measured state (all-pairs geometry) and writes the rows asked for: one row
evaluated alone equals the whole swarm's (tests/test_controller_rows.py), at N times the
cost. Over UDP each controller process receives every agent's state (as for every law),
runs the same detector on it and applies its own row, so a lock-stepped run equals the
in-process one (tests/test_net_lockstep.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .cage import cage_bound_H_bar, make_cage
from .conventional import conventional_accel
from .detect import Detection, ResidualDetector
from .estimator import ParameterEstimator
from .law import LawSample, LawSetup
from .layers import Layers, neighbour_assumptions, online_group_refusals
from .malicious import regressor, regressor_times
from .paper import PaperLaw

__all__ = ["DetectingPaperLaw", "OnlineGroup"]


@dataclass
class OnlineGroup:
    """A group built at a detection: the flagged agent, its Layer 2 (sorted ids), its
    cage, H_bar and estimator, and the time it was built (s)."""

    agent: int
    layer2: tuple
    cage: object
    H_bar: float
    estimator: ParameterEstimator
    t_s: float

    def __post_init__(self):
        self.l2_mask = None
        self.C_star = None   # the cage's regressor at rest (Cage.regressor_at_rest)


class DetectingPaperLaw:
    """The law of ``--controller paper-detect`` (module docstring).

    Attributes
    ----------
    detector : the :class:`controllers.detect.ResidualDetector` (built at the first sample).
    groups : the :class:`OnlineGroup` built so far, in the order of their detections.
    events : one dict per flag: ``agent``, ``t_s``, ``residual_mps2``, ``layer2`` (None when
        refused), ``refused`` (the reasons, None when the group was built) and ``notes``
        (an Assumption 4 violation at the flag, which does not refuse the group).
    """

    def __init__(self, setup: LawSetup):
        self.cfg = setup.cfg
        self.n = setup.pos0_m.shape[0]
        self.detector: ResidualDetector | None = None
        self.groups: list[OnlineGroup] = []
        self.events: list[dict] = []
        self._paper: PaperLaw | None = None
        self._flagged = np.zeros(self.n, dtype=bool)
        self._all = np.ones(self.n, dtype=bool)
        self._steps = 0

    # ------------------------------------------------------------------ the sample
    def __call__(self, s: LawSample, u: np.ndarray) -> None:
        if self.detector is None:
            self.detector = ResidualDetector(self.cfg.detect, self.n, s.dt_s)
        t_s = self._steps * s.dt_s
        self._steps += 1
        for d in self.detector.update(s.vel_mps):
            self._on_flag(d, s, t_s)
        pred = self._predict(s)
        u[s.normal] = pred[s.normal]
        self.detector.expect(s.vel_mps, pred)

    def _predict(self, s: LawSample) -> np.ndarray:  # every row, whatever ``s.rows`` asks
        """(N, m) every agent's command under the law of its role at this sample (the
        prediction the detector checks at the next); advances the law's states."""
        cfg, geo = self.cfg, s.geo
        a2 = conventional_accel(geo, geo.adj, cfg.R_m, cfg.E)
        if self._paper is None:
            return a2
        pred = np.zeros_like(a2)
        c_hats = [regressor(geo, g.agent, geo.adj_row(g.agent) & g.l2_mask, cfg.R_m, cfg.E)
                  for g in self.groups]
        # a cage held where it was flagged: its regressor there taken out (SwarmController)
        c_hats = [c if g.C_star is None else c - g.C_star for g, c in zip(self.groups, c_hats)]
        ffs = [regressor_times(c, g.estimator.k_hat) for g, c in zip(self.groups, c_hats)]
        self._paper(LawSample(geo, s.vel_mps, s.dt_s, None, self._all, ffs[0],
                              ffs if len(ffs) > 1 else None), pred)
        pred[self._flagged] = a2[self._flagged]
        for g, c in zip(self.groups, c_hats):
            g.estimator.step(c, s.vel_mps[g.agent], -c[:, 0], s.dt_s)
        return pred

    # ------------------------------------------------------------------ re-layering
    def _on_flag(self, d: Detection, s: LawSample, t_s: float) -> None:
        geo, cfg = s.geo, self.cfg
        i_f = d.agent
        refused = online_group_refusals(geo.adj, i_f, [(g.agent, g.layer2) for g in self.groups])
        notes = [v for v in neighbour_assumptions(geo.adj, i_f) if v.startswith("Assumption 4")]
        event = {"agent": i_f, "t_s": t_s, "residual_mps2": d.residual_mps2,
                 "layer2": None, "refused": refused or None, "notes": notes or None}
        self.events.append(event)
        if refused:
            return
        self._flagged[i_f] = True
        layer2 = tuple(int(j) for j in np.flatnonzero(geo.adj_row(i_f)))
        rel_m = geo.x_ij[:, i_f, :]          # positions relative to i_f: what the cage uses
        cage = make_cage(rel_m, i_f, layer2, cfg.cage_radius_m, cfg.cage_shape)
        H_bar = cfg.H_bar
        if H_bar is None:
            lam = float(np.max(np.linalg.eigvalsh(np.linalg.inv(cfg.estimator.gamma))))
            H_bar = cage_bound_H_bar(rel_m, s.vel_mps, cage, geo.adj, cfg.R_m, cfg.kappa_x,
                                     lam, cfg.k_bound, cfg.estimator.k_hat0)
        g = OnlineGroup(i_f, layer2, cage, float(H_bar),
                        ParameterEstimator(cfg.estimator, s.vel_mps[i_f]), t_s)
        g.l2_mask = np.zeros(self.n, dtype=bool)
        g.l2_mask[list(layer2)] = True
        g.C_star = cage.regressor_at_rest(cfg.R_m, cfg.E)
        self.groups.append(g)
        event["layer2"] = list(layer2)
        self._build_paper(rel_m)

    def layers(self) -> Layers | None:
        """The layers built so far (None before the first group)."""
        if not self.groups:
            return None
        ids = [g.agent for g in self.groups]
        l2 = sorted(j for g in self.groups for j in g.layer2)
        l3 = tuple(i for i in range(self.n) if not self._flagged[i] and i not in set(l2))
        groups = tuple((g.agent, g.layer2) for g in self.groups) if len(ids) > 1 else ()
        return Layers(ids[0], tuple(l2), l3, groups)

    def _build_paper(self, pos_m: np.ndarray) -> None:
        """The paper's law over the current groups (the Layer-3 gains alpha carried over)."""
        g0 = self.groups[0]
        cfg = replace(self.cfg, malicious=g0.agent)
        old = self._paper
        self._paper = PaperLaw(LawSetup(
            cfg, pos_m, np.zeros_like(pos_m), self.layers(), g0.cage, g0.H_bar,
            cages=tuple(g.cage for g in self.groups), H_bars=tuple(g.H_bar for g in self.groups)))
        if old is not None:
            self._paper.alpha[...] = old.alpha

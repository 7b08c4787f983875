"""[layer2].sum_over -> the neighbour set of (b3), stated directly.

At a hand-made state the two choices give different accelerations, computed here by
hand, so a swap anywhere between the scenario key and the kernel fails::

        2 ---------- 0 ---------- 1        0: malicious, v = (30, 0)
     (-12, 0)     (0, 0)      (12, 0)      1: v = (30, 1)    2: v = (29, -1)

Agents 1 and 2 (Layer 2) sit exactly on the cage (every |x_jp - x*_jp| = 0, so the
position terms of (b3) vanish) and the estimate starts at k_hat = 0 (no feed-forward):
(b3) is u_j = -kappa_v sum_p (v_j - v_p) with kappa_v = 6, p over

* V_g ("V_g", the proof): N(j) and the malicious agent 0
      u_1 = -6 ((0, 1) + (1, 2)) = (-6, -18),   u_2 = -6 ((-1, -1) + (-1, -2)) = (12, 18);
* V_l ("V_l", (b3) as printed): N(j) in Layer 2 only
      u_1 = -6 (1, 2) = (-6, -12),              u_2 = (6, 12).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controllers.registry import preset
from controllers.swarm import SwarmController

from .conftest import edited

WANT = {"V_g": [[-6.0, -18.0], [12.0, 18.0]], "V_l": [[-6.0, -12.0], [6.0, 12.0]]}


def _layer2_u(sum_over: str, controller: str = "paper") -> np.ndarray:
    """u of agents 1, 2 at the state drawn above, through the scenario key and the law."""
    sc = edited("paper_13uav.toml", sum_over=f'"{sum_over}"')
    cfg = sc.flocking_config()
    assert (cfg.kappa_v, cfg.cage_radius_m) == (6.0, 12.0)
    cfg = replace(preset(cfg, controller), malicious=0, H_bar=100.0,
                  estimator=replace(cfg.estimator, k_hat0=np.zeros(3)))
    # the cage make_cage builds: vertices at bearings 0 and pi, radius 12 m
    pos = np.array([[0.0, 0.0], [12.0, 0.0], [12.0 * np.cos(np.pi), 12.0 * np.sin(np.pi)]])
    vel = np.array([[30.0, 0.0], [30.0, 1.0], [29.0, -1.0]])
    ctrl = SwarmController(cfg, pos, vel)
    assert ctrl.cage.members == (1, 2) and ctrl.layers.layer3 == ()
    assert np.array_equal(ctrl.cage.offsets_m, pos[1:]), "the agents sit on the cage"
    return ctrl.step(pos, vel, 0.002).u_mps2[1:]


@pytest.mark.parametrize("sum_over", ["V_g", "V_l"])
def test_sum_over_selects_the_neighbour_set_of_b3(sum_over):
    np.testing.assert_allclose(_layer2_u(sum_over), WANT[sum_over], rtol=1e-12, atol=1e-12)


def test_paper_literal_sums_over_V_l_whatever_the_scenario_says():
    np.testing.assert_allclose(_layer2_u("V_g", "paper-literal"), WANT["V_l"], rtol=1e-12,
                               atol=1e-12)

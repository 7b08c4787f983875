"""The paper's law in one compiled call (controllers.paper_fused) is the general evaluation
to the bit, and is used exactly where it covers the controller's case.

Two controllers on the same states, one with the fused step and one without
(``SwarmController(..., fused=False)``), driven along the fused one's trajectory on the
ideal plant: every sample's accelerations, edges, k_hat and H, and at the end the law's
gains alpha and the estimator's filter states, are compared with ``==``.
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.paper_fused import FusedPaperStep
from controllers.swarm import SwarmController, preset
from cosim.config.initial import initial_state
from cosim.plants.ideal import IdealPlant
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS


def _pair(sc, controller: str):
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), controller)
    fused = SwarmController(cfg, init.pos_m, init.vel_mps)
    general = SwarmController(cfg, init.pos_m, init.vel_mps, fused=False)
    return init, fused, general


@pytest.mark.parametrize("scenario, controller, overrides", [
    ("paper_13uav.toml", "paper", []),
    ("paper_13uav.toml", "paper-literal", []),
    ("paper_13uav_3d.toml", "paper", []),
    ("flight_13uav.toml", "paper", []),
    # the estimator's leakage, no edge hysteresis, the sgn switch with bounded gains,
    # degree-normalised pair weights
    ("flight_13uav.toml", "paper", ["estimator.leakage_per_s=0.3", "swarm.edge_add_radius_m=25.4",
                                    "layer3.switch='sign'", "layer3.alpha_max_mps2=5.0",
                                    "layer3.degree_normalised_ref=3.0"]),
])
def test_fused_step_is_the_general_one_to_the_bit(scenario, controller, overrides):
    sc = load_scenario(SCENARIOS / scenario)
    if overrides:
        sc = apply_overrides(sc, overrides)
    init, fused, general = _pair(sc, controller)
    assert isinstance(fused._fused, FusedPaperStep) and general._fused is None
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = IdealPlant(init.pos_m, init.vel_mps, dt)
    moved = 0.0
    for n in range(300):
        st = plant.state()
        want_H = n % 7 == 0
        a = fused.step(st.pos_m, st.vel_mps, dt, want_H=want_H)
        b = general.step(st.pos_m, st.vel_mps, dt, want_H=want_H)
        assert np.array_equal(a.u_mps2, b.u_mps2), n
        assert np.array_equal(a.geo.adj, b.geo.adj) and np.array_equal(a.geo.dist_m, b.geo.dist_m)
        assert np.array_equal(a.k_hat, b.k_hat), n
        assert (a.H == b.H) if want_H else (np.isnan(a.H) and np.isnan(b.H)), (n, a.H, b.H)
        assert a.H_each.keys() == b.H_each.keys()
        moved = max(moved, float(np.max(np.abs(a.k_hat - sc.flocking_config().estimator.k_hat0))))
        plant.step(a.u_mps2)
    assert np.array_equal(fused.law.alpha, general.law.alpha) and fused.law.alpha.any()
    for name in ("v_F", "C_F", "k_hat"):
        assert np.array_equal(getattr(fused.estimator, name), getattr(general.estimator, name))
    assert moved > 0.0   # the estimator ran: a comparison of still states would prove little


@pytest.mark.parametrize("scenario, controller", [
    ("paper_13uav.toml", "conventional"),
    ("paper_13uav.toml", "wmsr"),
    ("paper_13uav.toml", "paper-predict"),     # a subclass of the law, with its own states
    ("two_malicious_28uav.toml", "paper"),     # several malicious agents
    ("flight_100uav.toml", "paper"),           # the candidate-pair geometry
])
def test_fused_step_declines_what_it_does_not_cover(scenario, controller):
    sc = load_scenario(SCENARIOS / scenario)
    _, fused, _ = _pair(sc, controller)
    assert fused._fused is None


def test_a_schedule_or_climb_damping_takes_the_general_path():
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    sched = apply_overrides(sc, ["malicious.schedule="
                                 "[{t_s = 1.0, k_v = 0.8, k_a = 0.0, k_r = 10.0}]"])
    assert _pair(sched, "paper")[1]._fused is None
    sc3 = apply_overrides(load_scenario(SCENARIOS / "paper_13uav_3d.toml"),
                          ["swarm.climb_damping_per_s=1.0"])
    assert _pair(sc3, "paper")[1]._fused is None

"""The Layer-3 adaptive gains alpha of (u3): the paper's law lets them grow without bound;
[layer3].alpha_max_mps2 projects them onto alpha <= alpha_max (flight_13uav uses 5)."""
from __future__ import annotations

import numpy as np
import pytest

from controllers.swarm import SwarmController, preset
from cosim.errors import ScenarioError
from cosim.config.initial import initial_state
from cosim.plants.ideal import IdealPlant
from cosim.config.scenario import load_scenario, parse_scenario

from .conftest import SCENARIOS


def _alphas(alpha_max, controller="paper", n_steps=300):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    sc.sections["layer3"] = dict(sc["layer3"], alpha_max_mps2=alpha_max)
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), controller)
    c = SwarmController(cfg, init.pos_m, init.vel_mps)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = IdealPlant(init.pos_m, init.vel_mps, dt)
    for _ in range(n_steps):
        st = plant.state()
        plant.step(c.step(st.pos_m, st.vel_mps, dt, want_H=False).u_mps2)
    l3 = list(c.layers.layer3)
    return c.law.alpha[l3][:, :], c


def test_unbounded_gains_grow_and_the_projection_caps_them():
    free, _ = _alphas(None)
    cap = 0.5 * float(free.max())
    assert cap > 0.0
    capped, _ = _alphas(cap)
    assert capped.max() == pytest.approx(cap, rel=1e-12)   # reached the bound...
    assert np.all(capped <= cap)                            # ...and never beyond it


def test_paper_literal_drops_the_projection():
    _, c = _alphas(1e-3, controller="paper-literal", n_steps=50)
    assert c.cfg.alpha_max_mps2 is None and c.law.alpha.max() > 1e-3


def test_alpha_max_below_alpha0_is_refused():
    text = (SCENARIOS / "flight_13uav.toml").read_text()
    assert "alpha_max_mps2 = 5.0" in text
    with pytest.raises(ScenarioError, match=r"\[layer3\]\.alpha_max_mps2 must be >= alpha0"):
        parse_scenario(text.replace("alpha_max_mps2 = 5.0", "alpha_max_mps2 = -1.0"))

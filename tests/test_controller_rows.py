"""Evaluating only some agents' rows gives, for those agents, exactly what the whole-swarm
evaluation gives (SwarmController.step(rows=...)): one controller process per UAV relies on it
to reproduce the in-process run."""
from __future__ import annotations

import numpy as np
import pytest

from controllers.registry import get_law, law_names
from controllers.swarm import SwarmController, preset
from cosim.config.initial import initial_state
from cosim.plants.ideal import IdealPlant
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS


def _fleet(scenario: str, controller: str, n_steps: int):
    """Drive an ideal plant with the whole-swarm controller, and step one controller per
    agent (rows=[i]) on the same states. Returns the full u's and the per-row u's."""
    sc = load_scenario(SCENARIOS / scenario)
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), controller)
    full = SwarmController(cfg, init.pos_m, init.vel_mps)
    per_agent = [SwarmController(cfg, init.pos_m, init.vel_mps) for _ in range(sc.n)]
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = IdealPlant(init.pos_m, init.vel_mps, dt)
    u_full, u_rows = [], []
    for n in range(n_steps):
        st = plant.state()
        info = full.step(st.pos_m, st.vel_mps, dt, want_H=(n % 10 == 0))
        rows = np.empty_like(info.u_mps2)
        for i, c in enumerate(per_agent):
            ri = c.step(st.pos_m, st.vel_mps, dt, want_H=False, rows=[i])
            assert not np.any(np.delete(ri.u_mps2, i, axis=0)), "rows not asked for are zero"
            rows[i] = ri.u_mps2[i]
        u_full.append(info.u_mps2.copy())
        u_rows.append(rows)
        plant.step(info.u_mps2)
    return sc, full, per_agent, np.array(u_full), np.array(u_rows)


#: steps of the paper scenario (500 Hz) per law; paper-literal diverges at 0.18 s (paper notes)
STEPS = {"paper": 400, "paper-literal": 60}


@pytest.mark.parametrize("controller", law_names())
def test_single_rows_equal_the_whole_swarm_to_the_bit(controller):
    """Every registered law keeps the contract one controller process per UAV relies on."""
    _, full, per_agent, u_full, u_rows = _fleet("paper_13uav.toml", controller,
                                                STEPS.get(controller, 200))
    assert np.all(np.isfinite(u_full))
    assert np.array_equal(u_rows, u_full)
    # it is a real trajectory: the controls move and every layer acts
    assert np.abs(u_full).max() > 1.0
    if get_law(controller).estimator:
        layers = full.layers
        def alpha(c):             # the paper law's adaptive gains (paper-predict wraps it)
            return getattr(c.law, "paper", c.law).alpha

        for j in layers.layer3:       # each Layer-3 process advanced its own gains only
            assert np.array_equal(alpha(per_agent[j])[j], alpha(full)[j])
        for j in layers.layer2:       # every Layer-2 process ran the estimator
            assert np.array_equal(per_agent[j].estimator.k_hat, full.estimator.k_hat)


def test_flight_scenario_rows_equal_the_whole_swarm():
    """flight_13uav's settings (guard, boundary layer 2 m/s, 50 Hz) on the ideal plant."""
    _, _, _, u_full, u_rows = _fleet("flight_13uav.toml", "paper", 300)
    assert np.array_equal(u_rows, u_full)


def test_rows_subset_and_reporting():
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper")
    c = SwarmController(cfg, init.pos_m, init.vel_mps)
    j3 = c.layers.layer3[0]
    info = c.step(init.pos_m, init.vel_mps, 0.002, want_H=True, rows=[j3])
    # a Layer-3 agent alone does not run the estimator: no H, no k_hat
    assert info.k_hat is None and np.isnan(info.H)
    j2 = c.layers.layer2[0]
    info = c.step(init.pos_m, init.vel_mps, 0.002, want_H=True, rows=[j2, j3])
    assert info.k_hat is not None and np.isfinite(info.H)
    assert np.count_nonzero(np.abs(info.u_mps2).sum(axis=1)) == 2


def test_two_malicious_rows_equal_the_whole_swarm():
    """Two malicious agents (each its own Layer 2, cage and estimator; generated, 11 UAVs,
    the second with its own gains): one row equals the whole swarm too."""
    from cosim.config.generate import generate
    from cosim.config.scenario import parse_scenario

    text11 = generate(11, malicious=2, base_scenario_path=SCENARIOS / "paper_13uav.toml")
    sc = parse_scenario(text11 + "\n[malicious.1]\nk_v = 0.0\nk_a = 40.0\nk_r = 0.0\n")
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper")
    full = SwarmController(cfg, init.pos_m, init.vel_mps)
    per = [SwarmController(cfg, init.pos_m, init.vel_mps) for _ in range(sc.n)]
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    plant = IdealPlant(init.pos_m, init.vel_mps, dt)
    for _ in range(100):
        st = plant.state()
        info = full.step(st.pos_m, st.vel_mps, dt)
        for i, c in enumerate(per):
            assert np.array_equal(c.step(st.pos_m, st.vel_mps, dt, rows=[i]).u_mps2[i],
                                  info.u_mps2[i])
        plant.step(info.u_mps2)
    assert np.abs(info.u_mps2).max() > 0.1
    for g, (_, l2) in enumerate(full.layers.all_groups()):
        for j in l2:   # each Layer-2 process ran its own malicious agent's estimator
            assert np.array_equal(per[j].groups[g].estimator.k_hat,
                                  full.groups[g].estimator.k_hat)
    k0, k1 = (g.estimator.k_hat for g in full.groups)
    assert not np.array_equal(k0, k1)            # two estimators, two agents
    assert set(info.H_each) == {0, 1}

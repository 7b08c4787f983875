"""Extending: a new control law is one registry entry plus its module.

The worked example of README, "Extending", executed from README.md itself: a toy law
"damped" (every normal agent steers its velocity towards its neighbours' mean,
u_i = -c (v_i - mean_{j in N(i)} v_j), no potential, no cage) registered in a few lines
and run on paper_13uav in process.
"""
from __future__ import annotations

import numpy as np
import pytest

from controllers.registry import LAWS, LawSpec, get_law, law_names, register_law
from cosim.config.initial import initial_state
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario
from .readme import run_block


@pytest.fixture
def damped():
    """README's block, run as it stands: it registers "damped"."""
    ns = run_block('register_law(LawSpec("damped"')
    yield get_law("damped"), ns
    LAWS.unregister("damped")


def _spread(vel_mps):
    return np.linalg.norm(vel_mps - vel_mps.mean(axis=0), axis=1).max()


def test_a_registered_law_runs_through_the_run(damped, tmp_path):
    spec, ns = damped
    assert "damped" in law_names() and spec.build is ns["damped_law"]
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    s = run_scenario(sc, tmp_path / "damped", controller="damped", duration_s=2.0, record=False)
    assert s["controller"] == "damped" and s["sim_time_s"] == pytest.approx(2.0)
    assert s["estimate"]["k_hat"] is None and s["lyapunov"]["H_bar"] is None  # no estimator
    i_f = s["malicious"][0]
    v0 = np.delete(initial_state(sc, s["seed"]).vel_mps, i_f, axis=0)
    v = np.delete(np.array(s["final"]["velocities_mps"]), i_f, axis=0)
    # c = 2 /s for 2 s: the normal agents' velocities close in on one another
    # (measured: max |v_i - mean| from 5.1 to 0.7 m/s) ...
    assert _spread(v0) > 2.0 and _spread(v) < 0.25 * _spread(v0)
    # ... and, without a potential, nobody came closer than the collision distance
    assert s["min_separation_m"] > sc["outcome"]["collision_distance_m"]


def test_an_unknown_law_names_the_registered_ones():
    with pytest.raises(ValueError, match="unknown controller 'damp'; choose one of paper, "
                                         "paper-literal, conventional"):
        get_law("damp")


def test_a_taken_name_is_refused(damped):
    with pytest.raises(ValueError, match="already registered"):
        register_law(LawSpec("damped", "again", damped[1]["damped_law"]))


def test_its_rows_evaluated_one_at_a_time_equal_the_whole_swarm(damped):
    """The contract of controllers.law.Law that one controller process per UAV relies on."""
    from controllers.registry import preset
    from controllers.swarm import SwarmController

    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "damped")
    whole = SwarmController(cfg, init.pos_m, init.vel_mps).step(init.pos_m, init.vel_mps, 0.002)
    assert np.abs(whole.u_mps2).max() > 1.0
    for i in range(sc.n):
        one = SwarmController(cfg, init.pos_m, init.vel_mps).step(init.pos_m, init.vel_mps,
                                                                  0.002, rows=[i])
        assert np.array_equal(one.u_mps2[i], whole.u_mps2[i])
        assert not np.delete(one.u_mps2, i, axis=0).any()


def test_a_law_that_declares_its_limits_is_refused_outside_them(damped, tmp_path):
    """``inproc_only`` / ``dense_only`` on the spec: the run refuses them before anything is
    created (one line naming the law), for any law, and so does ``cosim controller``."""
    from types import SimpleNamespace

    from cosim.errors import ScenarioError
    from cosim.net.controller_proc import ControllerNode
    from cosim.run import RunOptions, execute

    law = damped[1]["damped_law"]
    spec = register_law(LawSpec("whole-swarm", "needs every row at once", law,
                                inproc_only="it reads every row", dense_only=True))
    try:
        sc = load_scenario(SCENARIOS / "paper_13uav.toml")
        with pytest.raises(ScenarioError, match=r"^--controller whole-swarm: in process only "
                                                r".*\(it reads every row\)$"):
            execute(sc, RunOptions(controller="whole-swarm", transport="udp",
                                   out_dir=tmp_path / "u"))
        assert not (tmp_path / "u").exists()
        args = SimpleNamespace(scenario=str(SCENARIOS / "paper_13uav.toml"), id=0, seed=None,
                               controller="whole-swarm", allow_assumption_violations=False,
                               impair=None)
        with pytest.raises(ScenarioError, match="whole-swarm: in process only"):
            ControllerNode(args)
        big = load_scenario(SCENARIOS / "swarm_100.toml")
        with pytest.raises(ScenarioError, match="whole-swarm: all-pairs neighbours only, "
                                                r"\[swarm\].n_agents = 100"):
            execute(big, RunOptions(controller="whole-swarm", out_dir=tmp_path / "b"))
        assert spec.inproc_only and get_law("paper").inproc_only is None
    finally:
        LAWS.unregister("whole-swarm")

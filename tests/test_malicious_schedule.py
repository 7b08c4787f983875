"""A malicious agent whose gains change during the run (``[malicious].schedule``).

The malicious agent's command is u = -C k (regressor form of (a3)-(aa3)): on one state it
depends on k alone, so under a schedule its command must be, sample by sample, the
command of a controller built with the gains then in force: bit for bit, in the
whole-swarm evaluation and in the one-row evaluation a UDP controller process makes.
"""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from controllers.malicious import MaliciousGains, scheduled_gains
from controllers.swarm import SwarmController
from cosim.errors import ScenarioError
from cosim.config.initial import initial_state
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS

PAPER = SCENARIOS / "paper_13uav.toml"
NORMAL = MaliciousGains(1.0, 1.0, 1.0)
COLLIDE = MaliciousGains(-0.5, 40.0, 0.0)


def test_the_gains_in_force_step_at_each_change():
    sched = ((2.0, COLLIDE), (5.0, NORMAL))
    base = MaliciousGains(0.8, 0.0, 450000.0)
    got = [scheduled_gains(base, sched, t) for t in (0.0, 1.999, 2.0, 4.9, 5.0, 1e9)]
    assert got == [base, base, COLLIDE, COLLIDE, NORMAL, NORMAL]
    assert scheduled_gains(base, (), 100.0) is base


def test_the_malicious_command_follows_the_schedule_to_the_bit():
    sc = load_scenario(PAPER)
    init = initial_state(sc, 1)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    cfg0 = replace(sc.flocking_config(), gains=NORMAL)
    sched = replace(cfg0, gains_schedule=((10 * dt, COLLIDE),))      # from sample 10 on
    i_f = cfg0.malicious
    ctl = {name: SwarmController(c, init.pos_m, init.vel_mps)
           for name, c in (("normal", cfg0), ("collide", replace(cfg0, gains=COLLIDE)),
                           ("schedule", sched))}
    row = SwarmController(sched, init.pos_m, init.vel_mps)          # UAV i_f's own process
    rng = np.random.default_rng(7)
    pos, vel = init.pos_m.copy(), init.vel_mps.copy()
    for n in range(20):
        u = {name: c.step(pos, vel, dt).u_mps2[i_f] for name, c in ctl.items()}
        u_row = row.step(pos, vel, dt, rows=[i_f]).u_mps2[i_f]
        expect = u["normal"] if n < 10 else u["collide"]
        assert np.array_equal(u["schedule"], expect), n
        assert np.array_equal(u_row, expect), n
        assert not np.array_equal(u["normal"], u["collide"])         # the test can fail
        pos = pos + dt * vel + rng.normal(0.0, 0.01, pos.shape)
        vel = vel + rng.normal(0.0, 0.01, vel.shape)
    assert np.array_equal(ctl["schedule"].k_true, COLLIDE.vector())


@pytest.mark.parametrize("value, says", [
    ("[{t_s = 0.0, k_v = 1, k_a = 1, k_r = 1}]", "[malicious].schedule[0].t_s must be > 0"),
    ("[{t_s = 5.0, k_v = 1, k_a = 1, k_r = 1}, {t_s = 5.0, k_v = 1, k_a = 1, k_r = 1}]",
     "[malicious].schedule[1].t_s must be > 5"),
    ("[{t_s = 5.0, k_v = 1, k_a = 1}]", "[malicious].schedule[0]: expected a table"),
    ("[3]", "[malicious].schedule[0]: expected a table"),
    ("[{t_s = 5.0, k_v = 1, k_a = 1, k_r = inf}]", "[malicious].schedule[0].k_r must be finite"),
    ("[{t_s = 5.0, k_v = 1, k_a = 1, k_r = \"big\"}]", "[malicious].schedule[0].k_r"),
])
def test_a_bad_schedule_is_one_line_naming_the_entry(value, says):
    with pytest.raises(ScenarioError) as e:
        apply_overrides(load_scenario(PAPER), [f"malicious.schedule={value}"])
    assert says in str(e.value) and "\n" not in str(e.value)


def test_cosim_run_refuses_a_bad_schedule_exit_2_nothing_created(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "cosim", "run", str(PAPER), "--out", str(out),
                        "--set", "malicious.schedule=[{t_s = -1.0, k_v = 1, k_a = 1, k_r = 1}]"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and not out.exists()
    assert len(r.stderr.strip().splitlines()) == 1
    assert "[malicious].schedule[0].t_s must be > 0" in r.stderr

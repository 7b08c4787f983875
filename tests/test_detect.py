"""Online detection and re-layering (``--controller paper-detect``) and the role move.

flight_13uav (13 UAVs, 50 Hz, ideal plant), UAV 6 in the middle of its Layer 2::

        3     1
     4    5   2    0          the law knows no identity: every UAV on (a2) until the
          6 (?)                detector flags one, then Layer 2 = its neighbours at that
     8    7   10   12         sample on (b3), the rest on (u3)
        9     11

Short runs (3 s): attack-free (UAV 6's gains those of a normal agent) gives no flag; the
scenario's repulsive UAV 6 is flagged within the hold time plus two periods, with its four
neighbours as Layer 2, the same to the bit when run again.
"""
from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from controllers.conventional import conventional_accel
from controllers.detect import DetectConfig, ResidualDetector, acceleration_residual
from controllers.graph import geometry
from controllers.malicious import MaliciousGains, malicious_accel, regressor
from controllers.registry import preset
from controllers.swarm import SwarmController
from cosim.errors import ScenarioError
from cosim.config.initial import initial_state
from cosim.run import RunOptions, execute
from cosim.config.scenario import apply_overrides, load_scenario, parse_scenario

from .conftest import ROOT, SCENARIOS

FLIGHT = SCENARIOS / "flight_13uav.toml"
NORMAL_GAINS = ["malicious.k_v=1.0", "malicious.k_a=1.0", "malicious.k_r=1.0"]


def test_residual_is_the_finite_difference_against_the_prediction():
    dt = 0.02
    v_prev = np.array([[30.0, 0.0], [20.0, 5.0]])
    v_now = np.array([[30.1, 0.0], [20.0, 5.0]])          # agent 0: +5 m/s^2 along x
    u_pred = np.array([[1.0, 4.0], [0.0, 0.0]])
    r = acceleration_residual(v_prev, v_now, u_pred, dt)
    # agent 0: |(5, 0) - (1, 4)| = |(4, -4)| = 4 sqrt(2); agent 1: 0
    assert r == pytest.approx([4.0 * np.sqrt(2.0), 0.0], abs=1e-9)

    det = ResidualDetector(DetectConfig(threshold_mps2=5.0, hold_s=0.06), 2, dt)
    assert det.hold == 3
    flags = []
    for n in range(5):                 # sample 0: nothing to difference; then 4 sqrt 2 > 5
        v = v_prev + n * (v_now - v_prev)
        flags.append(det.update(v))
        det.expect(v, u_pred)
    assert [len(f) for f in flags] == [0, 0, 0, 1, 0]        # after 3 samples above, once
    d = flags[3][0]
    assert (d.agent, d.t_s) == (0, pytest.approx(3 * dt))
    assert d.residual_mps2 == pytest.approx(4.0 * np.sqrt(2.0), abs=1e-9)
    assert not det.monitored[0] and det.monitored[1]


def test_the_first_prediction_is_the_conventional_law_for_every_agent():
    sc = load_scenario(FLIGHT)
    init = initial_state(sc, 1)
    cfg = preset(sc.flocking_config(), "paper-detect")
    ctrl = SwarmController(cfg, init.pos_m, init.vel_mps)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    u = ctrl.step(init.pos_m, init.vel_mps, dt).u_mps2
    geo = geometry(init.pos_m, init.vel_mps, cfg.R_m, None, cfg.R_add_m, cfg.E)
    a2 = conventional_accel(geo, geo.adj, cfg.R_m, cfg.E)
    normal = np.arange(13) != 6
    assert np.array_equal(u[normal], a2[normal])
    assert np.array_equal(ctrl.law.detector._prev[1], a2)
    # the plant side still makes UAV 6 malicious
    C = regressor(geo, 6, geo.adj[6], cfg.R_m, cfg.E)
    assert np.array_equal(u[6], malicious_accel(C, cfg.gains.vector()))
    assert not np.allclose(u[6], a2[6])


def _run(tmp_path, name, sets, duration=3.0, controller="paper-detect", **kw):
    sc = apply_overrides(load_scenario(FLIGHT), sets) if sets else load_scenario(FLIGHT)
    summary, code = execute(sc, RunOptions(controller=controller, duration_s=duration,
                                           plant="ideal",
                                           out_dir=tmp_path / name, record=False, **kw))
    assert code == 0
    return summary


@pytest.fixture(scope="module")
def attack_3s(tmp_path_factory):
    """The scenario's repulsive UAV 6 under paper-detect, 3 s on the ideal plant."""
    return _run(tmp_path_factory.mktemp("attack"), "a", [])


def test_no_flag_without_a_malicious_agent(tmp_path):
    s = _run(tmp_path, "free", NORMAL_GAINS)
    assert s["detections"] == [] and s["detection_latency_s"] is None
    assert s["detect"]["false_positives"] == 0 and s["detect"]["onsets_s"] == {}
    # the margin is large: the ideal plant's residual is the float32 set-point's rounding
    assert s["detect"]["peak_held_residual_normal_mps2"] < 1e-2 * s["detect"]["threshold_mps2"]


def test_the_malicious_agent_is_flagged_and_the_layers_built_around_it(attack_3s, tmp_path):
    s = attack_3s
    dt = 1.0 / 50
    d = s["detections"]
    assert [e["agent"] for e in d] == [6], d
    assert d[0]["malicious"] and d[0]["refused"] is None
    assert d[0]["layer2"] == [2, 5, 7, 10]
    assert s["detection_latency_s"] <= s["detect"]["hold_s"] + 2 * dt
    assert d[0]["residual_mps2"] > s["detect"]["threshold_mps2"]
    assert s["detect"]["false_positives"] == 0
    again = _run(tmp_path, "b", [])
    assert again["final"]["positions_m"] == s["final"]["positions_m"]
    assert again["detections"] == d


def test_after_the_flag_the_swarm_flies_the_paper_law_not_the_conventional_one(attack_3s,
                                                                              tmp_path):
    """What the re-layering gives a user: UAV 6 flagged at 0.1 s, its Layer 2 on (b3) and the
    rest on (u3) from then on, so at 3 s the cage is as closed as under the known-identity
    ``paper`` law (which had 0.1 s more), not as open as under the conventional law (a2),
    which every UAV flies until a flag. A flag that rebuilt nothing would end at (a2)'s
    containment error and outcome."""
    pd = attack_3s
    paper = _run(tmp_path, "paper", [], controller="paper")
    a2 = _run(tmp_path, "a2", [], controller="conventional")
    e_pd, e_paper, e_a2 = (s["final"]["containment_error_m"] for s in (pd, paper, a2))
    assert e_paper < e_a2                         # the cage needs the paper's law at all
    assert abs(e_pd - e_paper) < abs(e_pd - e_a2) / 4, (e_pd, e_paper, e_a2)
    assert pd["outcome"] == paper["outcome"] == "contained" != a2["outcome"]
    assert pd["detections"][0]["contained_at_end"]
    assert pd["detections"][0]["containment_error_m"] == pytest.approx(e_pd)


def test_detections_with_a_threshold_too_low_are_counted_as_false(tmp_path):
    s = _run(tmp_path, "low", [*NORMAL_GAINS, "detect.threshold_mps2=1e-9", "detect.hold_s=0.02"],
             duration=0.2)
    assert s["detect"]["false_positives"] == len(s["detections"]) > 0
    assert all(not e["malicious"] for e in s["detections"])


@pytest.mark.parametrize("setting, where", [
    ("detect.hold_s=0", "[detect].hold_s must be in (0, 100000], got 0"),
    ("detect.command_limit_mps2=-1", "[detect].command_limit_mps2 must be > 0"),
    ("detect.window=3", "[detect]"),
])
def test_bad_detect_keys_are_named(setting, where):
    with pytest.raises(ScenarioError, match=re.escape(where)):
        apply_overrides(load_scenario(FLIGHT), [setting])


def test_bad_detect_input_is_one_line_exit_2_nothing_created(tmp_path):
    out = tmp_path / "o"
    p = subprocess.run([sys.executable, "-m", "cosim", "run", str(FLIGHT), "--controller",
                        "paper-detect", "--set", "detect.threshold_mps2=-1", "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "[detect].threshold_mps2 must be > 0" in lines[0], p.stderr
    assert not out.exists()


def test_cosim_run_prints_each_flag_with_its_latency_and_layer2(tmp_path, capsys):
    from cosim.cli import main

    code = main(["run", str(FLIGHT), "--plant", "ideal", "--controller", "paper-detect",
                 "--duration", "0.5", "--out", str(tmp_path / "o"), "--no-record",
                 "--no-report"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert ("detected             UAV 6 at 0.10 s (latency 0.10 s), Layer 2 [2, 5, 7, 10]"
            in out), out
    code = main(["run", str(FLIGHT), "--plant", "ideal", "--duration", "0.1", "--out",
                 str(tmp_path / "p"), "--no-record", "--no-report"])
    lines = capsys.readouterr().out.splitlines()
    assert code == 0 and not [x for x in lines if x.startswith("  detect")]  # does not detect


# ---------------------------------------------------------------- the role moves
def _moving_text(entry: str) -> str:
    text = FLIGHT.read_text()
    return text.replace("[malicious]\n", f"[malicious]\nschedule = [{entry}]\n", 1)


def test_schedule_entries_move_the_role_and_bad_ones_are_named():
    sc = parse_scenario(_moving_text("{t_s = 1.0, agent = 3}"))
    assert sc.role_schedule() == ((1.0, 3),) and sc.gains_schedule() == ()
    sc = parse_scenario(_moving_text("{t_s = 1.0, agent = 3, k_v = 1.0, k_a = 40.0, k_r = 0.0}"))
    assert sc.gains_schedule() == ((1.0, MaliciousGains(1.0, 40.0, 0.0)),)
    with pytest.raises(ScenarioError, match=r"\[malicious\]\.schedule\[0\]\.agent"):
        parse_scenario(_moving_text("{t_s = 1.0, agent = 13}"))
    with pytest.raises(ScenarioError, match=r"\[malicious\]\.schedule\[0\]: expected"):
        parse_scenario(_moving_text("{t_s = 1.0, agent = 3, k_v = 1.0}"))


def test_after_the_move_the_new_agent_runs_a3_and_the_old_one_a2():
    sc = parse_scenario(_moving_text("{t_s = 0.1, agent = 3}"))
    init = initial_state(sc, 1)
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    base = sc.flocking_config()
    for law in ("paper", "conventional", "paper-detect"):
        cfg = preset(base, law)
        fixed = SwarmController(replace(cfg, role_schedule=()), init.pos_m, init.vel_mps)
        moving = SwarmController(cfg, init.pos_m, init.vel_mps)
        pos, vel = init.pos_m.copy(), init.vel_mps.copy()
        for n in range(8):
            u_fixed = fixed.step(pos, vel, dt).u_mps2
            info = moving.step(pos, vel, dt)
            u, geo = info.u_mps2, info.geo
            if n * dt + 0.5 * dt < 0.1:
                assert np.array_equal(u, u_fixed), (law, n)
            else:
                C3 = regressor(geo, 3, geo.adj[3], cfg.R_m, cfg.E)
                assert np.array_equal(u[3], malicious_accel(C3, cfg.gains.vector())), law
                a2 = conventional_accel(geo, geo.adj, cfg.R_m, cfg.E)
                assert np.array_equal(u[6], a2[6]), (law, n)   # normal again
            pos = pos + dt * vel
            vel = vel + dt * u

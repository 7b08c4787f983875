"""The control delay ([sim].delay_steps, cosim.loop.delay) and the delay-compensated law
(paper-predict, controllers.predict), in process.

::

    state_n ──► controller ──► u_n ──► [ u_(n-1) ... u_(n-D) ] ──► plant holds u_(n-D)

* D = 0 is the undelayed run, bit for bit; paper-predict with D = 0 is the paper's law,
  bit for bit.
* With D = 3 the set-point the plant gets at step n is the one computed at step n - 3
  (a recording plant behind the delay line, against the telemetry's computed set-points);
  zero acceleration over the first 3 periods.
* One seed where the paper's law loses a delay (D = 8) that paper-predict holds.
* The predictor against values worked out by hand; rows evaluated one at a time equal
  the whole swarm's evaluation (what one controller process per UAV relies on).
* Bad values refused with one line, exit 2, nothing created.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest

from controllers.predict import predict_states
from controllers.swarm import SwarmController, preset
from cosim.cli import main
from cosim.config.initial import initial_state
from cosim.config.scenario import apply_overrides, load_scenario

from .conftest import SCENARIOS, run_scenario

FLIGHT = SCENARIOS / "flight_13uav.toml"
SHORT = {"duration_s": 2.0, "record": False, "plant": "ideal"}


def _telemetry(run_dir) -> dict[str, np.ndarray]:
    t = pq.read_table(run_dir / "telemetry.parquet").to_pydict()
    return {k: np.asarray(v) for k, v in t.items()}


def _same_run(a_dir, b_dir) -> None:
    ta, tb = _telemetry(a_dir), _telemetry(b_dir)
    assert ta.keys() == tb.keys()
    for k in ta:
        assert np.array_equal(ta[k], tb[k]), k


def test_zero_delay_is_the_undelayed_run(tmp_path):
    sc = load_scenario(FLIGHT)
    plain = run_scenario(sc, tmp_path / "plain", **SHORT)
    zero = run_scenario(apply_overrides(sc, ["sim.delay_steps=0"]), tmp_path / "zero", **SHORT)
    assert plain["delay_steps"] == zero["delay_steps"] == 0
    assert zero["final"] == plain["final"]
    _same_run(tmp_path / "plain", tmp_path / "zero")
    # a delay changes the run (the setting reaches the plant) and is recorded
    late = run_scenario(apply_overrides(sc, ["sim.delay_steps=3"]), tmp_path / "late", **SHORT)
    assert late["delay_steps"] == 3 and late["overrides"] == ["sim.delay_steps=3"]
    assert late["final"]["positions_m"] != plain["final"]["positions_m"]


def test_predictive_law_without_delay_is_the_paper_law(tmp_path):
    sc = load_scenario(FLIGHT)
    paper = run_scenario(sc, tmp_path / "paper", controller="paper", **SHORT)
    pred = run_scenario(sc, tmp_path / "pred", controller="paper-predict", **SHORT)
    assert pred["controller"] == "paper-predict"
    assert pred["final"] == paper["final"] and pred["estimate"] == paper["estimate"]
    _same_run(tmp_path / "paper", tmp_path / "pred")


def test_paper_predict_holds_a_delay_the_paper_law_does_not(tmp_path):
    """README's delay-margin table in small: flight_13uav on the point mass, seed 2, 10 s.
    At D = 5 (100 ms, within both laws' margin) the paper's law is contained; at D = 8
    (160 ms) it is not converged (the Layer-3 UAVs oscillate about the mean velocity: the
    switching term of (u3) on 160 ms old velocities; the spread is above its tolerance with
    no collision), while paper-predict, the same law on the predicted states, is contained.
    (At the scenario's full 60 s the outcomes are the same, spreads 1.22 and 0.0018 m/s.)"""
    sc = load_scenario(FLIGHT)
    tol = sc["outcome"]["velocity_spread_tol_mps"]
    run = {}
    for law, d in (("paper", 5), ("paper", 8), ("paper-predict", 8)):
        run[law, d] = run_scenario(apply_overrides(sc, [f"sim.delay_steps={d}"]),
                                   tmp_path / f"{law}{d}", controller=law, seed=2,
                                   duration_s=10.0, record=False, plant="pointmass")
        assert run[law, d]["delay_steps"] == d
        assert run[law, d]["min_separation_m"] > sc["outcome"]["collision_distance_m"]
    assert run["paper", 5]["outcome"] == "contained"
    late = run["paper", 8]
    assert late["outcome"] == "not_converged" and late["final"]["velocity_spread_mps"] > tol
    assert late["final"]["containment_error_m"] < sc["outcome"]["containment_tol_m"]
    assert run["paper-predict", 8]["outcome"] == "contained"


@pytest.mark.parametrize("controller", ["paper", "paper-predict"])
def test_setpoint_applied_three_steps_late(recording_plant, tmp_path, controller):
    # every control sample in the telemetry (output rate = control rate, 50 Hz)
    sc = apply_overrides(load_scenario(FLIGHT), ["sim.delay_steps=3", "sim.output_rate_hz=50"])
    s = run_scenario(sc, tmp_path, duration_s=1.0, record=False, plant="recording",
                     controller=controller)
    assert s["exit_code"] == 0 and s["delay_steps"] == 3
    tel = _telemetry(tmp_path)
    steps = np.unique(tel["step"])
    assert np.array_equal(steps, np.arange(51))           # samples 0..50
    order = np.lexsort((tel["agent"], tel["step"]))
    u = np.stack([tel["ux_mps2"][order], tel["uy_mps2"][order]], axis=-1).reshape(51, sc.n, 2)
    applied = np.stack(recording_plant[0].applied)        # (50, N, 2): steps 0..49
    assert applied.shape == (50, sc.n, 2)
    assert not applied[:3].any()                           # zero acceleration first
    computed = u[:47].astype(np.float32).astype(np.float64)   # as the set-point carries it
    assert np.array_equal(applied[3:], computed)
    assert np.abs(u[:47]).max() > 0.1                      # the check compares real commands


def test_predictor_by_hand():
    """D = 2, T = 0.1 s; agent 1 predicts with its two set-points (1, 0) then (0, 2)."""
    pos = np.array([[0.0, 0.0], [10.0, 5.0], [-3.0, 4.0]])
    vel = np.array([[1.0, 2.0], [3.0, -1.0], [0.0, 0.5]])
    pipe = np.array([[1.0, 0.0], [0.0, 2.0]])
    p, v = predict_states(pos, vel, 1, pipe, 0.1)
    # others: x + 0.2 v
    assert p[0] == pytest.approx([0.2, 0.4], abs=1e-12)
    assert p[2] == pytest.approx([-3.0, 4.1], abs=1e-12)
    assert np.array_equal(v[[0, 2]], vel[[0, 2]])
    # itself: v + 0.1 (1, 2) = (3.1, -0.8);
    # x + 0.2 v + 0.01 (1.5 (1, 0) + 0.5 (0, 2)) = (10.6 + 0.015, 4.8 + 0.01)
    assert v[1] == pytest.approx([3.1, -0.8], abs=1e-12)
    assert p[1] == pytest.approx([10.615, 4.81], abs=1e-12)
    # exact for a double integrator under a zero-order hold: integrate it finely
    x, w, h = pos[1].copy(), vel[1].copy(), 1e-4
    for a in pipe:
        for _ in range(1000):
            x, w = x + h * w + 0.5 * h * h * a, w + h * a
    assert p[1] == pytest.approx(x, abs=1e-9) and v[1] == pytest.approx(w, abs=1e-9)
    # no delay: the measured state
    p0, v0 = predict_states(pos, vel, 1, np.zeros((0, 2)), 0.1)
    assert np.array_equal(p0, pos) and np.array_equal(v0, vel)


def _controllers(delay_steps: int, law: str = "paper-predict"):
    sc = load_scenario(FLIGHT)
    init = initial_state(sc, 1, False)
    cfg = replace(preset(sc.flocking_config(), law), delay_steps=delay_steps)
    return init, cfg


def test_predictive_rows_one_at_a_time_equal_the_swarm():
    init, cfg = _controllers(2)
    whole = SwarmController(cfg, init.pos_m, init.vel_mps)
    rows = [SwarmController(cfg, init.pos_m, init.vel_mps) for _ in range(len(init.pos_m))]
    rng = np.random.default_rng(3)
    pos, vel = init.pos_m.copy(), init.vel_mps.copy()
    for _ in range(6):
        u = whole.step(pos, vel, 0.02).u_mps2
        for i, c in enumerate(rows):
            assert np.array_equal(c.step(pos, vel, 0.02, rows=[i]).u_mps2[i], u[i])
        pos = pos + 0.02 * vel + rng.normal(0, 0.05, pos.shape)
        vel = vel + 0.02 * u + rng.normal(0, 0.05, vel.shape)


def test_prediction_changes_the_command_and_uses_the_pipe():
    """With D = 2 the first command is the paper law's on the constant-velocity prediction
    (the pipe is still zero; Layer 3, which has no feed-forward measured elsewhere); the
    law remembers what it sent."""
    init, cfg = _controllers(2)
    pred = SwarmController(cfg, init.pos_m, init.vel_mps)
    paper = SwarmController(replace(cfg, law="paper"), init.pos_m, init.vel_mps)
    u_pred = pred.step(init.pos_m, init.vel_mps, 0.02).u_mps2
    shifted = paper.step(init.pos_m + 0.04 * init.vel_mps, init.vel_mps, 0.02).u_mps2
    l3 = list(pred.layers.layer3)
    assert np.allclose(u_pred[l3], shifted[l3], rtol=0, atol=1e-9)
    now = SwarmController(replace(cfg, law="paper"), init.pos_m, init.vel_mps)
    assert not np.allclose(u_pred[l3], now.step(init.pos_m, init.vel_mps, 0.02).u_mps2[l3],
                           rtol=0, atol=1e-6)
    normal = np.ones(len(u_pred), dtype=bool)
    normal[cfg.malicious] = False
    pipe = pred.law.pipe_mps2
    assert not pipe[0].any()
    assert np.array_equal(pipe[1][normal], u_pred[normal].astype(np.float32))


@pytest.mark.parametrize("value", ["-1", "1001", "2.5", "abc"])
def test_bad_delay_refused(tmp_path, capsys, value):
    out = tmp_path / "run"
    code = main(["run", str(FLIGHT), "--quiet", "--no-record", "--no-report",
                 "--out", str(out), "--delay-steps", value])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "[sim].delay_steps" in err
    assert not out.exists()


def test_delay_over_udp_refused(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(FLIGHT), "--quiet", "--no-record", "--no-report", "--out", str(out),
                 "--transport", "udp", "--delay-steps", "2"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "[sim].delay_steps" in err and "in-process only" in err
    assert not out.exists()


def test_predicted_geometry_equals_each_agents_own_geometry():
    """Row i of the one predicted geometry is agent i's whole prediction's row i."""
    from controllers.graph import geometry
    from controllers.predict import predicted_geometry, predicted_geometry_reference

    init, cfg = _controllers(3)
    rng = np.random.default_rng(5)
    geo = geometry(init.pos_m, init.vel_mps, cfg.R_m, None, cfg.R_add_m, cfg.E)
    pipe = rng.normal(0.0, 3.0, (3, *init.pos_m.shape))
    args = (geo, init.vel_mps, pipe, 0.02, cfg.R_m, cfg.R_add_m, cfg.E)
    fast, ref = predicted_geometry(*args), predicted_geometry_reference(*args)
    for name in ("x_ij", "v_ij", "dist_m"):
        assert np.allclose(getattr(fast, name), getattr(ref, name), rtol=0, atol=1e-12), name
    assert np.array_equal(fast.adj, ref.adj)
    for a, b in zip(fast.factors(cfg.R_m, cfg.E), ref.factors(cfg.R_m, cfg.E)):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12)
    assert not np.allclose(fast.x_ij, geo.x_ij, atol=1e-3)    # the prediction moved it

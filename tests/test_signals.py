"""Ctrl-C and SIGTERM keep the data: one final sample, at one time, everywhere.

The signal is sent at a known simulation time (from the progress callback, which
the loop calls at each telemetry sample), or to a run that cannot end first,
so nothing here depends on how fast the machine is.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from cosim.errors import RunAborted
from cosim.run import RunOptions, StopRequest, execute, handle_signals
from cosim.output.rundir import load_run
from cosim.config.scenario import load_scenario
from cosim.output.summary import OUTCOMES

from .conftest import ROOT, SCENARIOS

PAPER = SCENARIOS / "paper_13uav.toml"


def _kill_at(t_stop_s: float, signum: int, times: int = 1):
    """A progress callback that sends ``signum`` to this process at t >= t_stop_s."""
    sent = []

    def progress(t_s, wall_s, swarm):
        if t_s >= t_stop_s and not sent:
            sent.append(t_s)
            for _ in range(times):
                os.kill(os.getpid(), signum)
    return progress, sent


def _check_one_final_sample(out, s):
    """final.*, H_final, the last telemetry row, sim_time_s and the message agree."""
    _, a = load_run(out)
    t_last = float(a["t_s"][-1])
    assert t_last == pytest.approx(s["sim_time_s"], abs=1e-12)
    assert re.search(r"t = ([0-9.]+) s", s["error"]).group(1) == f"{t_last:.3f}"
    np.testing.assert_array_equal(a["pos_m"][-1], np.asarray(s["final"]["positions_m"]))
    np.testing.assert_array_equal(a["vel_mps"][-1], np.asarray(s["final"]["velocities_mps"]))
    assert s["lyapunov"]["H_final"] == pytest.approx(float(a["swarm.H"][-1]), rel=1e-15)
    return t_last


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_in_process_stops_at_the_next_sample_and_keeps_the_data(tmp_path, signum):
    sc = load_scenario(PAPER)
    progress, sent = _kill_at(0.2, signum)
    stop = StopRequest()
    opts = RunOptions(out_dir=tmp_path, duration_s=5.0, progress=progress, stop=stop,
                      record=True, report=True)
    with handle_signals(stop):
        s, code = execute(sc, opts)
    assert code == 130
    assert s["outcome"] == "interrupted" and s["outcome_estimate"] in OUTCOMES
    assert s["outcome_estimate"] != "interrupted"
    assert s["interrupted_by"] == signal.Signals(signum).name
    t_last = _check_one_final_sample(tmp_path, s)
    # the signal came at the 0.2 s sample: the loop stopped at the very next one (2 ms on)
    assert sent == [pytest.approx(0.2)] and t_last == pytest.approx(0.202)
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "interrupted"
    # an interrupted run skips the recording and the figures
    assert not (tmp_path / "recording.rrd").exists() and not list(tmp_path.glob("*.png"))
    # the handlers are restored afterwards
    assert signal.getsignal(signal.SIGTERM) is not None


def test_a_second_signal_changes_nothing_written_and_no_traceback(tmp_path):
    sc = load_scenario(PAPER)
    progress, _ = _kill_at(0.1, signal.SIGTERM, times=2)
    stop = StopRequest()
    with handle_signals(stop):
        s, code = execute(sc, RunOptions(out_dir=tmp_path, duration_s=5.0, progress=progress,
                                         stop=stop, record=True, report=True))
    assert code == 130 and stop.count == 2 and s["outcome"] == "interrupted"
    _check_one_final_sample(tmp_path, s)


def test_a_signal_while_the_figures_are_drawn_abandons_them(tmp_path, monkeypatch):
    """The run ended; a signal during the figures leaves the data and no figure at all."""
    from cosim.output import report

    real_fig6 = report.fig6

    def fig6_then_signal(*a, **kw):
        real_fig6(*a, **kw)
        os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(report, "fig6", fig6_then_signal)
    sc = load_scenario(PAPER)
    stop = StopRequest()
    with handle_signals(stop), pytest.raises(RunAborted):
        execute(sc, RunOptions(out_dir=tmp_path, duration_s=0.2, stop=stop, record=False,
                               report=True))
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] != "interrupted" and s["sim_time_s"] == pytest.approx(0.2)
    assert pq.read_table(tmp_path / "telemetry.parquet").num_rows > 0
    assert not list(tmp_path.glob("*.png"))   # all figures or none


def test_sigterm_to_a_cosim_run_process_keeps_the_telemetry(tmp_path):
    """A real process: SIGTERM once its run directory exists (the run cannot end first:
    10000 s of simulated time)."""
    out = tmp_path / "o"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(PAPER), "--duration",
                          "10000", "--no-record", "--no-report", "--quiet", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         cwd=ROOT)
    try:
        deadline = time.monotonic() + 300
        while not out.exists():
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "the run directory never appeared"
            time.sleep(0.05)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert err.count("\n") == 1 and "interrupted at t = " in err and "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "interrupted" and s["interrupted_by"] == "SIGTERM"
    _check_one_final_sample(out, s)


class _Unreadable:
    """A plant extra whose conversion to an array raises ``exc`` (KeyboardInterrupt, or
    that wrapped in a SystemError as compiled code does)."""

    def __init__(self, wrapped: bool = False):
        self.wrapped = wrapped

    def __array__(self, dtype=None, copy=None):
        if self.wrapped:
            raise SystemError("CPUDispatcher(<function pair_geometry>) returned a result "
                              "with an exception set") from KeyboardInterrupt()
        raise KeyboardInterrupt


class _CtrlCWhileRecording:
    """The ideal plant with an ``airspeed_mps`` extra, and a Ctrl-C (KeyboardInterrupt,
    as over UDP) landing half-way through the recording of its ``at_sample``-th recorded
    sample: after that sample's positions, velocities and commands went into the
    telemetry, before its extras and its swarm row."""

    def __init__(self, plant, at_sample: int, wrapped: bool = False):
        self.plant, self.n_agents, self.dim = plant, plant.n_agents, plant.dim
        self.at_sample, self.extras, self.wrapped = at_sample, 0, wrapped

    def state(self, extra: bool = True):
        st = self.plant.state(extra)
        if extra:
            self.extras += 1
            st.extra["airspeed_mps"] = (_Unreadable(self.wrapped) if self.extras == self.at_sample
                                        else np.linalg.norm(st.vel_mps, axis=1))
        return st

    def step(self, accel_cmd_mps2) -> None:
        self.plant.step(accel_cmd_mps2)

    def counters(self) -> dict:
        return self.plant.counters()

    def close(self) -> None:
        self.plant.close()


@pytest.mark.parametrize("wrapped", [False, True], ids=["KeyboardInterrupt", "SystemError"])
def test_an_interrupt_half_way_through_a_sample_keeps_the_samples_recorded_whole(tmp_path,
                                                                                 wrapped):
    """Over UDP a Ctrl-C is a KeyboardInterrupt wherever the loop is; one that lands inside
    the recording of a sample left the telemetry's columns of different lengths, and
    writing them failed (the whole telemetry lost). The run keeps the samples recorded
    whole, and final.*, H_final and the message are the last of them. The same when the
    interrupt arrives wrapped in the SystemError Python makes of it under a call into
    compiled code (a controller process exited 1 that way in CI; such a run ended
    "diverged")."""
    from cosim.plants.registry import get_plant
    from cosim.run.transports import register_transport, unregister_transport

    def start(s):   # a cosim.run.transports.TransportSetup
        plant = get_plant(s.plant_kind).make(s.sc, s.init, s.dt_s, s.seed, None)
        return _CtrlCWhileRecording(plant, at_sample=6, wrapped=wrapped), s.controller

    register_transport("ctrl-c-while-recording", start)
    try:
        s, code = execute(load_scenario(PAPER), RunOptions(
            out_dir=tmp_path, duration_s=5.0, transport="ctrl-c-while-recording",
            record=False, report=False))
    finally:
        unregister_transport("ctrl-c-while-recording")
    assert code == 130 and s["outcome"] == "interrupted"
    t_last = _check_one_final_sample(tmp_path, s)
    _, a = load_run(tmp_path)
    assert len(a["t_s"]) == 5 and a["airspeed_mps"].shape == (5, 13)   # the 6th was cut
    swarm = pq.read_table(tmp_path / "swarm.parquet")
    assert swarm.num_rows == 5 and swarm.column("t_s").to_pylist()[-1] == t_last


class _SignalOnCounters:
    """The ideal plant whose ``counters()`` (over UDP: the processes stopped, reaped and
    their reports read, after the loop) receives a SIGINT."""

    def __init__(self, plant):
        self.plant, self.n_agents, self.dim = plant, plant.n_agents, plant.dim
        self.state, self.step, self.close = plant.state, plant.step, plant.close

    def counters(self) -> dict:
        os.kill(os.getpid(), signal.SIGINT)
        return self.plant.counters()


@pytest.mark.parametrize("during", ["the processes' stop", "the telemetry's write"])
def test_a_signal_after_the_loop_waits_for_the_data(tmp_path, monkeypatch, during):
    """Without a StopRequest (over UDP a Ctrl-C is a KeyboardInterrupt) a second Ctrl-C
    could land after the loop, while the processes are stopped or the telemetry is
    written, and lose the whole run: it now waits for the telemetry and summary.json, then
    the run exits 130 without the recording and figures."""
    from cosim.plants.registry import get_plant
    from cosim.output.telemetry import TelemetryBuffer
    from cosim.run.transports import register_transport, unregister_transport

    if during == "the telemetry's write":
        real_write = TelemetryBuffer.write

        def signal_then_write(self, *a, **kw):
            os.kill(os.getpid(), signal.SIGINT)
            return real_write(self, *a, **kw)

        monkeypatch.setattr(TelemetryBuffer, "write", signal_then_write)
        transport = "inproc"
    else:
        transport = "signal-on-counters"
        register_transport(transport, lambda s: (_SignalOnCounters(
            get_plant(s.plant_kind).make(s.sc, s.init, s.dt_s, s.seed, None)), s.controller))
    before = signal.getsignal(signal.SIGINT)
    try:
        s, code = execute(load_scenario(PAPER), RunOptions(
            out_dir=tmp_path, duration_s=0.2, transport=transport, record=True, report=True))
    except KeyboardInterrupt:
        pytest.fail(f"the signal during {during} interrupted the writing of the data")
    finally:
        unregister_transport("signal-on-counters")
    assert code == 130 and s["sim_time_s"] == pytest.approx(0.2)
    assert pq.read_table(tmp_path / "telemetry.parquet").num_rows == 13 * len(
        pq.read_table(tmp_path / "swarm.parquet"))
    assert json.loads((tmp_path / "summary.json").read_text())["run_id"] == s["run_id"]
    assert not (tmp_path / "recording.rrd").exists() and not list(tmp_path.glob("*.png"))
    assert signal.getsignal(signal.SIGINT) is before   # restored


def test_a_signal_while_a_process_starts_reaches_the_runs_handler_after_it():
    """A UDP run starts its processes with signals deferred (a Ctrl-C inside Popen would
    leave a started child that nobody stops); the signal then goes to the run's handler,
    which records it (summary.json's ``interrupted_by``) and, in a UDP run's start-up,
    raises KeyboardInterrupt."""
    from cosim.net.children import _signals_deferred

    stop = StopRequest()
    stop.phase = "interrupt"
    with handle_signals(stop):
        with pytest.raises(KeyboardInterrupt), _signals_deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):   # the deferring handler runs at one of these bytecodes
                pass
            assert stop.count == 0
    assert stop.count == 1 and stop.signum == signal.SIGTERM


def test_the_runs_handler_hides_only_the_interrupt_it_acts_on(monkeypatch):
    """A KeyboardInterrupt the handler raised into a finaliser is not printed (the run acts
    on the request it recorded); anything else Python drops there still is."""
    printed = []

    def hook(u):
        printed.append(u.exc_type)

    monkeypatch.setattr(sys, "unraisablehook", hook)

    class Raises:
        def __init__(self, exc):
            self.exc = exc

        def __del__(self):
            raise self.exc

    stop = StopRequest()
    stop.phase = "interrupt"
    with handle_signals(stop):
        Raises(ValueError("not ours"))
        Raises(KeyboardInterrupt())   # no signal yet: not the handler's
        stop.request(signal.SIGINT)
        Raises(KeyboardInterrupt())   # the handler's: hidden
        Raises(ValueError("not ours"))
    assert printed == [ValueError, KeyboardInterrupt, ValueError]
    assert sys.unraisablehook is hook


@pytest.mark.parametrize("exc, stopped", [
    (SystemExit(143), "stopped"), (KeyboardInterrupt(), "interrupted"),
    ("wrapped SystemExit", "stopped"), (SystemError("a real one"), None),
    (ValueError("bad"), None)])
def test_a_process_stopped_in_compiled_code_exits_0_as_stopped(exc, stopped, tmp_path):
    """A plant or controller process (cosim.net.common.run_node) stopped by SIGTERM exits 0
    with its report, also when the SystemExit came wrapped in a SystemError (a
    controller stopped in the middle of a numba call exited 1 in CI); any other
    exception is an error, exit 1."""
    from cosim.net.common import run_node

    class Node:
        report_path = tmp_path / "node.json"
        exit, error = "running", None

        def report(self):
            return {"exit": self.exit, "error": self.error}

    def run(node):
        if exc == "wrapped SystemExit":
            raise SystemError("CPUDispatcher(<function pair_geometry>) returned a result "
                              "with an exception set") from SystemExit(143)
        raise exc

    closed = []
    code = run_node("cosim controller 4", Node, run, closed.append)
    rep = json.loads((tmp_path / "node.json").read_text())
    assert len(closed) == 1
    if stopped:
        assert code == 0 and rep == {"exit": stopped, "error": None}
    else:
        assert code == 1 and rep["exit"] == "error" and str(exc) in rep["error"]

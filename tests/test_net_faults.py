"""Faults a ``cosim run --transport udp`` must survive, and no process left behind.

Each test runs ``cosim run`` as a child process on 127.0.0.1 with its own
block of ports, the paper's scenario at 50 Hz with k_r = 10 (a stiffness the
50 Hz step can integrate; the paper's 450000 needs 500 Hz), so that a few
seconds of flight are a few hundred lock steps:

* a controller killed mid-run: its plant falls back, the run finishes, and
  summary.json says which UAV and when;
* a plant killed mid-run: outcome "diverged", telemetry and summary written;
* Ctrl-C (SIGINT), SIGTERM and SIGKILL of the orchestrator: every child goes;
* non-MAVLink bytes, truncated frames, unsigned and wrongly signed set-points
  sent to every port during a run: counted, nothing crashes, and the lock-stepped result is
  still the in-process one.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.net.common import free_base_port, processes_mentioning
from cosim.run import RunOptions, execute
from cosim.scenario import load_scenario
from cosim.transport.codec import Mavlink2Codec
from cosim.transport.messages import (COMPID_CONTROLLER, encode_setpoint, encode_state,
                                      AgentState, sysid_for_uav)

from .conftest import SCENARIOS

N = 13
READY_S = 400.0


@pytest.fixture(scope="module")
def scenario_50hz(tmp_path_factory) -> Path:
    text = (SCENARIOS / "paper_13uav.toml").read_text()
    for key, value in (("control_rate_hz", "50"), ("output_rate_hz", "10"), ("k_r", "10.0")):
        lines = [ln for ln in text.splitlines() if ln.startswith(f"{key} = ")]
        assert len(lines) == 1
        text = text.replace(lines[0], f"{key} = {value}")
    path = tmp_path_factory.mktemp("scn") / "paper_50hz.toml"
    path.write_text(text)
    return path


#: no Rerun recording, no PNG figures (when this version of cosim run makes them)
_QUIET_OUTPUTS = [flag for field, flag in (("record", "--no-record"), ("report", "--no-report"))
                  if field in RunOptions.__dataclass_fields__]


def _start(scn: Path, out: Path, base: int, duration: float, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(scn), "--transport", "udp", "--duration",
         str(duration), "--out", str(out), "--base-port", str(base), "--quiet",
         *_QUIET_OUTPUTS, *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_ready(proc: subprocess.Popen, out: Path) -> None:
    deadline = time.monotonic() + READY_S
    while not (out / "net" / "ready").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "processes not ready"
        time.sleep(0.1)


def _child_pid(base: int, role: str, i: int) -> int:
    port = base + 1 + i + (N if role == "controller" else 0)
    pids = [p for p in processes_mentioning(f"--port {port} ")
            if role in Path(f"/proc/{p}/cmdline").read_bytes().decode(errors="replace")]
    assert len(pids) == 1, pids
    return pids[0]


def _finish(proc: subprocess.Popen, timeout: float = 300.0) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, err.decode(errors="replace")


def _none_left(base: int, within_s: float = 10.0) -> None:
    deadline = time.monotonic() + within_s
    while processes_mentioning(f"127.0.0.1:{base}"):
        assert time.monotonic() < deadline, processes_mentioning(f"127.0.0.1:{base}")
        time.sleep(0.1)


def test_controller_killed_mid_run_its_plant_falls_back_and_the_run_finishes(scenario_50hz,
                                                                            tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 8.0)
    _wait_ready(proc, tmp_path)
    time.sleep(2.0)
    os.kill(_child_pid(base, "controller", 3), signal.SIGKILL)
    code, err = _finish(proc)
    assert code == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    net = s["counters"]["net"]
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 3 and 0.0 < lost["t_s"] < 8.0 and "exited" in lost["reason"]
    (fb,) = net["plant_fallbacks"]  # one episode, from the loss to the end
    assert fb["uav"] == 3 and fb["steps"] > 0 and "controller lost" in fb["reason"]
    assert abs(fb["t_s"] - lost["t_s"]) <= 0.1  # the next step or so
    assert s["counters"]["fallback_steps"][3] == fb["steps"]
    assert sum(s["counters"]["fallback_steps"]) == fb["steps"]
    assert net["exit_codes"]["controller3"] == -signal.SIGKILL
    assert s["sim_time_s"] == pytest.approx(8.0)
    _none_left(base)


def test_plant_killed_mid_run_ends_diverged_with_outputs_written(scenario_50hz, tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 60.0)
    _wait_ready(proc, tmp_path)
    time.sleep(2.0)
    os.kill(_child_pid(base, "plant", 5), signal.SIGKILL)
    code, err = _finish(proc)
    assert code == 1
    assert "plant of UAV 5" in err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "diverged" and "plant of UAV 5" in s["error"]
    assert 0.0 < s["sim_time_s"] < 60.0
    (lost,) = s["counters"]["net"]["plants_lost"]
    assert lost["uav"] == 5
    import pyarrow.parquet as pq

    tel = pq.read_table(tmp_path / "telemetry.parquet")
    assert tel.num_rows > 0 and max(tel.column("t_s").to_pylist()) <= s["sim_time_s"] + 1e-9
    _none_left(base)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_and_reaps_every_process(scenario_50hz, tmp_path, sig):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 600.0)
    _wait_ready(proc, tmp_path)
    time.sleep(1.0)
    assert len(processes_mentioning(f"127.0.0.1:{base}")) == 2 * N
    proc.send_signal(sig)
    code, err = _finish(proc, timeout=60.0)
    assert code == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert "interrupted" in s["error"]
    assert len(s["counters"]["net"]["exit_codes"]) == 2 * N
    _none_left(base, within_s=1.0)


def test_orchestrator_killed_children_exit_by_themselves(scenario_50hz, tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 600.0)
    _wait_ready(proc, tmp_path)
    assert len(processes_mentioning(f"127.0.0.1:{base}")) == 2 * N
    proc.kill()
    proc.communicate()
    _none_left(base, within_s=15.0)


def _attack(base: int, rounds: int = 5) -> dict:
    """Garbage, truncated frames and unsigned set-points/states to all 2N + 1 ports."""
    sent = {"not_mavlink": 0, "truncated": 0, "unsigned": 0, "bad_signature": 0}
    junk = b"this is not MAVLink, just bytes" * 2  # no 0xFD / 0xFE in it
    ports = list(range(base, base + 2 * N + 1))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for r in range(rounds):
            for port in ports:
                i = (port - base - 1) % N
                unsigned = Mavlink2Codec(sysid_for_uav(i), COMPID_CONTROLLER, None)
                forger = Mavlink2Codec(sysid_for_uav(i), COMPID_CONTROLLER, bytes(32))
                sp_msg = encode_setpoint(np.array([50.0, -50.0, 0.0]), 0, sysid_for_uav(i))
                sp = unsigned.pack(sp_msg)
                forged = forger.pack(sp_msg)
                st = unsigned.pack(encode_state(AgentState(i, 10**6, 0, np.zeros(3), np.zeros(3),
                                                           np.zeros(3))))
                for data in (junk, sp[:15], sp, st, forged):
                    s.sendto(data, ("127.0.0.1", port))
                sent["not_mavlink"] += len(junk)
                sent["truncated"] += 1
                sent["unsigned"] += 2
                sent["bad_signature"] += 1
            time.sleep(0.2)
    return sent


def test_garbage_truncated_and_unsigned_to_every_port_counted_result_unchanged(
        scenario_50hz, tmp_path):
    duration = 6.0
    sc = load_scenario(scenario_50hz)
    kw = {"record": False} if "record" in RunOptions.__dataclass_fields__ else {}
    ref, _ = execute(sc, RunOptions(out_dir=tmp_path / "inproc", duration_s=duration, **kw))
    base = free_base_port(N)
    out = tmp_path / "udp"
    proc = _start(scenario_50hz, out, base, duration)
    _wait_ready(proc, out)
    sent = _attack(base)
    code, err = _finish(proc)
    assert code == 0, err
    s = json.loads((out / "summary.json").read_text())
    tot = s["counters"]["net"]["link_totals"]
    assert tot["not_mavlink_bytes"] >= sent["not_mavlink"]
    assert tot["truncated"] >= sent["truncated"]
    assert tot["unsigned"] >= sent["unsigned"]
    assert tot["bad_signature"] >= sent["bad_signature"]
    assert set(s["counters"]["net"]["exit_codes"].values()) == {0}
    assert s["outcome"] == ref["outcome"]
    assert np.max(np.abs(np.array(s["final"]["positions_m"])
                         - np.array(ref["final"]["positions_m"]))) <= 1e-6
    _none_left(base)

"""Hardware-in-the-loop style: a foreign controller board flies a running ``cosim plant``.

The "board" is a plain pymavlink script (common dialect, ``mavutil``, no
project code), run as its own process: it signs with the run's key
(``setup_signing``), says hello with a HEARTBEAT (the plant learns its
address from that first authenticated message), reads LOCAL_POSITION_NED
(``cosim plant --output common``) and answers every state with an
acceleration-only SET_POSITION_TARGET_LOCAL_NED stamped with the state's
``time_boot_ms``: a PD law towards a point 60 m north and 40 m east of
where the UAV started. The plant is lock-stepped on those set-points.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from cosim.net.common import free_base_port
from cosim.transport.keys import generate_key_hex

from .test_net_faults import scenario_50hz  # noqa: F401 - fixture

BOARD = textwrap.dedent('''
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"   # mavutil speaks MAVLink 1 unless told (no signing there)
    from pymavlink import mavutil

    port, key_hex, steps = int(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    # optional: re-sent copies of step 0's state to see before the first answer; after the
    # last answer, listen on until the state of step `steps + linger` (the plant's fallbacks)
    wait_resends = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    linger = int(sys.argv[5]) if len(sys.argv) > 5 else 0
    m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200,
                                   source_component=191, dialect="common")
    m.setup_signing(bytes.fromhex(key_hex), sign_outgoing=True)

    def hello():
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                             mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    hello()
    first = last = None
    n_hb, n_hello, copies, unanswered = 0, 1, 0, []
    t_end = time.time() + 240   # a liveness bound only
    while time.time() < t_end:
        msg = m.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"], blocking=True, timeout=1)
        if msg is None:   # nothing yet: say hello again
            hello()
            n_hello += 1
            continue
        if msg.get_type() == "HEARTBEAT":
            n_hb += 1
            continue
        if last is None and copies - n_hello - 1 < wait_resends:
            copies += 1   # step 0's state (each hello is answered, and the first send)
            if msg.time_boot_ms != 0:
                unanswered.append(msg.time_boot_ms)   # stepped with no set-point
            continue
        if last is not None and msg.time_boot_ms <= last.time_boot_ms:
            continue      # a re-sent copy of a state already answered
        if first is None:
            first = msg
        last = msg
        if msg.time_boot_ms >= (steps + linger) * 20:
            break
        if msg.time_boot_ms >= steps * 20:
            continue      # no longer answering: the plant must fall back
        tn, te = first.x + 60.0, first.y + 40.0      # NED target, m
        an = 0.5 * (tn - msg.x) - 1.2 * msg.vx
        ae = 0.5 * (te - msg.y) - 1.2 * msg.vy
        m.mav.set_position_target_local_ned_send(
            msg.time_boot_ms, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F,
            0, 0, 0, 0, 0, 0, an, ae, 0, 0, 0)
    print(json.dumps({"first": [first.x, first.y], "last": [last.x, last.y, last.vx, last.vy],
                      "t_ms": last.time_boot_ms, "heartbeats": n_hb, "hellos": n_hello,
                      "step0_copies": copies, "unanswered_steps_ms": unanswered}))
''')


def _plant_and_board(scenario, tmp_path, fallback_ms: int):
    """A lock-stepped ``cosim plant`` (UAV 0, common-dialect output, signed with a fresh key)
    and the board script; returns (plant process, port, key hex, report path, board path)."""
    key = generate_key_hex()
    key_file = tmp_path / "mavlink.key"
    key_file.write_text(key + "\n")
    port = free_base_port(0)
    report = tmp_path / "plant0.json"
    plant = subprocess.Popen(
        [sys.executable, "-m", "cosim", "plant", str(scenario), "--id", "0", "--port",
         str(port), "--output", "common", "--key-file", str(key_file), "--summary-json",
         str(report), "--fallback-ms", str(fallback_ms)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    board_py = tmp_path / "board.py"
    board_py.write_text(BOARD)
    return plant, port, key, report, board_py



def external_command(run, name: str) -> list[str]:
    """The command line the orchestrator ``run`` (stderr a text pipe) prints for the
    external process ``name``, read once it says it waits for it."""
    line = ""
    while f"waiting for external {name}" not in line:
        line = run.stderr.readline()
        assert line, run.communicate()
    return run.stderr.readline().split()


def test_a_plain_pymavlink_board_flies_a_cosim_plant(scenario_50hz, tmp_path):
    plant, port, key, report, board_py = _plant_and_board(scenario_50hz, tmp_path, 60000)
    steps = 600  # 12 s at 50 Hz
    try:
        board = subprocess.run([sys.executable, str(board_py), str(port), key, str(steps)],
                               capture_output=True, text=True, timeout=180)
    finally:
        plant.terminate()
        _, err = plant.communicate(timeout=30)
    assert board.returncode == 0, board.stderr
    got = json.loads(board.stdout.strip().splitlines()[-1])
    assert got["t_ms"] == steps * 20 and got["heartbeats"] >= 1
    (n0, e0), (n, e, vn, ve) = got["first"], got["last"]
    # from ~30 m/s cruise, the PD law brings it near the point and nearly to rest
    assert abs(n - (n0 + 60.0)) < 10.0 and abs(e - (e0 + 40.0)) < 10.0, got
    assert abs(vn) < 3.0 and abs(ve) < 3.0, got
    rep = json.loads(report.read_text())
    assert rep["exit"] == "stopped" and rep["error"] is None, err
    assert rep["setpoints_applied"] == steps and rep["fallback_steps"] == 0
    assert rep["link"]["accepted"] >= steps and rep["link"]["unsigned"] == 0


@pytest.mark.parametrize("k", [1, 3])
def test_an_external_controller_started_by_hand_joins_the_lock_step(scenario_50hz, tmp_path, k):
    """``--external controller0``: the orchestrator prints the command line and waits; we
    start it ourselves (as on another board). The run still reproduces the in-process one.
    With process hosts (``--uavs-per-process 3``) UAV 0's controller is simply in no host:
    plant hosts {0, 1, 2} and {3, 4, 5}, controller hosts {1, 2, 3} and {4, 5}."""
    from cosim.run import RunOptions, execute
    from cosim.config.scenario import load_scenario

    from .test_net_faults import _QUIET_OUTPUTS, N, _none_left

    duration = 4.0
    kw = {"record": False} if "record" in RunOptions.__dataclass_fields__ else {}
    ref, _ = execute(load_scenario(scenario_50hz),
                     RunOptions(out_dir=tmp_path / "inproc", duration_s=duration, **kw))
    base = free_base_port(N)
    out = tmp_path / "udp"
    run = subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(scenario_50hz), "--transport", "udp",
         "--duration", str(duration), "--out", str(out), "--base-port", str(base), "--quiet",
         "--external", "controller0", "--uavs-per-process", str(k), *_QUIET_OUTPUTS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    board = None
    try:
        cmd = external_command(run, "controller0")
        assert cmd[1:4] == ["-m", "cosim", "controller"] and "--id" in cmd
        board = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
        # the end of the run reaches the external process too (a signed COMMAND_LONG)
        assert board.wait(timeout=60) == 0
        rep = json.loads(Path(cmd[cmd.index("--summary-json") + 1]).read_text())
        assert rep["exit"] == "ended", rep
    finally:
        if board is not None:
            board.terminate()
            board.wait(timeout=30)
        if run.poll() is None:
            run.kill()
    s = json.loads((out / "summary.json").read_text())
    assert s["counters"]["net"]["external"] == ["controller0"]
    # all but the external one
    assert s["counters"]["net"]["processes"] == (2 * N - 1 if k == 1 else 4)
    if k > 1:
        assert s["counters"]["net"]["hosts"] == {
            "planthost0": [0, 1, 2], "planthost1": [3, 4, 5],
            "controllerhost0": [1, 2, 3], "controllerhost1": [4, 5]}
    assert s["outcome"] == ref["outcome"]
    import numpy as np

    assert np.max(np.abs(np.array(s["final"]["positions_m"])
                         - np.array(ref["final"]["positions_m"]))) <= 1e-6
    _none_left(base)


def test_a_lock_stepped_plant_waits_for_step_0_and_falls_back_only_once_started(
        scenario_50hz, tmp_path):
    """With no set-point, a lock-stepped plant waits at step 0 however long that takes
    (start-up of a swarm, a board plugged in late): falling back there would make the run
    differ from the in-process one. Once its set-points stop, it falls back after
    ``--fallback-ms``.

    No wall-clock wait: the board says hello and does not answer until it has seen 60
    re-sends of step 0's state. The plant re-sends a state after ``--resend-ms`` (50 ms)
    without a set-point, on its own clock, so it has then waited at least 3 s, 10 x
    ``--fallback-ms`` (300 ms), at step 0, on any machine. The board then answers steps
    0-2 and listens until the state of step 5: two steps the plant made by itself."""
    plant, port, key, report, board_py = _plant_and_board(scenario_50hz, tmp_path, 300)
    resends = 60
    try:
        board = subprocess.run([sys.executable, str(board_py), str(port), key, "3",
                                str(resends), "2"], capture_output=True, text=True, timeout=300)
    finally:
        plant.terminate()
        _, err = plant.communicate(timeout=30)
    assert board.returncode == 0, board.stderr
    got = json.loads(board.stdout.strip().splitlines()[-1])
    assert got["step0_copies"] - got["hellos"] - 1 >= resends, got
    assert got["unanswered_steps_ms"] == [], got       # no step before the first answer
    assert got["t_ms"] == 5 * 20, got
    rep = json.loads(report.read_text())
    assert rep["exit"] == "stopped", err
    assert rep["resends"] >= resends
    assert rep["setpoints_applied"] == 3 and rep["late_setpoints"] == 0
    assert rep["first_fallback"]["step"] == 3, rep["first_fallback"]
    assert rep["fallback_steps"] >= 2

"""ATTITUDE sent to a MAVLink viewer (``--telemetry-out``) has JSBSim's pitch, nose up > 0.

flight_13uav on JSBSim over UDP, 1 s, watched by a plain pymavlink client (common
dialect, no key). In level flight JSBSim's theta is the trim angle of attack, a few
degrees nose up, so a sign error shows: every ATTITUDE.pitch must equal the pitch the
telemetry records for that UAV at that time (JSBSim's theta) to float32 precision.

The same run is watched by a real ground station in between, when MAVProxy is installed
(the ``test`` extra)::

    cosim run --telemetry-out :G --> MAVProxy (--master udpin:G, tlog) --out udp:V --> reader

MAVProxy must detect all N vehicles (its own "Detected vehicle" lines), its telemetry log
read back with pymavlink must hold each UAV's HEARTBEAT and LOCAL_POSITION_NED equal to the
run's telemetry, and the reader gets ATTITUDE through it. Nothing waits on a clock: MAVProxy
is ready once its port is bound (``/proc/net/udp``), the reader ends after the run has ended
and one second without a message, and MAVProxy is stopped (SIGTERM) after that.
"""
from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.net.common import free_base_port
from cosim.net.common import agent_state
from cosim.transport.messages import encode_viewer_messages
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS

VIEWER = textwrap.dedent('''
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    port = int(sys.argv[1])
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    print("BOUND", flush=True)
    rows, beats, t_end = [], set(), time.time() + 600
    while time.time() < t_end:
        msg = m.recv_match(type=["ATTITUDE", "HEARTBEAT"], blocking=True, timeout=1)
        if msg is None:
            if rows:
                break
            continue
        if msg.get_type() == "HEARTBEAT":
            beats.add(msg.get_srcSystem())
        else:
            rows.append((msg.get_srcSystem(), msg.time_boot_ms, msg.pitch))
    print(json.dumps({"attitude": rows, "heartbeats": sorted(beats)}))
''')


def test_wire_pitch_is_nose_down_flu_for_an_aviation_pitch_up():
    """A plant's pitch_rad (aviation, nose up > 0) is negated onto the wire's FLU pitch,
    and ATTITUDE (FRD/NED, nose up > 0) carries it back with its sign."""
    a = agent_state(0, 0, 20000, np.zeros(2), np.array([20.0, 0.0]),
                    {"roll_rad": np.array([0.1]), "pitch_rad": np.array([0.05]),
                     "yaw_rad": np.array([0.0]), "alt_m": np.array([100.0])})
    assert a.rpy_enu_rad[1] == -0.05
    att = encode_viewer_messages(a)[1]
    assert att.get_type() == "ATTITUDE"
    assert att.pitch == pytest.approx(0.05) and att.roll == pytest.approx(0.1)


#: MAVProxy runs headless; the "log" module writes its telemetry log (``--logfile``)
_GS_MODULES = "log"
_GS_READY_S = 120.0  # bounds a hung start-up only


def _udp_port_bound(port: int) -> bool:
    """Some socket is bound to 127.0.0.1:port (Linux ``/proc/net/udp``)."""
    want = f"0100007F:{port:04X}"
    lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    return any(ln.split()[1] == want for ln in lines)


def _start_ground_station(gs_dir: Path, master_port: int, out_port: int) -> subprocess.Popen:
    """MAVProxy, headless, listening on ``master_port`` and forwarding to ``out_port``;
    returns once its port is bound."""
    gs_dir.mkdir()
    gs = subprocess.Popen(
        [sys.executable, "-u", "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{master_port}",
         f"--out=udp:127.0.0.1:{out_port}", "--daemon", "--non-interactive",
         "--state-basedir", str(gs_dir), "--logfile", "gs.tlog",
         "--default-modules", _GS_MODULES],
        cwd=gs_dir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + _GS_READY_S
    while not _udp_port_bound(master_port):
        assert gs.poll() is None, gs.communicate()
        assert time.monotonic() < deadline, "MAVProxy did not bind its port"
        time.sleep(0.05)
    return gs


def _stop_ground_station(gs: subprocess.Popen) -> str:
    """SIGTERM (MAVProxy unloads its modules, closing the log) and its output."""
    gs.terminate()
    try:
        out, _ = gs.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        gs.kill()
        out, _ = gs.communicate()
    return out


def _tlog(path: Path) -> dict:
    """(sysid, type) -> [messages] of a MAVProxy telemetry log (the swarm's sysids only)."""
    from pymavlink import mavutil  # noqa: PLC0415

    log = mavutil.mavlink_connection(str(path), dialect="common")
    got: dict = {}
    while (msg := log.recv_match()) is not None:
        if msg.get_srcSystem() != 255:  # MAVProxy's own requests to the swarm
            got.setdefault((msg.get_srcSystem(), msg.get_type()), []).append(msg)
    return got


def _check_ground_station(n: int, gs_out: str, tlog: dict, tel: dict) -> None:
    """MAVProxy saw N vehicles and logged each one's heartbeat and the run's positions."""
    detected = {int(s) for s, c in re.findall(r"Detected vehicle (\d+):(\d+)", gs_out)}
    assert detected == set(range(1, n + 1)), gs_out
    for sysid in range(1, n + 1):
        (hb, *_) = tlog[(sysid, "HEARTBEAT")]
        assert hb.type == 1 and hb.base_mode & 0x80  # MAV_TYPE_FIXED_WING, armed
    pos = {(int(a) + 1, round(t * 1000)): (y, x, -z)  # ENU -> NED
           for t, a, x, y, z in zip(tel["t_s"], tel["agent"], tel["x_m"], tel["y_m"],
                                    tel["alt_m"])}
    for sysid in range(1, n + 1):
        rows = [(pos[(sysid, m.time_boot_ms)], (m.x, m.y, m.z))
                for m in tlog[(sysid, "LOCAL_POSITION_NED")]
                if (sysid, m.time_boot_ms) in pos]
        assert rows, f"no position of UAV {sysid - 1} logged at a telemetry sample"
        want, got = np.array(rows, dtype=np.float64).transpose(1, 0, 2)
        np.testing.assert_array_equal(got, want.astype(np.float32))


def test_a_viewer_reads_jsbsim_pitch_with_its_sign(tmp_path):
    """Through MAVProxy when it is installed (see the module doc), else directly."""
    pytest.importorskip("jsbsim")
    # MAVProxy 1.8.74 imports `future` without requiring it: both are in the test extra
    has_gs = all(importlib.util.find_spec(m) is not None for m in ("MAVProxy", "future"))
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    vport = free_base_port(0)
    viewer = subprocess.Popen([sys.executable, "-c", VIEWER, str(vport)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert viewer.stdout.readline().strip() == "BOUND", viewer.communicate()
    gs = gs_out = None
    try:
        tel_port = vport
        if has_gs:
            tel_port = free_base_port(0)  # the reader holds vport: not this one
            gs = _start_ground_station(tmp_path / "gs", tel_port, vport)
        s, code = execute(sc, RunOptions(
            out_dir=tmp_path / "run", plant="jsbsim", duration_s=1.0, transport="udp",
            record=False,
            net={"base_port": free_base_port(sc.n), "telemetry_out": f"127.0.0.1:{tel_port}"}))
        seen, err = viewer.communicate(timeout=120)
    finally:
        viewer.kill()
        if gs is not None:
            gs_out = _stop_ground_station(gs)
    assert code == 0, s["error"]
    got = json.loads(seen.strip().splitlines()[-1])
    rows = got["attitude"]
    assert len(rows) >= sc.n, err
    assert got["heartbeats"] == list(range(1, sc.n + 1))
    import pyarrow.parquet as pq  # noqa: PLC0415

    tel = pq.read_table(tmp_path / "run" / "telemetry.parquet",
                        columns=["t_s", "agent", "pitch_rad", "x_m", "y_m", "alt_m"]).to_pydict()
    theta = {(int(a) + 1, round(t * 1000)): p
             for t, a, p in zip(tel["t_s"], tel["agent"], tel["pitch_rad"])}
    matched = [(p, theta[(sysid, t_ms)]) for sysid, t_ms, p in rows if (sysid, t_ms) in theta]
    assert len(matched) >= sc.n
    got, want = np.array(matched).T
    assert np.all(want > 0.0)  # trimmed level flight: nose up by the angle of attack
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    if not has_gs:
        pytest.skip("MAVProxy or future not installed (the test extra): the ground station "
                    "not checked")
    _check_ground_station(sc.n, gs_out, _tlog(tmp_path / "gs" / "gs.tlog"), tel)

"""ATTITUDE sent to a MAVLink viewer (``--telemetry-out``) has JSBSim's pitch, nose up > 0.

flight_13uav on JSBSim over UDP, 1 s, watched by a plain pymavlink client (common
dialect, no key). In level flight JSBSim's theta is the trim angle of attack, a few
degrees nose up, so a sign error shows: every ATTITUDE.pitch must equal the pitch the
telemetry records for that UAV at that time (JSBSim's theta) to float32 precision.
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.net.common import free_base_port
from cosim.net.common import agent_state
from cosim.transport.messages import encode_viewer_messages
from cosim.run import RunOptions, execute
from cosim.scenario import load_scenario

from .conftest import SCENARIOS

VIEWER = textwrap.dedent('''
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    port = int(sys.argv[1])
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    print("BOUND", flush=True)
    rows, t_end = [], time.time() + 600
    while time.time() < t_end:
        msg = m.recv_match(type=["ATTITUDE"], blocking=True, timeout=1)
        if msg is None:
            if rows:
                break
            continue
        rows.append((msg.get_srcSystem(), msg.time_boot_ms, msg.pitch))
    print(json.dumps(rows))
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


def test_a_viewer_reads_jsbsim_pitch_with_its_sign(tmp_path):
    pytest.importorskip("jsbsim")
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    vport = free_base_port(0)
    viewer = subprocess.Popen([sys.executable, "-c", VIEWER, str(vport)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert viewer.stdout.readline().strip() == "BOUND", viewer.communicate()
    try:
        s, code = execute(sc, RunOptions(
            out_dir=tmp_path, plant="jsbsim", duration_s=1.0, transport="udp", record=False,
            net={"base_port": free_base_port(sc.n), "telemetry_out": f"127.0.0.1:{vport}"}))
        seen, err = viewer.communicate(timeout=120)
    finally:
        viewer.kill()
    assert code == 0, s["error"]
    rows = json.loads(seen.strip().splitlines()[-1])
    assert len(rows) >= sc.n, err
    import pyarrow.parquet as pq  # noqa: PLC0415

    tel = pq.read_table(tmp_path / "telemetry.parquet",
                        columns=["t_s", "agent", "pitch_rad"]).to_pydict()
    theta = {(int(a) + 1, round(t * 1000)): p
             for t, a, p in zip(tel["t_s"], tel["agent"], tel["pitch_rad"])}
    matched = [(p, theta[(sysid, t_ms)]) for sysid, t_ms, p in rows if (sysid, t_ms) in theta]
    assert len(matched) >= sc.n
    got, want = np.array(matched).T
    assert np.all(want > 0.0)  # trimmed level flight: nose up by the angle of attack
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)

"""``cosim run --transport udp --clock realtime``: paced to the wall clock, late set-points
held for a bounded time, then the plant falls back; all of it counted.

The conventional law (a2) at 50 Hz (the scenario of test_net_faults): its 13
controller processes keep up on a 2-core machine. The paper's hierarchical
law does not (about 6 ms per evaluation and process under load, 13
processes, 20 ms period): its set-points come one period late, the plants
hold them, and the one-period delay destabilises the stiff cage (measured,
see README); that is a property of the machine, not of the protocol.
"""
from __future__ import annotations

import json
import os
import signal
import time

import pytest

from cosim.net.common import free_base_port

from .test_net_faults import (N, _child_pid, _finish, _none_left, _start,  # noqa: F401
                              _wait_ready, scenario_50hz)

HOLD_MS = 100.0


@pytest.fixture(scope="module")
def realtime_run(scenario_50hz, tmp_path_factory):
    load = os.getloadavg()[0]
    if load > float(os.environ.get("COSIM_RT_MAX_LOAD", 2.0 * (os.cpu_count() or 1))):
        pytest.skip(f"load average {load:.1f} on {os.cpu_count()} CPUs: too busy for a "
                    f"real-time run ({2 * N + 1} processes must each get their share every "
                    "20 ms); COSIM_RT_MAX_LOAD sets the threshold (default 2 x CPUs)")
    out = tmp_path_factory.mktemp("rt")
    base = free_base_port(N)
    proc = _start(scenario_50hz, out, base, 6.0, "--clock", "realtime", "--controller",
                  "conventional", "--hold-ms", str(HOLD_MS))
    _wait_ready(proc, out)
    time.sleep(3.0)
    os.kill(_child_pid(base, "controller", 2), signal.SIGKILL)
    code, err = _finish(proc)
    return code, err, json.loads((out / "summary.json").read_text()), base


def test_realtime_is_paced_to_the_wall_clock(realtime_run):
    code, err, s, base = realtime_run
    assert code == 0, err
    assert s["sim_time_s"] == pytest.approx(6.0)
    # never ahead of the wall clock; behind it only by start-up and load (2 cores, 2 N + 1
    # processes)
    assert 0.3 <= s["real_time_factor"] <= 1.02
    net = s["counters"]["net"]
    assert net["clock"] == "realtime"
    for p in net["per_process"]["plants"]:
        assert p["steps"] >= 300
        assert p["setpoints_applied"] + p["held_steps"] + p["fallback_steps"] == p["steps"]
    _none_left(base)


def test_realtime_lost_controller_is_held_then_falls_back(realtime_run):
    _, _, s, _ = realtime_run
    net = s["counters"]["net"]
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 2 and "exited" in lost["reason"]
    p2 = net["per_process"]["plants"][2]
    assert p2["held_steps"] >= int(HOLD_MS / 20.0)  # held for --hold-ms (5 periods at 50 Hz)
    assert p2["fallback_steps"] > 100  # then wings level / zero acceleration to the end
    # the last fallback episode (under load there can be earlier, short ones) starts when
    # the hold expires after the kill and lasts to the end of the run
    fb = [f for f in net["plant_fallbacks"] if f["uav"] == 2][-1]
    assert "hold-ms" in fb["reason"] and fb["steps"] > 100
    assert fb["step"] + fb["steps"] == p2["steps"]
    assert lost["t_s"] - 1.0 <= fb["t_s"] <= lost["t_s"] + HOLD_MS / 1e3 + 1.0
    # the other plants mostly got their set-points on time (how many: load dependent)
    others = [p for i, p in enumerate(net["per_process"]["plants"]) if i != 2]
    assert sum(p["setpoints_applied"] for p in others) >= 0.5 * sum(p["steps"] for p in others)

"""``cosim run --transport udp --clock realtime``: paced to the wall clock, late set-points
held for a bounded time, then the plant falls back; all of it counted per UAV, alike for
a process per UAV (K = 1) and process hosts (``--uavs-per-process 3``: two plant hosts
pacing three plants each off one clock, two controller hosts).

How many set-points come late depends on how fast the machine is and how loaded (a
measurement: ``bench/bench_realtime.py``, docs/performance.md), so nothing here counts
them or bounds the real-time factor from below. What holds at any speed:

* the run is never ahead of the wall clock, and it ends with an outcome and no process
  left;
* for every UAV, set-points applied + held + fallback steps = the plant's steps;
* controller 2, stopped at 2 s of simulated time (``--kill controller2@2.0``), is lost,
  and its plant holds the last set-point it received (step s) for ``--hold-ms``, then
  falls back from step s + hold + 1 to the end of the run.

The scenario is test_net_faults' (N = 6, the ideal plant at 50 Hz), with the
conventional law (a2).
"""
from __future__ import annotations

import json

import pytest

from cosim.net.common import free_base_port
from cosim.output.summary import OUTCOMES

from .test_net_faults import N, READY_S, _finish, _none_left, _start
from .test_net_faults import scenario_50hz  # noqa: F401 - fixture

HOLD_MS = 100.0
DT_S = 0.02                                   # the scenario's 50 Hz
HOLD_STEPS = int(HOLD_MS / 1e3 / DT_S + 1e-9)  # 5 periods
DURATION_S = 6.0
KILL_S = 2.0


@pytest.fixture(scope="module", params=[1, 3], ids=["K1", "K3"])
def realtime_run(request, scenario_50hz, tmp_path_factory):  # noqa: F811 - the fixture
    k = request.param
    out = tmp_path_factory.mktemp(f"rt-k{k}")
    base = free_base_port(N)
    proc = _start(scenario_50hz, out, base, DURATION_S, "--clock", "realtime", "--controller",
                  "conventional", "--hold-ms", str(HOLD_MS), "--uavs-per-process", str(k),
                  "--kill", f"controller2@{KILL_S}")
    code, err = _finish(proc, timeout=READY_S + 300.0)
    return k, code, err, json.loads((out / "summary.json").read_text()), base


def test_realtime_is_paced_and_ends_cleanly(realtime_run):
    k, code, err, s, base = realtime_run
    assert code == 0, err
    assert s["outcome"] in OUTCOMES
    assert s["sim_time_s"] == pytest.approx(DURATION_S)
    # never ahead of the wall clock (how far behind it: the machine's speed and load)
    assert 0.0 < s["real_time_factor"] <= 1.01
    net = s["counters"]["net"]
    assert net["clock"] == "realtime"
    assert net["uavs_per_process"] == k
    assert net["processes"] == 2 * -(-N // k)
    plants = net["per_process"]["plants"]
    assert [p["uav"] for p in plants] == list(range(N))
    for p in plants:
        assert p["clock"] == "realtime" and p["exit"] == "stopped"
        assert p["steps"] >= 1
        assert p["setpoints_applied"] + p["held_steps"] + p["fallback_steps"] == p["steps"]
        # each set-point applied came on time, counted by how early (whole ms, one bin a ms)
        assert len(p["setpoint_margin_ms"]) == round(DT_S * 1e3) + 1
        assert sum(p["setpoint_margin_ms"]) >= p["setpoints_applied"]
    _none_left(base)


def test_realtime_lost_controller_is_held_then_falls_back_to_the_end(realtime_run):
    k, code, err, s, _ = realtime_run
    assert code == 0, err
    net = s["counters"]["net"]
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 2
    if k == 1:   # its process SIGKILLed, noticed when the orchestrator next polls
        assert "exited" in lost["reason"] and lost["t_s"] >= KILL_S
    else:        # its node in a host ended by the router's message, at that step
        assert "stopped by --kill" in lost["reason"] and lost["t_s"] == pytest.approx(KILL_S)
    p2 = net["per_process"]["plants"][2]
    last = p2["last_setpoint_step"]   # the last set-point plant 2 received and used
    assert last is not None
    # held for --hold-ms: every step after it up to `last` + HOLD_STEPS ...
    assert p2["held_steps"] >= HOLD_STEPS
    # ... then the fallback, from the next step to the end of the run (one episode)
    fb = [f for f in net["plant_fallbacks"] if f["uav"] == 2][-1]
    assert fb["step"] == last + HOLD_STEPS + 1
    assert fb["reason"] == f"last set-point older than --hold-ms (step {last})"
    assert fb["step"] + fb["steps"] == p2["steps"]

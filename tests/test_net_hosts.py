"""Process hosts (``--uavs-per-process K``): K UAVs' plants in one process, K controllers in
another, each UAV with its own socket, key and messages; lock step equal to in process.

* paper_13uav (ideal plant) and flight_13uav (point mass) with K in {1, 4, 13}: the
  final states and every telemetry sample equal to the in-process run's, to the bit, on
  2 * ceil(13 / K) processes;
* flight_13uav on JSBSim with K = 13 (2 processes);
* flight_100uav on the point mass with K = 10 (20 processes), shortened;
* ``--kill controller3@S`` inside a host stops UAV 3's controller alone (its socket
  closes, the host's other UAVs go on): the same run as killing controller 3's own
  process with K = 1, to the bit; ``--kill plant5@S`` ends the run as a lost plant does;
* hosts on other addresses (127.0.0.2, 127.0.0.3: loopback addresses standing for two
  machines), one of them started by hand from the command line the run prints.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.net.common import free_base_port
from cosim.net.host import per_uav
from cosim.net.supervisor import bindable
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS
from .test_net_faults import _QUIET_OUTPUTS, N, _finish, _none_left, _start
from .test_net_faults import scenario_50hz  # noqa: F401 - fixture
from .test_net_hil import external_command

QUIET = {"record": False, "report": False}


def _runs(sc, tmp: Path, k: int, net=None, **kw):
    ref, c_ref = execute(sc, RunOptions(out_dir=tmp / "inproc", **QUIET, **kw))
    udp, c_udp = execute(sc, RunOptions(
        out_dir=tmp / "udp", transport="udp", **QUIET, **kw,
        net={"base_port": free_base_port(sc.n), "uavs_per_process": k, **(net or {})}))
    assert c_ref == c_udp == 0, (ref.get("error"), udp.get("error"))
    return ref, udp


def _telemetry(path: Path) -> dict:
    import pyarrow.parquet as pq

    t = pq.read_table(path / "telemetry.parquet")
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


def _assert_equal_runs(ref, udp, tmp: Path) -> None:
    assert udp["outcome"] == ref["outcome"]
    assert udp["final"]["positions_m"] == ref["final"]["positions_m"]
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    assert udp["estimate"]["k_hat"] == ref["estimate"]["k_hat"]
    a, b = _telemetry(tmp / "inproc"), _telemetry(tmp / "udp")
    assert {"x_m", "y_m", "vx_mps", "vy_mps", "ux_mps2", "uy_mps2"} <= set(a) & set(b)
    for col in set(a) & set(b):   # what the wire carries (the in-process extras are more)
        values = a[col]
        if col.startswith("u"):   # the wire's set-points are float32, as the plants apply
            values = values.astype(np.float32)
        if values.dtype.kind == "f":
            np.testing.assert_array_equal(b[col], values, err_msg=col)


def _assert_hosts(udp, n: int, k: int) -> None:
    net = udp["counters"]["net"]
    assert net["uavs_per_process"] == k
    assert net["processes"] == 2 * math.ceil(n / k)
    assert set(net["exit_codes"].values()) == {0}
    hosts = net["hosts"]
    if k == 1:
        assert hosts == {}
        return
    for role in ("plant", "controller"):
        groups = [uavs for name, uavs in hosts.items() if name.startswith(f"{role}host")]
        assert sorted(i for g in groups for i in g) == list(range(n))
        assert max(len(g) for g in groups) == k
    # every UAV's node wrote its own report; each names its host (one alone: none)
    for rep in net["per_process"]["plants"] + net["per_process"]["controllers"]:
        assert rep["exit"] == "stopped"
        members = rep.get("host", {"uavs": [rep["uav"]]})["uavs"]
        assert rep["uav"] in members and members in hosts.values()
        assert rep["link"]["bad_signature"] == 0 and rep["link"]["unsigned"] == 0


@pytest.mark.parametrize("k", [1, 4, 13])
@pytest.mark.parametrize("name,plant,duration", [("paper_13uav.toml", "ideal", 0.4),
                                                 ("flight_13uav.toml", "pointmass", 1.0)])
def test_hosts_of_k_uavs_reproduce_inproc_to_the_bit(tmp_path, k, name, plant, duration):
    sc = load_scenario(SCENARIOS / name)
    ref, udp = _runs(sc, tmp_path, k, plant=plant, duration_s=duration)
    _assert_equal_runs(ref, udp, tmp_path)
    _assert_hosts(udp, sc.n, k)


def test_jsbsim_in_two_processes_reproduces_inproc(tmp_path):
    """flight_13uav on JSBSim, K = 13: the 13 aircraft in one process, each its own FDM
    seeded as that UAV of the in-process swarm."""
    pytest.importorskip("jsbsim")
    sc = load_scenario(SCENARIOS / "flight_13uav.toml")
    ref, udp = _runs(sc, tmp_path, 13, plant="jsbsim", duration_s=0.5, seed=3)
    _assert_equal_runs(ref, udp, tmp_path)
    _assert_hosts(udp, sc.n, 13)


def test_flight_100uav_on_20_processes_reproduces_inproc(tmp_path):
    """100 UAVs over UDP (the point mass), K = 10: 10 plant hosts, 10 controller hosts."""
    sc = load_scenario(SCENARIOS / "flight_100uav.toml")
    ref, udp = _runs(sc, tmp_path, 10, plant="pointmass", duration_s=0.6)
    _assert_equal_runs(ref, udp, tmp_path)
    _assert_hosts(udp, 100, 10)


def test_killing_a_controller_in_a_host_stops_that_uav_alone(scenario_50hz, tmp_path):
    """``--kill controller3@1.0`` with K = 3 (hosts {0, 1, 2} and {3, 4, 5}): UAV 3's node
    ends (report ``ended``), its socket closes, its plant falls back from that step; UAVs 4
    and 5 in the same host fly on. The run is the K = 1 run whose controller 3 process is
    SIGKILLed at 1.0 s, to the bit."""
    runs = {}
    for k in (1, 3):
        out = tmp_path / f"k{k}"
        base = free_base_port(N)
        proc = _start(scenario_50hz, out, base, 2.0, "--kill", "controller3@1.0",
                      "--uavs-per-process", str(k))
        code, err = _finish(proc)
        assert code == 0, err
        runs[k] = json.loads((out / "summary.json").read_text())
        _none_left(base)
    one, host = runs[1], runs[3]
    net = host["counters"]["net"]
    assert net["processes"] == 4 and set(net["exit_codes"].values()) == {0}
    (lost,) = net["controllers_lost"]
    assert lost["uav"] == 3 and lost["t_s"] == pytest.approx(1.0)
    assert "stopped by --kill" in lost["reason"] and "controllerhost1" in lost["reason"]
    (fb,) = net["plant_fallbacks"]
    assert fb["uav"] == 3 and fb["t_s"] == pytest.approx(1.0)
    assert fb == one["counters"]["net"]["plant_fallbacks"][0]
    ctrls = {r["uav"]: r for r in net["per_process"]["controllers"]}
    assert ctrls[3]["exit"] == "ended" and ctrls[3]["next_step"] == 50
    assert ctrls[4]["exit"] == ctrls[5]["exit"] == "stopped" and ctrls[4]["next_step"] >= 100
    assert host["final"]["positions_m"] == one["final"]["positions_m"]
    assert host["final"]["velocities_mps"] == one["final"]["velocities_mps"]


def test_killing_a_plant_in_a_host_ends_the_run_as_a_lost_plant(scenario_50hz, tmp_path):
    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 60.0, "--kill", "plant5@1.0",
                  "--uavs-per-process", "3")
    code, err = _finish(proc)
    assert code == 1 and "plant of UAV 5" in err, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "diverged"
    assert 1.0 - 0.02 - 1e-9 <= s["sim_time_s"] <= 1.0 + 1e-9
    (lost,) = s["counters"]["net"]["plants_lost"]
    assert lost["uav"] == 5 and "stopped by --kill" in lost["reason"]
    _none_left(base)


def test_hosts_on_other_addresses_one_started_by_hand(scenario_50hz, tmp_path):
    """Two "machines" on loopback addresses: the plants on 127.0.0.2, the controllers on
    127.0.0.3, K = 3. ``--external planthost1`` is started by hand from the command line
    the run prints (as on the other machine); the run equals the in-process one."""
    if not (bindable("127.0.0.2") and bindable("127.0.0.3")):
        pytest.skip("this kernel binds 127.0.0.1 only")
    duration = 1.0
    ref, _ = execute(load_scenario(scenario_50hz),
                     RunOptions(out_dir=tmp_path / "inproc", duration_s=duration, **QUIET))
    base = free_base_port(N)
    out = tmp_path / "udp"
    run = subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(scenario_50hz), "--transport", "udp",
         "--duration", str(duration), "--out", str(out), "--base-port", str(base), "--quiet",
         "--uavs-per-process", "3", "--plant-hosts", "127.0.0.2",
         "--controller-hosts", "127.0.0.3", "--external", "planthost1", *_QUIET_OUTPUTS],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    other = None
    try:
        cmd = external_command(run, "planthost1")
        assert cmd[1:4] == ["-m", "cosim", "plant"]
        assert cmd[cmd.index("--id") + 1] == "3,4,5"
        assert cmd[cmd.index("--bind") + 1] == "127.0.0.2"
        other = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, err = run.communicate(timeout=300)
        assert run.returncode == 0, err
        assert other.wait(timeout=60) == 0, other.communicate()   # the end of the run, signed
    finally:
        for p in (other, run):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    s = json.loads((out / "summary.json").read_text())
    net = s["counters"]["net"]
    assert net["external"] == ["planthost1"] and net["processes"] == 3
    assert net["ports"]["plant_hosts"] == ["127.0.0.2"] * N
    assert net["ports"]["controller_hosts"] == ["127.0.0.3"] * N
    for i in (3, 4, 5):
        assert json.loads((out / "net" / f"plant{i}.json").read_text())["exit"] == "ended"
    assert s["final"]["positions_m"] == ref["final"]["positions_m"]
    _none_left(base)


def test_a_hosts_options_are_one_per_uav():
    import argparse

    a = argparse.Namespace(id=[0, 1, 2], port=[5, 6, 7], key_file="a,b,c", report=None,
                           plant_addr="h:1,h:2,h:3", host="127.0.0.1")
    got = per_uav(a)
    assert [(x.id, x.port, x.key_file, x.plant_addr) for x in got] == \
        [(0, 5, "a", "h:1"), (1, 6, "b", "h:2"), (2, 7, "c", "h:3")]
    assert all(x.host == "127.0.0.1" and x.report is None for x in got)
    a.key_file = "a,b"
    with pytest.raises(ScenarioError, match="--key-file: expected one value per UAV"):
        per_uav(a)
    # one UAV: a path is taken as it is, comma and all
    (one,) = per_uav(argparse.Namespace(id=[4], port=None, key_file="dir,x/k", report="r"))
    assert (one.id, one.key_file, one.report) == (4, "dir,x/k", "r")


@pytest.mark.parametrize("args,msg", [
    (["--uavs-per-process", "0"], "must be an integer >= 1"),
    (["--uavs-per-process", "-3"], "must be an integer >= 1"),
])
def test_bad_uavs_per_process_is_refused_in_one_line(scenario_50hz, tmp_path, args, msg):
    r = subprocess.run([sys.executable, "-m", "cosim", "run", str(scenario_50hz), "--transport",
                        "udp", "--out", str(tmp_path / "x"), *_QUIET_OUTPUTS, *args],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and msg in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_stopped_host_is_waited_for_then_its_uavs_are_hung(scenario_50hz, tmp_path):
    """SIGSTOP of a controller host (UAVs 3, 4, 5; alive, bound, silent): waited for up to
    the hang limit (here 1 s), then each of its UAVs is ``hung`` and lost, their plants fall
    back on the router's clock, and the run finishes."""
    import os
    import signal

    out = tmp_path / "udp"
    stopped = []

    def progress(t_s, wall_s, swarm):
        if t_s >= 0.2 and not stopped:
            pid = json.loads((out / "net" / "pids.json").read_text())["controllerhost1"]
            os.kill(pid, signal.SIGSTOP)
            stopped.append(pid)

    s, code = execute(load_scenario(scenario_50hz), RunOptions(
        out_dir=out, duration_s=0.6, transport="udp", **QUIET, progress=progress,
        net={"base_port": free_base_port(N), "hang_s": 1.0, "uavs_per_process": 3}))
    assert code == 0 and stopped, s.get("error")
    net = s["counters"]["net"]
    assert sorted(h["name"] for h in net["hung"]) == ["controller3", "controller4",
                                                      "controller5"]
    assert [x["uav"] for x in net["controllers_lost"]] == [3, 4, 5]
    assert all(x["reason"].startswith("hung") for x in net["controllers_lost"])
    assert sorted(fb["uav"] for fb in net["plant_fallbacks"]) == [3, 4, 5]
    assert s["sim_time_s"] == pytest.approx(0.6)


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_hosts_go_when_the_run_is_stopped_or_killed(scenario_50hz, tmp_path, sig):
    """SIGTERM of ``cosim run`` with K = 3: exit 130, every host stopped and reaped, every
    UAV's report written; SIGKILL: the hosts exit by themselves (their parent is gone)."""
    import signal

    from cosim.net.common import processes_mentioning

    from .test_net_faults import LONG_S, _wait_ready

    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, LONG_S, "--uavs-per-process", "3")
    _wait_ready(proc, tmp_path, "running")
    assert len(processes_mentioning(f"127.0.0.1:{base}")) == 4 + 1   # + the fork server
    if sig == "SIGKILL":
        proc.kill()
        proc.communicate()
        _none_left(base, within_s=15.0)
        return
    proc.send_signal(signal.SIGTERM)
    code, err = _finish(proc, timeout=60.0)
    assert code == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    net = s["counters"]["net"]
    assert set(net["exit_codes"]) == {"planthost0", "planthost1", "controllerhost0",
                                      "controllerhost1"}
    for rep in net["per_process"]["plants"] + net["per_process"]["controllers"]:
        assert rep["exit"] == "stopped"
    _none_left(base, within_s=1.0)


def test_killing_a_whole_host_loses_all_its_uavs(scenario_50hz, tmp_path):
    """``--kill controllerhost1@1.0``: the host process of UAVs 3, 4, 5 SIGKILLed; the three
    are lost, their plants fall back, the run finishes."""
    import signal

    base = free_base_port(N)
    proc = _start(scenario_50hz, tmp_path, base, 2.0, "--kill", "controllerhost1@1.0",
                  "--uavs-per-process", "3")
    code, err = _finish(proc)
    assert code == 0, err
    s = json.loads((tmp_path / "summary.json").read_text())
    net = s["counters"]["net"]
    assert net["exit_codes"]["controllerhost1"] == -signal.SIGKILL
    lost = net["controllers_lost"]
    assert [x["uav"] for x in lost] == [3, 4, 5]
    assert all("its host controllerhost1 exited" in x["reason"] for x in lost)
    assert sorted(fb["uav"] for fb in net["plant_fallbacks"]) == [3, 4, 5]
    assert s["sim_time_s"] == pytest.approx(2.0)
    _none_left(base)

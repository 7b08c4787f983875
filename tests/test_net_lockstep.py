"""``cosim run --transport udp`` in lock step reproduces ``--transport inproc``.

The paper's 13-UAV scenario (ideal plant, 500 Hz) over 2 s: 26 processes
(13 plants, 13 controllers) and the orchestrator's router, MAVLink 2 signed
with a per-run key, on 127.0.0.1. Final positions must equal the in-process
run's exactly (float64 states on the wire, float32 set-points in both
transports: the same arithmetic), with the same outcome, and no process may be
left running afterwards. A plain pymavlink client (no key) watches --telemetry-out and
must see all 13 UAVs as MAVLink systems (HEARTBEAT and LOCAL_POSITION_NED).
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cosim.net.common import free_base_port, processes_mentioning
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, inproc_and_udp

DURATION_S = 2.0


@pytest.fixture(scope="module")
def paired_runs(tmp_path_factory):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    # no Rerun recording if this version of RunOptions makes one (not what is compared)
    kw = {"record": False} if "record" in RunOptions.__dataclass_fields__ else {}
    ref, code_ref = execute(sc, RunOptions(out_dir=tmp_path_factory.mktemp("inproc"),
                                           duration_s=DURATION_S, **kw))
    base = free_base_port(sc.n)
    out = tmp_path_factory.mktemp("udp")
    vport = free_base_port(0)
    viewer = subprocess.Popen([sys.executable, "-c", VIEWER, str(vport), str(sc.n)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert viewer.stdout.readline().strip() == "BOUND", viewer.communicate()  # it listens now
    try:
        udp, code_udp = execute(sc, RunOptions(
            out_dir=out, duration_s=DURATION_S, transport="udp",
            net={"base_port": base, "telemetry_out": f"127.0.0.1:{vport}"}, **kw))
        seen, err = viewer.communicate(timeout=60)
    finally:
        viewer.kill()
    return ref, code_ref, udp, code_udp, base, out, (seen, err)


#: A third-party MAVLink client: plain pymavlink (common dialect, no key), listening.
VIEWER = textwrap.dedent('''
    import json, os, sys, time
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil
    port, n = int(sys.argv[1]), int(sys.argv[2])
    m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
    print("BOUND", flush=True)
    hb, pos = set(), {}
    t_end = time.time() + 120
    while time.time() < t_end and (len(hb) < n or len(pos) < n):
        msg = m.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True, timeout=1)
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT":
            hb.add(msg.get_srcSystem())
        else:
            pos[msg.get_srcSystem()] = (msg.x, msg.y, msg.z)
    print(json.dumps({"heartbeats": sorted(hb), "positions": sorted(pos)}))
''')


def test_lockstep_udp_reproduces_inproc_final_positions(paired_runs):
    ref, code_ref, udp, code_udp, *_ = paired_runs
    assert code_ref == code_udp == 0
    assert udp["transport"] == "udp"
    assert udp["outcome"] == ref["outcome"]
    p_ref = np.array(ref["final"]["positions_m"])
    p_udp = np.array(udp["final"]["positions_m"])
    assert p_udp.shape == p_ref.shape == (13, 2)
    # the same arithmetic on the same float64 states and float32 set-points: equal to the bit
    assert (p_udp == p_ref).all(), np.max(np.abs(p_udp - p_ref))
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    assert udp["min_separation_m"] == ref["min_separation_m"]
    assert udp["estimate"]["k_hat"] == ref["estimate"]["k_hat"]


def test_every_process_ran_every_step_signed_and_was_reaped(paired_runs):
    _, _, udp, _, base, out, _ = paired_runs
    net = udp["counters"]["net"]
    assert net["clock"] == "lockstep" and net["signing"] == "generated for this run"
    assert net["processes"] == 26
    assert set(net["exit_codes"].values()) == {0}
    assert net["controllers_lost"] == [] and net["plants_lost"] == [] and \
        net["plant_fallbacks"] == []
    n_steps = int(DURATION_S * 500)
    for p in net["per_process"]["plants"]:
        # the loop also asks for u at the last sample, which a plant may or may not have
        # applied by the time it is stopped
        assert p["setpoints_applied"] in (n_steps, n_steps + 1) and p["fallback_steps"] == 0
        assert p["link"]["unsigned"] == 0 and p["link"]["bad_signature"] == 0
    for c in net["per_process"]["controllers"]:
        # likewise the reply to the last sample may still be in flight when the
        # controller is told to stop (seen once in CI under load: 1000 of 1001)
        assert c["steps"] in (n_steps, n_steps + 1)
    assert processes_mentioning(f"127.0.0.1:{base}") == []
    # summary.json on disk carries the same report
    assert json.loads((out / "summary.json").read_text())["counters"]["net"]["processes"] == 26


def test_a_plain_mavlink_client_sees_every_uav_of_the_swarm(paired_runs):
    """--telemetry-out: N systems (sysid = UAV + 1), each with HEARTBEAT and LOCAL_POSITION_NED."""
    *_, udp, _, _, _, (seen, err) = paired_runs
    got = json.loads(seen.strip().splitlines()[-1])
    assert got == {"heartbeats": list(range(1, 14)), "positions": list(range(1, 14))}, err
    assert udp["counters"]["net"]["telemetry_out"]["errors"] == 0


def test_lockstep_udp_reproduces_inproc_on_jsbsim_in_turbulence(tmp_path):
    """The aircraft plant too: flight_13uav on JSBSim with light turbulence, 1 s. Each plant
    process flies one UAV, seeded as that UAV of the in-process swarm (gusts included)."""
    pytest.importorskip("jsbsim")
    text = (SCENARIOS / "flight_13uav.toml").read_text()
    assert 'turbulence = "none"' in text
    gusty = tmp_path / "flight_13uav_gusty.toml"
    gusty.write_text(text.replace('turbulence = "none"', 'turbulence = "light"'))
    sc = load_scenario(gusty)
    kw = dict(plant="jsbsim", duration_s=1.0, seed=3, record=False, report=False)
    ref, udp = inproc_and_udp(sc, tmp_path, **kw)
    p_ref = np.array(ref["final"]["positions_m"])
    p_udp = np.array(udp["final"]["positions_m"])
    assert np.max(np.abs(p_udp - p_ref)) <= 1e-6
    # the wire carries altitude and attitude: the altitude rule and the recording see them
    assert udp["altitude_deviation_max_m"] == pytest.approx(ref["altitude_deviation_max_m"],
                                                            abs=1e-9)
    assert udp["altitude_deviation_max_m"] > 0.0
    import pyarrow.parquet as pq  # noqa: PLC0415

    cols = ["alt_m", "roll_rad", "pitch_rad", "yaw_rad"]
    t_ref = pq.read_table(tmp_path / "inproc" / "telemetry.parquet", columns=cols)
    t_udp = pq.read_table(tmp_path / "udp" / "telemetry.parquet", columns=cols)
    for c in cols:
        np.testing.assert_allclose(t_udp.column(c).to_numpy(), t_ref.column(c).to_numpy(),
                                   rtol=0, atol=1e-9, err_msg=c)
    # and the gusts did something: without them the same run ends elsewhere
    still, _ = execute(load_scenario(SCENARIOS / "flight_13uav.toml"),
                       RunOptions(out_dir=tmp_path / "calm", **kw))
    assert np.max(np.abs(np.array(still["final"]["positions_m"]) - p_ref)) > 1e-3


@pytest.mark.parametrize("law", ["wmsr", "paper-detect"])
def test_lockstep_udp_reproduces_inproc_for_the_laws_beyond_the_paper(law, tmp_path):
    """W-MSR (its trimmed consensus), and paper-detect, whose every controller process runs
    the swarm's detector on the states it receives: UAV 6 flagged at 0.1 s, the layers
    built online, the same bits as in process."""
    ref, udp = inproc_and_udp(load_scenario(SCENARIOS / "flight_13uav.toml"), tmp_path,
                              plant="ideal", controller=law, duration_s=0.4, record=False,
                              report=False)
    assert udp["final"]["positions_m"] == ref["final"]["positions_m"]
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    assert udp["counters"]["net"]["controllers_lost"] == []
    if law == "paper-detect":
        flags = [(d["agent"], d["t_s"], d.get("layer2")) for d in udp["detections"]]
        assert flags == [(d["agent"], d["t_s"], d.get("layer2")) for d in ref["detections"]]
        assert flags[0][0] == 6 and flags[0][1] == pytest.approx(0.1)


def test_udp_refuses_a_scenario_changed_after_loading(tmp_path):
    """The processes load the scenario's file: an in-memory change would not reach them."""
    from cosim.errors import ScenarioError  # noqa: PLC0415

    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    sc.sections["layer2"] = dict(sc["layer2"], kappa_v=1.0)
    with pytest.raises(ScenarioError, match="differs from its file"):
        execute(sc, RunOptions(out_dir=tmp_path, duration_s=0.1, transport="udp",
                               net={"base_port": free_base_port(sc.n)}, record=False))


def test_udp_with_set_runs_the_changed_scenario_and_equals_inproc(tmp_path):
    """``cosim run SCENARIO --transport udp --set ...``: the processes load the scenario as it
    runs (DIR/net/scenario.toml, overrides applied) and the lock-stepped run equals the
    in-process run with the same --set to the bit; without the --set it ends elsewhere."""
    import tomllib  # noqa: PLC0415

    from cosim.cli import main  # noqa: PLC0415

    scenario = str(SCENARIOS / "paper_13uav.toml")
    common = ["run", scenario, "--duration", "0.4", "--no-record", "--no-report", "--quiet"]
    override = ["--set", "layer2.kappa_v=1.5"]
    base = free_base_port(13)
    assert main([*common, *override, "--out", str(tmp_path / "inproc")]) == 0
    assert main([*common, *override, "--out", str(tmp_path / "udp"), "--transport", "udp",
                 "--base-port", str(base)]) == 0
    assert main([*common, "--out", str(tmp_path / "plain")]) == 0
    ref, udp, plain = (json.loads((tmp_path / d / "summary.json").read_text())
                       for d in ("inproc", "udp", "plain"))
    assert udp["transport"] == "udp" and udp["overrides"] == ref["overrides"] == \
        ["layer2.kappa_v=1.5"]
    loaded = tomllib.loads((tmp_path / "udp" / "net" / "scenario.toml").read_text())
    assert loaded["layer2"]["kappa_v"] == 1.5
    assert set(udp["counters"]["net"]["exit_codes"].values()) == {0}
    assert udp["final"]["positions_m"] == ref["final"]["positions_m"]
    assert udp["final"]["velocities_mps"] == ref["final"]["velocities_mps"]
    assert udp["estimate"]["k_hat"] == ref["estimate"]["k_hat"]
    # the override took effect: kappa_v 6 -> 1.5 moves Layer 2 elsewhere
    assert plain["final"]["positions_m"] != ref["final"]["positions_m"]

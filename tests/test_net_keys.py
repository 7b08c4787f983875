"""Per-UAV signing keys: a stolen key flies no other UAV, a replay and a forged future
timestamp are rejected and counted, and the lock step is unchanged.

Key hierarchy (:mod:`cosim.transport.keys`, :mod:`cosim.net.runkey`)::

    swarm secret S (orchestrator / router only)
      ├── k_0 = BLAKE2b(key=S, person="cosim-uav" || 0)   plant 0, controller 0
      ├── ...
      └── k_5                                            plant 5, controller 5

    controller i ──(k_i)──► plant i           router ──(k_i, re-signed)──► controller i
    plant i, controller i ──(k_i)──► router (checked with the key of the frame's sysid)

The unit tests use codecs only, but one: a real Router on loopback, sent a state signed
correctly with UAV 3's key that claims to be UAV 5's, keeps and relays plant 5's. The UDP
test runs ONE swarm of the 6-UAV scenario of tests/test_net_faults.py and, during its lock
step, attacks UAV 5 with UAV 3's key (set-points to plant 5 under controller 3's and
controller 5's ids, one with a signing timestamp a day ahead; states to controller 5 and
the router), replays a set-point signed with UAV 5's key, then interrupts the run:
everything is counted where it was dropped and every telemetry sample is the in-process
run's, to the bit.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import stat
import time
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.net.common import free_base_port
from cosim.net.runkey import RunKey
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario
from cosim.transport.codec import Mavlink2Codec, resign_frame, signing_time_now
from cosim.transport.keys import derive_uav_key, derive_uav_keys, key_from_file
from cosim.transport.messages import (
    COMPID_CONTROLLER,
    COMPID_PLANT,
    AgentState,
    encode_setpoint,
    encode_state,
    sysid_for_uav,
)

from .test_net_faults import (  # noqa: F401 - scenario_50hz is a fixture
    LONG_S,
    N,
    _child_pid,
    _children_errors,
    _finish,
    _none_left,
    _start,
    _wait_ready,
    scenario_50hz,
)

SECRET = bytes.fromhex("5ec2e7" * 10 + "0a0b")
DAY_10US = 86400 * 100_000


def _setpoint(uav: int, step: int = 0):
    return encode_setpoint(np.array([50.0, -50.0, 0.0]), step * 20, sysid_for_uav(uav),
                           COMPID_PLANT)


def _state(uav: int, step: int = 10**6):
    """UAV ``uav``'s state at ``step``, 1 km out on every axis."""
    return encode_state(AgentState(uav, step, 0, np.full(3, 1e3), np.zeros(3), np.zeros(3)))


# --- keys and codecs (no sockets) ---------------------------------------------------------

def test_uav_keys_are_distinct_deterministic_and_depend_on_the_secret():
    keys = derive_uav_keys(SECRET, 255)
    assert all(len(k) == 32 for k in keys) and len(set(keys)) == 255
    assert keys == derive_uav_keys(bytes(SECRET), 255)  # deterministic
    assert derive_uav_key(SECRET, 3) == keys[3]
    other = derive_uav_keys(bytes(32), 255)
    assert not set(keys) & set(other) and SECRET not in keys
    with pytest.raises(ScenarioError, match="32 bytes"):
        derive_uav_key(SECRET[:16], 0)


def test_a_frame_signed_with_key_3_fails_with_key_5_and_passes_with_key_3():
    k3, k5 = derive_uav_key(SECRET, 3), derive_uav_key(SECRET, 5)
    frame = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, k3).pack(_setpoint(5))
    plant5 = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, k5)
    assert plant5.decode_datagram(frame) == [] and plant5.counters.bad_signature == 1
    plant3ish = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, k3)
    (d,) = plant3ish.decode_datagram(frame)
    assert d.authenticated


def test_router_checks_each_sender_with_its_own_uav_key():
    keys = derive_uav_keys(SECRET, N)
    router = Mavlink2Codec(255, 190, bytes(32), rx_keys={sysid_for_uav(j): k
                                                          for j, k in enumerate(keys)})
    own = Mavlink2Codec(sysid_for_uav(3), COMPID_PLANT, keys[3]).pack(_state(3))
    spoofed = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, keys[3]).pack(_state(5))
    stranger = Mavlink2Codec(200, COMPID_PLANT, keys[3]).pack(_state(5))
    got = router.decode_datagram(own + spoofed + stranger)
    assert [(d.sysid, d.authenticated) for d in got] == [(sysid_for_uav(3), True)]
    assert router.counters.bad_signature == 2


@pytest.mark.parametrize("forged_first", [True, False])
def test_the_router_keeps_and_relays_a_state_only_as_the_uav_that_signed_it(forged_first):
    """A state that claims to be UAV 5's, signed correctly with UAV 3's key under UAV 3's
    ids: the codec accepts it (it checks a frame's signature against the key of the sysid
    it carries, and this one is UAV 3's), so only the router's check that ``uav_id`` is the
    sender's keeps it from being UAV 5's state. A real Router on loopback gets step 0's
    states of the N plants and the forgery in one datagram, the forgery first or last (the
    first state of a step is the one kept, the last frame of it the one relayed): UAV 5's
    state kept and the frame relayed to controller 5 as UAV 5's are plant 5's, and the
    forgery is counted as a message for nobody, not as a re-sent state."""
    from cosim.net.clock import Lockstep
    from cosim.net.common import Ports
    from cosim.net.router import Router

    keys = derive_uav_keys(SECRET, N)
    genuine = [Mavlink2Codec(sysid_for_uav(j), COMPID_PLANT, keys[j]).pack(_state(j, 0))
               for j in range(N)]
    fake = AgentState(5, 0, 0, np.full(3, -7e3), np.zeros(3), np.zeros(3))
    # on a signing link of its own, so its timestamp and plant 3's do not meet (a replay)
    forged = Mavlink2Codec(sysid_for_uav(3), COMPID_PLANT, keys[3], link_id=7).pack(
        encode_state(fake))
    data = b"".join([forged, *genuine] if forged_first else [*genuine, forged])
    base = free_base_port(N)
    router = Router(Ports(base, N), N, 2, 0.02, keys, Lockstep())
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(data, ("127.0.0.1", base))
        deadline = time.monotonic() + 60.0        # a liveness bound: loopback takes us
        while router.link.counters.rx_datagrams < 1:
            assert time.monotonic() < deadline, "the datagram did not arrive"
            router.pump(0.5)
        router.pump(0.0)
        c = router.link.counters
        assert (c.accepted, c.bad_signature) == (N + 1, 0)       # the codec let it through
        assert router.stats["states"] == N and router.stats["duplicate_states"] == 0
        assert router.stats["other_messages"] == 1
        assert router.states[0][5].pos_enu_m[0] == 1e3            # plant 5's, not -7e3
        batch = router.pack_batch(0, router.states[0])
    finally:
        router.close()
    ctrl5 = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, keys[5])
    got = [d for chunk in (ctrl5.decode_datagram(x) for x in batch[5]) for d in chunk]
    assert [(d.sysid, d.msg.uav_id, d.authenticated) for d in got] == \
        [(sysid_for_uav(j), j, True) for j in range(N)]
    assert got[5].frame[:-13] == genuine[5][:-13]                  # plant 5's bits


def test_a_replayed_frame_is_counted_and_a_new_one_accepted():
    k5 = derive_uav_key(SECRET, 5)
    ctrl = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, k5)
    plant = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, k5)
    captured = ctrl.pack(_setpoint(5, 7))
    assert len(plant.decode_datagram(captured)) == 1
    for _ in range(3):
        assert plant.decode_datagram(captured) == []
    assert plant.counters.replayed == 3
    assert len(plant.decode_datagram(ctrl.pack(_setpoint(5, 7)))) == 1  # a re-send is new


def test_a_forged_future_timestamp_does_not_block_the_stream():
    """Signed with the wrong key, a day ahead, on the genuine stream (link 0, controller
    5's ids): refused before its timestamp is looked at, so later genuine frames pass."""
    k3, k5 = derive_uav_key(SECRET, 3), derive_uav_key(SECRET, 5)
    ctrl = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, k5)
    plant = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, k5)
    assert len(plant.decode_datagram(ctrl.pack(_setpoint(5, 1)))) == 1
    forged = resign_frame(ctrl.pack(_setpoint(5, 2)), k3, 0, signing_time_now() + DAY_10US)
    assert plant.decode_datagram(forged) == [] and plant.counters.bad_signature == 1
    for step in (2, 3, 4):
        assert len(plant.decode_datagram(ctrl.pack(_setpoint(5, step)))) == 1
    assert plant.counters.replayed == 0
    # the same timestamp with the right key would block it: what the order of checks avoids
    plant.decode_datagram(resign_frame(forged, k5, 0, signing_time_now() + DAY_10US))
    assert plant.decode_datagram(ctrl.pack(_setpoint(5, 5))) == []
    assert plant.counters.replayed == 1


def test_run_keys_one_private_file_per_uav_deleted_at_the_end(tmp_path):
    secret_file = tmp_path / "swarm.key"
    secret_file.write_text(SECRET.hex() + "\n")
    rk = RunKey(True, str(secret_file), N)
    try:
        assert rk.uav_keys == derive_uav_keys(SECRET, N)
        assert [key_from_file(p) for p in rk.paths] == rk.uav_keys
        for p in rk.paths:
            assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
            assert SECRET.hex() not in Path(p).read_text()
        assert stat.S_IMODE(os.stat(Path(rk.paths[0]).parent).st_mode) == 0o700
    finally:
        rk.close()
    assert not any(Path(p).exists() for p in rk.paths)
    off = RunKey(False, str(secret_file), N)
    assert off.uav_keys is None and off.paths is None and off.source == "off"


def test_a_key_directory_gives_the_uav_keys_as_they_are(tmp_path):
    keys = [bytes([i]) * 32 for i in range(N)]
    for i, k in enumerate(keys):
        (tmp_path / f"uav{i}.key").write_text(k.hex())
    rk = RunKey(True, str(tmp_path), N)
    assert rk.uav_keys == keys and rk.paths == [str(tmp_path / f"uav{i}.key") for i in range(N)]
    (tmp_path / "uav4.key").unlink()
    with pytest.raises(ScenarioError, match="missing uav4.key"):
        RunKey(True, str(tmp_path), N)
    (tmp_path / "uav4.key").write_text(keys[0].hex())
    with pytest.raises(ScenarioError, match="same key"):
        RunKey(True, str(tmp_path), N)


# --- one UDP swarm under attack -------------------------------------------------------------

def _key_file_of(pid: int) -> str:
    # NUL-separated (exec), or one line (a forked child's title: cosim.cli.forkserver)
    argv = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").split()
    return argv[argv.index(b"--key-file") + 1].decode()


def _attack(base: int, rounds: int = 5) -> dict:
    """UAV 3's key against UAV 5, and a replay of a set-point signed with UAV 5's key."""
    k3, k5 = derive_uav_key(SECRET, 3), derive_uav_key(SECRET, 5)
    plant5, ctrl5, router = ("127.0.0.1", base + 1 + 5), ("127.0.0.1", base + 1 + N + 5), \
        ("127.0.0.1", base)
    as_ctrl3 = Mavlink2Codec(sysid_for_uav(3), COMPID_CONTROLLER, k3)
    as_ctrl5 = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, k3)  # spoofed ids
    as_plant5 = Mavlink2Codec(sysid_for_uav(5), COMPID_PLANT, k3)
    # UAV 5's key on a link id of its own: a stream apart from controller 5's, so the
    # captured frame cannot block it; stamped step 0, which plant 5 is past (stale)
    captured = Mavlink2Codec(sysid_for_uav(5), COMPID_CONTROLLER, k5, link_id=7).pack(
        _setpoint(5, 0))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(rounds):
            s.sendto(as_ctrl3.pack(_setpoint(5)), plant5)
            future = resign_frame(as_ctrl5.pack(_setpoint(5)), k3, 0,
                                  signing_time_now() + DAY_10US)
            s.sendto(future, plant5)
            s.sendto(as_plant5.pack(_state(5)), ctrl5)
            s.sendto(as_plant5.pack(_state(5)), router)
            s.sendto(captured, plant5)
            time.sleep(0.2)
    return {"plant5": 2 * rounds, "ctrl5": rounds, "router": rounds, "replays": rounds - 1}


def _telemetry(path: Path) -> np.ndarray:
    import pyarrow.parquet as pq

    cols = ["t_s", "agent", "x_m", "y_m", "vx_mps", "vy_mps", "ux_mps2", "uy_mps2"]
    tab = pq.read_table(path)
    return np.column_stack([tab.column(c).to_numpy() for c in cols])


def test_a_stolen_key_a_replay_and_a_forged_timestamp_leave_the_lock_step_unchanged(
        scenario_50hz, tmp_path, monkeypatch):
    monkeypatch.setenv("COSIM_MAVLINK_KEY", "ab" * 32)  # not the run's key: must not leak
    secret_file = tmp_path / "swarm.key"
    secret_file.write_text(SECRET.hex() + "\n")
    base = free_base_port(N)
    out = tmp_path / "udp"
    proc = _start(scenario_50hz, out, base, LONG_S, "--key-file", str(secret_file))
    _wait_ready(proc, out, "running")
    # each child holds its UAV's key only, and not the environment's
    for role, i in (("plant", 5), ("controller", 3)):
        pid = _child_pid(base, role, i)
        assert key_from_file(_key_file_of(pid)) == derive_uav_key(SECRET, i)
        assert b"COSIM_MAVLINK_KEY" not in Path(f"/proc/{pid}/environ").read_bytes()
    sent = _attack(base)
    proc.send_signal(signal.SIGINT)  # a run of LONG_S cannot have ended: see test_net_faults
    code, err = _finish(proc)
    assert code == 130, err
    s = json.loads((out / "summary.json").read_text())
    net = s["counters"]["net"]
    assert net["signing"] == "file (swarm secret)"
    assert set(net["exit_codes"].values()) == {0}, _children_errors(net, out / "net")
    plant5 = net["per_process"]["plants"][5]
    ctrl5 = net["per_process"]["controllers"][5]
    assert plant5["link"]["bad_signature"] >= sent["plant5"]
    assert plant5["link"]["replayed"] >= sent["replays"]
    assert plant5["link"]["stale"] >= 1  # the captured frame's first copy
    assert ctrl5["link"]["bad_signature"] >= sent["ctrl5"]
    assert net["router"]["link"]["bad_signature"] >= sent["router"]
    # the forged timestamp blocked nothing: plant 5 applied every step's set-point
    assert plant5["fallback_steps"] == 0 and plant5["future_setpoints"] == 0
    assert plant5["setpoints_applied"] == plant5["steps"]
    # every sample the UDP run recorded is the in-process run's, to the bit
    udp = _telemetry(out / "telemetry.parquet")
    t_last = float(udp[:, 0].max())
    ref_s, _ = execute(load_scenario(scenario_50hz),
                       RunOptions(out_dir=tmp_path / "inproc", duration_s=t_last, record=False))
    assert ref_s["error"] is None
    ref = _telemetry(tmp_path / "inproc" / "telemetry.parquet")
    ref = ref[ref[:, 0] <= t_last + 1e-9]
    assert udp.shape == ref.shape
    ref[:, 6:] = ref[:, 6:].astype(np.float32)  # u: float32 set-points over UDP
    assert (udp == ref).all(), np.max(np.abs(udp - ref), axis=0)
    _none_left(base)

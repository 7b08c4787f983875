"""MavlinkUdpLink over loopback: one UAV's plant and controller links.

::

    controller link  (sysid 4, compid 191)          plant link (sysid 4, compid 1)
    127.0.0.1:<ephemeral> --- SET_POSITION_TARGET_LOCAL_NED --->  127.0.0.1:<ephemeral>
                         <--- COSIM_STATE ----------------------
    attacker: a plain UDP socket (garbage, truncated, MAVLink 1, unsigned, forged)

Every test uses 127.0.0.1 only, ephemeral ports, and bounded waits. Attack
datagrams are followed by a genuine "sentinel" message; once the sentinel has
arrived, every earlier datagram has been processed (loopback keeps order).
"""
from __future__ import annotations

import os
import socket
import sys
import time

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.transport import MavlinkUdpLink
from cosim.transport.codec import Mavlink2Codec
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.messages import (COMPID_CONTROLLER, COMPID_PLANT, AgentState, decode_setpoint,
                                      decode_state, encode_heartbeat, encode_setpoint,
                                      encode_state, quantize_setpoint, step_to_time_ms,
                                      sysid_for_uav)

KEY = bytes.fromhex("4f" * 16 + "a1" * 16)
OTHER_KEY = bytes(32)
UAV = 3
SYSID = sysid_for_uav(UAV)  # 4
PERIOD_US = 20_000  # 50 Hz
WAIT_S = 2.0


def _state(step: int, rng: np.random.Generator | None = None) -> AgentState:
    rng = rng or np.random.default_rng(step)
    return AgentState(uav_id=UAV, step=step, time_usec=step * PERIOD_US,
                      pos_enu_m=rng.normal(0.0, 300.0, 3), vel_enu_mps=rng.normal(0.0, 30.0, 3),
                      rpy_enu_rad=rng.uniform(-np.pi, np.pi, 3))


@pytest.fixture
def pair():
    """(plant, controller) links of UAV 3, signed with KEY, each knowing the other."""
    plant = MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, KEY)
    ctrl = MavlinkUdpLink(("127.0.0.1", 0), plant.local_addr, SYSID, COMPID_CONTROLLER, KEY)
    plant.remote_addr = ctrl.local_addr
    yield plant, ctrl
    plant.close()
    ctrl.close()


@pytest.fixture
def attacker():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield s
    s.close()


def _recv_type(link: MavlinkUdpLink, msg_type: str, timeout_s: float = WAIT_S):
    """The next accepted message of ``msg_type`` (others skipped), or None by the deadline."""
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        rx = link.recv(timeout_s=left)
        if rx is not None and rx.msg.get_type() == msg_type:
            return rx
    return None


def _sentinel(sender: MavlinkUdpLink, receiver: MavlinkUdpLink) -> None:
    """Send a HEARTBEAT and wait until it arrives (all earlier datagrams are then processed)."""
    assert sender.send(encode_heartbeat("controller"), receiver.local_addr)
    assert _recv_type(receiver, "HEARTBEAT") is not None, receiver.counters


def _setpoint(step: int, accel=(0.5, -1.25, 0.1)):
    return encode_setpoint(np.array(accel), step_to_time_ms(step, PERIOD_US), SYSID, COMPID_PLANT)


# --- round trips ---------------------------------------------------------------------

def test_state_round_trip_is_bit_exact(pair):
    plant, ctrl = pair
    rng = np.random.default_rng(42)
    for step in range(1, 21):
        sent = _state(step, rng)
        assert plant.send(encode_state(sent))
        rx = _recv_type(ctrl, "COSIM_STATE")
        assert rx is not None and rx.authenticated and rx.stamp == step
        assert (rx.sysid, rx.compid) == (SYSID, COMPID_PLANT)
        got = decode_state(rx.msg)
        assert (got.uav_id, got.step, got.time_usec) == (UAV, step, step * PERIOD_US)
        assert np.array_equal(got.pos_enu_m, sent.pos_enu_m)  # float64 on the wire: exact
        assert np.array_equal(got.vel_enu_mps, sent.vel_enu_mps)
        np.testing.assert_allclose(got.rpy_enu_rad, sent.rpy_enu_rad, rtol=0, atol=1e-15)
    assert ctrl.counters.rx_dropped() == 0


def test_setpoint_round_trip_equals_quantize_setpoint(pair):
    plant, ctrl = pair
    rng = np.random.default_rng(7)
    for step in range(1, 21):
        accel = rng.normal(0.0, 5.0, 3) * 10.0 ** rng.integers(-6, 3)
        assert ctrl.send(_setpoint(step, accel))
        rx = _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED")
        assert rx is not None and rx.authenticated
        assert rx.msg.type_mask == 0x0C3F and rx.msg.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
        got, t_ms = decode_setpoint(rx.msg)
        assert t_ms == rx.stamp == step * 20
        assert np.array_equal(got, quantize_setpoint(accel))  # the in-process path's rounding
        # and NED on the wire: north = ENU y, east = ENU x, down = -ENU z
        q = quantize_setpoint(accel)
        assert (rx.msg.afx, rx.msg.afy, rx.msg.afz) == (q[1], q[0], -q[2])


def test_batch_of_states_in_few_datagrams(pair):
    plant, ctrl = pair
    states = [AgentState(i, 5, 5 * PERIOD_US, np.full(3, float(i)), np.zeros(3), np.zeros(3))
              for i in range(13)]
    assert plant.send_many([encode_state(s) for s in states])
    # 114 B per signed frame, 1400 B per datagram at most
    assert plant.counters.tx_messages == 13 and plant.counters.tx_datagrams == 2
    got = [_recv_type(ctrl, "COSIM_STATE") for _ in range(13)]
    assert [decode_state(r.msg).uav_id for r in got] == list(range(13))


def test_remote_is_learned_from_an_authenticated_message():
    server = MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, KEY)
    client = MavlinkUdpLink(("127.0.0.1", 0), server.local_addr, SYSID, COMPID_CONTROLLER, KEY)
    with server, client:
        assert server.send(encode_heartbeat("plant")) is False
        assert server.counters.tx_no_remote == 1
        assert client.send(encode_heartbeat("controller"))
        assert _recv_type(server, "HEARTBEAT") is not None
        assert server.remote_addr == client.local_addr
        assert server.send(encode_heartbeat("plant"))
        assert _recv_type(client, "HEARTBEAT") is not None


# --- signing -------------------------------------------------------------------------

def test_unsigned_and_wrongly_signed_setpoints_are_dropped_and_counted(pair):
    plant, ctrl = pair
    unsigned = MavlinkUdpLink(("127.0.0.1", 0), plant.local_addr, SYSID, COMPID_CONTROLLER, None)
    forger = MavlinkUdpLink(("127.0.0.1", 0), plant.local_addr, SYSID, COMPID_CONTROLLER, OTHER_KEY)
    with unsigned, forger:
        for step in range(1, 4):
            assert unsigned.send(_setpoint(step))
            assert forger.send(_setpoint(step))
        assert ctrl.send(_setpoint(1))  # the genuine one
        rx = _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED")
    assert rx is not None and rx.authenticated and rx.stamp == 20
    assert plant.counters.unsigned == 3
    assert plant.counters.bad_signature == 3
    assert plant.counters.accepted == 1
    assert plant.recv(timeout_s=0.05) is None


def test_accept_unsigned_lets_unsigned_through_but_never_bad_signatures():
    plant = MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, KEY, accept_unsigned=True)
    unsigned = MavlinkUdpLink(("127.0.0.1", 0), plant.local_addr, SYSID, COMPID_CONTROLLER, None)
    forger = MavlinkUdpLink(("127.0.0.1", 0), plant.local_addr, SYSID, COMPID_CONTROLLER, OTHER_KEY)
    with plant, unsigned, forger:
        assert forger.send(_setpoint(1))
        assert unsigned.send(_setpoint(2))
        rx = _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED")
        assert rx is not None and not rx.authenticated and rx.stamp == 40
        assert plant.counters.accepted_unsigned == 1 and plant.counters.bad_signature == 1
        assert plant.remote_addr is None  # an unauthenticated sender does not become the peer


def test_replayed_signed_frame_is_dropped(pair, attacker):
    plant, ctrl = pair
    # a genuine signed frame captured off the wire, sent twice
    sniffed = Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY).pack(_setpoint(1))
    attacker.sendto(sniffed, plant.local_addr)
    attacker.sendto(sniffed, plant.local_addr)
    assert _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED") is not None
    _sentinel(ctrl, plant)
    assert plant.counters.replayed == 1


def test_forged_signing_timestamp_does_not_block_the_stream(pair, attacker):
    """pymavlink 2.4.50's check_signature stores a frame's timestamp before checking its
    signature, so this forgery would block every later genuine frame; ours must not."""
    plant, ctrl = pair
    frame = bytearray(Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY).pack(_setpoint(1)))
    frame[-12:-6] = (2**48 - 1).to_bytes(6, "little")  # far-future timestamp, signature now wrong
    attacker.sendto(bytes(frame), plant.local_addr)
    assert ctrl.send(_setpoint(2))
    rx = _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED")
    assert rx is not None and rx.stamp == 40
    assert plant.counters.bad_signature == 1 and plant.counters.replayed == 0


# --- hostile and malformed input ------------------------------------------------------

def test_garbage_truncated_and_mavlink1_are_counted_and_harmless(pair, attacker):
    plant, ctrl = pair
    to = plant.local_addr
    good = Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY).pack(_setpoint(9))

    attacker.sendto(b"hello, not MAVLink at all" * 3, to)  # no 0xFD/0xFE byte: 75 bytes
    attacker.sendto(b"", to)
    for cut in (1, 5, 11, len(good) - 20, len(good) - 1):  # header-short and body-short
        attacker.sendto(good[:cut], to)
    v1 = mavlink.MAVLink(None, SYSID, COMPID_CONTROLLER)
    attacker.sendto(_setpoint(9).pack(v1, force_mavlink1=True), to)
    attacker.sendto(encode_heartbeat("controller").pack(v1, force_mavlink1=True) + b"\xfe", to)
    bad_crc = bytearray(good)
    bad_crc[20] ^= 0xFF
    attacker.sendto(bytes(bad_crc), to)
    flags = bytearray(good)
    flags[2] |= 0x02  # an incompatibility flag we do not know
    attacker.sendto(bytes(flags), to)
    unknown = bytearray(good)
    unknown[7:10] = (0xABCDEF).to_bytes(3, "little")
    attacker.sendto(bytes(unknown), to)
    _sentinel(ctrl, plant)

    c = plant.counters
    assert c.not_mavlink_bytes == 75
    assert c.truncated == 5
    assert c.mavlink1 == 3
    assert (c.bad_crc, c.unsupported_flags, c.unknown_msg) == (1, 1, 1)
    assert c.accepted == 1  # the sentinel only
    assert c.rx_datagrams == 13


def test_random_datagrams_never_raise_and_are_never_accepted(pair, attacker):
    plant, ctrl = pair
    rng = np.random.default_rng(2024)
    good = Mavlink2Codec(SYSID, COMPID_CONTROLLER, KEY).pack(_setpoint(3))
    for i in range(300):
        if i % 3 == 0:
            data = rng.bytes(int(rng.integers(0, 400)))
        else:  # mutate a genuine frame: flips, cuts, magic-heavy noise
            frame = bytearray(good)
            for _ in range(int(rng.integers(1, 6))):
                frame[int(rng.integers(0, len(frame)))] = int(rng.integers(0, 256))
            data = bytes(frame[: int(rng.integers(0, len(frame) + 1))]) + b"\xfd" * (i % 4)
        attacker.sendto(data, plant.local_addr)
        if i % 50 == 49:  # keep well inside the socket's receive buffer
            assert plant.recv_all() == []
    _sentinel(ctrl, plant)
    assert plant.counters.accepted == 1
    assert plant.counters.rx_datagrams == 301
    assert plant.counters.rx_dropped() > 0


def test_setpoint_for_another_system_is_dropped(pair):
    plant, ctrl = pair
    msg = encode_setpoint(np.zeros(3), 20, target_system=SYSID + 1, target_component=COMPID_PLANT)
    assert ctrl.send(msg)
    _sentinel(ctrl, plant)
    assert plant.counters.wrong_target == 1


# --- stale and duplicate stamps -------------------------------------------------------

def test_stale_and_duplicate_states_are_dropped_and_counted(pair):
    plant, ctrl = pair
    for step in (1, 2, 2, 1, 3, 3, 0, 5):
        assert plant.send(encode_state(_state(step)))
    got = [_recv_type(ctrl, "COSIM_STATE", 0.5) for _ in range(4)]
    assert [r.stamp for r in got] == [1, 2, 3, 5]
    assert _recv_type(ctrl, "COSIM_STATE", 0.05) is None
    assert ctrl.counters.duplicate == 2 and ctrl.counters.stale == 2
    assert ctrl.counters.replayed == 0  # each send is a fresh signed frame


def test_resent_setpoint_is_a_duplicate_not_a_replay(pair):
    plant, ctrl = pair
    sp = _setpoint(4)
    assert ctrl.send(sp)
    assert ctrl.send(sp)  # the lock-step re-send after a timeout
    assert _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED").stamp == 80
    _sentinel(ctrl, plant)
    assert plant.counters.duplicate == 1 and plant.counters.replayed == 0


def test_streams_are_separate_per_uav_and_resettable(pair):
    plant, ctrl = pair
    other = AgentState(7, 1, PERIOD_US, np.zeros(3), np.zeros(3), np.zeros(3))
    assert plant.send_many([encode_state(_state(4)), encode_state(other)])  # step 4 and step 1
    got = [_recv_type(ctrl, "COSIM_STATE") for _ in range(2)]
    assert [r.stamp for r in got] == [4, 1]
    ctrl.stamps.reset()  # e.g. the peer restarted its run
    assert plant.send(encode_state(_state(1)))
    assert _recv_type(ctrl, "COSIM_STATE").stamp == 1


def test_stamp_filter_can_be_disabled():
    a = MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_CONTROLLER, KEY, stamp_rules={})
    b = MavlinkUdpLink(("127.0.0.1", 0), a.local_addr, SYSID, COMPID_PLANT, KEY)
    with a, b:
        for _ in range(3):
            assert b.send(encode_state(_state(1)))
        got = [_recv_type(a, "COSIM_STATE") for _ in range(3)]
        assert all(r is not None and r.stamp is None for r in got)


# --- timing and set-up ---------------------------------------------------------------

@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_RXQ_OVFL is Linux only")
def test_kernel_drops_on_a_full_receive_buffer_are_counted(attacker):
    plant = MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, KEY, rcvbuf_bytes=4096)
    with plant:
        for _ in range(200):
            attacker.sendto(b"x" * 64, plant.local_addr)
        plant.recv_all()
        attacker.sendto(b"y", plant.local_addr)  # the drop count rides on the next datagram
        plant.recv_all()
        c = plant.counters
        assert c.rx_kernel_drops > 0
        assert c.rx_kernel_drops + c.rx_datagrams == 201


def test_recv_timeout_is_bounded(pair):
    plant, _ = pair
    t0 = time.monotonic()
    assert plant.recv(timeout_s=0.05) is None
    assert 0.04 <= time.monotonic() - t0 < 1.0
    assert plant.recv() is None  # poll


def test_setup_errors_are_scenario_errors(pair):
    plant, _ = pair
    with pytest.raises(ScenarioError, match="32 bytes"):
        MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, b"short")
    with pytest.raises(ScenarioError, match="sysid"):
        MavlinkUdpLink(("127.0.0.1", 0), None, 0, COMPID_PLANT, KEY)
    with pytest.raises(ScenarioError, match="cannot bind"):
        MavlinkUdpLink(plant.local_addr, None, SYSID, COMPID_PLANT, KEY)
    with pytest.raises(ScenarioError, match="unknown MAVLink message"):
        MavlinkUdpLink(("127.0.0.1", 0), None, SYSID, COMPID_PLANT, KEY,
                       stamp_rules={"NO_SUCH_MESSAGE": lambda m: (None, 0)})


def test_field_out_of_range_raises_valueerror_on_send(pair):
    _, ctrl = pair
    with pytest.raises(ValueError, match="cannot pack"):
        ctrl.send(encode_setpoint(np.zeros(3), 2**33, SYSID))  # time_boot_ms is uint32


@pytest.mark.skipif(os.name != "posix", reason="closed-socket behaviour is platform specific")
def test_send_after_close_is_counted_not_raised(pair):
    plant, ctrl = pair
    ctrl.close()
    assert ctrl.send(encode_heartbeat("controller")) is False
    assert ctrl.counters.tx_errors == 1


# --- the lock-step contract ------------------------------------------------------------

def _toy_control(pos, vel):
    """A stand-in flocking law: PD towards a point (ENU, m/s^2)."""
    return -0.8 * (pos - np.array([100.0, -50.0, 20.0])) - 1.3 * vel


def _toy_step(pos, vel, accel, dt=PERIOD_US * 1e-6):
    vel = vel + dt * accel
    return pos + dt * vel, vel


def test_lockstep_over_udp_reproduces_the_in_process_run_exactly(pair):
    """Plant and controller exchange COSIM_STATE / set-point per step; the in-process run
    applies quantize_setpoint to its commands. The trajectories are bit-identical."""
    plant, ctrl = pair
    p0, v0 = np.array([0.0, 0.0, 100.0]), np.array([30.0, 5.0, 0.0])

    pos, vel = p0.copy(), v0.copy()
    ref = []
    for _ in range(200):
        pos, vel = _toy_step(pos, vel, quantize_setpoint(_toy_control(pos, vel)))
        ref.append(pos)

    pos, vel = p0.copy(), v0.copy()
    got = []
    for k in range(200):
        assert plant.send(encode_state(AgentState(UAV, k, k * PERIOD_US, pos, vel, np.zeros(3))))
        s = decode_state(_recv_type(ctrl, "COSIM_STATE").msg)
        assert ctrl.send(encode_setpoint(_toy_control(s.pos_enu_m, s.vel_enu_mps),
                                         step_to_time_ms(s.step, PERIOD_US), SYSID))
        rx = _recv_type(plant, "SET_POSITION_TARGET_LOCAL_NED")
        accel, t_ms = decode_setpoint(rx.msg)
        assert t_ms == step_to_time_ms(k, PERIOD_US)
        pos, vel = _toy_step(pos, vel, accel)
        got.append(pos)
    assert np.array_equal(np.array(got), np.array(ref))
    assert plant.counters.rx_dropped() == ctrl.counters.rx_dropped() == 0

    pos, vel = p0.copy(), v0.copy()  # without quantize_setpoint the runs part ways
    for _ in range(200):
        pos, vel = _toy_step(pos, vel, _toy_control(pos, vel))
    assert not np.array_equal(pos, ref[-1])

"""ENU <-> NED at the wire, set-point quantisation, stamps and identities (no sockets)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.transport.codec import Mavlink2Codec
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.messages import (ACCEL_ONLY_TYPE_MASK, COMPID_CONTROLLER, COMPID_PLANT,
                                      AgentState, WireFormatError, decode_setpoint, decode_state,
                                      encode_heartbeat, encode_setpoint, encode_state,
                                      encode_timesync_reply, encode_timesync_request,
                                      encode_viewer_messages, enu_to_ned, ned_to_enu,
                                      quantize_setpoint, rpy_enu_to_ned, rpy_ned_to_enu,
                                      step_to_time_ms, sysid_for_uav, time_ms_to_step,
                                      uav_for_sysid)


def _wire(msg):
    """Pack with one codec and decode with another, as a UDP hop would."""
    tx = Mavlink2Codec(4, COMPID_CONTROLLER, None)
    rx = Mavlink2Codec(4, COMPID_PLANT, None)
    (d,) = rx.decode_datagram(tx.pack(msg))
    return d.msg


# --- positions and velocities ------------------------------------------------------------

def test_enu_to_ned_axes():
    east, north, up = np.eye(3)
    assert np.array_equal(enu_to_ned(east), [0.0, 1.0, 0.0])   # east is NED y
    assert np.array_equal(enu_to_ned(north), [1.0, 0.0, 0.0])  # north is NED x
    assert np.array_equal(enu_to_ned(up), [0.0, 0.0, -1.0])    # up is -down
    v = np.random.default_rng(0).normal(size=(50, 3)) * 1e3
    assert np.array_equal(ned_to_enu(enu_to_ned(v)), v)  # exact involution, batched


def test_wire_state_is_ned_and_exact():
    s = AgentState(2, 11, 220_000, np.array([100.0, 200.0, 50.0]), np.array([30.0, -1.0, 2.0]),
                   np.array([0.1, -0.05, 0.3]))
    m = _wire(encode_state(s))
    assert (m.x, m.y, m.z) == (200.0, 100.0, -50.0)      # north, east, down
    assert (m.vx, m.vy, m.vz) == (-1.0, 30.0, -2.0)
    back = decode_state(m)
    assert np.array_equal(back.pos_enu_m, s.pos_enu_m)
    assert np.array_equal(back.vel_enu_mps, s.vel_enu_mps)
    # 1e-6 m lock-step equality needs float64: float32 would lose ~3e-5 m at 500 m
    far = np.array([523.123456789, -1234.56789012, 99.999999])
    assert np.array_equal(decode_state(_wire(encode_state(
        AgentState(0, 0, 0, far, np.zeros(3), np.zeros(3))))).pos_enu_m, far)
    assert np.max(np.abs(far.astype(np.float32) - far)) > 1e-6


# --- attitude ----------------------------------------------------------------------------

def _R_zyx(r, p, y):
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    cy, sy = math.cos(y), math.sin(y)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def test_attitude_conversion_matches_the_rotation_matrices():
    """R_ned_frd = T R_enu_flu B with T: ENU->NED axes and B: FRD->FLU axes."""
    T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    B = np.diag([1.0, -1.0, -1.0])
    rng = np.random.default_rng(1)
    for _ in range(200):
        rpy = np.array([rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)])
        ned = rpy_enu_to_ned(rpy)
        np.testing.assert_allclose(_R_zyx(*ned), T @ _R_zyx(*rpy) @ B, atol=1e-12)
        np.testing.assert_allclose(rpy_ned_to_enu(ned), rpy, rtol=0, atol=1e-15)


def test_attitude_meanings():
    # heading east in ENU (yaw 0) is NED yaw +pi/2; heading north (ENU yaw pi/2) is NED yaw 0
    assert rpy_enu_to_ned([0, 0, 0])[2] == pytest.approx(math.pi / 2)
    assert rpy_enu_to_ned([0, 0, math.pi / 2])[2] == pytest.approx(0.0)
    # FLU pitch > 0 is nose down, which is NED pitch < 0
    assert rpy_enu_to_ned([0, 0.2, 0])[1] == -0.2


def test_viewer_messages_are_float32_ned_and_wrapped():
    s = AgentState(0, 3, 60_000, np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0, 6.0]),
                   np.array([0.0, 0.0, -3.0]))
    lp, att = (_wire(m) for m in encode_viewer_messages(s))
    assert lp.time_boot_ms == att.time_boot_ms == 60
    assert (lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz) == (2.0, 1.0, -3.0, 5.0, 4.0, -6.0)
    assert -math.pi <= att.yaw <= math.pi
    assert att.yaw == pytest.approx(math.remainder(math.pi / 2 + 3.0, 2 * math.pi), abs=1e-6)


# --- set-points --------------------------------------------------------------------------

def test_type_mask_is_acceleration_only():
    assert ACCEL_ONLY_TYPE_MASK == 0x0C3F == 3135
    m = _wire(encode_setpoint(np.array([1.0, 2.0, 3.0]), 40, 4))
    assert m.type_mask == 0x0C3F and m.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert (m.afx, m.afy, m.afz) == (2.0, 1.0, -3.0)
    assert (m.target_system, m.target_component, m.time_boot_ms) == (4, COMPID_PLANT, 40)


def test_wire_setpoint_equals_quantize_setpoint_bit_for_bit():
    rng = np.random.default_rng(3)
    values = [rng.normal(size=3) * 10.0 ** rng.integers(-30, 30) for _ in range(300)]
    values += [np.array([0.1, -0.1, 1 / 3]), np.array([-0.0, 0.0, 1e-45]),
               np.array([3.4e38, -3.4e38, 1.0 + 2.0**-24])]  # halfway cases round to even
    for a in values:
        got, _ = decode_setpoint(_wire(encode_setpoint(a, 0, 4)))
        assert np.array_equal(got, quantize_setpoint(a)), a


def test_quantize_setpoint_works_on_swarm_arrays_and_is_idempotent():
    a = np.random.default_rng(4).normal(size=(13, 2))
    q = quantize_setpoint(a)
    assert q.shape == (13, 2) and q.dtype == np.float64
    assert np.array_equal(quantize_setpoint(q), q)
    assert np.max(np.abs(q - a)) < 1e-7


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0, 1e39]])
def test_unrepresentable_setpoints_are_refused(bad):
    with pytest.raises(ValueError):
        quantize_setpoint(np.array(bad))
    with pytest.raises(ValueError):
        encode_setpoint(np.array(bad), 0, 4)


def test_decode_setpoint_checks_the_contract():
    good = encode_setpoint(np.zeros(3), 0, 4)
    good.type_mask = 0x0DFF
    with pytest.raises(WireFormatError, match="type_mask"):
        decode_setpoint(good)
    other = encode_setpoint(np.zeros(3), 0, 4)
    other.coordinate_frame = mavlink.MAV_FRAME_BODY_NED
    with pytest.raises(WireFormatError, match="frame"):
        decode_setpoint(other)
    nan = encode_setpoint(np.zeros(3), 0, 4)
    nan.afx = float("nan")
    with pytest.raises(WireFormatError, match="finite"):
        decode_setpoint(nan)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        encode_setpoint(np.zeros(2), 0, 4)


def test_step_and_time_ms():
    assert step_to_time_ms(0, 20_000) == 0
    assert step_to_time_ms(123_456, 20_000) == 2_469_120
    assert time_ms_to_step(2_469_120, 20_000) == 123_456
    with pytest.raises(ScenarioError, match="whole number of ms"):
        step_to_time_ms(1, 16_667)  # 60 Hz
    with pytest.raises(ScenarioError, match="uint32"):
        step_to_time_ms(2**32, 1000)
    with pytest.raises(WireFormatError):
        time_ms_to_step(30, 20_000)


# --- identities, heartbeat, timesync -------------------------------------------------------

def test_sysid_mapping():
    assert [sysid_for_uav(i) for i in (0, 6, 12)] == [1, 7, 13]
    assert uav_for_sysid(13) == 12
    for bad in (-1, 254, 1.5):
        with pytest.raises(ScenarioError):
            sysid_for_uav(bad)
    with pytest.raises(ScenarioError):
        uav_for_sysid(255)


def test_heartbeats_and_timesync():
    hb = _wire(encode_heartbeat("plant"))
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING and hb.mavlink_version == 3
    assert _wire(encode_heartbeat("controller")).type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    with pytest.raises(ValueError):
        encode_heartbeat("gcs")
    req = _wire(encode_timesync_request(123_000_000))
    rep = _wire(encode_timesync_reply(req, 456_000_000))
    assert (req.tc1, req.ts1, rep.tc1, rep.ts1) == (0, 123_000_000, 456_000_000, 123_000_000)


def test_run_loop_rounds_commands_like_the_wire():
    """In-process runs hold the same float32-rounded command a set-point carries."""
    from cosim.loop.runloop import setpoint_precision

    rng = np.random.default_rng(5)
    a = rng.normal(scale=300.0, size=(13, 3))
    np.testing.assert_array_equal(setpoint_precision(a), quantize_setpoint(a))

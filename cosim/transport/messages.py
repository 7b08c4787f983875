"""Encode and decode the co-simulation's MAVLink messages, converting frames at the wire.

The project works in a local ENU frame (x east, y north, z up; see
:mod:`cosim.plants.base`); MAVLink local frames are NED (x north, y east,
z down). This module is the only place where the two meet: every encoder
takes ENU and writes NED, every decoder reads NED and returns ENU.

.. math::

    p_{NED} = (p_y, p_x, -p_z)_{ENU}

an exact involution in floating point (a swap and a sign flip), so ENU state
survives a float64 field bit for bit.

Attitude convention (REP-103 style, stated here because nothing else in the
project states it yet): the project's ``(roll, pitch, yaw)`` are Z-Y-X Euler
angles of a forward-left-up (FLU) body frame relative to ENU; yaw is the
heading measured from +x (east) towards +y (north), i.e. the plants' ``chi``;
positive pitch is nose *down* (a right-handed rotation about the left wing).
MAVLink's are Z-Y-X angles of a forward-right-down (FRD) body relative to
NED. Then

.. math::

    \\phi_{NED} = \\phi_{ENU}, \\quad \\theta_{NED} = -\\theta_{ENU}, \\quad
    \\psi_{NED} = \\pi/2 - \\psi_{ENU}

(the yaw conversion is exact to one unit in the last place of pi/2, about
2e-16 rad). A plant that keeps aviation pitch (nose up positive) must negate
it before calling :func:`encode_state`.

Wire design (one UAV = plant + controller):

========================  =============  =========================================
message                   sender         carries, stamp
========================  =============  =========================================
COSIM_STATE (61500)       plant          float64 NED state; stamp ``step`` (uint64)
SET_POSITION_TARGET_      controller     float32 NED acceleration, type_mask 0x0C3F;
LOCAL_NED (84)                           stamp ``time_boot_ms`` = sim time, ms
HEARTBEAT (0)             both           role (fixed wing / onboard controller)
TIMESYNC (111)            both           tc1/ts1, ns (sim time in lock-step)
LOCAL_POSITION_NED (32),  plant          float32 copies for third-party viewers;
ATTITUDE (30)                            stamp ``time_boot_ms``
========================  =============  =========================================

System id = UAV index + 1 (:func:`sysid_for_uav`); the plant is component
MAV_COMP_ID_AUTOPILOT1 (1), the controller MAV_COMP_ID_ONBOARD_COMPUTER (191).
"""
from __future__ import annotations

import math
import struct
from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np

from cosim.errors import ScenarioError
from cosim.transport.dialect import cosim as mavlink

__all__ = [
    "ACCEL_ONLY_TYPE_MASK",
    "COMPID_CONTROLLER",
    "COMPID_PLANT",
    "DEFAULT_STAMP_RULES",
    "MAX_UAV_ID",
    "AgentState",
    "StampRule",
    "WireFormatError",
    "decode_setpoint",
    "decode_state",
    "encode_end_of_run",
    "encode_heartbeat",
    "encode_setpoint",
    "encode_state",
    "encode_timesync_reply",
    "encode_timesync_request",
    "encode_viewer_messages",
    "enu_to_ned",
    "is_end_of_run",
    "mavlink",
    "ned_to_enu",
    "quantize_setpoint",
    "rpy_enu_to_ned",
    "rpy_ned_to_enu",
    "step_to_time_ms",
    "sysid_for_uav",
    "time_ms_to_step",
    "uav_for_sysid",
]


class WireFormatError(ValueError):
    """A message that decodes as MAVLink but breaks the project's wire contract."""


# --- identities -----------------------------------------------------------------

COMPID_PLANT = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
COMPID_CONTROLLER = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # 191
#: sysid 255 is left to ground stations, so UAV indices run 0..253.
MAX_UAV_ID = 253


def sysid_for_uav(uav_id: int) -> int:
    """MAVLink system id of UAV ``uav_id`` (0-based): ``uav_id + 1``."""
    if not isinstance(uav_id, (int, np.integer)) or not 0 <= uav_id <= MAX_UAV_ID:
        raise ScenarioError(f"UAV id must be an integer in 0..{MAX_UAV_ID} "
                            f"(MAVLink sysid = id + 1, 255 is for ground stations), got {uav_id!r}")
    return int(uav_id) + 1


def uav_for_sysid(sysid: int) -> int:
    """Inverse of :func:`sysid_for_uav`."""
    if not 1 <= sysid <= MAX_UAV_ID + 1:
        raise ScenarioError(f"system id {sysid} is not a UAV's (1..{MAX_UAV_ID + 1})")
    return sysid - 1


# --- frames ---------------------------------------------------------------------

def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """ENU vector(s), shape (..., 3), to NED: ``(y, x, -z)``. Exact in floating point."""
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise ValueError(f"expected shape (..., 3), got {v.shape}")
    return np.stack((v[..., 1], v[..., 0], -v[..., 2]), axis=-1)


#: NED to ENU is the same swap and sign flip.
ned_to_enu = enu_to_ned


def rpy_enu_to_ned(rpy_enu_rad: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) FLU/ENU -> FRD/NED, rad: ``(r, -p, pi/2 - y)`` (see module docstring)."""
    r, p, y = np.asarray(rpy_enu_rad, dtype=np.float64)
    return np.array(_rpy_swap(float(r), float(p), float(y)))


def _rpy_swap(r: float, p: float, y: float) -> tuple[float, float, float]:
    # The same formula both ways: (r, -p, pi/2 - y) is its own inverse.
    return r, -p, _HALF_PI - y


_HALF_PI = math.pi / 2


def rpy_ned_to_enu(rpy_ned_rad: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) FRD/NED -> FLU/ENU, rad: ``(r, -p, pi/2 - y)``."""
    return rpy_enu_to_ned(rpy_ned_rad)


# --- state ----------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class AgentState:
    """One UAV's state at one step, in project units and frames.

    Attributes
    ----------
    uav_id : 0-based UAV index.
    step : simulation step index (integer count of control periods).
    time_usec : simulation time, us (step times the control period).
    pos_enu_m : (3,) float64, local ENU position, m.
    vel_enu_mps : (3,) float64, ENU ground velocity, m/s.
    rpy_enu_rad : (3,) float64, roll/pitch/yaw of the FLU body in ENU, rad.
    """

    uav_id: int
    step: int
    time_usec: int
    pos_enu_m: np.ndarray
    vel_enu_mps: np.ndarray
    rpy_enu_rad: np.ndarray


def _vec3(name: str, v: np.ndarray) -> list[float]:
    """A finite (3,) vector as three Python floats (plain floats: the per-message
    numpy overhead would otherwise dominate the link's cost)."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {a.shape}")
    xyz = a.tolist()
    if not (math.isfinite(xyz[0]) and math.isfinite(xyz[1]) and math.isfinite(xyz[2])):
        raise ValueError(f"{name} must be finite, got {a}")
    return xyz


def encode_state(state: AgentState) -> mavlink.MAVLink_cosim_state_message:
    """COSIM_STATE for ``state`` (float64 NED on the wire: lossless)."""
    pe, pn, pu = _vec3("pos_enu_m", state.pos_enu_m)
    ve, vn, vu = _vec3("vel_enu_mps", state.vel_enu_mps)
    r, p, y = _rpy_swap(*_vec3("rpy_enu_rad", state.rpy_enu_rad))
    return mavlink.MAVLink_cosim_state_message(
        int(state.step), int(state.time_usec), int(state.uav_id),
        pn, pe, -pu, vn, ve, -vu, r, p, y)


def decode_state(msg: mavlink.MAVLink_cosim_state_message) -> AgentState:
    """The :class:`AgentState` carried by a COSIM_STATE message (ENU again)."""
    return AgentState(
        uav_id=msg.uav_id, step=msg.step, time_usec=msg.time_usec,
        pos_enu_m=np.array((msg.y, msg.x, -msg.z)),
        vel_enu_mps=np.array((msg.vy, msg.vx, -msg.vz)),
        rpy_enu_rad=np.array(_rpy_swap(msg.roll, msg.pitch, msg.yaw)))


# --- acceleration set-point -----------------------------------------------------

#: Ignore position (bits 0-2), velocity (3-5), yaw (10) and yaw rate (11); use acceleration.
ACCEL_ONLY_TYPE_MASK = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
assert ACCEL_ONLY_TYPE_MASK == 0x0C3F

_F32_MAX = float(np.finfo(np.float32).max)


def quantize_setpoint(accel_enu_mps2: np.ndarray) -> np.ndarray:
    """Round an acceleration command to what SET_POSITION_TARGET_LOCAL_NED can carry.

    The set-point's afx/afy/afz are float32, so a command sent over UDP
    arrives rounded to the nearest float32. The in-process run must apply
    this same function to its commands (any shape, e.g. the swarm's (N, m)
    array) for the two runs to agree: ``decode_setpoint(encode_setpoint(a))``
    equals ``quantize_setpoint(a)`` bit for bit, because rounding to nearest
    is symmetric and the ENU/NED swap and sign flip commute with it.

    Returns float64. Raises ValueError for non-finite values or values beyond
    float32's range (about 3.4e38), which the wire cannot carry.
    """
    a = np.asarray(accel_enu_mps2, dtype=np.float64)
    if not np.all(np.abs(a) <= _F32_MAX):  # also false for NaN
        raise ValueError(f"acceleration set-point not representable as finite float32: {a}")
    return a.astype(np.float32).astype(np.float64)


def _quantize3(name: str, v: np.ndarray) -> list[float]:
    """:func:`quantize_setpoint` of one (3,) vector, as Python floats (same rounding)."""
    xyz = _vec3(name, v)
    if not (abs(xyz[0]) <= _F32_MAX and abs(xyz[1]) <= _F32_MAX and abs(xyz[2]) <= _F32_MAX):
        raise ValueError(f"acceleration set-point not representable as finite float32: {xyz}")
    return _F32.unpack(_F32.pack(*xyz))


_F32 = struct.Struct("<3f")


def encode_setpoint(accel_enu_mps2: np.ndarray, time_boot_ms: int, target_system: int,
                    target_component: int = COMPID_PLANT
                    ) -> mavlink.MAVLink_set_position_target_local_ned_message:
    """SET_POSITION_TARGET_LOCAL_NED with an acceleration-only set-point.

    Parameters
    ----------
    accel_enu_mps2 : (3,) ENU acceleration, m/s^2 (rounded to float32 on the wire,
        see :func:`quantize_setpoint`).
    time_boot_ms : the stamp: simulation time, ms, of the state step this
        set-point answers (:func:`step_to_time_ms`).
    target_system, target_component : the plant's sysid and compid.
    """
    ae, an, au = _quantize3("accel_enu_mps2", accel_enu_mps2)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        int(time_boot_ms), int(target_system), int(target_component),
        mavlink.MAV_FRAME_LOCAL_NED, ACCEL_ONLY_TYPE_MASK,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, an, ae, -au, 0.0, 0.0)


def decode_setpoint(msg: mavlink.MAVLink_set_position_target_local_ned_message
                    ) -> tuple[np.ndarray, int]:
    """``(accel_enu_mps2 (3,) float64, time_boot_ms)`` of an acceleration set-point.

    Raises WireFormatError unless the frame is MAV_FRAME_LOCAL_NED, the type
    mask is exactly 0x0C3F and the acceleration is finite.
    """
    if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        raise WireFormatError(
            f"set-point frame {msg.coordinate_frame}, expected MAV_FRAME_LOCAL_NED (1)")
    if msg.type_mask != ACCEL_ONLY_TYPE_MASK:
        raise WireFormatError(f"set-point type_mask 0x{msg.type_mask:04X}, expected 0x0C3F")
    a = (msg.afy, msg.afx, -msg.afz)
    if not (math.isfinite(a[0]) and math.isfinite(a[1]) and math.isfinite(a[2])):
        raise WireFormatError(f"set-point acceleration not finite: {a}")
    return np.array(a), msg.time_boot_ms


def step_to_time_ms(step: int, period_us: int) -> int:
    """Simulation time of ``step`` in whole ms (the set-point stamp).

    Raises ScenarioError unless the control period is a whole number of ms
    (50 Hz = 20000 us is) and the result fits time_boot_ms (uint32, 49.7 days).
    """
    if period_us <= 0 or period_us % 1000:
        raise ScenarioError(f"control period {period_us} us is not a whole number of ms; "
                            "the set-point stamp (time_boot_ms) needs one")
    ms = step * (period_us // 1000)
    if not 0 <= ms <= 0xFFFFFFFF:
        raise ScenarioError(f"step {step} at {period_us} us is outside time_boot_ms (uint32 ms)")
    return ms


def time_ms_to_step(time_ms: int, period_us: int) -> int:
    """Inverse of :func:`step_to_time_ms`; raises WireFormatError off the step grid."""
    step, rem = divmod(time_ms * 1000, period_us)
    if rem:
        raise WireFormatError(f"time_boot_ms {time_ms} is not on the {period_us} us step grid")
    return step


# --- third-party viewers, heartbeat, time sync ------------------------------------

def _wrap_pi(angle: float) -> float:
    return math.remainder(angle, 2.0 * math.pi)


def encode_viewer_messages(state: AgentState) -> list:
    """LOCAL_POSITION_NED and ATTITUDE (float32, time_boot_ms = sim ms) for ground stations.

    Not used by the co-simulation itself; rates (ATTITUDE roll/pitch/yaw speed)
    are sent as 0.
    """
    t_ms = (int(state.time_usec) // 1000) & 0xFFFFFFFF
    pe, pn, pu = _vec3("pos_enu_m", state.pos_enu_m)
    ve, vn, vu = _vec3("vel_enu_mps", state.vel_enu_mps)
    r, pt, y = _rpy_swap(*_vec3("rpy_enu_rad", state.rpy_enu_rad))
    return [
        mavlink.MAVLink_local_position_ned_message(t_ms, pn, pe, -pu, vn, ve, -vu),
        mavlink.MAVLink_attitude_message(
            t_ms, _wrap_pi(r), _wrap_pi(pt), _wrap_pi(y), 0.0, 0.0, 0.0),
    ]


def encode_heartbeat(role: str) -> mavlink.MAVLink_heartbeat_message:
    """HEARTBEAT for ``role`` "plant" (a guided, armed fixed wing) or "controller"."""
    if role == "plant":
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC,
            mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
            0, mavlink.MAV_STATE_ACTIVE, 3)
    if role == "controller":
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3)
    raise ValueError(f"heartbeat role must be 'plant' or 'controller', got {role!r}")


#: COMMAND_LONG end of run: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, param1 = param2 = 2 (shut
#: down the autopilot and the onboard computer), sent by the router when a run ends.
END_OF_RUN_COMMAND = mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN


def encode_end_of_run() -> mavlink.MAVLink_command_long_message:
    """The router's "the run is over: exit" to a plant or controller (any system)."""
    return mavlink.MAVLink_command_long_message(0, 0, END_OF_RUN_COMMAND, 0,
                                                2, 2, 0, 0, 0, 0, 0)


def is_end_of_run(msg) -> bool:
    """True for :func:`encode_end_of_run`'s message (the sender is the caller's to check)."""
    return (msg.get_type() == "COMMAND_LONG" and msg.command == END_OF_RUN_COMMAND
            and msg.param1 == 2 and msg.param2 == 2)


def encode_timesync_request(ts1_ns: int) -> mavlink.MAVLink_timesync_message:
    """TIMESYNC request (tc1 = 0): sim time in ns in lock-step, a monotonic clock in real time."""
    return mavlink.MAVLink_timesync_message(0, int(ts1_ns))


def encode_timesync_reply(request: mavlink.MAVLink_timesync_message,
                          tc1_ns: int) -> mavlink.MAVLink_timesync_message:
    """TIMESYNC reply: our time in tc1, the request's ts1 mirrored."""
    return mavlink.MAVLink_timesync_message(int(tc1_ns), request.ts1)


# --- stamp rules for the link's stale/duplicate filter ------------------------------

#: Maps a message to ``(subkey, stamp)``: the stream within its sender and the stamp.
StampRule = Callable[[mavlink.MAVLink_message], tuple[Hashable, int]]

#: Messages judged stale/duplicate by :class:`~cosim.transport.link.MavlinkUdpLink`
#: by default. HEARTBEAT and TIMESYNC carry no simulation stamp and pass unfiltered.
DEFAULT_STAMP_RULES: dict[str, StampRule] = {
    "COSIM_STATE": lambda m: (m.uav_id, m.step),
    "SET_POSITION_TARGET_LOCAL_NED": lambda m: ((m.target_system, m.target_component),
                                                m.time_boot_ms),
    "LOCAL_POSITION_NED": lambda m: (None, m.time_boot_ms),
    "ATTITUDE": lambda m: (None, m.time_boot_ms),
}

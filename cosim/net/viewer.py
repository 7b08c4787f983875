r"""``--telemetry-out HOST:PORT``: the swarm as N MAVLink systems for ground stations.

Every transport has it: over UDP the router sends each relayed step's states
(:meth:`ViewerOut.send`), in process the run loop each recorded sample
(:meth:`ViewerOut.added`, a follower of the telemetry); both build the same wire state
(:func:`cosim.net.common.agent_state`) and so send the same messages.

Per UAV ``i``, as system ``i + 1`` component 1 (signed with UAV i's key over UDP, unsigned
in process; a viewer without the keys can still read them), in one datagram:

* at every telemetry sample (``[sim].output_rate_hz``): GLOBAL_POSITION_INT,
  LOCAL_POSITION_NED, ATTITUDE, VFR_HUD;
* with the first sample and then once per simulated second, before those: HEARTBEAT,
  SYS_STATUS, GPS_GLOBAL_ORIGIN and HOME_POSITION.

Geodetic positions. The local ENU frame is the flat-earth local tangent plane of
:mod:`cosim.flight.frames` (WGS-84 radii of curvature at the origin's latitude; the
conversion the JSBSim plant uses), about the scenario's origin ``[initial].origin_lat_deg``,
``origin_lon_deg``, ``origin_alt_m`` (height above the WGS-84 ellipsoid of the plane z = 0
of the aircraft plants' altitude; sent as MAVLink's "MSL" altitude, no geoid model):

.. math::

    \varphi = \varphi_0 + y / R_M, \qquad \lambda = \lambda_0 + x / (R_N \cos\varphi_0),
    \qquad h = h_0 + a

with ``a`` a UAV's altitude above the plane (the aircraft plants' ``alt_m``: the wire's z
in 2-D; ``[initial].altitude_m + z`` otherwise). Latitude and longitude go out as int32
degrees x 1e7 (rounded), heights as int32 mm. GPS_GLOBAL_ORIGIN is the origin; a UAV's
HOME_POSITION is where it was at the first sample. VFR_HUD: the plant's airspeed where it
reports one in process (``airspeed_mps``), else the ground speed (the wire carries none);
heading the course of the ground velocity; altitude and climb. SYS_STATUS: no sensors, no
battery (the fields' "unknown" values).

Pacing (``--telemetry-pace``): ``realtime`` sends sample ``t`` no earlier than ``t`` seconds
of wall time after the first (a run that is faster than real time waits; over UDP the
router waits, which a lock-stepped run does not notice but in its wall time); ``off``
sends as fast as the run goes.
"""
from __future__ import annotations

import math
import socket
import time

import numpy as np

from cosim.flight.frames import LocalTangentPlane
from cosim.net.options import PACE_NAMES
from cosim.transport.codec import Mavlink2Codec
from cosim.transport.messages import (
    COMPID_PLANT,
    encode_heartbeat,
    encode_viewer_messages,
    mavlink,
    sysid_for_uav,
)

__all__ = ["PACE_NAMES", "ViewerOut", "viewer_for_run"]

_UINT16_MAX = 0xFFFF


def _i32(x: float) -> int:
    return int(max(-2**31, min(2**31 - 1, round(x))))


def _i16(x: float) -> int:
    return int(max(-2**15, min(2**15 - 1, round(x))))


class ViewerOut:
    """The swarm as N MAVLink systems (the module docstring).

    ``addr``: (host, port); ``n``: the number of UAVs; ``uav_keys``: each UAV's signing key
    (None: unsigned); ``period_us``: the control period, us; ``every``: the control periods
    between two telemetry samples (:meth:`send` skips the others); ``origin``: (lat deg,
    lon deg, height m) of the local frame; ``alt_offset_m``: added to the wire's z to give
    the altitude above the origin; ``pace``: one of :data:`PACE_NAMES`.
    """

    def __init__(self, addr, n: int, uav_keys, period_us: int, every: int, *,
                 origin=(45.5, 0.0, 0.0), alt_offset_m: float = 0.0, pace: str = "realtime"):
        if pace not in PACE_NAMES:
            raise ValueError(f"pace must be one of {PACE_NAMES}, got {pace!r}")
        self.addr, self.n, self.period_us, self.every = addr, n, int(period_us), int(every)
        self.plane = LocalTangentPlane.at(float(origin[0]), float(origin[1]))
        self.origin = tuple(float(v) for v in origin)
        self.alt_offset_m = float(alt_offset_m)
        self.pace = pace
        self.codecs = [Mavlink2Codec(sysid_for_uav(i), COMPID_PLANT,
                                     None if uav_keys is None else uav_keys[i])
                       for i in range(n)]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.hb = encode_heartbeat("plant")
        self.home: dict[int, tuple] = {}
        self._next_hb_s = 0.0
        self._wall0 = None
        self.stats = {"datagrams": 0, "errors": 0}

    # --- the two transports' entry points ---------------------------------------------

    def send(self, s: int, states: dict, airspeed_mps=None) -> None:
        """Step ``s``'s states ({uav: AgentState}), if ``s`` is a telemetry step."""
        if s % self.every:
            return
        self._send(s * self.period_us * 1e-6, [states[j] for j in range(self.n)], airspeed_mps)

    def added(self, tel) -> None:
        """The telemetry's last sample (in process: a follower of
        :class:`cosim.output.telemetry.TelemetryBuffer`)."""
        from cosim.net.common import agent_state

        step = tel.steps[-1]
        pos, vel = tel.pos[-1], tel.vel[-1]
        extra = {k: v[-1] for k, v in tel.extra.items()}
        states = [agent_state(j, step, self.period_us, pos[j], vel[j],
                              {k: np.ravel(v)[j:j + 1] for k, v in extra.items()})
                  for j in range(self.n)]
        air = extra.get("airspeed_mps")
        self._send(step * self.period_us * 1e-6, states, None if air is None else np.ravel(air))

    # --- messages ---------------------------------------------------------------------

    def _pace(self, t_s: float) -> None:
        if self.pace != "realtime":
            return
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - t_s
        wait = self._wall0 + t_s - now
        if wait > 0:
            time.sleep(wait)

    def _send(self, t_s: float, states, airspeed_mps) -> None:
        self._pace(t_s)
        beat = t_s >= self._next_hb_s - 1e-9
        if beat:
            self._next_hb_s = math.floor(t_s + 1e-9) + 1.0
        for j, st in enumerate(states):
            msgs = self.global_messages(st, None if airspeed_mps is None else
                                        float(airspeed_mps[j]))
            msgs += encode_viewer_messages(st)
            if beat:
                msgs = [self.hb, self.sys_status(), *self.origin_messages(j, st), *msgs]
            try:
                self.sock.sendto(b"".join(self.codecs[j].pack(m) for m in msgs), self.addr)
                self.stats["datagrams"] += 1
            except OSError:
                self.stats["errors"] += 1

    def geodetic(self, st) -> tuple[float, float, float]:
        """(lat deg, lon deg, height m above the ellipsoid) of a wire state."""
        lat, lon = self.plane.geodetic_from_enu(float(st.pos_enu_m[0]), float(st.pos_enu_m[1]))
        h = self.origin[2] + self.alt_offset_m + float(st.pos_enu_m[2])
        return math.degrees(lat), math.degrees(lon), h

    def global_messages(self, st, airspeed_mps: float | None) -> list:
        """GLOBAL_POSITION_INT and VFR_HUD of one wire state."""
        t_ms = (int(st.time_usec) // 1000) & 0xFFFFFFFF
        lat, lon, h = self.geodetic(st)
        ve, vn, vu = (float(v) for v in st.vel_enu_mps)
        course = math.degrees(math.atan2(ve, vn)) % 360.0          # from north, clockwise
        home_h = self.home.get(st.uav_id, (lat, lon, h))[2]
        ground = math.hypot(ve, vn)
        return [
            mavlink.MAVLink_global_position_int_message(
                t_ms, _i32(lat * 1e7), _i32(lon * 1e7), _i32(h * 1000.0),
                _i32((h - home_h) * 1000.0), _i16(vn * 100.0), _i16(ve * 100.0),
                _i16(-vu * 100.0), int(round(course * 100.0)) % 36000),
            mavlink.MAVLink_vfr_hud_message(
                ground if airspeed_mps is None else airspeed_mps, ground,
                int(round(course)) % 360, 0, h, vu),
        ]

    def sys_status(self):
        """SYS_STATUS: no sensors reported, no battery."""
        return mavlink.MAVLink_sys_status_message(0, 0, 0, 0, _UINT16_MAX, -1, -1, 0, 0, 0, 0,
                                                  0, 0)

    def origin_messages(self, j: int, st) -> list:
        """GPS_GLOBAL_ORIGIN (the local frame's origin) and HOME_POSITION (UAV ``j`` at its
        first sample)."""
        if j not in self.home:
            self.home[j] = (*self.geodetic(st), st.pos_enu_m.copy())
        lat0, lon0, h0 = self.origin
        lat, lon, h, p = self.home[j]
        t_us = int(st.time_usec)
        return [
            mavlink.MAVLink_gps_global_origin_message(
                _i32(lat0 * 1e7), _i32(lon0 * 1e7), _i32(h0 * 1000.0), t_us),
            mavlink.MAVLink_home_position_message(
                _i32(lat * 1e7), _i32(lon * 1e7), _i32(h * 1000.0),
                float(p[1]), float(p[0]), float(-p[2]), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                t_us),
        ]

    def close(self) -> None:
        self.sock.close()


def viewer_for_run(sc, addr: str, period_us: int, every: int, uav_keys=None,
                   wire_extras=(), pace: str = "realtime") -> ViewerOut:
    """The run's viewer output: the scenario's origin, the altitude of its wire state
    (2-D aircraft plants put the altitude in z; otherwise z is above
    ``[initial].altitude_m``)."""
    from cosim.net.common import parse_addr
    from cosim.plants.flight import geodetic_origin

    aircraft_2d = sc.dim == 2 and "alt_m" in wire_extras
    return ViewerOut(parse_addr(addr), sc.n, uav_keys, period_us, every,
                     origin=geodetic_origin(sc),
                     alt_offset_m=0.0 if aircraft_2d else float(sc.initial.altitude_m),
                     pace=pace)

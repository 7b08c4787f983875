"""The router of a UDP run: gathers the plants' states, relays each step's batch to the
controllers, keeps the controllers' set-point copies for the telemetry, and clocks the
plants of lost controllers (see :mod:`cosim.net.orchestrator` for the protocol)."""
from __future__ import annotations

import secrets
import socket
from dataclasses import replace

import numpy as np

from cosim.transport import MavlinkUdpLink
from cosim.transport.codec import Mavlink2Codec, resign_frames, signing_time_now
from cosim.transport.messages import (
    COMPID_CONTROLLER,
    COMPID_PLANT,
    WireFormatError,
    decode_setpoint,
    decode_state,
    encode_end_of_run,
    encode_state,
    encode_timesync_request,
    sysid_for_uav,
    time_ms_to_step,
)
from cosim.transport.outbox import Outbox

from .common import ROUTER_COMPID, ROUTER_SYSID

__all__ = ["Router"]

#: The signing link id of the relayed frames (the router's own messages are on link 0).
RELAY_LINK_ID = 1


def _new_stats() -> dict:
    return {"states": 0, "duplicate_states": 0, "reforwards": 0, "ticks": 0,
            "setpoint_copies": 0, "bad_setpoints": 0, "states_filled": 0, "late_states": 0,
            "relay_skipped_steps": 0, "recorder_filled": 0, "relay_datagrams": 0,
            "relay_errors": 0, "batches": 0, "other_messages": 0}


class Router:
    """The router's link and tables.

    ``states[s][j]`` / ``raw[s][j]``: UAV j's state of step s (decoded / its plant's signed
    frame); ``batches[s][j]``: the datagrams relayed to controller j for step s (signed with
    UAV j's key); ``sp[s][j]``: controller j's
    set-point copy for step s; ``latest_sp[j]``: its newest (step, accel); ``last_state[j]``:
    UAV j's newest state. ``lost_ctrl``: the UAVs whose controller is lost (their plant gets
    a tick instead of a batch). ``clock``: the clock policy (:mod:`cosim.net.clock`).

    ``uav_keys``: UAV j's signing key for each j (None: signing off). The router checks
    what plant j and controller j send with key j (a frame whose sysid names UAV j but is
    signed with another key is ``bad_signature``), and signs what it sends to them with
    key j: ticks, the start epoch, the end of the run, and the relayed states.
    """

    def __init__(self, ports, n: int, dim: int, dt: float, uav_keys, clock, viewer=None,
                 impairment=None):
        self.ports, self.n, self.dim, self.dt = ports, n, dim, dt
        self.period_us = round(dt * 1e6)
        self.clock, self.viewer = clock, viewer
        self.lost_ctrl: dict[int, dict] = {}
        self.states: dict[int, dict[int, object]] = {}
        self.batches: dict[int, dict[int, list[bytes]]] = {}
        self.raw: dict[int, dict[int, bytes]] = {}
        self.sp: dict[int, dict[int, np.ndarray]] = {}
        self.latest_sp: dict[int, tuple[int, np.ndarray]] = {}
        self.last_state: dict[int, object] = {}
        self.seen: set[tuple[int, int]] = set()
        self.stats = _new_stats()
        self.t0 = None       # real time: the wall-clock epoch of step 0, s
        self.relayed = -1    # the newest step relayed
        self.recorder_k = 0  # the run loop's step (tables are kept from two steps before it)
        self._keys = None if uav_keys is None else list(uav_keys)
        # frames to an address that is no UAV's are signed with a key nobody else holds
        own = None if uav_keys is None else secrets.token_bytes(32)
        rx_keys = tx_keys = None
        if self._keys is not None:
            rx_keys = {sysid_for_uav(j): k for j, k in enumerate(self._keys)}
            tx_keys = {**{ports.plant(j): k for j, k in enumerate(self._keys)},
                       **{ports.controller(j): k for j, k in enumerate(self._keys)}}
        self.link = MavlinkUdpLink(ports.router, None, ROUTER_SYSID, ROUTER_COMPID, own,
                                   stamp_rules={}, rcvbuf_bytes=1 << 22,
                                   impairment=impairment, rx_keys=rx_keys, tx_keys=tx_keys,
                                   any_target=True)  # set-points to plant j, via plant j
        self._relay_codec = Mavlink2Codec(ROUTER_SYSID, ROUTER_COMPID, own,
                                          link_id=RELAY_LINK_ID)
        self._relay_ts = 0  # the newest signing timestamp of a relayed frame
        self.relay_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.relay_sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 22)
        self.relay = Outbox(self.relay_sock, impairment)  # the batches leave here
        self.link.add_outbox(self.relay)  # delayed batches go out while the router reads
        self.impairment = impairment
        loopback = all(ports.controller(i)[0].startswith("127.") for i in range(n))
        self._relay_max = 65000 if loopback else 1400

    # --- receiving ---------------------------------------------------------------
    def pump(self, timeout_s: float) -> None:
        """Handle what arrives within ``timeout_s`` (all that is queued once one has)."""
        rx = self.link.recv(timeout_s=timeout_s)
        if rx is None:
            return
        self._handle(rx)
        for rx in self.link.recv_all():
            self._handle(rx)
        self.clock.after_pump(self)

    def _handle(self, rx) -> None:
        typ = rx.msg.get_type()
        self.seen.add((rx.sysid, rx.compid))
        if typ == "COSIM_STATE" and rx.compid == COMPID_PLANT:
            self._on_state(rx)
        elif typ == "SET_POSITION_TARGET_LOCAL_NED" and rx.compid == COMPID_CONTROLLER:
            self._on_setpoint(rx)
        elif typ == "HEARTBEAT":
            if rx.compid == COMPID_PLANT and 0 <= rx.sysid - 1 < self.n:
                self.clock.on_plant_hello(self, rx.sysid - 1)
        else:
            self.stats["other_messages"] += 1

    def _on_state(self, rx) -> None:
        j, s = int(rx.msg.uav_id), int(rx.msg.step)
        if not 0 <= j < self.n or j != rx.sysid - 1:
            self.stats["other_messages"] += 1
            return
        if s in self.batches:
            if self.clock.drops_late_states:  # relayed without it (held): too late
                self.stats["late_states"] += 1
                self.note_last(j, s, rx.msg)
                return
            self.stats["duplicate_states"] += 1
            if s == max(self.batches):  # a plant waiting: its controller missed the batch
                self.send_batch_to(j, s)
                self.stats["reforwards"] += 1
            return
        d = self.states.setdefault(s, {})
        if j in d:
            self.stats["duplicate_states"] += 1
            self.raw.setdefault(s, {})[j] = rx.frame  # a re-send: relay the newest frame
            return
        d[j] = self.note_last(j, s, rx.msg)
        self.raw.setdefault(s, {})[j] = rx.frame  # relayed as it is (pack_batch)
        self.stats["states"] += 1

    def _on_setpoint(self, rx) -> None:
        j = rx.sysid - 1
        try:
            accel, t_ms = decode_setpoint(rx.msg)
            s = time_ms_to_step(t_ms, self.period_us)
        except WireFormatError:
            self.stats["bad_setpoints"] += 1
            return
        if not 0 <= j < self.n:
            return
        self.sp.setdefault(s, {})[j] = accel[:self.dim]
        self.stats["setpoint_copies"] += 1
        if j not in self.latest_sp or self.latest_sp[j][0] <= s:
            self.latest_sp[j] = (s, accel[:self.dim])

    def note_last(self, j: int, s: int, msg):
        st = decode_state(msg)
        if j not in self.last_state or self.last_state[j].step < s:
            self.last_state[j] = st
        return st

    def fill(self, k: int, d: dict, counter: str = "states_filled") -> dict:
        """Step ``k``'s states with each missing UAV's last state, held, stamped ``k``."""
        d = dict(d)
        for j in range(self.n):
            if j not in d:
                self.stats[counter] += 1
                last = self.last_state[j]
                d[j] = replace(last, step=k, time_usec=k * self.period_us)
        return d

    # --- relaying ------------------------------------------------------------------
    def pack_batch(self, s: int, states: dict, to=None) -> dict[int, list[bytes]]:
        """Step ``s``'s batch for each controller in ``to`` (default: all N): {j: datagrams}.

        Each state is its plant's frame as received (``raw``: header, payload and CRC
        unchanged, so every controller decodes the plant's bits); a state the router filled
        in (real time: a missing UAV's last state, re-stamped) is packed as the router. With
        signing, each frame is re-signed for controller j with UAV j's key
        (:func:`~cosim.transport.codec.resign_frames`: each frame's signed part built once,
        the same signing time for every controller) on signing link 1, a stream of its
        own, at signing time now (so a long start-up never makes a frame too old for a new
        stream); controller j holds key j only and accepts nothing else. On loopback a
        controller's batch is one datagram, else datagrams of at most 1400 bytes."""
        raw = self.raw.pop(s, {})
        frames = [raw[j] if j in raw else self._relay_codec.pack(encode_state(states[j]))
                  for j in range(self.n)]
        to = range(self.n) if to is None else to
        if self._keys is None:
            same = self._datagrams(frames)
            return {j: same for j in to}
        to = list(to)
        ts = self._relay_ts = max(self._relay_ts + 1, signing_time_now())
        self._relay_ts += len(frames) - 1
        signed = resign_frames(frames, [self._keys[j] for j in to], RELAY_LINK_ID, ts)
        return {j: self._datagrams(batch) for j, batch in zip(to, signed)}

    def _datagrams(self, frames: list[bytes]) -> list[bytes]:
        out, chunk, size = [], [], 0
        for frame in frames:
            if chunk and size + len(frame) > self._relay_max:
                out.append(b"".join(chunk))
                chunk, size = [], 0
            chunk.append(frame)
            size += len(frame)
        if chunk:
            out.append(b"".join(chunk))
        return out

    def send_batch_to(self, j: int, s: int) -> None:
        if j in self.lost_ctrl or j not in self.batches[s]:
            self.tick(j, s)
            return
        addr = self.ports.controller(j)
        for data in self.batches[s][j]:
            try:
                self.relay.send(data, addr)
                self.stats["relay_datagrams"] += 1
            except OSError:
                self.stats["relay_errors"] += 1

    def tick(self, j: int, s: int) -> None:
        """Plant j's "step now" for step s (its controller is lost)."""
        self.stats["ticks"] += 1
        self.link.send(encode_timesync_request(s * self.period_us * 1000), self.ports.plant(j))

    def forward(self, s: int, states: dict) -> None:
        """Relay step ``s``'s batch to every controller (and the viewer); prune old steps."""
        self.relayed = max(self.relayed, s)
        self.batches[s] = self.pack_batch(s, states,
                                          [j for j in range(self.n) if j not in self.lost_ctrl])
        self.stats["batches"] += 1
        if self.viewer is not None:
            self.viewer.send(s, states)
        for j in range(self.n):
            self.send_batch_to(j, s)
        for old in [x for x in self.batches if x < s - 2]:
            del self.batches[old]
        keep = min(s, self.recorder_k) - 2  # the recorder (run loop) may lag behind the relay
        for table in (self.states, self.sp, self.raw):
            for old in [x for x in table if x < keep]:
                del table[old]

    def send_end(self, addrs, repeat: int = 3) -> None:
        """The end of the run to each address (signed COMMAND_LONG; external processes
        obey it and exit), a few times: a datagram may be lost."""
        msg = encode_end_of_run()
        for _ in range(repeat):
            for addr in addrs:
                self.link.send(msg, addr)

    def close(self) -> None:
        self.link.close()
        self.relay.close()
        self.relay_sock.close()

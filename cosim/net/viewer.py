"""``--telemetry-out HOST:PORT``: the swarm as N MAVLink systems for third-party viewers."""
from __future__ import annotations

import socket

from cosim.transport.codec import Mavlink2Codec
from cosim.transport.messages import (
    COMPID_PLANT,
    encode_heartbeat,
    encode_viewer_messages,
    sysid_for_uav,
)

__all__ = ["ViewerOut"]


class ViewerOut:
    """The swarm as N MAVLink systems for third-party viewers (MAVProxy, QGroundControl,
    a plain ``mavutil`` connection): each UAV's HEARTBEAT (once per simulated second) and
    LOCAL_POSITION_NED + ATTITUDE (at the scenario's output rate), sent as system
    ``i + 1``, component 1, signed with UAV i's key (``uav_keys``, None: unsigned; a viewer
    without the keys can still read them), to one UDP address."""

    def __init__(self, addr, n: int, uav_keys, every: int, rate_hz: int):
        self.addr, self.every, self.rate = addr, every, rate_hz
        self.codecs = [Mavlink2Codec(sysid_for_uav(i), COMPID_PLANT,
                                     None if uav_keys is None else uav_keys[i])
                       for i in range(n)]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.hb = encode_heartbeat("plant")
        self.stats = {"datagrams": 0, "errors": 0}

    def send(self, s: int, states: dict) -> None:
        """Step ``s``'s states ({uav: AgentState}), if ``s`` is an output step."""
        if s % self.every:
            return
        for j, codec in enumerate(self.codecs):
            msgs = encode_viewer_messages(states[j])
            if s % self.rate == 0:
                msgs.insert(0, self.hb)
            try:
                self.sock.sendto(b"".join(codec.pack(m) for m in msgs), self.addr)
                self.stats["datagrams"] += 1
            except OSError:
                self.stats["errors"] += 1

    def close(self) -> None:
        self.sock.close()

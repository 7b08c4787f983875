"""The MAVLink 2 / UDP link layer between plant and controller processes.

Modules: ``link`` (:class:`MavlinkUdpLink`, the socket), ``codec`` (framing,
signing, per-drop counters), ``outbox`` (where datagrams leave a socket, through an
optional network impairment), ``messages`` (ENU <-> NED encode/decode of the
project's messages), ``stamps`` (stale/duplicate filter), ``keys`` (signing
keys), ``dialect`` (``cosim.xml`` and its generated pymavlink module).
"""
from cosim.transport.codec import LinkCounters, Mavlink2Codec
from cosim.transport.keys import load_signing_key
from cosim.transport.link import MavlinkUdpLink, Received
from cosim.transport.stamps import StampFilter, Verdict

__all__ = [
           "LinkCounters",
           "Mavlink2Codec",
           "MavlinkUdpLink",
           "Received",
           "StampFilter",
           "Verdict",
           "load_signing_key",
]

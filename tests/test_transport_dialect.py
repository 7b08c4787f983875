"""The committed dialect module against the installed pymavlink: the same wire format.

The runs import only the committed ``cosim/transport/dialect/cosim.py`` (self-contained:
it imports nothing of pymavlink), so the installed pymavlink (``>=2.4.40``, unpinned)
matters where others read or make our frames: a ground station or a board speaking its
common dialect (MAVProxy, ``mavutil``, tests/test_net_hil.py), and ``generate.py``'s
mavgen. What must hold with whatever version is installed:

* every common message both modules define has the same wire format (id, CRC extra,
  payload layout): the installed pymavlink decodes what the project packs and the
  project decodes what it packs, for each message the project uses;
* COSIM_STATE as the installed mavgen makes it from cosim.xml has the committed wire
  format, and frames pass between the two modules.

The committed text is reproduced exactly only with the pymavlink named in its header
(other versions may change the generated code, not the wire): skipped otherwise.
"""
from __future__ import annotations

import re
import types
from importlib import metadata

import numpy as np
import pytest

from cosim.transport.codec import Mavlink2Codec
from cosim.transport.dialect import cosim as mavlink
from cosim.transport.dialect import generate
from cosim.transport.messages import (
    COMPID_CONTROLLER,
    COMPID_PLANT,
    AgentState,
    encode_end_of_run,
    encode_heartbeat,
    encode_setpoint,
    encode_state,
    encode_timesync_request,
    encode_viewer_messages,
)

COSIM_STATE_ID = 61500
#: the messages the project sends or reads (cosim/transport/messages.py)
USED = ("HEARTBEAT", "SET_POSITION_TARGET_LOCAL_NED", "TIMESYNC", "COMMAND_LONG",
        "LOCAL_POSITION_NED", "ATTITUDE", "COSIM_STATE")


def _wire(cls) -> tuple:
    """What decides a message's bytes on the wire and their check."""
    return (cls.id, cls.msgname, cls.crc_extra, cls.unpacker.format,
            tuple(cls.ordered_fieldnames), tuple(cls.array_lengths))


def _used_messages() -> list:
    state = AgentState(3, 7, 140000, np.array([1.5, -2.25, 100.0]), np.array([30.0, 1.0, -0.5]),
                       np.array([0.1, -0.05, 1.2]))
    return [encode_heartbeat("plant"), encode_setpoint(np.array([1.0, -2.0, 0.5]), 140, 4),
            encode_timesync_request(123456789), encode_end_of_run(), encode_state(state),
            *encode_viewer_messages(state)]


def _fields(msg) -> dict:
    return {k: getattr(msg, k) for k in msg.get_fieldnames()}


def _parse(module, frame: bytes):
    (msg,) = module.MAVLink(None).parse_buffer(frame)
    return msg


@pytest.fixture(scope="module")
def installed_common():
    from pymavlink.dialects.v20 import common

    return common


@pytest.fixture(scope="module")
def regenerated():
    """cosim.xml through the installed mavgen (generate.py), imported as a module."""
    mod = types.ModuleType("cosim_regenerated")
    exec(compile(generate.generate_text(), "cosim_regenerated.py", "exec"), mod.__dict__)
    return mod


def test_cosim_state_is_float64_and_fits_a_frame():
    cls = mavlink.MAVLink_cosim_state_message
    assert cls.id == COSIM_STATE_ID == mavlink.MAVLINK_MSG_ID_COSIM_STATE
    types_ = dict(zip(cls.fieldnames, cls.fieldtypes))
    assert types_["step"] == types_["time_usec"] == "uint64_t" and types_["uav_id"] == "uint8_t"
    doubles = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
    assert all(types_[f] == "double" for f in doubles)
    assert cls.unpacker.size == 89  # + 10 header + 2 CRC + 13 signature = 114 bytes on the wire
    assert mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED == 84  # common.xml is included


def test_common_messages_have_the_installed_pymavlinks_wire_format(installed_common):
    ours, theirs = mavlink.mavlink_map, installed_common.mavlink_map
    shared = set(ours) & set(theirs)
    assert {cls.msgname for cls in ours.values()} >= set(USED)
    assert {ours[i].msgname for i in shared} >= set(USED) - {"COSIM_STATE"}
    differ = sorted(ours[i].msgname for i in shared if _wire(ours[i]) != _wire(theirs[i]))
    assert differ == [], f"the wire format of {differ} differs from pymavlink " \
        f"{metadata.version('pymavlink')}'s common.xml: regenerate the dialect"
    # a message the installed common.xml has that ours lacks is only counted unknown_msg
    assert set(ours) - shared == {COSIM_STATE_ID}


def test_the_installed_pymavlink_reads_the_projects_frames(installed_common):
    """The project's own packing (its fast path, unsigned) parsed by the installed
    pymavlink's common dialect, field for field, and its frames packed by pymavlink
    decoded by the project's codec."""
    codec = Mavlink2Codec(4, COMPID_PLANT, None)
    rx = Mavlink2Codec(4, COMPID_PLANT, None)   # the set-point's target
    for msg in _used_messages():
        if msg.id == COSIM_STATE_ID:
            continue
        frame = codec.pack(msg)
        (ours,) = rx.decode_datagram(frame)        # the values on the wire (float32 fields)
        want = _fields(ours.msg)
        got = _parse(installed_common, frame)
        assert got.get_type() == msg.get_type() and _fields(got) == want
        back = getattr(installed_common, type(msg).__name__)(*want.values())
        out = rx.decode_datagram(back.pack(installed_common.MAVLink(None, 5, 191)))
        assert [(d.sysid, d.msg.get_type(), _fields(d.msg)) for d in out] == \
            [(5, msg.get_type(), want)]


def test_cosim_state_is_what_the_installed_mavgen_makes(regenerated):
    assert _wire(regenerated.mavlink_map[COSIM_STATE_ID]) == \
        _wire(mavlink.MAVLink_cosim_state_message)
    assert regenerated.WIRE_PROTOCOL_VERSION == mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    # every message both define, CRC extra and layout alike
    shared = set(regenerated.mavlink_map) & set(mavlink.mavlink_map)
    assert COSIM_STATE_ID in shared
    assert [i for i in shared
            if _wire(regenerated.mavlink_map[i]) != _wire(mavlink.mavlink_map[i])] == []
    # a signed state as a plant packs it (114 bytes) parsed by the regenerated module, and
    # its own packing decoded by the project's codec
    (state,) = [m for m in _used_messages() if m.id == COSIM_STATE_ID]
    frame = Mavlink2Codec(4, COMPID_PLANT, bytes(range(32))).pack(state)
    got = _parse(regenerated, frame)
    assert len(frame) == 114 and got.get_type() == "COSIM_STATE"
    assert _fields(got) == _fields(state)
    back = regenerated.MAVLink_cosim_state_message(*_fields(state).values())
    (d,) = Mavlink2Codec(200, COMPID_CONTROLLER, None).decode_datagram(
        back.pack(regenerated.MAVLink(None, 4, 1)))
    assert (d.sysid, _fields(d.msg)) == (4, _fields(state))


def test_committed_module_is_reproducible():
    header = generate.MODULE_PATH.read_text(encoding="utf-8").splitlines()[1]
    made_with = re.search(r"pymavlink (\S+) mavgen", header).group(1)
    if made_with != metadata.version("pymavlink"):
        pytest.skip(f"cosim.py was generated with pymavlink {made_with}; "
                    f"{metadata.version('pymavlink')} is installed (the wire format is "
                    f"checked above; regenerate to update the text)")
    assert generate.generate_text() == generate.MODULE_PATH.read_text(encoding="utf-8"), (
        "cosim.py differs from cosim.xml: run python -m cosim.transport.dialect.generate")

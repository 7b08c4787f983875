"""The committed dialect module is what generate.py makes from cosim.xml."""
from __future__ import annotations

import re
from importlib import metadata

import pytest

from cosim.transport.dialect import cosim as mavlink
from cosim.transport.dialect import generate


def test_cosim_state_is_float64_and_fits_a_frame():
    cls = mavlink.MAVLink_cosim_state_message
    assert cls.id == 61500 == mavlink.MAVLINK_MSG_ID_COSIM_STATE
    types = dict(zip(cls.fieldnames, cls.fieldtypes))
    assert types["step"] == types["time_usec"] == "uint64_t" and types["uav_id"] == "uint8_t"
    doubles = ("x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw")
    assert all(types[f] == "double" for f in doubles)
    assert cls.unpacker.size == 89  # + 10 header + 2 CRC + 13 signature = 114 bytes on the wire
    assert mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED == 84  # common.xml is included


def test_committed_module_is_reproducible():
    header = generate.MODULE_PATH.read_text(encoding="utf-8").splitlines()[1]
    made_with = re.search(r"pymavlink (\S+) mavgen", header).group(1)
    if made_with != metadata.version("pymavlink"):
        pytest.skip(f"cosim.py was generated with pymavlink {made_with}; "
                    f"{metadata.version('pymavlink')} is installed (regenerate to update)")
    assert generate.generate_text() == generate.MODULE_PATH.read_text(encoding="utf-8"), (
        "cosim.py differs from cosim.xml: run python -m cosim.transport.dialect.generate")

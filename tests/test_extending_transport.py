"""Extending: a new transport is one registry entry (cosim.run.transports).

README's worked example, executed from README.md itself: a toy transport, ``tap``: the
in-process plant behind a wire that counts every command and state crossing it (what a
transport's counters would report), registered in a few lines. The run loop does not
know it is there: the run equals the in-process one bit for bit, and the tap saw one
command per control period.
"""
from __future__ import annotations

import pytest

from cosim.config.scenario import load_scenario
from cosim.run.transports import start_transport, unregister_transport

from .conftest import SCENARIOS, run_scenario
from .readme import run_block


@pytest.fixture
def tap():
    """README's block as it stands: it defines TapPlant and registers "tap"."""
    run_block('register_transport("tap"')
    yield
    unregister_transport("tap")


def test_a_registered_transport_carries_a_run_unchanged(tap, tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    kw = {"duration_s": 0.5, "record": False}
    ref = run_scenario(sc, tmp_path / "inproc", **kw)
    got = run_scenario(sc, tmp_path / "tap", transport="tap", **kw)
    assert got["transport"] == "tap" and got["exit_code"] == 0
    assert got["final"]["positions_m"] == ref["final"]["positions_m"]
    n_steps = round(0.5 * sc["sim"]["control_rate_hz"])
    assert got["counters"]["tap"] == {"commands": n_steps, "states": n_steps + 1}


def test_an_unknown_transport_names_the_registered_ones(tmp_path):
    from cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match="unknown transport 'carrier-pigeon'; choose one "
                                            "of inproc, udp"):
        start_transport("carrier-pigeon", None, None, None, None, "ideal", "paper", 0, 0.01,
                        tmp_path)

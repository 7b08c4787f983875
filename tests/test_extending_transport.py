"""Extending: a new transport is one registry entry (cosim.run.transports).

A toy transport, ``tap``: the in-process plant behind a wire that counts every command
and state crossing it (what a transport's counters would report), registered in a few
lines. The run loop does not know it is there: the run equals the in-process one bit
for bit, and the tap saw one command per control period.
"""
from __future__ import annotations

import pytest

from cosim.plants.registry import get_plant
from cosim.config.scenario import load_scenario
from cosim.run.transports import register_transport, start_transport, unregister_transport

from .conftest import SCENARIOS, run_scenario


class TapPlant:
    """Any plant, with the crossings counted (``counters()['tap']``)."""

    def __init__(self, plant):
        self.plant, self.n_agents, self.dim = plant, plant.n_agents, plant.dim
        self.tap = {"commands": 0, "states": 0}

    def state(self, extra: bool = True):
        self.tap["states"] += 1
        return self.plant.state(extra)

    def step(self, accel_cmd_mps2) -> None:
        self.tap["commands"] += 1
        self.plant.step(accel_cmd_mps2)

    def counters(self) -> dict:
        return {**self.plant.counters(), "tap": dict(self.tap)}

    def close(self) -> None:
        self.plant.close()


def start_tap(s):  # a cosim.run.transports.TransportSetup
    plant = get_plant(s.plant_kind).make(s.sc, s.init, s.dt_s, s.seed, None)
    return TapPlant(plant), s.controller


@pytest.fixture
def tap():
    register_transport("tap", start_tap)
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

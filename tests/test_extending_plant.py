"""Extending: a new plant is one registry entry (cosim.plants.registry).

A toy plant, a double integrator whose acceleration follows the command through a
first-order lag of time constant ``tau_s`` (an actuator), registered in a few lines
and flown through ``cosim.run.execute`` on paper_13uav for 2 s in process:

* ``tau_s = 0`` is the ideal plant (the same semi-implicit Euler): the same run, bit
  for bit;
* ``tau_s = 5 ms`` flies another run, and the plant's own counter reaches summary.json.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.plants.base import PlantState
from cosim.plants.registry import PlantSpec, get_plant, register_plant, unregister_plant
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario


class LagPlant:
    """N double integrators; acceleration a follows the command u: da/dt = (u - a) / tau.

    pos, vel: (N, m) ENU, m and m/s; exact zero-order-hold update of a over one period,
    then the ideal plant's semi-implicit Euler with a.
    """

    def __init__(self, pos_m, vel_mps, dt_s: float, tau_s: float):
        self.pos, self.vel = np.array(pos_m, dtype=float), np.array(vel_mps, dtype=float)
        self.acc = np.zeros_like(self.pos)
        self.n_agents, self.dim = self.pos.shape
        self.dt_s = dt_s
        self.gain = 1.0 if tau_s == 0 else -math.expm1(-dt_s / tau_s)
        self.lagging = [0] * self.n_agents

    def state(self, extra: bool = True) -> PlantState:  # noqa: ARG002
        return PlantState(self.pos.copy(), self.vel.copy())

    def step(self, accel_cmd_mps2) -> None:
        self.acc = accel_cmd_mps2 if self.gain == 1.0 else \
            self.acc + self.gain * (accel_cmd_mps2 - self.acc)
        for i in np.flatnonzero(np.any(self.acc != accel_cmd_mps2, axis=1)):
            self.lagging[i] += 1
        self.vel += self.dt_s * self.acc
        self.pos += self.dt_s * self.vel

    def counters(self) -> dict:
        return {"lagging_steps": list(self.lagging)}

    def close(self) -> None:
        pass


@pytest.fixture
def lag_plants():
    for name, tau in (("lag0", 0.0), ("lag5ms", 0.005)):
        register_plant(PlantSpec(
            name, f"double integrator behind a {tau * 1e3:g} ms lag",
            lambda sc, init, dt_s, seed, uav_ids, tau=tau:
                LagPlant(init.pos_m, init.vel_mps, dt_s, tau)))
    yield
    unregister_plant("lag0")
    unregister_plant("lag5ms")


def test_a_registered_plant_flies_a_run(lag_plants, tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    kw = {"duration_s": 2.0, "record": False}
    ideal = run_scenario(sc, tmp_path / "ideal", **kw)
    lag0 = run_scenario(sc, tmp_path / "lag0", plant="lag0", **kw)
    lag = run_scenario(sc, tmp_path / "lag5ms", plant="lag5ms", **kw)
    assert lag0["plant"] == "lag0" and lag0["exit_code"] == 0
    assert lag0["final"]["positions_m"] == ideal["final"]["positions_m"]
    assert lag0["counters"]["lagging_steps"] == [0] * sc.n
    assert lag["final"]["positions_m"] != ideal["final"]["positions_m"]
    assert min(lag["counters"]["lagging_steps"]) > 0


def test_an_unknown_plant_names_the_registered_ones():
    from cosim.errors import ScenarioError

    with pytest.raises(ScenarioError, match="unknown plant 'nope'; choose one of ideal, "
                                            "pointmass, jsbsim"):
        get_plant("nope")

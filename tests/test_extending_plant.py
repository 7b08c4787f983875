"""Extending: a new plant is one registry entry (cosim.plants.registry).

README's worked example, executed from README.md itself: a toy plant, a double
integrator whose acceleration follows the command through a first-order lag of time
constant ``tau_s`` (an actuator), registered in a few lines and flown through
``cosim.run.execute`` on paper_13uav for 2 s in process:

* ``tau_s = 0`` is the ideal plant (the same semi-implicit Euler): the same run, bit
  for bit;
* ``tau_s = 5 ms`` flies another run, and the plant's own counter reaches summary.json.
"""
from __future__ import annotations

import pytest

from cosim.plants.registry import PlantSpec, get_plant, register_plant, unregister_plant
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario
from .readme import run_block


@pytest.fixture
def lag_plants():
    """README's block as it stands (it defines LagPlant and registers "lag", 5 ms), and
    README's LagPlant with no lag as "lag0"."""
    ns = run_block('register_plant(PlantSpec("lag"')
    lag_plant = ns["LagPlant"]
    register_plant(PlantSpec("lag0", "double integrator behind no lag",
                             lambda sc, init, dt_s, seed, uav_ids:
                                 lag_plant(init.pos_m, init.vel_mps, dt_s, tau_s=0.0)))
    yield
    unregister_plant("lag0")
    unregister_plant("lag")


def test_a_registered_plant_flies_a_run(lag_plants, tmp_path):
    sc = load_scenario(SCENARIOS / "paper_13uav.toml")
    kw = {"duration_s": 2.0, "record": False}
    ideal = run_scenario(sc, tmp_path / "ideal", **kw)
    lag0 = run_scenario(sc, tmp_path / "lag0", plant="lag0", **kw)
    lag = run_scenario(sc, tmp_path / "lag", plant="lag", **kw)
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

"""The table of plants by name: what ``[sim].plant`` / ``--plant`` may name.

Each entry says how to build the plant for a scenario and what it puts on the
wire of a UDP run (:mod:`cosim.net`), so that neither the run nor the
transports test plant names. The table is a :class:`controllers.table.Registry`
(:data:`PLANTS`); a new plant is one :func:`register_plant` (``PLANTS.register``) call::

    from cosim.plants.registry import PlantSpec, register_plant

    register_plant(PlantSpec(
        name="lag", summary="double integrator behind a first-order lag",
        make=lambda sc, init, dt_s, seed, uav_ids: LagPlant(init.pos_m, init.vel_mps, dt_s)))

``make(sc, init, dt_s, seed, uav_ids)`` returns a :class:`cosim.plants.base.Plant`
of the agents in ``init`` (:class:`cosim.config.initial.InitialState`); ``seed`` is the
run's seed (None: the scenario's), ``uav_ids`` the swarm indices of those agents
(None: 0..N-1; a UDP plant process builds one UAV and passes its id).

``wire_extras``: the per-UAV extras the wire's state (COSIM_STATE) carries back to
the recorder of a UDP run, by name, from :data:`WIRE_EXTRAS` (``alt_m``: the
state's z in a planar scenario; ``roll_rad``/``pitch_rad``/``yaw_rad``: its
attitude). ``aircraft``: the plant uses the aircraft kernels (FBL, point-mass
state), loaded before the clock starts (:mod:`cosim.loop.compiled`).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controllers.table import Registry, ScenarioError

__all__ = [
    "WIRE_EXTRAS",
    "PLANTS",
    "PlantSpec",
    "get_plant",
    "make_plant",
    "plant_names",
    "register_plant",
    "unregister_plant",
]

#: The extras a plant may declare in ``wire_extras``: name -> where the wire state
#: (:class:`cosim.transport.messages.AgentState`) carries it.
WIRE_EXTRAS: dict[str, Callable] = {
    "alt_m": lambda s: s.pos_enu_m[2],
    "roll_rad": lambda s: s.rpy_enu_rad[0],
    "pitch_rad": lambda s: -s.rpy_enu_rad[1],  # aviation pitch (nose up) from FLU
    "yaw_rad": lambda s: s.rpy_enu_rad[2],
}


@dataclass(frozen=True)
class PlantSpec:
    """One plant of the table (see the module docstring)."""

    name: str
    summary: str
    make: Callable
    wire_extras: tuple[str, ...] = ()
    aircraft: bool = False
    #: the scenario dimensions ([scenario].dim) it flies; cosim.run refuses the others
    dims: tuple[int, ...] = (2, 3)

    def __post_init__(self):
        bad = [x for x in self.wire_extras if x not in WIRE_EXTRAS]
        if bad:
            raise ScenarioError(f"plant {self.name!r}: wire_extras {bad} not among "
                             f"{sorted(WIRE_EXTRAS)}")


#: every plant by name, in the order they were registered
PLANTS: Registry[PlantSpec] = Registry("plant")
register_plant = PLANTS.register
unregister_plant = PLANTS.unregister
plant_names = PLANTS.names
get_plant = PLANTS.get


def make_plant(name: str, sc, init, dt_s: float, seed: int | None = None, uav_ids=None):
    """Build plant ``name`` for scenario ``sc`` (see the module docstring)."""
    return get_plant(name).make(sc, init, dt_s, seed, uav_ids)


def _make_ideal(sc, init, dt_s, seed, uav_ids):
    from .ideal import IdealPlant

    return IdealPlant(init.pos_m, init.vel_mps, dt_s)


def _flight_maker(kind: str) -> Callable:
    def make(sc, init, dt_s, seed, uav_ids):
        from . import flight

        return flight.make_plant(kind, sc, init, dt_s, seed=seed, uav_ids=uav_ids)

    return make


register_plant(PlantSpec("ideal", "double integrator, the paper's theory", _make_ideal))
register_plant(PlantSpec("pointmass", "point-mass aircraft behind the flight computer (FBL)",
                         _flight_maker("pointmass"), ("alt_m",), aircraft=True))
register_plant(PlantSpec("jsbsim", "JSBSim 6-DOF aircraft behind the flight computer",
                         _flight_maker("jsbsim"), ("alt_m", "roll_rad", "pitch_rad", "yaw_rad"),
                         aircraft=True))

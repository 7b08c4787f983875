"""The plant interface shared by every fidelity and transport.

Frame: a local Cartesian frame, ``x`` east, ``y`` north, ``z`` up (ENU), in
metres, origin at the scenario's reference point. Planar scenarios (m = 2) use
``(x, y)`` only; the aircraft plants hold altitude there. Heading ``chi`` is
measured from +x towards +y (counter-clockwise), so a ground velocity is
``V cos(gamma) (cos chi, sin chi)``.

A plant advances all N agents of the swarm by one control period under a
zero-order hold of the commanded acceleration. The run loop only ever sees
this interface; it does not know whether the plant lives in-process or behind
a socket.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Plant", "PlantState"]


@dataclass
class PlantState:
    """What the controllers may measure of the swarm.

    Attributes
    ----------
    pos_m : (N, m) float array, local ENU position, m.
    vel_mps : (N, m) float array, ENU ground velocity, m/s.
    extra : per-agent arrays of shape (N,) or (N, k) that a fidelity adds
        (``airspeed_mps``, ``bank_rad``, ``roll_rad``/``pitch_rad``/``yaw_rad``,
        ``alt_m``...). Telemetry records them; controllers ignore them.
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)


@runtime_checkable
class Plant(Protocol):
    """N agents' dynamics, stepped under a zero-order-hold acceleration command."""

    n_agents: int
    dim: int

    def state(self, extra: bool = True) -> PlantState:
        """The current measured state (copies; the caller may keep them).

        ``extra=False``: positions and velocities only, ``extra`` empty (the run
        loop asks for the extras only at the telemetry rate; a plant may skip
        the work of measuring them).
        """

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        """Advance by one control period holding ``accel_cmd_mps2`` ((N, m), m/s^2, ENU)."""

    def counters(self) -> dict[str, list[int]]:
        """Per-agent event counts (saturations, fallbacks...), each a list of N ints."""

    def close(self) -> None:
        """Release resources (processes, sockets, JSBSim instances)."""


class PlantWrapper:
    """A plant in front of another (a control delay, a lossy set-point link): ``state``,
    ``counters``, ``close`` and every other attribute (e.g. an aircraft plant's extras)
    are those of the wrapped plant ``self._plant``; a subclass sets ``_plant``,
    ``n_agents`` and ``dim`` and defines ``step`` (and may add to ``counters``)."""

    _plant: Plant

    @property
    def wrapped(self) -> Plant:
        """The plant behind this one."""
        return self._plant

    def state(self, extra: bool = True) -> PlantState:
        return self._plant.state(extra)

    def counters(self) -> dict[str, list[int]]:
        return self._plant.counters()

    def close(self) -> None:
        self._plant.close()

    def __getattr__(self, name: str):
        if name == "_plant":   # not set yet (or being unpickled): no recursion
            raise AttributeError(name)
        return getattr(self._plant, name)

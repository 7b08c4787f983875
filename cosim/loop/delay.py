"""A control delay: the plant applies each set-point D control periods after it was computed.

``[sim].delay_steps`` = D (``cosim run --delay-steps D``) puts a first-in first-out line
of D set-points between the controller and the plant::

    controller.step(state_n) -> u_n          # computed from the state sampled at step n
    plant.step(u_n)                          # DelayedPlant: u_n enters the line,
                                             # u_(n-D) leaves it and is held over [n, n+1)

so the set-point computed at step n is applied over the period from step n + D to
n + D + 1. Over the first D periods (n < D) no set-point has come out of the line yet:
the plant is given **zero acceleration** (u = 0 for every agent: the ideal plant keeps
its velocity, the aircraft plants' flight computers hold the current velocity vector,
i.e. straight and level at the current airspeed). D = 0 is no wrapper at all (the run
is the undelayed one to the bit).

The line holds the set-points exactly as the run loop hands them over (already rounded
to float32, :func:`cosim.loop.runloop.setpoint_precision`). The telemetry's ``ux_mps2``,
``uy_mps2`` are the computed set-points u_n (the applied one at step n is the row of
step n - D); :attr:`DelayedPlant.applied_mps2` is the one applied last. In process
only: the UDP transport refuses D > 0 (:func:`cosim.run.execute`).
"""
from __future__ import annotations

from collections import deque

import numpy as np

from cosim.plants.base import PlantWrapper

__all__ = ["DelayedPlant"]


class DelayedPlant(PlantWrapper):
    """``plant`` behind a line of ``delay_steps`` set-points (see the module docstring).

    Parameters
    ----------
    plant : any :class:`cosim.plants.base.Plant` (local ENU, (N, m) arrays).
    delay_steps : D >= 1, control periods between computing a set-point and applying it.

    Attributes
    ----------
    applied_mps2 : (N, m) the set-point the plant got at its last step, m/s^2, ENU
        (None before the first step).
    """

    def __init__(self, plant, delay_steps: int):
        if int(delay_steps) < 1:
            raise ValueError(f"delay_steps must be >= 1 for a DelayedPlant, got {delay_steps!r}")
        self._plant = plant
        self.delay_steps = int(delay_steps)
        self.n_agents, self.dim = plant.n_agents, plant.dim
        zero = np.zeros((plant.n_agents, plant.dim))
        self._line: deque[np.ndarray] = deque(zero.copy() for _ in range(self.delay_steps))
        self.applied_mps2: np.ndarray | None = None

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        """Queue ``accel_cmd_mps2`` (N, m) and step the plant with the one queued D steps ago."""
        self._line.append(np.array(accel_cmd_mps2, dtype=float, copy=True))
        self.applied_mps2 = self._line.popleft()
        self._plant.step(self.applied_mps2)

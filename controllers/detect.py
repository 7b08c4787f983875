"""The residual detector: flags an agent whose measured acceleration departs from what the
normal agents' law predicts for it.

What it uses, and whose: at every control sample n each agent j's velocity
:math:`v_j(n)` as its neighbours sense it (the state the swarm already exchanges: the
same measured positions and velocities every law is evaluated on), and the command
:math:`\\hat u_j(n-1)` that the law in force for j's role would give j at the previous
sample, computed from the previous sample's measured states of j and its neighbours
(before any detection the conventional law (a2) for every agent; after one, (b3) for a
Layer-2 agent and (u3) for a Layer-3 agent). The residual is

.. math::
    r_j(n) = \\Big| \\frac{v_j(n) - v_j(n-1)}{\\Delta t} - \\hat u_j(n-1) \\Big|,
    \\quad \\text{m/s}^2,

the finite difference of j's sensed velocity over one control period against the
prediction. An agent is flagged when :math:`r_j` is above ``threshold_mps2`` at every one
of ``hold_steps`` consecutive samples (the hold time ``hold_s`` in samples, at least 1).
A flagged agent is no longer monitored. The detector keeps, for each agent, the largest
value over the run of the smallest residual in a hold window (``peak_held_mps2``: what the
threshold is compared with), so a run measures its own margin.

On the ideal plant (a zero-order hold of the float32 set-point, symplectic Euler) a normal
agent's residual is the set-point's rounding only. On an aircraft the flight computer clips
each command to a norm (``command_limit_mps2``, which the prediction applies too) and the
flight-control layer's other limits and lags remain in the residual, which the threshold
and hold time must cover (docs/results.md, "Detection and re-layering"). No I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DetectConfig", "Detection", "ResidualDetector", "acceleration_residual", "limited"]


@dataclass(frozen=True)
class DetectConfig:
    """``[detect]``: the residual threshold (m/s^2) and the hold time (s).

    The defaults are measured (``python bench/detect_threshold.py --plants ideal``, README
    "Detection and re-layering"): on the ideal plant a normal agent's held residual stays
    below 2e-6 m/s^2 and UAV 6's (flight_13uav, both attack types) is above 0.6 m/s^2 over
    its first 0.1 s.
    """

    threshold_mps2: float = 0.1
    hold_s: float = 0.1
    #: the norm the agents' flight computers clip a command to, m/s^2 (the prediction is
    #: clipped the same way, :func:`limited`); None: commands are applied as computed
    command_limit_mps2: float | None = None

    def hold_steps(self, dt_s: float) -> int:
        """The hold time in control samples (at least one)."""
        return max(1, int(math.ceil(self.hold_s / dt_s - 1e-9)))


@dataclass(frozen=True)
class Detection:
    """One flag: ``agent`` flagged at ``t_s`` (s) with residual ``residual_mps2`` (m/s^2),
    the smallest over its hold window."""

    agent: int
    t_s: float
    residual_mps2: float


def acceleration_residual(vel_prev_mps: np.ndarray, vel_mps: np.ndarray,
                          u_pred_prev_mps2: np.ndarray, dt_s: float) -> np.ndarray:
    """(N,) :math:`|(v(n) - v(n-1))/\\Delta t - \\hat u(n-1)|`, m/s^2.

    ``vel_prev_mps``, ``vel_mps``: (N, m) sensed velocities at samples n-1 and n, m/s;
    ``u_pred_prev_mps2``: (N, m) the law's prediction at sample n-1, m/s^2.
    """
    a = (vel_mps - vel_prev_mps) / dt_s
    return np.sqrt(np.sum((a - u_pred_prev_mps2) ** 2, axis=1))


def limited(u_mps2: np.ndarray, limit_mps2: float | None) -> np.ndarray:
    """(N, m) each row clipped to the norm ``limit_mps2``, its direction kept
    (:math:`u \\min(1, a_{lim}/|u|)`, as the flight computer's limiter,
    :class:`cosim.plants.flight.CommandLimiter`); ``u_mps2`` itself when None."""
    if limit_mps2 is None:
        return u_mps2
    norm = np.sqrt(np.sum(u_mps2 * u_mps2, axis=1))
    scale = np.minimum(1.0, limit_mps2 / np.maximum(norm, 1e-300))
    return u_mps2 * scale[:, None]


class ResidualDetector:
    """The detector's state over a run (module docstring).

    Parameters
    ----------
    config : DetectConfig.
    n : number of agents.
    dt_s : the control period, s.
    """

    def __init__(self, config: DetectConfig, n: int, dt_s: float):
        self.config = config
        self.dt_s = float(dt_s)
        self.hold = config.hold_steps(dt_s)
        self.monitored = np.ones(n, dtype=bool)
        self.detections: list[Detection] = []
        self.peak_held_mps2 = np.zeros(n)
        self._window = np.full((self.hold, n), np.inf)   # the last `hold` residuals
        self._filled = 0
        self._prev = None            # (vel (N, m), u_pred (N, m)) of the previous sample
        self._steps = 0
        #: every sample's residuals (N,), m/s^2, when set to a list (for measurements)
        self.history: list | None = None

    def update(self, vel_mps: np.ndarray) -> list[Detection]:
        """Take sample n's sensed velocities (N, m), m/s: the residual against the prediction
        given at sample n-1 (:meth:`expect`; none at the first sample). Returns the agents
        flagged at this sample, in id order."""
        t_s = self._steps * self.dt_s
        self._steps += 1
        new: list[Detection] = []
        if self._prev is None:
            return new
        r = acceleration_residual(self._prev[0], vel_mps, self._prev[1], self.dt_s)
        self._prev = None
        if self.history is not None:
            self.history.append(r)
        self._window[self._filled % self.hold] = r
        self._filled += 1
        if self._filled < self.hold:
            return new
        held = self._window.min(axis=0)
        live = self.monitored & np.isfinite(held)
        self.peak_held_mps2[live] = np.maximum(self.peak_held_mps2[live], held[live])
        for j in np.flatnonzero(live & (held > self.config.threshold_mps2)):
            new.append(Detection(int(j), t_s, float(held[j])))
            self.monitored[j] = False
        self.detections += new
        return new

    def expect(self, vel_mps: np.ndarray, u_pred_mps2: np.ndarray) -> None:
        """Sample n's velocities (N, m), m/s, and the law's prediction (N, m), m/s^2, of
        every agent's command at this sample (clipped to ``command_limit_mps2`` here), for
        the residual at sample n+1."""
        u = limited(np.asarray(u_pred_mps2, dtype=float), self.config.command_limit_mps2)
        self._prev = (np.array(vel_mps, dtype=float), np.array(u, dtype=float))

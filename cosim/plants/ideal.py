"""The ideal double integrator (a1), the paper's theory.

Integration: semi-implicit (symplectic) Euler with the command held over the
step,

.. math:: v_{n+1} = v_n + \\Delta t\\, u_n, \\qquad x_{n+1} = x_n + \\Delta t\\, v_{n+1}.

Why: with k_r = 450000 the malicious agent sits in a stiff, lightly damped
well (about 475 rad/s between its neighbours). Explicit Euler and the exact
zero-order hold both amplify such an oscillation by a factor of about
1 + (omega dt)^2/4 per step; symplectic Euler keeps it bounded for
omega dt < 2 at one evaluation per step, and it keeps the estimator's
filter identity (filter3) exact in discrete time. The step is chosen by the
halving test (tests/test_paper_13uav.py, fixture paper_runs): halving it changes the final
containment error and velocity spread by less than 1e-3.
"""
from __future__ import annotations

import numpy as np

from .base import PlantState

__all__ = ["IdealPlant"]


class IdealPlant:
    """N double integrators in m dimensions.

    Parameters
    ----------
    pos0_m, vel0_mps : (N, m) initial state, ENU.
    dt_s : control period = integration step, s.
    """

    def __init__(self, pos0_m: np.ndarray, vel0_mps: np.ndarray, dt_s: float):
        self.pos = np.array(pos0_m, dtype=float)
        self.vel = np.array(vel0_mps, dtype=float)
        self.n_agents, self.dim = self.pos.shape
        self.dt_s = float(dt_s)

    def state(self, extra: bool = True) -> PlantState:
        return PlantState(self.pos.copy(), self.vel.copy())

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        self.vel += self.dt_s * accel_cmd_mps2
        self.pos += self.dt_s * self.vel

    def counters(self) -> dict[str, list[int]]:
        return {}

    def close(self) -> None:
        pass

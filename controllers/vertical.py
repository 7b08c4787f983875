r"""An opt-in vertical-speed reference for the normal agents in 3-D: climb-rate damping.

Theorem 1 makes the velocities agree; it does not fix the value they agree on (docs/paper_notes.md,
note 7). In the plane that is a speed and a course the envelope
has to allow; in 3-D it includes the common climb rate, and an aircraft flock whose
common velocity has a vertical component loses (or gains) altitude without bound.

With ``FlockingConfig.climb_damping_per_s`` = :math:`k_h` set, every *normal* agent's
acceleration, whatever its law, gets

.. math:: u_{i,z} \leftarrow u_{i,z} - k_h\, v_{i,z}, \qquad i \notin \mathcal V_f

(:math:`v_{i,z}` its measured climb rate, m/s; :math:`k_h` 1/s): a reference of zero
climb rate for the flock, applied by each agent from its own measurement (no
communication, no altitude reference). The malicious agent's (a3) is not changed.

Why it leaves the cage alone: at any common velocity :math:`v` with :math:`v_z = 0`
the term is zero, so the equilibria of the undamped closed loop with level flight are
equilibria of the damped one, the desired cage (Layer 2 on its regular configuration
around the malicious agent) among them. Away from them it is a force of
:math:`-k_h v_{j,z}` on each Layer-2 member: Layer 2 still follows the malicious agent
through (b3) (its velocity consensus includes it, :math:`\kappa_v` per neighbour), and
the malicious agent, whose (a3) follows its neighbours' velocities, is carried to
:math:`v_z = 0` with them. The term is dissipative for the normal agents' own kinetic
energy in z (:math:`\dot E = -k_h \sum v_{i,z}^2` from it alone) but it is not in the
paper's H, so Theorem 1 does not cover it: the runs that use it measure the outcome
(docs/results.md, "3-D").

Off (``None``, the default) the laws are unchanged to the bit.
"""
from __future__ import annotations

import numpy as np

__all__ = ["damp_climb"]


def damp_climb(u_mps2: np.ndarray, vel_mps: np.ndarray, rows: np.ndarray,
               k_per_s: float) -> None:
    """Subtract ``k_per_s`` times the climb rate from the vertical command, in place.

    Parameters
    ----------
    u_mps2 : (N, 3) accelerations, m/s^2, ENU (z up); its rows ``rows`` are changed.
    vel_mps : (N, 3) measured velocities, m/s, ENU.
    rows : (N,) bool, the agents to damp (the normal agents evaluated at this sample).
    k_per_s : the damping :math:`k_h`, 1/s (> 0).
    """
    if u_mps2.shape[1] != 3:
        raise ValueError(f"climb damping needs 3-D states, got (N, {u_mps2.shape[1]})")
    u_mps2[rows, 2] -= k_per_s * vel_mps[rows, 2]

"""The malicious agent's law (a3)-(aa3) and its regressor form (dyif)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._jit import jit
from .graph import Geometry

__all__ = [
    "NORMAL_GAINS",
    "MaliciousAgent",
    "MaliciousGains",
    "acting_agent",
    "malicious_accel",
    "regressor",
    "regressor_reference",
    "regressor_sums",
    "scheduled_gains",
]


@dataclass(frozen=True)
class MaliciousGains:
    """The falsified gains k = (k_v, k_a, k_r) of (a3)-(aa3).

    k_v scales velocity consensus, k_a the attraction part and k_r the
    repulsion part of the potential; k = (1, 1, 1) is a normal agent (a2).
    """

    k_v: float
    k_a: float
    k_r: float

    def vector(self) -> np.ndarray:
        return np.array([self.k_v, self.k_a, self.k_r], dtype=float)

    def is_normal(self) -> bool:
        """k = (1, 1, 1): (a3) with these gains is the normal law (a2)."""
        return self == NORMAL_GAINS


#: The gains of a normal agent: (a3) with k = (1, 1, 1) is (a2).
NORMAL_GAINS = MaliciousGains(1.0, 1.0, 1.0)


@dataclass(frozen=True)
class MaliciousAgent:
    """One malicious agent: its id, its gains k and their steps over the run.

    ``gains_schedule``: ``((t0_s, MaliciousGains), ...)``, t0_s increasing
    (:func:`scheduled_gains`); empty: ``gains`` for the whole run. ``role_schedule``:
    ``((t0_s, agent), ...)``, t0_s increasing: from t0_s on ``agent`` runs (a3) in its
    place (:func:`acting_agent`); empty: ``id`` for the whole run.
    """

    id: int
    gains: MaliciousGains
    gains_schedule: tuple = ()
    role_schedule: tuple = ()


def scheduled_gains(gains: MaliciousGains, schedule, t_s: float) -> MaliciousGains:
    """The malicious agent's gains in force at time ``t_s`` (s from the start of the run).

    ``schedule``: ``((t0_s, MaliciousGains), ...)`` with increasing t0_s: from each t0_s on,
    its gains (``[malicious].schedule``). Before the first change, and with no schedule,
    ``gains``. The paper's agent keeps one k for the whole run (Assumption 1 bounds it and
    the estimator's proof takes it constant); a schedule steps k, e.g. an agent that flies
    as a normal one, k = (1, 1, 1), until t0_s and maliciously after.
    """
    k = gains
    for t0_s, g in schedule:
        if t_s < t0_s:
            break
        k = g
    return k


def acting_agent(agent: MaliciousAgent, t_s: float) -> int:
    """The id that runs ``agent``'s (a3) at time ``t_s`` (s): ``agent.id`` before the first
    role move of ``agent.role_schedule``, then the last move's agent."""
    i = agent.id
    for t0_s, j in agent.role_schedule:
        if t_s < t0_s:
            break
        i = j
    return int(i)


def regressor(geo: Geometry, i_f: int, nbr: np.ndarray, R_m: float, E: float) -> np.ndarray:
    """The regressor :math:`C_{i_f}` of (dyif), shape (m, 3).

    .. math::
        C_{i_f} = \\Big(\\sum_{j} (v_{i_f} - v_j),\\;
                  \\sum_{j} \\nabla_{x_{i_f}} V_{a,i_fj},\\;
                  \\sum_{j} \\nabla_{x_{i_f}} V_{r,i_fj}\\Big),
        \\qquad \\dot v_{i_f} = -C_{i_f} k

    Parameters
    ----------
    nbr : (N,) bool, the neighbours summed over. The malicious agent itself
        uses its true sensing set; its Layer-2 neighbours can only sum over
        the agents they know (Layer 2), which is the same set exactly when the
        proof's assumption holds.
    """
    phi_r, phi_a = geo.factors(R_m, E)
    return regressor_sums(geo.x_ij, geo.v_ij, phi_r, phi_a, int(i_f),
                          np.ascontiguousarray(nbr, dtype=bool))


@jit
def regressor_sums(x_ij, v_ij, phi_r, phi_a, i_f, nbr):
    """Kernel of :func:`regressor`: C_{i_f} (m, 3) over the agents ``nbr`` (N,) bool."""
    n = x_ij.shape[0]
    m = x_ij.shape[2]
    C = np.zeros((m, 3))
    for j in range(n):
        if nbr[j]:
            for c in range(m):
                C[c, 0] += v_ij[i_f, j, c]
                C[c, 1] += phi_a[i_f, j] * x_ij[i_f, j, c]
                C[c, 2] += phi_r[i_f, j] * x_ij[i_f, j, c]
    return C


def regressor_reference(geo: Geometry, i_f: int, nbr: np.ndarray, R_m: float,
                        E: float) -> np.ndarray:
    """The numpy formulation of :func:`regressor` (same arguments), (m, 3)."""
    phi_r, phi_a = geo.factors(R_m, E)
    w = np.asarray(nbr).astype(float)
    x = geo.x_ij[i_f]
    C = np.empty((x.shape[1], 3))
    C[:, 0] = w @ geo.v_ij[i_f]
    C[:, 1] = (w * phi_a[i_f]) @ x
    C[:, 2] = (w * phi_r[i_f]) @ x
    return C


def malicious_accel(C: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(a3)-(aa3) in regressor form: :math:`u_{i_f} = -C_{i_f} k`, (m,) m/s^2."""
    return -regressor_times(np.ascontiguousarray(C, dtype=float),
                            np.ascontiguousarray(k, dtype=float))


@jit
def regressor_times(C, k):
    """C k for a regressor C (m, 3) and gains k (3,): (m,), each row summed in the order
    k_v, k_a, k_r. A compiled loop rather than numpy's ``C @ k`` (which may hand the
    product to BLAS, whose fused multiply-adds round differently), so that
    :mod:`controllers.paper_fused` gets the same bits."""
    m = C.shape[0]
    out = np.empty(m)
    for c in range(m):
        acc = 0.0
        for q in range(3):
            acc += C[c, q] * k[q]
        out[c] = acc
    return out

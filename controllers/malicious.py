"""The malicious agent's law (a3)-(aa3) and its regressor form (dyif)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import Geometry

__all__ = ["MaliciousGains", "regressor", "malicious_accel"]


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
    w = nbr.astype(float)
    phi_r, phi_a = (f[i_f] for f in geo.factors(R_m, E))
    x = geo.x_ij[i_f]
    return np.stack(
        [w @ geo.v_ij[i_f], (w * phi_a) @ x, (w * phi_r) @ x], axis=1
    )


def malicious_accel(C: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(a3)-(aa3) in regressor form: :math:`u_{i_f} = -C_{i_f} k`, (m,) m/s^2."""
    return -C @ k

"""The conventional flocking law (a2), the baseline the paper improves on."""
from __future__ import annotations

import numpy as np

from .graph import Geometry
from .law import LawSample, LawSetup

__all__ = ["conventional_accel", "conventional_law", "neighbour_sum", "potential_force"]


def neighbour_sum(mask: np.ndarray, field: np.ndarray) -> np.ndarray:
    """:math:`\\sum_j \\text{mask}_{ij} f_{ij}` for mask (N, N) and field (N, N, m)."""
    return np.einsum("ij,ijk->ik", mask.astype(float), field)


def potential_force(geo: Geometry, mask: np.ndarray, R_m: float, E: float) -> np.ndarray:
    """:math:`\\sum_{j} \\text{mask}_{ij} \\nabla_{x_i} V_{ij}(|x_{ij}|)` of (E1), (N, m)."""
    phi_r, phi_a = geo.factors(R_m, E)
    return np.einsum("ij,ijk->ik", np.where(mask, phi_r + phi_a, 0.0), geo.x_ij)


def conventional_accel(geo: Geometry, mask: np.ndarray, R_m: float, E: float) -> np.ndarray:
    """The conventional law (a2) for every agent, (N, m) m/s^2.

    .. math::
        u_i = -\\sum_{j\\in\\mathcal N(i)} (v_i - v_j)
              - \\sum_{j\\in\\mathcal N(i)} \\nabla_{x_i} V_{ij}(|x_{ij}|)

    ``mask`` (N, N) bool selects the neighbours each agent uses (normally the
    sensing adjacency ``geo.adj``).
    """
    return -neighbour_sum(mask, geo.v_ij) - potential_force(geo, mask, R_m, E)


def conventional_law(setup: LawSetup):
    """The law of :mod:`controllers.law` that runs (a2) on every normal agent."""
    R_m, E = setup.cfg.R_m, setup.cfg.E

    def law(s: LawSample, u: np.ndarray) -> None:
        if s.normal.any():
            u[s.normal] = conventional_accel(s.geo, s.geo.adj, R_m, E)[s.normal]

    return law

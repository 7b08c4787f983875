"""The point-mass aircraft model of Menon, Sweriduk & Sridhar (JGCD 1999, ref. [Me99]
of the paper), vectorised over N aircraft.

Frame: local ENU (x east, y north, h up), metres; heading ``chi`` measured
from +x towards +y (counter-clockwise seen from above), flight-path angle
``gamma`` positive climbing (see :mod:`cosim.plants.base`).

State array, shape (N, 6), columns (use the index constants)::

    IX  x_m        IY  y_m         IH      h_m (altitude)
    IV  V_mps      ICHI  chi_rad   IGAMMA  gamma_rad

Control array, shape (N, 3): ``IPHI`` bank phi (rad), ``ILIFT`` lift L (N),
``ITHRUST`` thrust T (N). Sign of the bank: with the equations below, phi > 0
gives chi' > 0, a turn towards +chi (to the left, counter-clockwise seen from
above). That is the opposite sign of the aerospace roll angle (right wing
down positive); compare with a 6-DOF model's roll only after flipping it.

Drag comes from the parameter polar (:meth:`AircraftParams.drag_N`). No wind:
airspeed equals the speed over ground, V cos(gamma) is the horizontal ground speed.

References
----------
[Me99] P. K. Menon, G. D. Sweriduk, B. Sridhar, "Optimal strategies for free-flight air
traffic conflict resolution", J. Guidance, Control, and Dynamics 22(2), 1999.
"""
from __future__ import annotations

import numpy as np

from cosim.flight.params import G_MPS2, AircraftParams

__all__ = [
    "ICHI",
    "IGAMMA",
    "IH",
    "ILIFT",
    "IPHI",
    "ITHRUST",
    "IV",
    "IX",
    "IY",
    "accel_enu_mps2",
    "derivative",
    "make_state",
    "path_axes",
    "rk4_step",
    "velocity_enu_mps",
]

IX, IY, IH, IV, ICHI, IGAMMA = range(6)
IPHI, ILIFT, ITHRUST = range(3)


def make_state(x_m, y_m, h_m, airspeed_mps, heading_rad, gamma_rad=0.0) -> np.ndarray:
    """Stack per-aircraft values (each (N,) or scalar, broadcast) into an (N, 6) state."""
    cols = np.broadcast_arrays(*(np.atleast_1d(np.asarray(c, dtype=float))
                                 for c in (x_m, y_m, h_m, airspeed_mps, heading_rad, gamma_rad)))
    return np.stack(cols, axis=1)


def derivative(state: np.ndarray, controls: np.ndarray, params: AircraftParams) -> np.ndarray:
    r"""Exact state derivative of the point-mass model [Me99].

    .. math::

        \dot x = V\cos\gamma\cos\chi, \quad
        \dot y = V\cos\gamma\sin\chi, \quad
        \dot h = V\sin\gamma,

        \dot V = \frac{T - D(V, L)}{m} - g\sin\gamma, \quad
        \dot\chi = \frac{L\sin\phi}{m V\cos\gamma}, \quad
        \dot\gamma = \frac{L\cos\phi - m g\cos\gamma}{m V}

    Parameters
    ----------
    state : (N, 6) array, columns x_m, y_m, h_m, V_mps, chi_rad, gamma_rad (ENU).
    controls : (N, 3) array, columns bank_rad, lift_N, thrust_N.
    params : the aircraft.

    Returns
    -------
    (N, 6) array: m/s, m/s, m/s, m/s^2, rad/s, rad/s.
    """
    v = state[:, IV]
    chi = state[:, ICHI]
    gam = state[:, IGAMMA]
    phi = controls[:, IPHI]
    lift = controls[:, ILIFT]
    thrust = controls[:, ITHRUST]
    m = params.mass_kg
    cg, sg = np.cos(gam), np.sin(gam)
    out = np.empty_like(state, dtype=float)
    out[:, IX] = v * cg * np.cos(chi)
    out[:, IY] = v * cg * np.sin(chi)
    out[:, IH] = v * sg
    out[:, IV] = (thrust - params.drag_N(v, lift)) / m - G_MPS2 * sg
    out[:, ICHI] = lift * np.sin(phi) / (m * v * cg)
    out[:, IGAMMA] = (lift * np.cos(phi) - m * G_MPS2 * cg) / (m * v)
    return out


def rk4_step(state: np.ndarray, controls: np.ndarray, params: AircraftParams,
             dt_s: float) -> np.ndarray:
    """One classical Runge-Kutta-4 step of ``dt_s`` seconds with ``controls`` held.

    Returns the new (N, 6) state (the input is not modified).
    """
    k1 = derivative(state, controls, params)
    k2 = derivative(state + 0.5 * dt_s * k1, controls, params)
    k3 = derivative(state + 0.5 * dt_s * k2, controls, params)
    k4 = derivative(state + dt_s * k3, controls, params)
    return state + (dt_s / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def path_axes(state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""The velocity-frame unit vectors in ENU, each (N, 3).

    .. math::

        \mathbf t = (\cos\gamma\cos\chi,\ \cos\gamma\sin\chi,\ \sin\gamma), \quad
        \mathbf n = \partial\mathbf t/\partial\gamma
                  = (-\sin\gamma\cos\chi,\ -\sin\gamma\sin\chi,\ \cos\gamma), \quad
        \mathbf e = (-\sin\chi,\ \cos\chi,\ 0)

    ``t`` along the velocity, ``n`` normal to it in the vertical plane (up-ish),
    ``e`` horizontal, to the left (towards +chi); the triad is orthonormal.
    """
    chi = state[:, ICHI]
    gam = state[:, IGAMMA]
    cc, sc, cg, sg = np.cos(chi), np.sin(chi), np.cos(gam), np.sin(gam)
    zero = np.zeros_like(chi)
    t = np.stack([cg * cc, cg * sc, sg], axis=1)
    n = np.stack([-sg * cc, -sg * sc, cg], axis=1)
    e = np.stack([-sc, cc, zero], axis=1)
    return t, n, e


def velocity_enu_mps(state: np.ndarray) -> np.ndarray:
    r"""Ground velocity :math:`V\,\mathbf t` in ENU, (N, 3), m/s."""
    t, _, _ = path_axes(state)
    return state[:, IV:IV + 1] * t


def accel_enu_mps2(state: np.ndarray, controls: np.ndarray, params: AircraftParams) -> np.ndarray:
    r"""ENU acceleration the model produces, from the exact derivative (no differencing).

    Differentiating :math:`\mathbf v = V\,\mathbf t(\chi, \gamma)`:

    .. math::

        \dot{\mathbf v} = \dot V\,\mathbf t + V\dot\gamma\,\mathbf n
                          + V\cos\gamma\,\dot\chi\,\mathbf e

    Returns
    -------
    (N, 3) array, m/s^2, ENU (x east, y north, z up).
    """
    d = derivative(state, controls, params)
    t, n, e = path_axes(state)
    v = state[:, IV]
    cg = np.cos(state[:, IGAMMA])
    return (d[:, IV, None] * t + (v * d[:, IGAMMA])[:, None] * n
            + (v * cg * d[:, ICHI])[:, None] * e)

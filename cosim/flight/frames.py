r"""Frame conversions of the flight models: geodetic <-> local ENU, NED <-> ENU, heading.

The local frame is the one of :mod:`cosim.plants.base`: ``x`` east, ``y`` north,
``z`` up, origin at a reference point ``(lat0, lon0)`` at height ``h0`` above the WGS84
ellipsoid (default 0; a scenario's ``[initial].origin_lat_deg``, ``origin_lon_deg``,
``origin_alt_m``). SI units: m, m/s, rad.

Geodetic <-> ENU
----------------
A flat-earth (local tangent plane) conversion about the reference point, with the
WGS84 radii of curvature at the reference latitude :math:`\varphi_0`:

.. math::

    R_N &= a / \sqrt{1 - e^2 \sin^2\varphi_0}              \quad\text{(prime vertical)} \\
    R_M &= a (1 - e^2) / (1 - e^2 \sin^2\varphi_0)^{3/2}    \quad\text{(meridian)} \\
    x &= \operatorname{wrap}(\lambda - \lambda_0)\, R_N \cos\varphi_0, \qquad
    y = (\varphi - \varphi_0)\, R_M, \qquad z = h - h_0

with the geodetic latitude :math:`\varphi`, the longitude :math:`\lambda` and the
height :math:`h` above the ellipsoid; :meth:`LocalTangentPlane.geodetic_from_enu` is
the inverse (used for initial positions). The scale error of this plane is about
h/R (1.6e-5 at 100 m) plus the curvature term d^2/(2R) in z (0.08 m at 1 km from the
origin); it is the same for every UAV, so inter-agent distances are affected at the
1e-5 level.

NED <-> ENU and heading
-----------------------
A vector in NED (north, east, down) is ``(e, n, -d)`` in ENU and back (a swap and a
sign flip, exact in floating point). The heading ``chi`` of the project is measured
from +x (east) towards +y (north), counter-clockwise; the true heading ``psi`` of a
NED attitude (from north, clockwise) is ``psi = pi/2 - chi``.

Body attitude: roll and pitch stay the Euler angles of the forward-right-down body
relative to NED (roll > 0 right wing down, pitch > 0 nose up); only the yaw is
converted, to ``chi`` (:func:`chi_from_psi`). (A forward-left-up body relative to ENU
has the same roll, the opposite pitch and the yaw ``chi``.)

The scalar kernels are compiled (``numba.njit``) so that the batched read-out of
:mod:`cosim.flight.swarm_io` calls the very same code as a one-UAV read-out; they take
floats (and :func:`wrap_pi` / :func:`chi_from_psi` numpy arrays too). Numba's on-disk
cache of a kernel that calls these is not invalidated by an edit here: after changing a
formula, delete ``cosim/flight/__pycache__/*.nbi`` (or touch the calling module).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

__all__ = ["WGS84_A_M", "WGS84_E2", "LocalTangentPlane", "chi_from_psi", "enu_xy_from_geodetic",
           "ned_to_enu", "wrap_pi"]

#: WGS84 semi-major axis, m.
WGS84_A_M = 6378137.0
#: WGS84 first eccentricity squared.
WGS84_E2 = 6.69437999014e-3

_jit = numba.njit(cache=True, nogil=True)


@_jit
def wrap_pi(angle_rad):
    """Angle(s) wrapped to [-pi, pi), rad (float or array)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@_jit
def chi_from_psi(psi_rad):
    """ENU heading chi (from east, counter-clockwise) of a true heading psi (from north,
    clockwise), wrapped to [-pi, pi), rad (float or array)."""
    return wrap_pi(0.5 * math.pi - psi_rad)


@_jit
def ned_to_enu(north, east, down):
    """A NED vector's ENU components ``(east, north, up)``; the inverse is the same swap."""
    return east, north, -down


@_jit
def enu_xy_from_geodetic(lat_rad, lon_rad, lat0_rad, lon0_rad, r_meridian_m, r_parallel_m):
    """Local-plane ``(x east, y north)``, m, of a geodetic latitude and longitude, rad
    (see the module docstring; ``r_parallel_m`` is ``R_N cos(lat0)``)."""
    return (wrap_pi(lon_rad - lon0_rad) * r_parallel_m, (lat_rad - lat0_rad) * r_meridian_m)


@dataclass(frozen=True)
class LocalTangentPlane:
    """The local ENU plane about a reference point of the WGS84 ellipsoid.

    Attributes: ``lat0_rad``, ``lon0_rad`` (geodetic origin), ``r_meridian_m`` (R_M),
    ``r_parallel_m`` (R_N cos lat0, the radius of the parallel through the origin),
    ``h0_m`` (the origin's height above the ellipsoid: z = h - h0).
    """

    lat0_rad: float
    lon0_rad: float
    r_meridian_m: float
    r_parallel_m: float
    h0_m: float = 0.0

    @classmethod
    def at(cls, ref_lat_deg: float, ref_lon_deg: float, h0_m: float = 0.0) -> LocalTangentPlane:
        """The plane about ``(ref_lat_deg, ref_lon_deg)`` (geodetic, degrees) at height
        ``h0_m`` above the ellipsoid."""
        lat0 = math.radians(ref_lat_deg)
        s2 = math.sin(lat0) ** 2
        r_n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
        r_m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        return cls(lat0, math.radians(ref_lon_deg), r_m, r_n * math.cos(lat0), float(h0_m))

    def geodetic_from_enu(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(latitude, longitude), rad, of the plane point (x east, y north), m."""
        return self.lat0_rad + y_m / self.r_meridian_m, self.lon0_rad + x_m / self.r_parallel_m

    def enu_from_geodetic(self, lat_rad: float, lon_rad: float, h_m: float) -> np.ndarray:
        """(3,) ENU position, m, of a geodetic point (rad, rad, m above the ellipsoid)."""
        x, y = enu_xy_from_geodetic(lat_rad, lon_rad, self.lat0_rad, self.lon0_rad,
                                    self.r_meridian_m, self.r_parallel_m)
        return np.array([x, y, h_m - self.h0_m])

"""Batched commands, stepping and read-out of N JSBSim UAVs (:class:`SwarmIO`).

The read-out converts JSBSim's raw values with :mod:`cosim.flight.frames` (the same
compiled conversions as a one-UAV read-out) to SI in each UAV's local ENU frame; signs
and units as :class:`cosim.flight.jsbsim_uav.UavState`.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba
import numpy as np

from cosim.flight.frames import chi_from_psi, enu_xy_from_geodetic, ned_to_enu
from cosim.flight.jsbsim_props import FT_M, LBF_N, PROP

if TYPE_CHECKING:
    from cosim.flight.jsbsim_uav import JsbsimUav

__all__ = ["ATTITUDE_PROPS", "MOTION_PROPS", "SwarmAttitude", "SwarmIO", "SwarmMotion"]

#: JSBSim properties of SwarmIO.motion() and SwarmIO.attitude(), in their order
MOTION_PROPS = (PROP.LAT, PROP.LON, PROP.H, PROP.V_N, PROP.V_E, PROP.V_D, PROP.VT)
ATTITUDE_PROPS = (PROP.SIM_TIME, PROP.PHI, PROP.THETA, PROP.PSI, PROP.ALPHA, PROP.BETA,
                  PROP.FWX, PROP.FWZ, PROP.MU, PROP.THRUST)


@dataclass
class SwarmMotion:
    """Position, ground velocity and airspeed of N UAVs (SI, local ENU).

    ``pos_m`` and ``vel_mps`` are (N, 3) (x east, y north, z up), ``airspeed_mps`` (N,):
    what the flight computer needs every control period.
    """

    pos_m: np.ndarray
    vel_mps: np.ndarray
    airspeed_mps: np.ndarray


@dataclass
class SwarmAttitude:
    """Attitude and forces of N UAVs, each (N,); the quantities, signs and units
    of :class:`cosim.flight.jsbsim_uav.UavState` (roll_rad, bank_rad, pitch_rad, yaw_rad,
    alpha_rad, beta_rad, lift_N, drag_N, load_factor, thrust_N) plus the simulation
    time t_s."""

    t_s: np.ndarray
    roll_rad: np.ndarray
    bank_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    alpha_rad: np.ndarray
    beta_rad: np.ndarray
    lift_N: np.ndarray
    drag_N: np.ndarray
    load_factor: np.ndarray
    thrust_N: np.ndarray


@numba.njit(cache=True, nogil=True)
def motion_enu(g, lat0, lon0, r_m, r_p, h0):
    """Raw JSBSim values to the local ENU frame.

    ``g``: (7 N,) the :data:`MOTION_PROPS` of UAV 0, then UAV 1, ... (rad, ft, ft/s);
    lat0, lon0, r_m, r_p, h0: (N,) each UAV's
    :class:`cosim.flight.frames.LocalTangentPlane` (origin, meridian and parallel radii,
    the origin's height: z = h - h0). Returns pos_m (N, 3), vel_mps (N, 3) ENU and the
    airspeed (N,), m/s. Compiled: as ~15 numpy operations on (N,) arrays it was
    ~30 us a period.
    """
    n = lat0.shape[0]
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    vt = np.empty(n)
    for i in range(n):
        k = 7 * i   # lat, lon, h, v_n, v_e, v_d, vt
        pos[i, 0], pos[i, 1] = enu_xy_from_geodetic(g[k], g[k + 1], lat0[i], lon0[i], r_m[i],
                                                    r_p[i])
        pos[i, 2] = g[k + 2] * FT_M - h0[i]
        vel[i, 0], vel[i, 1], vel[i, 2] = ned_to_enu(g[k + 3] * FT_M, g[k + 4] * FT_M,
                                                     g[k + 5] * FT_M)
        vt[i] = g[k + 6] * FT_M
    return pos, vel, vt


def attitude_si(g: np.ndarray, weight_N: np.ndarray) -> SwarmAttitude:
    """Raw JSBSim values to SI: ``g`` (N, 10) the :data:`ATTITUDE_PROPS` of each UAV,
    ``weight_N`` (N,) each UAV's standard weight m g0."""
    r = attitude_rows(np.ascontiguousarray(g, dtype=float), weight_N)
    return SwarmAttitude(t_s=r[0], roll_rad=r[1], bank_rad=r[2], pitch_rad=r[3], yaw_rad=r[4],
                         alpha_rad=r[5], beta_rad=r[6], lift_N=r[7], drag_N=r[8],
                         load_factor=r[9], thrust_N=r[10])


@numba.njit(cache=True, nogil=True)
def attitude_rows(g, weight_N):
    """:func:`attitude_si`'s conversion, compiled: (11, N), the rows t_s, roll, bank
    (mu), pitch, yaw (chi), alpha, beta, lift, drag, load factor, thrust in
    :class:`SwarmAttitude`'s units. As ~10 numpy operations on (N,) arrays it cost
    ~20 us a telemetry sample timed alone and several times that inside the run loop,
    right after the models' steps."""
    n = g.shape[0]
    r = np.empty((11, n))
    for i in range(n):
        # sim time, phi, theta, psi, alpha, beta, fwx, fwz, mu, thrust
        lift = g[i, 7] * LBF_N
        r[0, i], r[1, i], r[2, i], r[3, i] = g[i, 0], g[i, 1], g[i, 8], g[i, 2]
        r[4, i], r[5, i], r[6, i], r[7, i] = chi_from_psi(g[i, 3]), g[i, 4], g[i, 5], lift
        r[8, i] = g[i, 6] * LBF_N
        r[9, i] = (lift + g[i, 9] * math.sin(g[i, 4])) / weight_N[i]
        r[10, i] = g[i, 9]
    return r


class SwarmIO:
    """Batched access to N :class:`cosim.flight.jsbsim_uav.JsbsimUav`: commands, stepping
    and read-out.

    Equivalent to calling ``set_command``, ``step`` and ``state`` on each UAV (the same
    commands and steps; the read-out equal to rounding, as numpy's and math's sin may
    differ in the last bit), with the per-call Python work hoisted out of the control
    loop: the property nodes' bound getters and setters are collected once, and the unit
    and frame conversions are done on (N,) arrays. The read-out is split in two,
    :meth:`motion` (what the flight computer needs every period) and :meth:`attitude`
    (for telemetry, at its rate): reading a JSBSim property from Python costs about as
    much as a tenth of a physics step.
    """

    def __init__(self, uavs: Sequence[JsbsimUav]) -> None:
        self.uavs = list(uavs)
        self.n = len(self.uavs)
        self._get_motion_each = [[u.node(p).get_double_value for p in MOTION_PROPS]
                                 for u in self.uavs]
        self._get_motion = [f for each in self._get_motion_each for f in each]
        self._get_att = [u.node(p).get_double_value for u in self.uavs for p in ATTITUDE_PROPS]
        self._set = [(u.node(PROP.BANK_CMD).set_double_value,
                      u.node(PROP.NZ_CMD).set_double_value,
                      u.node(PROP.THRUST_CMD).set_double_value, u.fdm.run) for u in self.uavs]
        self._lat0 = np.array([u.plane.lat0_rad for u in self.uavs])
        self._lon0 = np.array([u.plane.lon0_rad for u in self.uavs])
        self._r_m = np.array([u.plane.r_meridian_m for u in self.uavs])
        self._r_p = np.array([u.plane.r_parallel_m for u in self.uavs])
        self._h0 = np.array([u.plane.h0_m for u in self.uavs])
        self._weight_N = np.array([u.weight_N for u in self.uavs])

    def _commands(self, bank_rad, load_factor, thrust_N) -> tuple[list, list, list]:
        """The three (N,) set-point arrays as lists of floats; a ValueError, before any UAV
        is commanded, for one of another shape (zip would command fewer UAVs silently)."""
        out = []
        for name, v in (("bank_rad", bank_rad), ("load_factor", load_factor),
                        ("thrust_N", thrust_N)):
            v = np.asarray(v, float)
            if v.shape != (self.n,):
                raise ValueError(f"{name} must have shape ({self.n},), got {v.shape}")
            out.append(v.tolist())
        return out[0], out[1], out[2]

    def command_and_step(self, bank_rad, load_factor, thrust_N, n_physics_steps: int) -> None:
        """Write each UAV's inner-loop set-points ((N,) each, as in
        ``JsbsimUav.set_command``), then run ``n_physics_steps`` physics
        steps of each UAV in turn."""
        k = int(n_physics_steps)
        for (sb, sn, st, run), b, nz, t in zip(self._set,
                                               *self._commands(bank_rad, load_factor, thrust_N)):
            sb(b)
            sn(nz)
            st(t)
            for _ in range(k):
                run()

    def step_and_motion(self, bank_rad, load_factor, thrust_N,
                        n_physics_steps: int) -> SwarmMotion:
        """:meth:`command_and_step`, then :meth:`motion`, with each UAV's motion read right
        after its own physics steps: the same commands, steps and values to the bit, read
        while that model's state is fresh (timed inside a run, a read-out after all the
        steps cost ~90-110 us a period at 13 UAVs, ~20 us with nothing run between; the
        whole loop's gain is within this machine's noise, docs/performance.md)."""
        k = int(n_physics_steps)
        raw = []
        keep = raw.extend
        for (sb, sn, st, run), gets, b, nz, t in zip(
                self._set, self._get_motion_each,
                *self._commands(bank_rad, load_factor, thrust_N)):
            sb(b)
            sn(nz)
            st(t)
            for _ in range(k):
                run()
            keep([f() for f in gets])
        return self._motion(np.fromiter(raw, float, len(raw)))

    def motion(self) -> SwarmMotion:
        """Every UAV's position, ground velocity and airspeed."""
        return self._motion(np.fromiter([f() for f in self._get_motion], float,
                                        len(self._get_motion)))

    def _motion(self, g: np.ndarray) -> SwarmMotion:
        pos, vel, vt = motion_enu(g, self._lat0, self._lon0, self._r_m, self._r_p, self._h0)
        return SwarmMotion(pos_m=pos, vel_mps=vel, airspeed_mps=vt)

    def attitude(self) -> SwarmAttitude:
        """Every UAV's attitude, aerodynamic angles and forces."""
        g = np.fromiter([f() for f in self._get_att], float, len(self._get_att))
        return attitude_si(g.reshape(self.n, len(ATTITUDE_PROPS)), self._weight_N)

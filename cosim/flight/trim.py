"""Straight, wings-level, level trim of a JSBSim fixed-wing model (relative to the air mass).

This project's own Newton solver instead of JSBSim's built-in trim: unknowns alpha,
elevator bias (``ap/elevator-trim-rad``) and thrust; residuals the body accelerations
udot, wdot, qdot as computed by JSBSim itself (``reset_to_initial_conditions`` with the
autopilot integrators held at zero). The requested ground speed and course ``chi`` are
converted to an air velocity with the horizontal wind
(:meth:`LevelFlightIC.from_ground_track`); a vertical wind, and turbulence, are the
caller's to apply after the trim.

Frames and units: SI; NED for the wind and the true heading ``psi`` (from north,
clockwise), ENU course ``chi`` (from east, counter-clockwise), see
:mod:`cosim.flight.frames`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cosim.flight.frames import LocalTangentPlane
from cosim.flight.jsbsim_props import FT_M, PROP, RESET_WITHOUT_RUN_IC

__all__ = ["LevelFlightIC", "TrimResult", "apply_level_ic", "trim_level", "trim_residual"]

#: Newton start (alpha rad, elevator bias rad, thrust N) and finite-difference steps.
_X0 = (0.03, 0.0, 15.0)
_FD_STEPS = (1e-5, 1e-5, 1e-3)
#: Largest alpha change of one Newton step, rad.
_MAX_DALPHA_RAD = 0.05


@dataclass(frozen=True)
class LevelFlightIC:
    """Where a level trim starts: geodetic position, the true heading of the air
    velocity, and the horizontal wind (the velocity of the air, NED, m/s)."""

    lat_rad: float
    lon_rad: float
    alt_m: float  # above the ellipsoid
    psi_rad: float  # true heading of the air velocity (from north, clockwise)
    wind_n_mps: float
    wind_e_mps: float

    @classmethod
    def from_ground_track(cls, plane: LocalTangentPlane, pos_xy_m, alt_m: float,
                          speed_mps: float, chi_rad: float, wind_n_mps: float,
                          wind_e_mps: float) -> tuple[LevelFlightIC, float]:
        """The IC at the plane point ``pos_xy_m`` (x east, y north, m) flying the ground
        speed ``speed_mps`` along the ENU course ``chi_rad`` in the wind; and the airspeed,
        m/s. ValueError when the air velocity is below 1 m/s."""
        vg_e = speed_mps * math.cos(chi_rad)
        vg_n = speed_mps * math.sin(chi_rad)
        va_n, va_e = vg_n - wind_n_mps, vg_e - wind_e_mps
        airspeed = math.hypot(va_n, va_e)
        if airspeed < 1.0:
            raise ValueError("ground speed minus wind gives an airspeed below 1 m/s")
        lat, lon = plane.geodetic_from_enu(pos_xy_m[0], pos_xy_m[1])
        return cls(lat_rad=lat, lon_rad=lon, alt_m=alt_m, psi_rad=math.atan2(va_e, va_n),
                   wind_n_mps=wind_n_mps, wind_e_mps=wind_e_mps), airspeed


@dataclass
class TrimResult:
    """Straight-and-level trim found by :func:`trim_level`."""

    airspeed_mps: float
    alpha_rad: float
    elevator_rad: float  # total elevator deflection
    elevator_bias_rad: float  # ap/elevator-trim-rad
    thrust_N: float
    residual: np.ndarray  # (udot m/s^2, wdot m/s^2, qdot rad/s^2) at the solution
    iterations: int


def apply_level_ic(fdm, ic: LevelFlightIC, airspeed_mps: float, alpha_rad: float) -> None:
    """Level, wings-level IC in the air mass: attitude, then the NED ground velocity.

    JSBSim's airspeed/alpha IC setters interact with a wind in an order-dependent
    way; Euler angles plus the Earth-relative NED velocity (air velocity + wind)
    followed by the wind are unambiguous (checked: the resulting vt, alpha, beta,
    gamma are the requested ones).
    """
    psi = ic.psi_rad
    wn, we = ic.wind_n_mps, ic.wind_e_mps
    fdm[PROP.IC_TERRAIN] = 0.0
    fdm[PROP.IC_LAT] = ic.lat_rad
    fdm[PROP.IC_LON] = ic.lon_rad
    fdm[PROP.IC_H] = ic.alt_m / FT_M
    fdm[PROP.IC_PHI] = 0.0
    fdm[PROP.IC_THETA] = alpha_rad  # level flight: theta = alpha (gamma = 0, beta = 0)
    fdm[PROP.IC_PSI] = psi
    fdm[PROP.IC_VN] = (airspeed_mps * math.cos(psi) + wn) / FT_M
    fdm[PROP.IC_VE] = (airspeed_mps * math.sin(psi) + we) / FT_M
    fdm[PROP.IC_VD] = 0.0
    wmag = math.hypot(wn, we)
    fdm[PROP.IC_WIND_MAG] = wmag / FT_M
    # JSBSim 1.3: ic/vw-dir-deg is the direction the air moves TOWARDS
    # (measured here; trim_level() checks the resulting wind-north/east)
    fdm[PROP.IC_WIND_DIR] = math.degrees(math.atan2(we, wn)) % 360.0 if wmag > 0 else 0.0


def trim_residual(fdm, ic: LevelFlightIC, airspeed_mps: float, x: np.ndarray) -> np.ndarray:
    """JSBSim's (udot m/s^2, wdot m/s^2, qdot rad/s^2) at ``x`` = (alpha rad, elevator
    bias rad, thrust N), from a fresh start at ``ic``."""
    alpha, bias, thrust = x
    # Re-initialise every model (filters, integrators) without running the
    # IC yet: that also zeroes the XML-declared ap/* properties, so they
    # are written afterwards, then run_ic() evaluates the derivatives.
    fdm.reset_to_initial_conditions(RESET_WITHOUT_RUN_IC)
    apply_level_ic(fdm, ic, airspeed_mps, alpha)
    fdm[PROP.BANK_CMD] = 0.0
    fdm[PROP.NZ_CMD] = 1.0
    fdm[PROP.ELEV_TRIM] = bias
    fdm[PROP.THRUST_CMD] = thrust
    fdm[PROP.THRUST] = thrust
    fdm[PROP.MOTOR_STATE] = thrust
    fdm[PROP.INT_RESET] = 1.0
    fdm.run_ic()
    return np.array([fdm[PROP.UDOT] * FT_M, fdm[PROP.WDOT] * FT_M, fdm[PROP.QDOT]])


def _newton(fdm, ic: LevelFlightIC, airspeed_mps: float, tol: float,
            max_iter: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Newton iteration with a finite-difference Jacobian: (x, residual, iterations)."""
    x = np.array(_X0)
    steps = np.array(_FD_STEPS)
    r = trim_residual(fdm, ic, airspeed_mps, x)
    for it in range(1, max_iter + 1):
        jac = np.empty((3, 3))
        for j in range(3):
            xp = x.copy()
            xp[j] += steps[j]
            jac[:, j] = (trim_residual(fdm, ic, airspeed_mps, xp) - r) / steps[j]
        try:
            dx = np.linalg.solve(jac, -r)
        except np.linalg.LinAlgError:
            raise RuntimeError(
                f"cannot trim at {airspeed_mps:.2f} m/s: singular Jacobian at alpha "
                f"{x[0]:.4f} rad (a control at its limit: below the 1-g stall speed?)"
            ) from None
        dx[0] = max(-_MAX_DALPHA_RAD, min(_MAX_DALPHA_RAD, dx[0]))
        x = x + dx
        r = trim_residual(fdm, ic, airspeed_mps, x)
        if np.max(np.abs(r)) < tol:
            return x, r, it
    raise RuntimeError(f"trim at {airspeed_mps} m/s did not converge: residual {r} at {x}")


def _check_ic_taken(fdm, ic: LevelFlightIC, airspeed_mps: float, alpha_rad: float) -> None:
    """RuntimeError unless JSBSim flies the requested wind, airspeed and alpha."""
    w_n, w_e = fdm[PROP.WIND_N] * FT_M, fdm[PROP.WIND_E] * FT_M
    if abs(w_n - ic.wind_n_mps) > 1e-6 or abs(w_e - ic.wind_e_mps) > 1e-6:
        raise RuntimeError(
            f"JSBSim wind ({w_n:.3f}, {w_e:.3f}) differs from the requested "
            f"({ic.wind_n_mps:.3f}, {ic.wind_e_mps:.3f}) m/s (IC convention)"
        )
    vt_mps = fdm[PROP.VT] * FT_M
    if abs(vt_mps - airspeed_mps) > 1e-6 or abs(fdm[PROP.ALPHA] - alpha_rad) > 1e-9:
        raise RuntimeError(
            f"JSBSim IC gives airspeed {vt_mps:.6f} m/s, alpha "
            f"{fdm[PROP.ALPHA]:.6f} rad; requested {airspeed_mps:.6f}, {alpha_rad:.6f}"
        )


def _check_unsaturated(fdm, airspeed_mps: float, thrust_N: float) -> None:
    """RuntimeError when the trim needs the motor or the elevator beyond its range."""
    saturated = []
    if abs(fdm[PROP.THRUST_CMD_SAT] - thrust_N) > 1e-9:
        saturated.append(f"thrust {thrust_N:.2f} N outside the motor's range")
    if abs(fdm[PROP.ELEV_CMD] - fdm[PROP.ELEV_POS]) > 1e-12:
        saturated.append(f"elevator {fdm[PROP.ELEV_CMD]:.4f} rad beyond its limit")
    if saturated:
        raise RuntimeError(f"cannot trim at {airspeed_mps:.2f} m/s: {'; '.join(saturated)}")


def trim_level(fdm, ic: LevelFlightIC, airspeed_mps: float, tol: float = 1e-7,
               max_iter: int = 20) -> TrimResult:
    """Trim ``fdm`` in straight level flight at ``airspeed_mps`` from ``ic`` and
    (re)start it there.

    Newton iteration on (alpha, elevator bias, thrust) with a finite-difference
    Jacobian; the residual is JSBSim's own (udot, wdot, qdot), converged when each
    is below ``tol`` (SI). Leaves the simulation at t = 0 in the trimmed state with
    the integrators released. RuntimeError when there is no trim (singular
    Jacobian, no convergence, a control saturated) or JSBSim did not take the IC.
    """
    x, r, it = _newton(fdm, ic, airspeed_mps, tol, max_iter)
    _check_ic_taken(fdm, ic, airspeed_mps, x[0])
    _check_unsaturated(fdm, airspeed_mps, x[2])
    fdm[PROP.INT_RESET] = 0.0
    return TrimResult(
        airspeed_mps=float(airspeed_mps),
        alpha_rad=float(x[0]),
        elevator_rad=float(fdm[PROP.ELEV_POS]),
        elevator_bias_rad=float(x[1]),
        thrust_N=float(x[2]),
        residual=r,
        iterations=it,
    )

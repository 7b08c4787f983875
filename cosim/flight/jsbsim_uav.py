"""One JSBSim fixed-wing UAV with its inner loops, in the project's local ENU frame.

:class:`JsbsimUav` owns one ``jsbsim.FGFDMExec`` running the model
``aircraft/<model>/<model>.xml`` of this repository (default
``aerosonde_uav``, the Beard & McLain Aerosonde-class airframe). The model
carries its own inner loops (``aircraft/<model>/Systems/autopilot.xml``,
executed by JSBSim at the physics rate); this wrapper only writes their three
commands and reads the state:

* ``set_command(bank_rad, load_factor, thrust_N)`` -> ``ap/bank-cmd-rad``,
  ``ap/nz-cmd``, ``ap/thrust-cmd-N``;
* ``step(n)`` runs ``n`` physics steps;
* ``state()`` / the properties return SI values in the local ENU frame.

The concerns around it live in their own modules: JSBSim's property names and
units in :mod:`cosim.flight.jsbsim_props`, the frame conversions in
:mod:`cosim.flight.frames`, the trim in :mod:`cosim.flight.trim`, the batched
read-out of N UAVs in :mod:`cosim.flight.swarm_io` (re-exported here).

Frames and units
----------------
SI everywhere (m, s, rad, N, kg). The local frame is the one of
:mod:`cosim.plants.base`: ``x`` east, ``y`` north, ``z`` up, origin at the
reference point ``(ref_lat_deg, ref_lon_deg)`` at height ``ref_alt_m`` (default 0)
above the WGS84 ellipsoid, with the flat-earth conversion of :mod:`cosim.flight.frames`;
``z`` is JSBSim's ``position/h-sl-ft`` (metres above the ellipsoid) minus ``ref_alt_m``,
latitude and
longitude are ``position/lat-geod-rad`` and ``position/long-gc-rad``.
Velocities are JSBSim's Earth-relative NED ground velocity rotated to ENU.
JSBSim itself integrates the full rotating, ellipsoidal Earth. Heading ``chi``
is measured from +x (east) towards +y (north), counter-clockwise; JSBSim's
true heading ``psi`` (from north, clockwise) is ``psi = pi/2 - chi``.

Signs of the bank and roll: aerospace, as JSBSim (right wing down > 0, so a
positive bank turns towards -chi, clockwise seen from above); pitch nose up
> 0; only the yaw is converted (to the ENU heading chi). The project's
point-mass model (:mod:`cosim.flight.pointmass`, :mod:`cosim.flight.fbl`)
uses the opposite bank sign (> 0 towards +chi): its phi is ``-bank_rad``
here (the plant adapter flips it). The bank the autopilot tracks is the
wind-axis bank mu (lift vector about the air velocity, ``bank_rad``), which
is the point-mass model's phi up to the sign; it differs from the Euler roll
``roll_rad`` by ~0.1 deg at 45 deg bank and alpha 0.055 rad.

Trim
----
The constructor trims in straight, wings-level, level flight relative to the
air mass (:func:`cosim.flight.trim.trim_level`); a vertical wind, and
turbulence, are applied after the trim.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("JSBSIM_DEBUG", "0")  # silence JSBSim's banner
import jsbsim

from cosim.flight.frames import LocalTangentPlane, chi_from_psi, ned_to_enu
from cosim.flight.jsbsim_props import (
    FT_M,
    G0_MPS2,
    LBF_N,
    PROP,
    SLUGFT3_KGM3,
    STATE_PROPS,
    TURB_MILSPEC_DRYDEN,
)
from cosim.flight.params import REPO_ROOT, aircraft_root
from cosim.flight.swarm_io import SwarmAttitude, SwarmIO, SwarmMotion
from cosim.flight.trim import LevelFlightIC, TrimResult, trim_level

# PROP, REPO_ROOT, SwarmIO, SwarmMotion, SwarmAttitude and TrimResult are re-exported:
# this module is where they have been imported from.
__all__ = ["PROP", "REPO_ROOT", "JsbsimUav", "SwarmAttitude", "SwarmIO", "SwarmMotion",
           "TrimResult", "UavState"]


@dataclass
class UavState:
    """Measured state of one UAV (SI, local ENU)."""

    t_s: float
    pos_m: np.ndarray  # (3,) x east, y north, z up (altitude above the ellipsoid)
    vel_mps: np.ndarray  # (3,) ground velocity, ENU
    airspeed_mps: float
    roll_rad: float  # Euler roll, > 0 right wing down (JSBSim phi)
    bank_rad: float  # wind-axis bank mu (tracked by the autopilot), > 0 right wing down
    pitch_rad: float  # Euler pitch, nose up > 0
    yaw_rad: float  # ENU heading chi of the body x axis (from east, CCW)
    alpha_rad: float
    beta_rad: float
    lift_N: float
    drag_N: float
    load_factor: float  # (lift + T sin alpha) / weight, as the autopilot measures it
    thrust_N: float


def _initial_position(pos_enu_m: Sequence[float], alt_m: float | None) -> tuple[list, float]:
    """(x, y) and the altitude from ``pos_enu_m`` (2 or 3 components) and ``alt_m``."""
    pos = [float(v) for v in pos_enu_m]
    if len(pos) == 3:
        if alt_m is not None:
            raise ValueError("give the altitude either as pos_enu_m[2] or as alt_m, not both")
        alt_m = pos[2]
    elif len(pos) != 2:
        raise ValueError(f"pos_enu_m must have 2 or 3 components, got {len(pos)}")
    return pos[:2], 100.0 if alt_m is None else alt_m


def _load_fdm(root_dir: Path, model: str, dt_s: float):
    """A quiet FGFDMExec with ``model`` loaded and the time step set."""
    fdm = jsbsim.FGFDMExec(str(root_dir))
    fdm.set_debug_level(0)
    fdm.disable_output()
    if not fdm.load_model(model):
        raise RuntimeError(f"JSBSim could not load model {model!r} from {root_dir}")
    fdm.set_dt(dt_s)
    return fdm


class JsbsimUav:
    """One JSBSim UAV (its own FGFDMExec), trimmed in straight level flight.

    Parameters
    ----------
    model : aircraft name, ``aircraft/<model>/<model>.xml`` under ``root_dir``.
    root_dir : JSBSim root (holds ``aircraft/``); default the repository root.
    rate_hz : physics (and inner-loop) rate, Hz.
    pos_enu_m : initial (x, y) or (x, y, z) in the local ENU frame, m. A z
        component is the altitude and then ``alt_m`` must be None.
    speed_mps : initial ground speed, m/s.
    chi_rad : initial course, rad, from +x (east) towards +y (north).
    alt_m : initial altitude above the origin (``ref_alt_m``), m (default 100).
    wind_ned_mps : constant wind (north, east, down), m/s (velocity of the air).
    turb_severity : 0 = no turbulence; 1..7 = JSBSim MIL-spec Dryden severity.
    turb_wind20_mps : wind speed at 20 ft AGL for the Dryden low-altitude model.
    seed : random seed for the turbulence (repeatable runs).
    ref_lat_deg, ref_lon_deg : origin of the local frame (WGS84, geodetic).
        The default latitude 45.5 deg is where JSBSim's effective gravity
        (WGS84 J2 gravitation minus the centrifugal term) equals standard
        gravity g0 = 9.80665 m/s^2 to 3e-5, so that load factor 1
        (lift = m g0 = ``weight_N``) is level flight; at the equator level
        flight needs n = 0.9973. The Eotvos (Coriolis) term adds
        +-3e-4 g depending on heading (east: less lift needed).
    ref_alt_m : the origin's height above the ellipsoid, m: JSBSim flies at
        ``ref_alt_m + alt_m`` and z is the height above the origin.

    Attributes
    ----------
    mass_kg, weight_N : mass and standard weight m g0; the autopilot's load
        factor is (lift + thrust sin(alpha)) / weight_N.
    plane : the :class:`cosim.flight.frames.LocalTangentPlane` of the local frame.
    trim_result : the :class:`cosim.flight.trim.TrimResult` of the initial trim.
    """

    def __init__(
        self,
        model: str = "aerosonde_uav",
        root_dir: str | os.PathLike | None = None,
        rate_hz: float = 120.0,
        pos_enu_m: Sequence[float] = (0.0, 0.0),
        speed_mps: float = 30.0,
        chi_rad: float = 0.0,
        alt_m: float | None = None,
        wind_ned_mps: Sequence[float] = (0.0, 0.0, 0.0),
        turb_severity: int = 0,
        turb_wind20_mps: float = 0.0,
        seed: int | None = None,
        ref_lat_deg: float = 45.5,
        ref_lon_deg: float = 0.0,
        ref_alt_m: float = 0.0,
    ) -> None:
        self.model = model
        self.root_dir = Path(root_dir) if root_dir is not None else aircraft_root()
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz
        pos_xy, alt_m = _initial_position(pos_enu_m, alt_m)
        self.plane = LocalTangentPlane.at(ref_lat_deg, ref_lon_deg, ref_alt_m)

        self.fdm = fdm = _load_fdm(self.root_dir, model, self.dt_s)
        pm = fdm.get_property_manager()
        self._node = {name: pm.get_node(name) for name in STATE_PROPS}
        for name in (PROP.BANK_CMD, PROP.NZ_CMD, PROP.THRUST_CMD):
            self._node[name] = pm.get_node(name)
        self._io = None  # SwarmIO([self]), made by the first state()
        fdm.run_ic()  # mass properties are evaluated by the first run
        self.weight_N = fdm[PROP.MASS_W] * LBF_N
        self.mass_kg = self.weight_N / G0_MPS2

        # Initial condition: position, then the trim in the air mass.
        wn, we, wd = (float(v) for v in wind_ned_mps)
        self.wind_ned_mps = np.array([wn, we, wd])
        self.initial_condition, airspeed = LevelFlightIC.from_ground_track(
            self.plane, pos_xy, alt_m + self.plane.h0_m, speed_mps, chi_rad, wn, we)
        self.trim_result = self.trim(airspeed)
        self._set_air_after_trim(wd, seed, turb_severity, turb_wind20_mps)
        self.set_command(0.0, 1.0, self.trim_result.thrust_N)

    def _set_air_after_trim(self, wind_down_mps: float, seed: int | None, turb_severity: int,
                            turb_wind20_mps: float) -> None:
        """Vertical wind, random seeds and turbulence (not part of the trim)."""
        fdm = self.fdm
        if wind_down_mps != 0.0:
            fdm[PROP.WIND_D] = wind_down_mps / FT_M
        if seed is not None:
            fdm[PROP.SEED_ATM] = int(seed)
            fdm[PROP.SEED_SIM] = int(seed)
        if turb_severity:
            fdm[PROP.TURB_TYPE] = TURB_MILSPEC_DRYDEN
            fdm[PROP.TURB_W20] = turb_wind20_mps / FT_M
            fdm[PROP.TURB_SEV] = int(turb_severity)

    def trim(self, airspeed_mps: float, tol: float = 1e-7, max_iter: int = 20) -> TrimResult:
        """Trim in straight level flight at ``airspeed_mps`` from the initial position
        and heading, and (re)start there (:func:`cosim.flight.trim.trim_level`)."""
        return trim_level(self.fdm, self.initial_condition, airspeed_mps, tol, max_iter)

    # ------------------------------------------------------------- interface
    def node(self, name: str):
        """The property node of ``name`` (one of :data:`STATE_PROPS` or a command)."""
        return self._node[name]

    def set_command(self, bank_rad: float, load_factor: float, thrust_N: float) -> None:
        """Inner-loop set-points, held until the next call.

        Parameters
        ----------
        bank_rad : bank angle of the lift vector about the air velocity
            (wind-axis bank mu), rad, aerospace sign: > 0 right wing down,
            turning towards -chi. The point-mass/FBL phi (> 0 towards +chi)
            is passed as ``-phi``. Limited to 60 deg in the autopilot.
        load_factor : n = (lift + thrust sin(alpha)) / weight_N; 1 = level
            flight (see ``ref_lat_deg``). For a lift in newtons use
            ``lift_N / uav.weight_N``.
        thrust_N : thrust, N (the motor saturates to 0..50 N, lag 0.25 s).
        """
        self._node[PROP.BANK_CMD].set_double_value(float(bank_rad))
        self._node[PROP.NZ_CMD].set_double_value(float(load_factor))
        self._node[PROP.THRUST_CMD].set_double_value(float(thrust_N))

    def step(self, n_physics_steps: int = 1) -> None:
        """Advance ``n_physics_steps`` steps of ``1/rate_hz`` s."""
        run = self.fdm.run
        for _ in range(int(n_physics_steps)):
            run()

    def _get(self, name: str) -> float:
        return self._node[name].get_double_value()

    @property
    def t_s(self) -> float:
        return self._get(PROP.SIM_TIME)

    @property
    def pos_m(self) -> np.ndarray:
        return self.plane.enu_from_geodetic(self._get(PROP.LAT), self._get(PROP.LON),
                                            self._get(PROP.H) * FT_M)

    @property
    def vel_mps(self) -> np.ndarray:
        return np.array(ned_to_enu(self._get(PROP.V_N) * FT_M, self._get(PROP.V_E) * FT_M,
                                   self._get(PROP.V_D) * FT_M))

    @property
    def airspeed_mps(self) -> float:
        return self._get(PROP.VT) * FT_M

    @property
    def roll_rad(self) -> float:
        """Euler roll, rad, > 0 right wing down (attitude/phi-rad)."""
        return self._get(PROP.PHI)

    @property
    def bank_rad(self) -> float:
        """Wind-axis bank mu (what the autopilot tracks), rad, > 0 right wing down."""
        return self._get(PROP.MU)

    @property
    def pitch_rad(self) -> float:
        """Euler pitch, rad, nose up > 0."""
        return self._get(PROP.THETA)

    @property
    def yaw_rad(self) -> float:
        """ENU heading chi of the body x axis: pi/2 - psi, wrapped to [-pi, pi)."""
        return chi_from_psi(self._get(PROP.PSI))

    @property
    def alpha_rad(self) -> float:
        return self._get(PROP.ALPHA)

    @property
    def lift_N(self) -> float:
        return self._get(PROP.FWZ) * LBF_N  # JSBSim reports lift positive

    @property
    def drag_N(self) -> float:
        return self._get(PROP.FWX) * LBF_N  # JSBSim reports drag positive

    @property
    def load_factor(self) -> float:
        """(lift + thrust sin(alpha)) / weight_N, from this frame's forces.

        The same quantity as the autopilot's ap/nz-meas, which is computed
        inside the step from the previous frame's forces (one step older).
        """
        return (self.lift_N + self.thrust_N * math.sin(self.alpha_rad)) / self.weight_N

    @property
    def thrust_N(self) -> float:
        return self._get(PROP.THRUST)

    @property
    def rho_kgpm3(self) -> float:
        return self._get(PROP.RHO) * SLUGFT3_KGM3

    def state(self) -> UavState:
        """All of the read-outs at once (each property read once; the same values as
        the individual properties), through the batched read-out of :class:`SwarmIO`."""
        if self._io is None:
            self._io = SwarmIO([self])
        mo, att = self._io.motion(), self._io.attitude()
        return UavState(
            t_s=float(att.t_s[0]), pos_m=mo.pos_m[0], vel_mps=mo.vel_mps[0],
            airspeed_mps=float(mo.airspeed_mps[0]), roll_rad=float(att.roll_rad[0]),
            bank_rad=float(att.bank_rad[0]), pitch_rad=float(att.pitch_rad[0]),
            yaw_rad=float(att.yaw_rad[0]), alpha_rad=float(att.alpha_rad[0]),
            beta_rad=float(att.beta_rad[0]), lift_N=float(att.lift_N[0]),
            drag_N=float(att.drag_N[0]), load_factor=float(att.load_factor[0]),
            thrust_N=float(att.thrust_N[0]))

    def close(self) -> None:
        """Release the FGFDMExec."""
        self.fdm = None  # type: ignore[assignment]
        self._node = {}
        self._io = None

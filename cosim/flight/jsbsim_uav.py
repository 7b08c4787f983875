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

Frames and units
----------------
SI everywhere (m, s, rad, N, kg). The local frame is the one of
:mod:`cosim.plants.base`: ``x`` east, ``y`` north, ``z`` up, origin at the
reference point ``(ref_lat_deg, ref_lon_deg)`` on the WGS84 ellipsoid (height
0). Heading ``chi`` is measured from +x (east) towards +y (north),
counter-clockwise; JSBSim's true heading ``psi`` (from north, clockwise) is
``psi = pi/2 - chi``.

Signs of the bank and roll: aerospace, as JSBSim (right wing down > 0, so a
positive bank turns towards -chi, clockwise seen from above); pitch nose up
> 0; only the yaw is converted (to the ENU heading chi). The project's
point-mass model (:mod:`cosim.flight.pointmass`, :mod:`cosim.flight.fbl`)
uses the opposite bank sign (> 0 towards +chi): its phi is ``-bank_rad``
here (the plant adapter flips it). The bank the autopilot tracks is the
wind-axis bank mu (lift vector about the air velocity, ``bank_rad``), which
is the point-mass model's phi up to the sign; it differs from the Euler roll
``roll_rad`` by ~0.1 deg at 45 deg bank and alpha 0.055 rad.

ENU <-> geodetic is a flat-earth (local tangent plane) conversion about the
reference point, with the WGS84 radii of curvature at the reference latitude
``lat0``::

    R_N = a / sqrt(1 - e2 sin^2 lat0)          (prime vertical)
    R_M = a (1 - e2) / (1 - e2 sin^2 lat0)^1.5 (meridian)
    x = (lon - lon0) * R_N * cos(lat0)
    y = (lat - lat0) * R_M
    z = h                     (JSBSim position/h-sl-ft, metres above the ellipsoid)

with geodetic latitude (``position/lat-geod-rad``) and longitude
(``position/long-gc-rad``); the inverse is used for the initial position.
The scale error of this plane is about h/R (1.6e-5 at 100 m) plus the
curvature term d^2/(2R) in z (0.08 m at 1 km from the origin); it is the same
for every UAV, so inter-agent distances are affected at the 1e-5 level.
Velocities are JSBSim's Earth-relative NED ground velocity rotated to ENU.
JSBSim itself integrates the full rotating, ellipsoidal Earth.

Trim
----
The constructor trims in straight, wings-level, level flight (relative to
the air mass) with its own Newton solver instead of JSBSim's built-in trim:
unknowns alpha, elevator bias (``ap/elevator-trim-rad``) and thrust; residuals
the body accelerations udot, wdot, qdot as computed by JSBSim itself
(``reset_to_initial_conditions`` with the autopilot integrators held at
zero). The requested ground speed and course ``chi`` are converted to an air
velocity with the horizontal wind; a vertical wind, and turbulence, are
applied after the trim.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numba
import numpy as np

os.environ.setdefault("JSBSIM_DEBUG", "0")  # silence JSBSim's banner
import jsbsim  # noqa: E402

__all__ = ["JsbsimUav", "UavState", "SwarmMotion", "SwarmAttitude", "SwarmIO", "TrimResult",
           "PROP", "REPO_ROOT"]

from cosim.flight.params import REPO_ROOT, aircraft_root  # noqa: E402


# Unit conversions (exact definitions).
FT_M = 0.3048
LBF_N = 4.4482216152605
G0_MPS2 = 9.80665  # standard gravity (JSBSim's lbm -> lbf)
SLUGFT3_KGM3 = 14.59390293720636 / FT_M**3

# WGS84
WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3


class PROP:
    """Every JSBSim property name used by this module (one place)."""

    # autopilot command interface (aircraft/<model>/Systems/autopilot.xml)
    BANK_CMD = "ap/bank-cmd-rad"
    NZ_CMD = "ap/nz-cmd"
    THRUST_CMD = "ap/thrust-cmd-N"
    ELEV_TRIM = "ap/elevator-trim-rad"
    INT_RESET = "ap/integrator-reset"
    NZ_MEAS = "ap/nz-meas"
    MU = "ap/mu-rad"
    THRUST = "fcs/thrust-N"
    MOTOR_STATE = "fcs/motor-lag/initial-integrator-value"  # sets the lag's state
    ELEV_POS = "fcs/elevator-pos-rad"
    ELEV_CMD = "fcs/elevator-cmd-rad"
    AIL_CMD = "fcs/aileron-cmd-rad"
    RUD_CMD = "fcs/rudder-cmd-rad"
    THRUST_CMD_FCS = "fcs/thrust-cmd-N"  # autopilot output, motor input
    THRUST_CMD_SAT = "fcs/thrust-cmd-sat-N"
    AIL_POS = "fcs/left-aileron-pos-rad"
    RUD_POS = "fcs/rudder-pos-rad"
    # initial conditions
    IC_LAT = "ic/lat-geod-rad"
    IC_LON = "ic/long-gc-rad"
    IC_H = "ic/h-sl-ft"
    IC_TERRAIN = "ic/terrain-elevation-ft"
    IC_PHI = "ic/phi-rad"
    IC_THETA = "ic/theta-rad"
    IC_PSI = "ic/psi-true-rad"
    IC_VN = "ic/vn-fps"
    IC_VE = "ic/ve-fps"
    IC_VD = "ic/vd-fps"
    IC_WIND_MAG = "ic/vw-mag-fps"
    IC_WIND_DIR = "ic/vw-dir-deg"
    # state
    LAT = "position/lat-geod-rad"
    LON = "position/long-gc-rad"
    H = "position/h-sl-ft"
    V_N = "velocities/v-north-fps"
    V_E = "velocities/v-east-fps"
    V_D = "velocities/v-down-fps"
    VT = "velocities/vt-fps"
    P = "velocities/p-rad_sec"
    Q = "velocities/q-rad_sec"
    R = "velocities/r-rad_sec"
    PHI = "attitude/phi-rad"
    THETA = "attitude/theta-rad"
    PSI = "attitude/psi-rad"
    ALPHA = "aero/alpha-rad"
    BETA = "aero/beta-rad"
    FWX = "forces/fwx-aero-lbs"
    FWZ = "forces/fwz-aero-lbs"
    UDOT = "accelerations/udot-ft_sec2"
    VDOT = "accelerations/vdot-ft_sec2"
    WDOT = "accelerations/wdot-ft_sec2"
    PDOT = "accelerations/pdot-rad_sec2"
    QDOT = "accelerations/qdot-rad_sec2"
    RDOT = "accelerations/rdot-rad_sec2"
    RHO = "atmosphere/rho-slugs_ft3"
    MASS_W = "inertia/weight-lbs"
    SIM_TIME = "simulation/sim-time-sec"
    # wind and turbulence
    WIND_N = "atmosphere/wind-north-fps"
    WIND_E = "atmosphere/wind-east-fps"
    WIND_D = "atmosphere/wind-down-fps"
    TURB_TYPE = "atmosphere/turb-type"
    TURB_W20 = "atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"
    TURB_SEV = "atmosphere/turbulence/milspec/severity"
    SEED_ATM = "atmosphere/randomseed"
    SEED_SIM = "simulation/randomseed"


# FGFDMExec::ResetToInitialConditions mode flag (FGFDMExec.h)
_DONT_EXECUTE_RUN_IC = 0x2

TURB_MILSPEC_DRYDEN = 3  # JSBSim atmosphere/turb-type: MIL-F-8785C / MIL-HDBK-1797 Dryden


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


@dataclass
class TrimResult:
    """Straight-and-level trim found by :meth:`JsbsimUav.trim`."""

    airspeed_mps: float
    alpha_rad: float
    elevator_rad: float  # total elevator deflection
    elevator_bias_rad: float  # ap/elevator-trim-rad
    thrust_N: float
    residual: np.ndarray  # (udot m/s^2, wdot m/s^2, qdot rad/s^2) at the solution
    iterations: int


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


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
    alt_m : initial altitude above the ellipsoid, m (default 100).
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

    Attributes
    ----------
    mass_kg, weight_N : mass and standard weight m g0; the autopilot's load
        factor is (lift + thrust sin(alpha)) / weight_N.
    trim_result : the :class:`TrimResult` of the initial trim.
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
    ) -> None:
        self.model = model
        self.root_dir = Path(root_dir) if root_dir is not None else aircraft_root()
        self.rate_hz = float(rate_hz)
        self.dt_s = 1.0 / self.rate_hz

        pos = [float(v) for v in pos_enu_m]
        if len(pos) == 3:
            if alt_m is not None:
                raise ValueError("give the altitude either as pos_enu_m[2] or as alt_m, not both")
            alt_m = pos[2]
        elif len(pos) != 2:
            raise ValueError(f"pos_enu_m must have 2 or 3 components, got {len(pos)}")
        if alt_m is None:
            alt_m = 100.0

        self._lat0 = math.radians(ref_lat_deg)
        self._lon0 = math.radians(ref_lon_deg)
        s2 = math.sin(self._lat0) ** 2
        self._r_n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
        self._r_m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2) ** 1.5
        self._r_e_cos = self._r_n * math.cos(self._lat0)

        fdm = jsbsim.FGFDMExec(str(self.root_dir))
        fdm.set_debug_level(0)
        fdm.disable_output()
        if not fdm.load_model(model):
            raise RuntimeError(f"JSBSim could not load model {model!r} from {self.root_dir}")
        fdm.set_dt(self.dt_s)
        self.fdm = fdm
        pm = fdm.get_property_manager()
        self._node = {name: pm.get_node(name) for name in _STATE_PROPS}
        self._io = None  # SwarmIO([self]), made by the first state()
        self._n_bank = pm.get_node(PROP.BANK_CMD)
        self._n_nz = pm.get_node(PROP.NZ_CMD)
        self._n_thrust = pm.get_node(PROP.THRUST_CMD)
        fdm.run_ic()  # mass properties are evaluated by the first run
        self.weight_N = fdm[PROP.MASS_W] * LBF_N
        self.mass_kg = self.weight_N / G0_MPS2

        # Initial condition: position, then the trim in the air mass.
        wn, we, wd = (float(v) for v in wind_ned_mps)
        self.wind_ned_mps = np.array([wn, we, wd])
        vg_e = speed_mps * math.cos(chi_rad)
        vg_n = speed_mps * math.sin(chi_rad)
        va_n, va_e = vg_n - wn, vg_e - we
        airspeed = math.hypot(va_n, va_e)
        if airspeed < 1.0:
            raise ValueError("ground speed minus wind gives an airspeed below 1 m/s")
        psi = math.atan2(va_e, va_n)  # true heading of the air velocity
        self._ic = dict(
            lat=self._lat0 + pos[1] / self._r_m,
            lon=self._lon0 + pos[0] / self._r_e_cos,
            h_ft=alt_m / FT_M,
            psi=psi,
            wind_n=wn,
            wind_e=we,
        )
        self.trim_result = self.trim(airspeed)

        # After the trim: vertical wind and turbulence (not part of the trim).
        if wd != 0.0:
            fdm[PROP.WIND_D] = wd / FT_M
        if seed is not None:
            fdm[PROP.SEED_ATM] = int(seed)
            fdm[PROP.SEED_SIM] = int(seed)
        if turb_severity:
            fdm[PROP.TURB_TYPE] = TURB_MILSPEC_DRYDEN
            fdm[PROP.TURB_W20] = turb_wind20_mps / FT_M
            fdm[PROP.TURB_SEV] = int(turb_severity)
        self.set_command(0.0, 1.0, self.trim_result.thrust_N)

    # ------------------------------------------------------------------ trim
    def _apply_ic(self, airspeed_mps: float, alpha: float) -> None:
        """Level, wings-level IC in the air mass: attitude, then the NED ground velocity.

        JSBSim's airspeed/alpha IC setters interact with a wind in an
        order-dependent way; Euler angles plus the Earth-relative NED velocity
        (air velocity + wind) followed by the wind are unambiguous (checked:
        the resulting vt, alpha, beta, gamma are the requested ones).
        """
        fdm, ic = self.fdm, self._ic
        psi = ic["psi"]
        wn, we = ic["wind_n"], ic["wind_e"]
        fdm[PROP.IC_TERRAIN] = 0.0
        fdm[PROP.IC_LAT] = ic["lat"]
        fdm[PROP.IC_LON] = ic["lon"]
        fdm[PROP.IC_H] = ic["h_ft"]
        fdm[PROP.IC_PHI] = 0.0
        fdm[PROP.IC_THETA] = alpha  # level flight: theta = alpha (gamma = 0, beta = 0)
        fdm[PROP.IC_PSI] = psi
        fdm[PROP.IC_VN] = (airspeed_mps * math.cos(psi) + wn) / FT_M
        fdm[PROP.IC_VE] = (airspeed_mps * math.sin(psi) + we) / FT_M
        fdm[PROP.IC_VD] = 0.0
        wmag = math.hypot(wn, we)
        fdm[PROP.IC_WIND_MAG] = wmag / FT_M
        # JSBSim 1.3: ic/vw-dir-deg is the direction the air moves TOWARDS
        # (measured here; trim() checks the resulting wind-north/east)
        fdm[PROP.IC_WIND_DIR] = math.degrees(math.atan2(we, wn)) % 360.0 if wmag > 0 else 0.0

    def _residual(self, airspeed_mps: float, x: np.ndarray) -> np.ndarray:
        alpha, bias, thrust = x
        fdm = self.fdm
        # Re-initialise every model (filters, integrators) without running the
        # IC yet: that also zeroes the XML-declared ap/* properties, so they
        # are written afterwards, then run_ic() evaluates the derivatives.
        fdm.reset_to_initial_conditions(_DONT_EXECUTE_RUN_IC)
        self._apply_ic(airspeed_mps, alpha)
        fdm[PROP.BANK_CMD] = 0.0
        fdm[PROP.NZ_CMD] = 1.0
        fdm[PROP.ELEV_TRIM] = bias
        fdm[PROP.THRUST_CMD] = thrust
        fdm[PROP.THRUST] = thrust
        fdm[PROP.MOTOR_STATE] = thrust
        fdm[PROP.INT_RESET] = 1.0
        fdm.run_ic()
        return np.array(
            [fdm[PROP.UDOT] * FT_M, fdm[PROP.WDOT] * FT_M, fdm[PROP.QDOT]]
        )

    def trim(self, airspeed_mps: float, tol: float = 1e-7, max_iter: int = 20) -> TrimResult:
        """Trim in straight level flight at ``airspeed_mps`` and (re)start there.

        Newton iteration on (alpha, elevator bias, thrust) with a finite-
        difference Jacobian; the residual is JSBSim's own (udot, wdot, qdot).
        Leaves the simulation at t = 0 in the trimmed state with the
        integrators released.
        """
        x = np.array([0.03, 0.0, 15.0])
        steps = np.array([1e-5, 1e-5, 1e-3])
        r = self._residual(airspeed_mps, x)
        it = 0
        for it in range(1, max_iter + 1):
            jac = np.empty((3, 3))
            for j in range(3):
                xp = x.copy()
                xp[j] += steps[j]
                jac[:, j] = (self._residual(airspeed_mps, xp) - r) / steps[j]
            try:
                dx = np.linalg.solve(jac, -r)
            except np.linalg.LinAlgError:
                raise RuntimeError(
                    f"cannot trim at {airspeed_mps:.2f} m/s: singular Jacobian at alpha "
                    f"{x[0]:.4f} rad (a control at its limit: below the 1-g stall speed?)"
                ) from None
            dx[0] = max(-0.05, min(0.05, dx[0]))
            x = x + dx
            r = self._residual(airspeed_mps, x)
            if np.max(np.abs(r)) < tol:
                break
        else:
            raise RuntimeError(
                f"trim at {airspeed_mps} m/s did not converge: residual {r} at {x}"
            )
        fdm = self.fdm
        w_n, w_e = fdm[PROP.WIND_N] * FT_M, fdm[PROP.WIND_E] * FT_M
        if abs(w_n - self._ic["wind_n"]) > 1e-6 or abs(w_e - self._ic["wind_e"]) > 1e-6:
            raise RuntimeError(
                f"JSBSim wind ({w_n:.3f}, {w_e:.3f}) differs from the requested "
                f"({self._ic['wind_n']:.3f}, {self._ic['wind_e']:.3f}) m/s (IC convention)"
            )
        if abs(fdm[PROP.VT] * FT_M - airspeed_mps) > 1e-6 or abs(fdm[PROP.ALPHA] - x[0]) > 1e-9:
            raise RuntimeError(
                f"JSBSim IC gives airspeed {fdm[PROP.VT] * FT_M:.6f} m/s, alpha "
                f"{fdm[PROP.ALPHA]:.6f} rad; requested {airspeed_mps:.6f}, {x[0]:.6f}"
            )
        saturated = []
        if abs(fdm[PROP.THRUST_CMD_SAT] - x[2]) > 1e-9:
            saturated.append(f"thrust {x[2]:.2f} N outside the motor's range")
        if abs(fdm[PROP.ELEV_CMD] - fdm[PROP.ELEV_POS]) > 1e-12:
            saturated.append(f"elevator {fdm[PROP.ELEV_CMD]:.4f} rad beyond its limit")
        if saturated:
            raise RuntimeError(f"cannot trim at {airspeed_mps:.2f} m/s: {'; '.join(saturated)}")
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

    # ------------------------------------------------------------- interface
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
        self._n_bank.set_double_value(float(bank_rad))
        self._n_nz.set_double_value(float(load_factor))
        self._n_thrust.set_double_value(float(thrust_N))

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
        lat, lon = self._get(PROP.LAT), self._get(PROP.LON)
        return np.array(
            [
                _wrap_pi(lon - self._lon0) * self._r_e_cos,
                (lat - self._lat0) * self._r_m,
                self._get(PROP.H) * FT_M,
            ]
        )

    @property
    def vel_mps(self) -> np.ndarray:
        return np.array(
            [self._get(PROP.V_E) * FT_M, self._get(PROP.V_N) * FT_M, -self._get(PROP.V_D) * FT_M]
        )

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
        return _wrap_pi(0.5 * math.pi - self._get(PROP.PSI))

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
    of :class:`UavState` (roll_rad, bank_rad, pitch_rad, yaw_rad, alpha_rad,
    beta_rad, lift_N, drag_N, load_factor, thrust_N) plus the simulation time t_s."""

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
def _motion_enu(g, lat0, lon0, r_m, r_e_cos):
    """Raw JSBSim values to the local ENU frame (the conversion of :meth:`JsbsimUav.state`).

    ``g``: (7 N,) the :data:`_MOTION_PROPS` of UAV 0, then UAV 1, ... (rad, ft,
    ft/s); lat0, lon0, r_m, r_e_cos: (N,) each UAV's frame origin and radii.
    Returns pos_m (N, 3), vel_mps (N, 3) ENU and the airspeed (N,), m/s.
    Compiled: as ~15 numpy operations on (N,) arrays it was ~30 us a period.
    """
    n = lat0.shape[0]
    pos = np.empty((n, 3))
    vel = np.empty((n, 3))
    vt = np.empty(n)
    for i in range(n):
        k = 7 * i   # lat, lon, h, v_n, v_e, v_d, vt
        pos[i, 0] = ((g[k + 1] - lon0[i] + math.pi) % (2.0 * math.pi) - math.pi) * r_e_cos[i]
        pos[i, 1] = (g[k] - lat0[i]) * r_m[i]
        pos[i, 2] = g[k + 2] * FT_M
        vel[i, 0] = g[k + 4] * FT_M
        vel[i, 1] = g[k + 3] * FT_M
        vel[i, 2] = -g[k + 5] * FT_M
        vt[i] = g[k + 6] * FT_M
    return pos, vel, vt


#: JSBSim properties of SwarmIO.motion() and SwarmIO.attitude(), in their order
_MOTION_PROPS = (PROP.LAT, PROP.LON, PROP.H, PROP.V_N, PROP.V_E, PROP.V_D, PROP.VT)
_ATTITUDE_PROPS = (PROP.SIM_TIME, PROP.PHI, PROP.THETA, PROP.PSI, PROP.ALPHA, PROP.BETA,
                   PROP.FWX, PROP.FWZ, PROP.MU, PROP.THRUST)


class SwarmIO:
    """Batched access to N :class:`JsbsimUav`: commands, stepping and read-out.

    Equivalent to calling :meth:`JsbsimUav.set_command`, :meth:`JsbsimUav.step`
    and :meth:`JsbsimUav.state` on each UAV (the same commands and steps; the
    read-out equal to rounding, as numpy's and math's sin may differ in the last
    bit), with the per-call Python work hoisted out of the control loop: the
    property nodes' bound getters and setters are collected once, and the unit
    and frame conversions are done on (N,) arrays. The read-out is split in two,
    :meth:`motion` (what the flight computer needs every period) and
    :meth:`attitude` (for telemetry, at its rate): reading a JSBSim property
    from Python costs about as much as a tenth of a physics step.
    """

    def __init__(self, uavs: Sequence[JsbsimUav]) -> None:
        self.uavs = list(uavs)
        self.n = len(self.uavs)
        self._get_motion = [u._node[p].get_double_value for u in self.uavs for p in _MOTION_PROPS]
        self._get_att = [u._node[p].get_double_value for u in self.uavs for p in _ATTITUDE_PROPS]
        self._set = [(u._n_bank.set_double_value, u._n_nz.set_double_value,
                      u._n_thrust.set_double_value, u.fdm.run) for u in self.uavs]
        self._lat0 = np.array([u._lat0 for u in self.uavs])
        self._lon0 = np.array([u._lon0 for u in self.uavs])
        self._r_m = np.array([u._r_m for u in self.uavs])
        self._r_e_cos = np.array([u._r_e_cos for u in self.uavs])
        self._weight_N = np.array([u.weight_N for u in self.uavs])

    def command_and_step(self, bank_rad, load_factor, thrust_N, n_physics_steps: int) -> None:
        """Write each UAV's inner-loop set-points ((N,) each, as in
        :meth:`JsbsimUav.set_command`), then run ``n_physics_steps`` physics
        steps of each UAV in turn."""
        k = int(n_physics_steps)
        for (sb, sn, st, run), b, nz, t in zip(self._set, np.asarray(bank_rad, float).tolist(),
                                               np.asarray(load_factor, float).tolist(),
                                               np.asarray(thrust_N, float).tolist()):
            sb(b)
            sn(nz)
            st(t)
            for _ in range(k):
                run()

    def motion(self) -> SwarmMotion:
        """Every UAV's position, ground velocity and airspeed."""
        g = np.array([f() for f in self._get_motion])
        pos, vel, vt = _motion_enu(g, self._lat0, self._lon0, self._r_m, self._r_e_cos)
        return SwarmMotion(pos_m=pos, vel_mps=vel, airspeed_mps=vt)

    def attitude(self) -> SwarmAttitude:
        """Every UAV's attitude, aerodynamic angles and forces."""
        g = np.array([f() for f in self._get_att]).reshape(self.n, len(_ATTITUDE_PROPS))
        t, phi, theta, psi, alpha, beta, fwx, fwz, mu, thrust = g.T
        lift = fwz * LBF_N
        return SwarmAttitude(
            t_s=t, roll_rad=phi, bank_rad=mu, pitch_rad=theta,
            yaw_rad=(0.5 * math.pi - psi + math.pi) % (2.0 * math.pi) - math.pi,
            alpha_rad=alpha, beta_rad=beta, lift_N=lift, drag_N=fwx * LBF_N,
            load_factor=(lift + thrust * np.sin(alpha)) / self._weight_N, thrust_N=thrust)


_STATE_PROPS = (
    PROP.SIM_TIME, PROP.LAT, PROP.LON, PROP.H, PROP.V_N, PROP.V_E, PROP.V_D, PROP.VT,
    PROP.PHI, PROP.THETA, PROP.PSI, PROP.ALPHA, PROP.BETA, PROP.FWX, PROP.FWZ,
    PROP.NZ_MEAS, PROP.MU, PROP.THRUST, PROP.RHO,
)

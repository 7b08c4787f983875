"""The aircraft plants of a scenario: ``make_plant(kind, sc, init, dt_s)``.

``cosim.run`` calls :func:`make_plant` for ``--plant pointmass`` and
``--plant jsbsim``:

* ``pointmass``: a :class:`cosim.plants.pointmass.PointMassPlant` (the Menon
  point-mass model [Me99] with the FBL flight computer at every physics substep).
* ``jsbsim``: a :class:`JsbsimPlant` of N :class:`cosim.flight.jsbsim_uav.JsbsimUav`
  (6-DOF JSBSim with the model's own inner loops), with the same FBL layer
  turning the desired acceleration into (bank, load factor L/(m g), thrust)
  once per control period.

What is taken from the scenario
-------------------------------
* aircraft parameters of the point-mass model / of the FBL layer: the file
  ``[flight].params`` (relative to the scenario file's directory), else
  ``aircraft/<[flight].aircraft>/params.toml`` under the repository root;
* the physics rate ``[flight].physics_rate_hz`` (must be an integer multiple of
  the control rate);
* the altitude ``[initial].altitude_m`` (held by the altitude loop in 2-D);
* initial horizontal positions, ground speeds and headings from ``init``
  (:class:`cosim.config.initial.InitialState`), flight-path angle 0 (paper);
* in 3-D (``[scenario].dim = 3``) each UAV starts at ``[initial].altitude_m`` + its z
  and the altitude channel is a flocking coordinate: both plants invert the full
  (N, 3) desired acceleration with the flight-path angle
  (:meth:`cosim.flight.fbl.FeedbackLinearisation.full`, no altitude hold), and
  :class:`AltitudeOrigin` reports positions in the scenario's frame, z = altitude -
  ``[initial].altitude_m`` (the extra ``alt_m`` is the altitude);
* ``[flight].wind_ne_mps`` and ``[flight].turbulence`` (JSBSim only: the
  point-mass model has no air mass, so a non-zero wind or any turbulence is
  refused for it rather than silently ignored).
* ``[flight].accel_limit_mps2`` (optional, default none): the flight
  computer's command limiter, see :class:`CommandLimiter`.

Frame: local ENU, heading from +x (east) towards +y (north), as in
:mod:`cosim.plants.base`. The FBL bank angle is positive turning towards +chi
(left); JSBSim's roll and bank command are positive right wing down, so the
JSBSim command is the negative of the FBL bank.
"""
from __future__ import annotations

import contextlib
import math
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np

from cosim.errors import ScenarioError, SimulationError
from cosim.flight import pointmass as pm
from cosim.flight.fbl import FeedbackLinearisation, inverse_kernel
from cosim.flight.params import G_MPS2, AircraftParams, aircraft_root
from cosim.plants.base import PlantState, PlantWrapper
from cosim.plants.pointmass import PointMassPlant, substeps_per_period

__all__ = ["TURBULENCE_SEVERITY", "AltitudeOrigin", "CommandLimiter", "JsbsimPlant",
           "geodetic_origin", "make_plant", "params_path"]

#: [flight].turbulence -> (JSBSim MIL-spec severity index, wind at 20 ft AGL, m/s).
#: JSBSim's milspec severity index selects a probability of exceedance of the
#: MIL-F-8785C / Yeager tables: 3 = 1e-2 ("light"), 4 = 1e-3 ("moderate"),
#: 6 = 1e-5 ("severe"); W20 = 15, 30, 45 kt for the low-altitude model.
#: The turbulence seed of UAV k is the run's seed * 1000 + k (see make_plant).
TURBULENCE_SEVERITY = {"none": (0, 0.0), "light": (3, 7.7), "moderate": (4, 15.4),
                       "severe": (6, 23.2)}


def params_path(sc) -> Path:
    """The aircraft-parameter TOML file the scenario asks for (see the module docstring)."""
    fl = sc["flight"] or {}
    rel = fl.get("params")
    if rel:
        p = Path(rel)
        if not p.is_absolute():
            p = Path(sc.path).resolve().parent / p
        return p
    try:
        root = aircraft_root()
    except FileNotFoundError as exc:
        raise ScenarioError(f"{sc.path}: {exc}") from None
    return root / "aircraft" / fl.get("aircraft", "aerosonde_uav") / "params.toml"


def _load_params(sc) -> AircraftParams:
    p = params_path(sc)
    if not p.is_file():
        raise ScenarioError(f"{sc.path}: aircraft parameters {p} not found: set [flight].params "
                            "to a params TOML (relative to the scenario file)")
    return AircraftParams.from_toml(p)


def _flight(sc) -> dict:
    return sc.section("flight")


def _wind_ne(sc, fl) -> tuple[float, float]:
    w = fl.get("wind_ne_mps")
    if w is None:
        return 0.0, 0.0
    try:
        wn, we = (float(x) for x in w)
    except (TypeError, ValueError):
        raise ScenarioError(f"{sc.path}: [flight].wind_ne_mps: expected [north, east] in m/s, "
                            f"got {w!r}") from None
    return wn, we


def make_plant(kind: str, sc, init, dt_s: float, *, seed: int | None = None, uav_ids=None):
    """Build the ``kind`` ("pointmass" or "jsbsim", :data:`AIRCRAFT`) plant for scenario
    ``sc``: the aircraft behind :class:`AltitudeOrigin` (3-D) and the flight computer's
    :class:`CommandLimiter`.

    ``seed``: the run's seed (``cosim run --seed``; default the scenario's); the
    JSBSim turbulence of UAV ``k`` is seeded with ``seed * 1000 + k``, ``k`` from
    ``uav_ids`` (default 0..N-1; a plant process of one UAV passes its id), so
    that the same seed gives the same gusts in-process and over UDP.

    Raises
    ------
    cosim.errors.ScenarioError
        On a bad or missing parameter file, a physics rate that does not divide
        into the control period, an initial speed outside the envelope, wind or
        turbulence asked of the point-mass plant, or a JSBSim plant that cannot
        be built.
    """
    build = AIRCRAFT.get(kind)
    if build is None:
        raise ScenarioError(f"unknown aircraft plant {kind!r} (known: {', '.join(AIRCRAFT)})")
    fl = _flight(sc)
    alt = sc.initial.altitude_m
    if seed is None:
        seed = sc.scenario.seed
    plant = build(sc, init, dt_s, fl, int(seed), uav_ids)
    if sc.dim == 3:
        plant = AltitudeOrigin(plant, alt)
    lim = fl.get("accel_limit_mps2")
    if lim is None:
        return plant
    if not lim > 0:
        plant.close()
        raise ScenarioError(f"{sc.path}: [flight].accel_limit_mps2 must be > 0, got {lim}")
    return CommandLimiter(plant, lim)


def _point_mass(sc, init, dt_s, fl, seed, uav_ids):
    """The Menon point-mass aircraft (no air mass: no wind, no turbulence)."""
    wn, we = _wind_ne(sc, fl)
    if wn or we or fl["turbulence"] != "none":
        raise ScenarioError(f"{sc.path}: the point-mass plant has no air mass: "
                            "[flight].wind_ne_mps must be zero and [flight].turbulence "
                            "'none' (use --plant jsbsim)")
    # 3-D: the altitude channel is a flocking coordinate (the full inverse with the
    # flight-path angle), each UAV starting at [initial].altitude_m + its z
    alt_m = _altitudes(sc, init, sc.initial.altitude_m)
    return PointMassPlant(_load_params(sc), pos_m=init.pos_m[:, :2],
                          ground_speed_mps=init.speed_mps, heading_rad=init.heading_rad,
                          alt_m=alt_m, dt_s=dt_s, physics_rate_hz=fl["physics_rate_hz"],
                          dim=sc.dim)


def _jsbsim(sc, init, dt_s, fl, seed, uav_ids):
    """N JSBSim aircraft behind the FBL layer, at the scenario's geodetic origin."""
    try:
        from cosim.flight.jsbsim_uav import JsbsimUav  # noqa: F401
    except Exception as exc:  # noqa: BLE001 - any failure means: not available
        raise ScenarioError(f"jsbsim plant not available yet: cannot import "
                            f"cosim.flight.jsbsim_uav ({type(exc).__name__}: {exc})") from None
    sev, w20 = TURBULENCE_SEVERITY[fl["turbulence"]]
    return JsbsimPlant(_load_params(sc), model=fl["aircraft"], pos_m=init.pos_m[:, :2],
                       ground_speed_mps=init.speed_mps, heading_rad=init.heading_rad,
                       alt_m=_altitudes(sc, init, sc.initial.altitude_m), dt_s=dt_s,
                       physics_rate_hz=fl["physics_rate_hz"], wind_ne_mps=_wind_ne(sc, fl),
                       turb_severity=sev, turb_wind20_mps=w20, seed=seed, uav_ids=uav_ids,
                       dim=sc.dim, origin=geodetic_origin(sc))


#: the aircraft models by plant name (the plant table, cosim.plants.registry, names them)
AIRCRAFT = {"pointmass": _point_mass, "jsbsim": _jsbsim}


def geodetic_origin(sc) -> tuple[float, float, float]:
    """(lat deg, lon deg, height m above the WGS-84 ellipsoid) of the scenario's local
    frame: ``[initial].origin_lat_deg``, ``origin_lon_deg``, ``origin_alt_m``."""
    ini = sc.initial
    return (float(ini.origin_lat_deg), float(ini.origin_lon_deg), float(ini.origin_alt_m))


def _altitudes(sc, init, alt_m: float):
    """Each UAV's initial altitude, m: ``[initial].altitude_m`` in 2-D (held there), and
    ``[initial].altitude_m`` + its z in 3-D, (N,)."""
    return alt_m if sc.dim == 2 else alt_m + init.pos_m[:, 2]


class AltitudeOrigin(PlantWrapper):
    r"""A 3-D aircraft plant seen in the scenario's frame: z = altitude - ``z0_m``.

    The aircraft plants integrate, and report, the altitude itself (the point-mass
    model's h, JSBSim's height above the ellipsoid); the scenario's positions, the
    controllers, the telemetry's ``z_m`` and summary.json speak the local ENU frame of
    :mod:`cosim.plants.base`, whose origin is the reference point at
    ``[initial].altitude_m`` (``z0_m``): a UAV at z = 5 m flies at altitude_m + 5 m.
    This adapter subtracts ``z0_m`` from the positions' z column; the velocities and
    the per-UAV extras pass unchanged (``alt_m`` stays the altitude, m).
    """

    def __init__(self, plant, z0_m: float) -> None:
        self._plant = plant
        self.z0_m = float(z0_m)
        self.n_agents, self.dim = plant.n_agents, plant.dim

    def state(self, extra: bool = True) -> PlantState:
        st = self._plant.state(extra)
        st.pos_m[:, 2] -= self.z0_m   # the plants hand out copies
        return st

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        self._plant.step(accel_cmd_mps2)


class CommandLimiter(PlantWrapper):
    r"""The flight computer's command limiter in front of an aircraft plant.

    Each aircraft's commanded horizontal acceleration is clipped to a norm of
    ``limit_mps2``, its direction kept, before the plant (and so its FBL layer)
    sees it:

    .. math:: u' = u \min(1, a_{lim} / |u|)

    Why: the flocking laws can ask for accelerations of 1e5-1e7 m/s^2 (the
    bounded potential (E1) at the sensing radius, the malicious agent's
    repulsion). The FBL layer (cosim.flight.fbl) puts the along-track demand A
    into the vertical-plane lift demand B = (u_h + g) cos(gamma) - A sin(gamma);
    with |A| ~ 1e7 any small flight-path angle makes B < 0, which the layer flies
    ballistically (L = 0), and the aircraft does not recover (measured:
    flight_13uav seed 5 without the limiter, two Layer-3 aircraft dive to
    -4 km while the planar metrics say "contained"). Clipping the norm keeps
    |A sin(gamma)| small against g. Limited periods are counted per aircraft
    under ``accel_limit`` (one per control period in which it bit).
    """

    def __init__(self, plant, limit_mps2: float) -> None:
        self._plant = plant
        self.limit_mps2 = float(limit_mps2)
        self.n_agents, self.dim = plant.n_agents, plant.dim
        self._count = np.zeros(self.n_agents, dtype=np.int64)

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        a = np.ascontiguousarray(accel_cmd_mps2, dtype=float)
        if a.shape != (self.n_agents, self.dim):
            raise ValueError(f"accel_cmd_mps2 must have shape ({self.n_agents}, {self.dim}), "
                             f"got {a.shape}")
        self._plant.step(_limit_rows(a, self.limit_mps2, self._count))

    def counters(self) -> dict[str, list[int]]:
        out = dict(self._plant.counters())
        out["accel_limit"] = [int(x) for x in self._count]
        return out


@numba.njit(cache=True, nogil=True)
def _limit_rows(a, limit_mps2, count):
    """:class:`CommandLimiter`'s clip, compiled: a copy of ``a`` (N, m) with each row whose
    norm (its squares summed in component order) exceeds ``limit_mps2`` scaled to that
    norm, ``count[i] += 1`` for each such row; a row with a NaN stays NaN."""
    out = a.copy()
    for i in range(a.shape[0]):
        s2 = 0.0
        for c in range(a.shape[1]):
            s2 += a[i, c] * a[i, c]
        norm = math.sqrt(s2)
        if norm > limit_mps2:
            count[i] += 1
            f = limit_mps2 / norm   # < 1: norm > limit_mps2 >= 0
            for c in range(a.shape[1]):
                out[i, c] = a[i, c] * f
    return out


@numba.njit(cache=True, nogil=True)
def _point_mass_state(pos_m, vel_mps, airspeed_mps):
    """The JsbsimPlant's (N, 6) point-mass state from the ENU measurement (N, 3) each
    and the airspeed (N,); and whether V > 0 and |gamma| < pi/2 - 1e-6 for all.
    Compiled: as ~12 numpy operations it was ~10 us a period."""
    n = pos_m.shape[0]
    x = np.empty((n, 6))
    ok = True
    for i in range(n):
        vx, vy, vz = vel_mps[i, 0], vel_mps[i, 1], vel_mps[i, 2]
        x[i, pm.IX] = pos_m[i, 0]
        x[i, pm.IY] = pos_m[i, 1]
        x[i, pm.IH] = pos_m[i, 2]
        x[i, pm.IV] = airspeed_mps[i]
        x[i, pm.ICHI] = math.atan2(vy, vx)
        x[i, pm.IGAMMA] = math.atan2(vz, max(math.hypot(vx, vy), 1e-6))
        if not (airspeed_mps[i] > 0.0 and abs(x[i, pm.IGAMMA]) < 0.5 * math.pi - 1e-6):
            ok = False
    return x, ok


@numba.njit(cache=True, nogil=True)
def _flight_computer(a, pos_m, vel_mps, airspeed_mps, alt_ref_m, planar, k, mg_N, counts):
    """The JSBSim plant's control period up to the JSBSim commands, compiled as one call:
    the command's finiteness, the point-mass state of the measurement and its FBL domain
    (:func:`_point_mass_state`), the inverse (:data:`cosim.flight.fbl.inverse_kernel`, in
    the planar mode with ``alt_ref_m`` or the full one), the saturation counts
    (``counts`` (6, N) += bits) and the load factor lift / ``mg_N``.

    ``a``: (N, 2) planar or (N, 3) full command, m/s^2; ``k``: the layer's constants
    (:meth:`FeedbackLinearisation.constants`). Returns (status, bank_rad, load_factor,
    thrust_N), status 0, or 1 (a non-finite command; nothing counted) or 2 (a UAV outside
    the FBL domain) with the arrays empty. What :meth:`FeedbackLinearisation.planar` /
    ``full`` with ``count=True`` compute from the same numbers, to the bit.
    """
    n = a.shape[0]
    none = np.empty(0)
    for i in range(n):
        for c in range(a.shape[1]):
            if not math.isfinite(a[i, c]):
                return 1, none, none, none
    x, ok = _point_mass_state(pos_m, vel_mps, airspeed_mps)
    if not ok:
        return 2, none, none, none
    u = np.empty((n, 3))
    for i in range(n):
        for c in range(a.shape[1]):
            u[i, c] = a[i, c]
    out, bits = inverse_kernel(x, u, alt_ref_m, planar, k)
    for q in range(bits.shape[0]):
        for i in range(n):
            counts[q, i] += bits[q, i]
    nz = np.empty(n)
    for i in range(n):
        nz[i] = out[1, i] / mg_N
    return 0, out[0].copy(), nz, out[2].copy()


_NO_ALT = np.zeros(0)   # the full inverse has no altitude reference


@numba.njit(cache=True, nogil=True)
def _all_finite(pos_m, vel_mps):
    """Whether every position (N, 3) and velocity (N, 3) component is finite."""
    for i in range(pos_m.shape[0]):
        for c in range(pos_m.shape[1]):
            if not (math.isfinite(pos_m[i, c]) and math.isfinite(vel_mps[i, c])):
                return False
    return True


def warm_up() -> None:
    """Load the aircraft plants' compiled code (:mod:`cosim.loop.compiled`): the FBL inverse and
    the JSBSim plant's point-mass state."""
    from cosim.flight.fbl import warm_up as fbl_warm_up

    fbl_warm_up()
    _limit_rows(np.zeros((1, 2)), 1.0, np.zeros(1, dtype=np.int64))
    _all_finite(np.zeros((1, 3)), np.zeros((1, 3)))
    _point_mass_state(np.zeros((1, 3)), np.array([[30.0, 0.0, 0.0]]), np.array([30.0]))
    k = np.ones(16)
    for planar, m in ((True, 2), (False, 3)):
        _flight_computer(np.zeros((1, m)), np.zeros((1, 3)), np.array([[30.0, 0.0, 0.0]]),
                         np.array([30.0]), np.full(1, 100.0) if planar else np.zeros(0), planar,
                         k, 1.0, np.zeros((6, 1), dtype=np.int64))


class JsbsimPlant:
    """N JSBSim UAVs behind the Plant protocol, with the FBL flight computer.

    Each control period: the FBL layer (:class:`cosim.flight.fbl.FeedbackLinearisation`)
    inverts the held desired acceleration at the measured state into bank, lift and
    thrust, in the planar mode with the altitude hold (``dim=2``: the command is (N, 2)
    and each UAV holds ``alt_m``) or in the full mode (``dim=3``: the command is (N, 3),
    its vertical component part of the lift and thrust demand through the flight-path
    angle); the UAV's inner loops get ``bank_cmd = -bank`` (JSBSim's sign),
    ``load factor = L / (m g)`` and the thrust, and JSBSim runs ``dt_s *
    physics_rate_hz`` physics steps. Positions and velocities are (N, dim), local ENU;
    in 3-D the position's z is the altitude itself (:class:`AltitudeOrigin` moves it
    to the scenario's frame). ``alt_m``: the initial altitude, scalar or (N,), m.

    The point-mass state the inverse needs is built from the measurement:
    x, y, h; V = the airspeed (drag and lift limits depend on it); chi and gamma
    of the ground velocity (the acceleration asked for is over ground). With a
    wind, the inverse's kinematics are then approximate (it assumes the air
    velocity along the ground velocity); the altitude and position loops close
    the remainder. ``mass_kg`` of the parameters is replaced by the JSBSim
    model's mass, so that the load factor command L/(m g) is the model's.

    Saturation counters count control periods in which a limit of the FBL
    layer bit (as in the point-mass plant).
    """

    def __init__(self, params: AircraftParams, *, model: str, pos_m, ground_speed_mps,
                 heading_rad, alt_m, dt_s: float, physics_rate_hz: float,
                 wind_ne_mps=(0.0, 0.0), turb_severity: int = 0, turb_wind20_mps: float = 0.0,
                 seed: int | None = None, uav_ids=None, root_dir=None, dim: int = 2,
                 origin=(45.5, 0.0, 0.0)) -> None:
        from cosim.flight.jsbsim_uav import JsbsimUav, SwarmIO

        pos = np.asarray(pos_m, dtype=float)
        n = pos.shape[0]
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.n_agents, self.dim = n, int(dim)
        alt = np.broadcast_to(np.asarray(alt_m, float), (n,))
        self.dt_s = float(dt_s)
        self.n_substeps = substeps_per_period(dt_s, physics_rate_hz)
        spd = np.broadcast_to(np.asarray(ground_speed_mps, float), (n,))
        hdg = np.broadcast_to(np.asarray(heading_rad, float), (n,))
        wn, we = (float(x) for x in wind_ne_mps)
        ids = list(range(n)) if uav_ids is None else [int(k) for k in uav_ids]
        if len(ids) != n:
            raise ValueError(f"uav_ids must name {n} UAVs, got {len(ids)}")
        self.uavs = []
        try:
            for i in range(n):
                self.uavs.append(JsbsimUav(
                    model=model, root_dir=root_dir, rate_hz=float(physics_rate_hz),
                    pos_enu_m=(pos[i, 0], pos[i, 1]), speed_mps=float(spd[i]),
                    chi_rad=float(hdg[i]), alt_m=float(alt[i]), wind_ned_mps=(wn, we, 0.0),
                    turb_severity=int(turb_severity), turb_wind20_mps=float(turb_wind20_mps),
                    seed=None if seed is None else int(seed) * 1000 + ids[i],
                    ref_lat_deg=float(origin[0]), ref_lon_deg=float(origin[1]),
                    ref_alt_m=float(origin[2])))
        except Exception as exc:  # noqa: BLE001
            self.close()
            raise ScenarioError(f"jsbsim plant not available yet: building UAV {len(self.uavs)} "
                                f"failed ({type(exc).__name__}: {exc})") from None
        self.params = replace(params, mass_kg=float(self.uavs[0].mass_kg))
        self.fbl = FeedbackLinearisation(self.params, n)
        # what step()'s compiled flight computer reads (_flight_computer)
        self._fbl_k = self.fbl.constants(planar=self.dim == 2)
        self._mg_N = self.params.mass_kg * G_MPS2
        self.alt_ref_m = np.array(alt, dtype=float)   # held in 2-D (a contiguous copy)
        self.tick = 0
        self._bank = np.zeros(n)
        self._nz = np.ones(n)
        self._thrust = np.array([u.trim_result.thrust_N for u in self.uavs])
        self._io = SwarmIO(self.uavs)
        self._meas = self._io.motion()   # step() replaces it after each period's steps

    # ------------------------------------------------------------------ protocol
    @property
    def time_s(self) -> float:
        return self.tick * self.dt_s

    def state(self, extra: bool = True) -> PlantState:
        """Positions and ground velocities ((N, dim), ENU); with ``extra`` also the
        per-UAV extras (airspeed, bank, attitude, altitude, load factor, thrust and
        the FBL's commands), which cost a second read of the JSBSim properties."""
        st = self._meas
        ex = {}
        if extra:
            att = self._io.attitude()
            ex = {
                "airspeed_mps": st.airspeed_mps,
                # FBL sign (> 0 towards +chi): the wind-axis bank mu the autopilot tracks
                "bank_rad": -att.bank_rad,
                "roll_rad": att.roll_rad,
                "pitch_rad": att.pitch_rad,
                "yaw_rad": att.yaw_rad,
                "alt_m": st.pos_m[:, 2].copy(),
                "load_factor": att.load_factor,
                "thrust_N": att.thrust_N,
                "bank_cmd_rad": self._bank,
                "nz_cmd": self._nz,
                "thrust_cmd_N": self._thrust,
            }
        m = self.dim
        return PlantState(pos_m=st.pos_m[:, :m].copy(), vel_mps=st.vel_mps[:, :m].copy(),
                          extra=ex)

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        a = np.ascontiguousarray(accel_cmd_mps2, dtype=float)
        if a.shape != (self.n_agents, self.dim):
            raise ValueError(f"accel_cmd_mps2 must have shape ({self.n_agents}, {self.dim}), "
                             f"got {a.shape}")
        st = self._meas
        planar = self.dim == 2
        status, bank, nz, thrust = _flight_computer(
            a, st.pos_m, st.vel_mps, st.airspeed_mps, self.alt_ref_m if planar else _NO_ALT,
            planar, self._fbl_k, self._mg_N, self.fbl._counts)
        if status == 1:
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
            raise SimulationError(f"non-finite acceleration command for agents {bad} at "
                                  f"t = {self.time_s:.3f} s")
        if status == 2:
            raise SimulationError(f"JSBSim state outside the FBL domain at t = {self.time_s:.3f} s")
        # fresh arrays each period: state() hands them out without copying
        self._bank, self._nz, self._thrust = bank, nz, thrust
        st = self._meas = self._io.step_and_motion(-self._bank, self._nz, self._thrust,
                                                   self.n_substeps)
        if not _all_finite(st.pos_m, st.vel_mps):
            bad = np.flatnonzero(~(np.all(np.isfinite(st.pos_m), axis=1)
                                   & np.all(np.isfinite(st.vel_mps), axis=1))).tolist()
            raise SimulationError(f"JSBSim state non-finite for agents {bad} at "
                                  f"t ~ {self.time_s:.3f} s")
        self.tick += 1

    def counters(self) -> dict[str, list[int]]:
        return self.fbl.counts()

    def close(self) -> None:
        for u in getattr(self, "uavs", []):
            with contextlib.suppress(Exception):  # closing is best effort
                u.close()
        self.uavs = []


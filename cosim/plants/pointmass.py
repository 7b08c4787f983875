"""The point-mass plant: N Menon point-mass aircraft [Me99] behind the Plant interface.

Frame: local ENU, x east, y north, z up, metres; heading from +x towards +y
(:mod:`cosim.plants.base`). In the planar mode (``dim=2``) the run loop sees
(x, y) and commands horizontal accelerations; the flight computer's altitude
hold keeps each aircraft at its reference altitude. In the 3-D mode (``dim=3``)
positions are (x, y, h) and commands (N, 3).

Timing: one :meth:`PointMassPlant.step` advances one control period ``dt_s``
in ``n_substeps = dt_s * physics_rate_hz`` RK4 steps (an integer, else the
constructor refuses). The commanded acceleration is held over the period
(zero-order hold, as the Plant protocol says). By default the FBL layer (the
flight computer) is re-evaluated at every physics substep from the current
state, its controls held over that substep only (a flight computer sampling
at the physics rate). Why: the protocol asks for a zero-order hold of the
*acceleration*; re-evaluating the inverse realises that inside the envelope
up to an error of first order in the *physics* step (bank, lift and thrust
are held over one substep while the velocity frame turns), so the point-mass
plant differs from the ideal double integrator essentially only where a limit
bites. Evaluated once per period, bank, lift and thrust would be held over
the whole period and the acceleration would turn with the velocity, an error
of first order in the *control* period that no physics rate removes: an
artefact of the sampling, not a property of the aircraft. (Measured, 5
aircraft, random |a_i| <= 0.7 m/s^2 for 5 s, position error against the
double integrator: 2.3e-4 m at 100 Hz and 2.3e-5 m at 1000 Hz per substep,
dt = 0.02 s; 7.0e-3 m once per period at dt = 0.1 s whatever the physics
rate.) It also matches the JSBSim plant, whose flight-control system runs
inside the physics step. ``fbl_every_substep=False`` selects the
once-per-period variant, for comparison.

Saturation counters count *control periods*: a kind is counted once for an
aircraft in a period if it bit at any substep of that period, so the counts do
not depend on the physics rate.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cosim.errors import ScenarioError, SimulationError
from cosim.flight import pointmass as pm
from cosim.flight.fbl import (
    AIRSPEED_GUARD_TAU_S,
    SATURATION_KINDS,
    AltitudeHold,
    FBLResult,
    FeedbackLinearisation,
)
from cosim.flight.params import AircraftParams
from cosim.plants.base import PlantState

__all__ = ["PointMassPlant", "substeps_per_period"]


def substeps_per_period(dt_s: float, physics_rate_hz: float) -> int:
    """The integer number of physics steps in one control period.

    Raises
    ------
    cosim.errors.ScenarioError
        If ``dt_s * physics_rate_hz`` is not a positive integer (to 1e-9 relative).
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise ScenarioError(f"dt_s must be a positive number of seconds, got {dt_s!r}")
    if not (physics_rate_hz > 0 and math.isfinite(physics_rate_hz)):
        raise ScenarioError(f"physics_rate_hz must be a positive rate, got {physics_rate_hz!r}")
    ratio = dt_s * physics_rate_hz
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
        raise ScenarioError(
            f"the physics rate must divide the control rate: dt_s * physics_rate_hz = "
            f"{dt_s} * {physics_rate_hz} = {ratio:.6g} is not a positive integer; choose e.g. "
            f"physics_rate_hz = {max(1, math.ceil(ratio)) / dt_s:g}")
    return int(n)


def _per_agent(name: str, value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ScenarioError(f"'{name}' must be a scalar or an ({n},) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(f"'{name}' must be finite")
    return arr


class PointMassPlant:
    """N point-mass aircraft with the FBL flight computer, stepped per control period.

    Parameters
    ----------
    params : :class:`AircraftParams`, or the path of its TOML file.
    pos_m : (N, 2) initial horizontal ENU position, m.
    ground_speed_mps : (N,) or scalar initial horizontal ground speed, m/s (no wind:
        airspeed V = ground_speed / cos(gamma)); must lie in the airspeed envelope.
    heading_rad : (N,) or scalar initial heading chi, rad, from +x (east) towards +y.
    alt_m : (N,) or scalar initial altitude, m.
    dt_s : control period, s.
    physics_rate_hz : physics rate, Hz; ``dt_s * physics_rate_hz`` must be an integer.
    dim : 2 (planar, altitude hold) or 3.
    alt_ref_m : (N,) or scalar altitude the planar mode holds, m; default ``alt_m``.
    flight_path_rad : (N,) or scalar initial flight-path angle gamma, rad (paper: 0).
    fbl_every_substep : evaluate the FBL layer at every physics substep (default,
        see the module docstring) or once per control period.
    altitude_hold : gains of the planar altitude loop (default :class:`AltitudeHold`).
    airspeed_guard_tau_s : time constant of the minimum-airspeed guard, s.
    """

    def __init__(self, params: AircraftParams | str | Path, *, pos_m, ground_speed_mps,
                 heading_rad, alt_m, dt_s: float, physics_rate_hz: float, dim: int = 2,
                 alt_ref_m=None, flight_path_rad=0.0, fbl_every_substep: bool = True,
                 altitude_hold: AltitudeHold | None = None,
                 airspeed_guard_tau_s: float = AIRSPEED_GUARD_TAU_S) -> None:
        self.params = params if isinstance(params, AircraftParams) else \
            AircraftParams.from_toml(params)
        if dim not in (2, 3):
            raise ScenarioError(f"'dim' must be 2 or 3, got {dim!r}")
        pos = np.asarray(pos_m, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1:
            raise ScenarioError(f"'pos_m' must be an (N, 2) array of horizontal ENU positions, "
                                f"got shape {pos.shape}")
        n = pos.shape[0]
        self.n_agents = n
        self.dim = dim
        self.dt_s = float(dt_s)
        self.n_substeps = substeps_per_period(dt_s, physics_rate_hz)
        self.physics_dt_s = self.dt_s / self.n_substeps
        self.fbl_every_substep = bool(fbl_every_substep)
        gam = _per_agent("flight_path_rad", flight_path_rad, n)
        if np.any(np.abs(gam) >= 0.5 * np.pi):
            raise ScenarioError("'flight_path_rad' must be within (-pi/2, pi/2)")
        airspeed = _per_agent("ground_speed_mps", ground_speed_mps, n) / np.cos(gam)
        p = self.params
        bad = np.flatnonzero((airspeed < p.airspeed_min_mps) | (airspeed > p.airspeed_max_mps))
        if bad.size:
            raise ScenarioError(
                f"initial airspeed of agents {bad.tolist()} "
                f"({airspeed[bad].round(3).tolist()} m/s) "
                f"is outside [airspeed_min_mps, airspeed_max_mps] = [{p.airspeed_min_mps}, "
                f"{p.airspeed_max_mps}]: change 'ground_speed_mps' or the aircraft")
        alt = _per_agent("alt_m", alt_m, n)
        self.alt_ref_m = alt.copy() if alt_ref_m is None else _per_agent("alt_ref_m", alt_ref_m, n)
        self._x = pm.make_state(pos[:, 0], pos[:, 1], alt,
                                airspeed, _per_agent("heading_rad", heading_rad, n), gam)
        self.fbl = FeedbackLinearisation(p, n, altitude_hold=altitude_hold,
                                         airspeed_guard_tau_s=airspeed_guard_tau_s)
        self.tick = 0
        self._last: FBLResult = self._evaluate(np.zeros((n, dim)))
        self._accel_mean = np.zeros((n, dim))

    # ------------------------------------------------------------------ protocol
    @property
    def time_s(self) -> float:
        """Simulation time, s (``tick`` control periods of ``dt_s``)."""
        return self.tick * self.dt_s

    def state(self, extra: bool = True) -> PlantState:
        """ENU position/velocity ((N, dim)) and per-agent extras (copies; none
        when ``extra`` is False).

        ``extra``: ``airspeed_mps``, ``bank_rad`` (> 0 turning towards +chi, i.e. the
        negative of the aerospace roll angle), ``lift_N``, ``thrust_N`` (the controls
        applied in the last physics substep; before the first step, the straight-flight
        controls), ``alt_m``, ``gamma_rad``, ``heading_rad`` (wrapped to [-pi, pi)),
        all (N,), and ``accel_achieved_mps2`` (N, dim), the mean acceleration over the
        last control period, (v_end - v_start) / dt_s (zeros before the first step).
        """
        x = self._x
        vel = pm.velocity_enu_mps(x)
        pos = np.column_stack([x[:, pm.IX], x[:, pm.IY], x[:, pm.IH]])
        if not extra:
            return PlantState(pos_m=pos[:, :self.dim].copy(), vel_mps=vel[:, :self.dim].copy())
        last = self._last
        ex = {
            "airspeed_mps": x[:, pm.IV].copy(),
            "bank_rad": last.bank_rad.copy(),
            "lift_N": last.lift_N.copy(),
            "thrust_N": last.thrust_N.copy(),
            "alt_m": x[:, pm.IH].copy(),
            "gamma_rad": x[:, pm.IGAMMA].copy(),
            "heading_rad": (x[:, pm.ICHI] + np.pi) % (2.0 * np.pi) - np.pi,
            "accel_achieved_mps2": self._accel_mean.copy(),
        }
        return PlantState(pos_m=pos[:, :self.dim].copy(), vel_mps=vel[:, :self.dim].copy(),
                          extra=ex)

    def step(self, accel_cmd_mps2: np.ndarray) -> None:
        """Advance one control period holding ``accel_cmd_mps2`` ((N, dim), m/s^2, ENU)."""
        a = np.asarray(accel_cmd_mps2, dtype=float)
        if a.shape != (self.n_agents, self.dim):
            raise ValueError(f"accel_cmd_mps2 must have shape ({self.n_agents}, {self.dim}), "
                             f"got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
            raise SimulationError(f"non-finite acceleration command for agents {bad} at "
                                  f"t = {self.time_s:.3f} s")
        v0 = pm.velocity_enu_mps(self._x)
        bits = {k: np.zeros(self.n_agents, dtype=bool) for k in SATURATION_KINDS}
        res = self._last
        for k in range(self.n_substeps):
            if k == 0 or self.fbl_every_substep:
                res = self._evaluate(a)
                for kind in SATURATION_KINDS:
                    bits[kind] |= res.saturated[kind]
            self._x = pm.rk4_step(self._x, res.controls, self.params, self.physics_dt_s)
            self._check()
        self.fbl.record(bits)
        self._last = res
        self._accel_mean = ((pm.velocity_enu_mps(self._x) - v0) / self.dt_s)[:, :self.dim]
        self.tick += 1

    def counters(self) -> dict[str, list[int]]:
        """Saturation events per kind (:data:`cosim.flight.fbl.SATURATION_KINDS`), N ints each.

        One event = one control period in which that limit bit for that aircraft.
        """
        return self.fbl.counts()

    def close(self) -> None:
        """Nothing to release (in-process)."""

    # ------------------------------------------------------------------ internals
    def _evaluate(self, a: np.ndarray) -> FBLResult:
        if self.dim == 2:
            return self.fbl.planar(self._x, a, self.alt_ref_m, count=False)
        return self.fbl.full(self._x, a, count=False)

    def _check(self) -> None:
        x = self._x
        bad = ~np.all(np.isfinite(x), axis=1) | (x[:, pm.IV] <= 0.0) | \
            (np.abs(x[:, pm.IGAMMA]) >= 0.5 * np.pi - 1e-6)
        if np.any(bad):
            raise SimulationError(
                f"point-mass state left the model's domain (non-finite, V <= 0 or |gamma| -> "
                f"pi/2) for agents {np.flatnonzero(bad).tolist()} at t ~ {self.time_s:.3f} s")

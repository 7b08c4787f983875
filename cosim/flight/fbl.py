r"""Feedback linearisation of the point-mass aircraft: desired accelerations to (phi, L, T).

This layer belongs to the UAV (flight-computer) side: the flocking controller
only speaks ENU accelerations, the flight computer turns them into bank, lift
and thrust for the point-mass model of :mod:`cosim.flight.pointmass` [Me99].

Frame: local ENU (x east, y north, z up); heading ``chi`` from +x towards +y;
bank ``phi > 0`` turns towards +chi (left), see :mod:`cosim.flight.pointmass`.

The inverse
-----------
With the velocity-frame unit vectors :math:`\mathbf t, \mathbf n, \mathbf e`
of :func:`cosim.flight.pointmass.path_axes` and a desired ENU acceleration
:math:`\mathbf u = (u_x, u_y, u_h)`, the model's acceleration is
:math:`\dot{\mathbf v} = \dot V\mathbf t + V\dot\gamma\,\mathbf n +
V\cos\gamma\,\dot\chi\,\mathbf e`. Projecting :math:`\mathbf u + g\mathbf z`
on the triad and substituting the model equations gives three independent
channels:

.. math::

    A &= u_x\cos\chi + u_y\sin\chi \\
    B &= (\mathbf u + g\mathbf z)\cdot\mathbf n = (u_h + g)\cos\gamma - A\sin\gamma
       = L\cos\phi / m \\
    C &= \mathbf u\cdot\mathbf e = u_y\cos\chi - u_x\sin\chi = L\sin\phi / m \\
    T &= m\left[(u_h + g)\sin\gamma + A\cos\gamma\right] + D(V, L)

so :math:`\phi = \operatorname{atan2}(C, B)` and :math:`L = m\sqrt{B^2 + C^2}`
(the transformation of the point-mass model to a double integrator, which the paper's
experiment, Sec. IV, takes from [Me99]; derived here by projection and checked by
substitution: :math:`\mathbf u\cdot\mathbf t = \dot V`,
:math:`\mathbf u\cdot\mathbf n = V\dot\gamma`, :math:`\mathbf u\cdot\mathbf e =
V\cos\gamma\,\dot\chi`). ``atan2`` rather than ``atan(C/B)`` keeps the sign of
the lift: with :math:`L \ge 0`, :math:`B < 0` would need :math:`|\phi| > \pi/2`.

Saturation (project choices, documented here)
----------------------------------------------
The lift vector :math:`(B, C)` (per unit mass) must lie in the sector
:math:`L \ge 0`, :math:`|\phi| \le \phi_{max}`, :math:`L \le L_{max}(V) =
\min(n_{max} m g, C_{L,max} q S)`. When it does not, the vertical-plane
component is kept first and the lateral one gets what is left:

.. math::

    B' = \operatorname{clip}(B, 0, L_{max}/m), \qquad
    C' = \operatorname{sign}(C)\min\left(|C|,\ B'\tan\phi_{max},\
         \sqrt{(L_{max}/m)^2 - B'^2}\right)

Reason: the paper's experiment is planar; holding altitude is what makes the
2-D double integrator a valid model, so a turn demand beyond the envelope is
flown as the tightest *level* turn rather than a climbing one (a Euclidean
projection onto the sector would climb). Negative lift is not modelled (the
parameters carry no negative load-factor limit), so a push-over command
(:math:`B < 0`, e.g. :math:`u_h < -g` in level flight) would need an inverted
bank: it is counted as a ``bank`` saturation and flown with :math:`L = 0`,
:math:`\phi = 0` (ballistic, :math:`B' = C' = 0`).

Along the track the desired :math:`\dot V = \mathbf u\cdot\mathbf t` is first
limited by the airspeed guards

.. math:: -(V - V_{min}) / \tau_{guard} \le \dot V \le (V_{max} - V) / \tau_{guard}

(so V approaches :math:`V_{min}` or :math:`V_{max}` no faster than
exponentially with time constant :math:`\tau_{guard}` and is pushed back
inside beyond them; far from the limits the bounds are far beyond anything
the drag or the thrust can give), then the thrust (computed with the drag of
the *saturated* lift) is clipped to :math:`[0, T_{max}]`. The maximum-airspeed
guard is the flight computer's overspeed protection: the flocking laws may
drive the swarm's common velocity up (docs/paper_notes.md), and with
50 N of thrust the model would otherwise fly far beyond the envelope's
:math:`V_{max}` (flight_13uav on JSBSim, seed 7, without it: 59 m/s).

A limit "bites" for an aircraft when the desired command violates it: ``bank``
(:math:`|\operatorname{atan2}(C, B)| > \phi_{max}`, including every
:math:`B < 0`), ``load_factor`` (:math:`m\sqrt{B^2 + C^2} > L_{max}(V)`, the
load-factor and the :math:`C_{L,max}` lift limits together), ``airspeed_min``
/ ``airspeed_max`` (a guard active), ``thrust_max`` / ``thrust_min`` (required thrust outside
:math:`[0, T_{max}]`). The achieved acceleration is always computed by the
point-mass model from the saturated controls
(:func:`cosim.flight.pointmass.accel_enu_mps2`), never assumed.

References
----------
[Me99] P. K. Menon, G. D. Sweriduk, B. Sridhar, "Optimal strategies for free-flight air
traffic conflict resolution", J. Guidance, Control, and Dynamics 22(2), 1999.
"""
from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numba
import numpy as np

from cosim.flight import pointmass as pm
from cosim.flight.params import G_MPS2, AircraftParams

__all__ = ["SATURATION_KINDS", "AltitudeHold", "FBLResult", "FeedbackLinearisation", "invert"]

#: The kinds of saturation events the layer detects and counts.
SATURATION_KINDS = ("bank", "load_factor", "thrust_max", "thrust_min", "airspeed_min",
                    "airspeed_max")

#: Default time constant of the minimum-airspeed guard, s (project choice).
AIRSPEED_GUARD_TAU_S = 1.0


@dataclass(frozen=True)
class AltitudeHold:
    r"""Altitude-hold loop of the planar mode: a PD law on altitude and climb rate.

    .. math::

        u_h = \operatorname{clip}\left(\omega^2 (h_{ref} - h) - 2\zeta\omega\,\dot h,\
              -a_{max},\ a_{max}\right), \qquad \dot h = V\sin\gamma

    With the exact inverse the closed loop is :math:`\ddot h + 2\zeta\omega\dot h
    + \omega^2 h = \omega^2 h_{ref}`. Defaults (project choices; the paper gives
    none): :math:`\omega = 1` rad/s, :math:`\zeta = 1` (critically damped, so
    :math:`k_h = 1\ \mathrm{s^{-2}}`, :math:`k_{\dot h} = 2\ \mathrm{s^{-1}}`), and
    :math:`a_{max} = 3` m/s^2 so that a large altitude error cannot take more
    than about 0.3 g of the lift away from the horizontal (flocking) demand.
    """

    omega_rad_s: float = 1.0
    zeta: float = 1.0
    accel_max_mps2: float = 3.0

    def __post_init__(self) -> None:
        for name in ("omega_rad_s", "zeta", "accel_max_mps2"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"AltitudeHold.{name} must be a positive number, got {v!r}")

    @property
    def kp_per_s2(self) -> float:
        """Altitude-error gain, 1/s^2."""
        return self.omega_rad_s ** 2

    @property
    def kd_per_s(self) -> float:
        """Climb-rate gain, 1/s."""
        return 2.0 * self.zeta * self.omega_rad_s

    def accel_mps2(self, alt_m: np.ndarray, climb_mps: np.ndarray,
                   alt_ref_m: np.ndarray | float) -> np.ndarray:
        """Desired vertical acceleration u_h, (N,) m/s^2 (up positive)."""
        err_m = np.asarray(alt_ref_m, dtype=float) - alt_m
        u = self.kp_per_s2 * err_m - self.kd_per_s * climb_mps
        return np.minimum(np.maximum(u, -self.accel_max_mps2), self.accel_max_mps2)


@dataclass
class FBLResult:
    """Output of one evaluation of the inverse for N aircraft.

    Attributes
    ----------
    bank_rad, lift_N, thrust_N : (N,) saturated controls (bank > 0 turns towards +chi).
    drag_N : (N,) drag at the saturated lift, N.
    lift_max_N : (N,) lift limit min(n_max m g, CL_max q S) at the current airspeed, N.
    accel_desired_mps2 : (N, 3) ENU desired acceleration that was inverted (in the
        planar mode its z column is the altitude-hold output u_h).
    accel_achieved_mps2 : (N, 3) ENU acceleration the point-mass model produces with
        the saturated controls at this state (equals the desired where nothing bit);
        None when the caller asked for ``achieved=False`` (a plant that only needs
        the controls, once per control period, skips that evaluation).
    saturated : kind -> (N,) bool, which limits bit at this call (see
        :data:`SATURATION_KINDS`).
    bits : (6, N) bool, the same bits stacked in the order of
        :data:`SATURATION_KINDS` (``saturated``'s arrays are its rows).
    """

    bank_rad: np.ndarray
    lift_N: np.ndarray
    thrust_N: np.ndarray
    drag_N: np.ndarray
    lift_max_N: np.ndarray
    accel_desired_mps2: np.ndarray
    accel_achieved_mps2: np.ndarray | None
    saturated: dict[str, np.ndarray] = field(default_factory=dict)
    bits: np.ndarray | None = None

    @property
    def controls(self) -> np.ndarray:
        """(N, 3) control array (bank_rad, lift_N, thrust_N) for the point-mass model."""
        return np.stack([self.bank_rad, self.lift_N, self.thrust_N], axis=1)

    @property
    def any_saturated(self) -> np.ndarray:
        """(N,) bool, any limit bit for that aircraft."""
        return np.logical_or.reduce([self.saturated[k] for k in SATURATION_KINDS])


def _check_state(state: np.ndarray) -> np.ndarray:
    state = np.asarray(state, dtype=float)
    if state.ndim != 2 or state.shape[1] != 6:
        raise ValueError(f"state must be an (N, 6) array, got shape {state.shape}")
    if state[:, pm.IV].min() <= 0.0 or np.abs(state[:, pm.IGAMMA]).max() >= 0.5 * np.pi:
        raise ValueError("the inverse needs V > 0 and |gamma| < pi/2 for every aircraft")
    return state


_IH, _IV, _ICHI, _IGAMMA = pm.IH, pm.IV, pm.ICHI, pm.IGAMMA


@functools.lru_cache(maxsize=32)
def _constants(params: AircraftParams, tau_s: float, hold: AltitudeHold | None) -> np.ndarray:
    """The constants :func:`_inverse` reads, in one array (see its unpacking)."""
    p = params
    kp, kd, amax = (0.0, 0.0, 0.0) if hold is None else (hold.kp_per_s2, hold.kd_per_s,
                                                         hold.accel_max_mps2)
    return np.array([p.mass_kg, G_MPS2, 0.5 * p.rho_kgpm3 * p.wing_area_m2,
                     p.load_factor_max * p.weight_N, p.cl_max, p.bank_max_rad,
                     math.tan(p.bank_max_rad), p.airspeed_min_mps, p.airspeed_max_mps,
                     float(tau_s), p.cd0, p.induced_drag_factor, p.thrust_max_N, kp, kd, amax])


@numba.njit(cache=True, nogil=True)
def _inverse(state, u, alt_ref_m, planar, k):
    """The saturated inverse of the module docstring, one aircraft at a time.

    ``k``: the constants of :func:`_constants`. With ``planar`` the vertical
    demand u[:, 2] is first written with :meth:`AltitudeHold.accel_mps2` (its
    gains in ``k``) from the altitude, the climb rate V sin(gamma) and
    ``alt_ref_m`` (N,).

    Returns (5, N) float rows (bank_rad, lift_N, thrust_N, drag_N, lift_max_N)
    and the bits (6, N) bool in the order of :data:`SATURATION_KINDS`. Compiled
    (numba, no fastmath): as ~50 numpy operations on (N,) arrays this cost
    ~100 us per control period in call overhead; the loop costs a few.
    """
    (m, g, half_rho_s, lift_cap_N, cl_max, bank_max, tan_bank_max, v_min, v_max, tau, cd0,
     k_ind, thrust_max, kp, kd, amax) = (k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8],
                                         k[9], k[10], k[11], k[12], k[13], k[14], k[15])
    n = state.shape[0]
    out = np.empty((5, n))
    bank, lift, thrust, drag, lmax_N = out[0], out[1], out[2], out[3], out[4]
    bits = np.zeros((6, n), dtype=np.bool_)
    for i in range(n):
        v = state[i, _IV]
        cc, sc = math.cos(state[i, _ICHI]), math.sin(state[i, _ICHI])
        cg, sg = math.cos(state[i, _IGAMMA]), math.sin(state[i, _IGAMMA])
        if planar:
            climb = v * sg
            u[i, 2] = min(max(kp * (alt_ref_m[i] - state[i, _IH]) - kd * climb, -amax), amax)
        ux, uy, uh = u[i, 0], u[i, 1], u[i, 2]
        a_h = ux * cc + uy * sc                   # A: along the horizontal track
        b = (uh + g) * cg - a_h * sg              # (u + g z) . n
        c = uy * cc - ux * sc                     # u . e
        q_s = half_rho_s * (v * v)                # dynamic pressure x S
        lm_N = min(lift_cap_N, cl_max * q_s)
        lm = lm_N / m
        # the lift channel: keep the vertical-plane part B first
        bits[0, i] = abs(math.atan2(c, b)) > bank_max
        bits[1, i] = math.hypot(b, c) > lm
        b_s = min(max(b, 0.0), lm)
        c_cap = min(b_s * tan_bank_max, math.sqrt(max(lm * lm - b_s * b_s, 0.0)))
        c_s = min(max(c, -c_cap), c_cap)
        bank[i] = math.atan2(c_s, b_s)
        lift[i] = m * math.hypot(b_s, c_s)
        # along the track: the airspeed guards, then the thrust
        vdot_des = a_h * cg + uh * sg             # u . t
        vdot_min = (v_min - v) / tau
        vdot_max = (v_max - v) / tau
        bits[4, i] = vdot_des < vdot_min
        bits[5, i] = vdot_des > vdot_max
        vdot = min(max(vdot_des, vdot_min), vdot_max)
        cl = lift[i] / q_s
        drag[i] = q_s * (cd0 + k_ind * cl * cl)
        t_req = m * (vdot + g * sg) + drag[i]
        bits[2, i] = t_req > thrust_max
        bits[3, i] = t_req < 0.0
        thrust[i] = min(max(t_req, 0.0), thrust_max)
        lmax_N[i] = lm_N
    return out, bits


def invert(params: AircraftParams, state: np.ndarray, accel_des_mps2: np.ndarray, *,
           airspeed_guard_tau_s: float = AIRSPEED_GUARD_TAU_S, achieved: bool = True,
           checked: bool = False) -> FBLResult:
    r"""Stateless saturated inverse: desired ENU accelerations to (phi, L, T).

    Parameters
    ----------
    params : the aircraft.
    state : (N, 6) point-mass state (see :mod:`cosim.flight.pointmass`), V > 0,
        :math:`|\gamma| < \pi/2`.
    accel_des_mps2 : (N, 3) desired ENU acceleration :math:`(\ddot x, \ddot y, \ddot h)`, m/s^2.
    airspeed_guard_tau_s : time constant of the airspeed guards, s.
    achieved : also evaluate the achieved acceleration (the point-mass model
        at the saturated controls); False leaves ``accel_achieved_mps2`` None.
    checked : the caller has already checked ``state`` (an (N, 6) float array
        with V > 0 and |gamma| < pi/2); skips the check.

    Returns
    -------
    FBLResult
        Saturated controls, the saturation bits and the achieved acceleration
        (module docstring for the equations and the saturation policy).

    Notes
    -----
    The projections on the triad of :func:`cosim.flight.pointmass.path_axes`
    are written out (A, B, C and :math:`\dot V = \mathbf u\cdot\mathbf t
    = A\cos\gamma + u_h\sin\gamma`) and evaluated one aircraft at a time by a
    compiled loop (``_inverse``): this runs once per control period for the swarm.
    """
    if not checked:
        state = _check_state(state)
    u = np.array(accel_des_mps2, dtype=float)
    if u.shape != (state.shape[0], 3):
        raise ValueError(f"accel_des_mps2 must have shape ({state.shape[0]}, 3), got {u.shape}")
    return _solve(params, state, u, airspeed_guard_tau_s, achieved)


def _solve(params: AircraftParams, state: np.ndarray, u: np.ndarray, tau_s: float,
           achieved: bool, hold: AltitudeHold | None = None, alt_ref_m=None) -> FBLResult:
    """:func:`invert` of a checked state and a fresh (N, 3) ``u``; with ``hold``, u[:, 2]
    is overwritten with the altitude hold's demand first (planar mode)."""
    planar = hold is not None
    n = state.shape[0]
    ref = _NO_REF
    if planar:
        ref = alt_ref_m
        if not (isinstance(ref, np.ndarray) and ref.shape == (n,) and ref.dtype == np.float64):
            ref = np.broadcast_to(np.asarray(ref, dtype=float), (n,))
        ref = np.ascontiguousarray(ref)
    out, bits = _inverse(np.ascontiguousarray(state), u, ref, planar,
                         _constants(params, float(tau_s), hold))
    bank, lift, thrust, drag, lmax_N = out
    acc = None
    if achieved:
        acc = pm.accel_enu_mps2(state, np.stack([bank, lift, thrust], axis=1), params)
    return FBLResult(bank_rad=bank, lift_N=lift, thrust_N=thrust, drag_N=drag, lift_max_N=lmax_N,
                     accel_desired_mps2=u, accel_achieved_mps2=acc,
                     saturated=dict(zip(SATURATION_KINDS, bits)), bits=bits)


_NO_REF = np.zeros(0)

#: the compiled inverse, ``inverse_kernel(state, u, alt_ref_m, planar, constants)`` ->
#: ((5, N) bank_rad, lift_N, thrust_N, drag_N, lift_max_N; (6, N) bits); ``alt_ref_m`` (N,)
#: in the planar mode (``u[:, 2]`` is then overwritten), a zero-length array in the full one
inverse_kernel = _inverse


def warm_up() -> None:
    """Load the compiled inverse (compiling it on a cold numba cache) before it is needed
    (:mod:`cosim.loop.compiled`)."""
    state = np.array([[0.0, 0.0, 100.0, 30.0, 0.0, 0.0]])
    _inverse(state, np.zeros((1, 3)), np.full(1, 100.0), True, np.ones(16))


class FeedbackLinearisation:
    """The flight computer's FBL layer for N aircraft, with saturation counters.

    Parameters
    ----------
    params : the aircraft (all N share it).
    n_agents : N.
    altitude_hold : the planar mode's altitude loop (:class:`AltitudeHold`).
    airspeed_guard_tau_s : airspeed guards' time constant, s.

    Notes
    -----
    ``counters`` holds, per kind, an (N,) int array of saturation events. Each
    call to :meth:`full` or :meth:`planar` with ``count=True`` adds one per
    aircraft and kind that bit; a caller that evaluates the layer several times
    per control period (the point-mass plant does) passes ``count=False`` and
    calls :meth:`record` once per period with the OR of the bits.
    """

    def __init__(self, params: AircraftParams, n_agents: int, *,
                 altitude_hold: AltitudeHold | None = None,
                 airspeed_guard_tau_s: float = AIRSPEED_GUARD_TAU_S) -> None:
        if not (isinstance(airspeed_guard_tau_s, (int, float)) and airspeed_guard_tau_s > 0):
            raise ValueError(f"airspeed_guard_tau_s must be > 0, got {airspeed_guard_tau_s!r}")
        self.params = params
        self.n_agents = int(n_agents)
        self.altitude_hold = altitude_hold if altitude_hold is not None else AltitudeHold()
        self.airspeed_guard_tau_s = float(airspeed_guard_tau_s)
        self._counts = np.zeros((len(SATURATION_KINDS), self.n_agents), dtype=np.int64)
        # kind -> (N,) view of a row of _counts
        self.counters: dict[str, np.ndarray] = dict(zip(SATURATION_KINDS, self._counts))

    def full(self, state: np.ndarray, accel_enu_mps2: np.ndarray, *,
             count: bool = True, achieved: bool = True, checked: bool = False) -> FBLResult:
        """3-D mode: invert a desired (N, 3) ENU acceleration, m/s^2 (``achieved``,
        ``checked``: as in :func:`invert`)."""
        res = invert(self.params, state, accel_enu_mps2,
                     airspeed_guard_tau_s=self.airspeed_guard_tau_s, achieved=achieved,
                     checked=checked)
        if count:
            self._counts += res.bits   # record(res.saturated), in one operation
        return res

    def planar(self, state: np.ndarray, accel_xy_mps2: np.ndarray,
               alt_ref_m: np.ndarray | float, *, count: bool = True,
               achieved: bool = True, checked: bool = False) -> FBLResult:
        r"""Planar mode: desired (N, 2) horizontal ENU acceleration plus altitude hold.

        The vertical demand is :math:`u_h` of :class:`AltitudeHold` from the
        altitude ``state[:, IH]``, the climb rate :math:`V\sin\gamma` and
        ``alt_ref_m`` ((N,) or scalar, m). ``achieved``, ``checked``: as in
        :func:`invert`.
        """
        if not checked:
            state = _check_state(state)
        a_xy = np.asarray(accel_xy_mps2, dtype=float)
        if a_xy.shape != (state.shape[0], 2):
            raise ValueError(f"accel_xy_mps2 must have shape ({state.shape[0]}, 2), "
                             f"got {a_xy.shape}")
        u = np.empty((state.shape[0], 3))
        u[:, :2] = a_xy
        res = _solve(self.params, state, u, self.airspeed_guard_tau_s, achieved,
                     self.altitude_hold, alt_ref_m)
        if count:
            self._counts += res.bits
        return res

    def constants(self, planar: bool) -> np.ndarray:
        """The constants array :func:`inverse_kernel` reads for this layer, in the planar
        mode (with the altitude hold's gains) or the full one: what :meth:`planar` and
        :meth:`full` pass it, for a caller that runs the kernel inside its own compiled
        code (the JSBSim plant's flight computer, :mod:`cosim.plants.flight`)."""
        return _constants(self.params, self.airspeed_guard_tau_s,
                          self.altitude_hold if planar else None)

    def record(self, saturated: Mapping[str, np.ndarray]) -> None:
        """Add one event per aircraft for each kind whose (N,) bool array is set."""
        for k in SATURATION_KINDS:
            self.counters[k] += saturated[k]  # (N,) bool adds as 0 / 1

    def counts(self) -> dict[str, list[int]]:
        """The counters as plain lists of N ints, keyed by kind."""
        return dict(zip(SATURATION_KINDS, self._counts.tolist()))

    def reset_counters(self) -> None:
        """Set every counter to zero."""
        self._counts[:] = 0

"""The sampled-data run loop: measure, control, hold, step.

At every control sample n (integer time: t = n / control_rate_hz)::

    state = plant.state()                      # measured
    info  = controller.step(pos, vel, dt)      # u_n for all agents
    plant.step(float32(info.u_mps2))           # u_n held for one period

The command is rounded to float32 before it is held, in every transport:
that is what a MAVLink set-point (SET_POSITION_TARGET_LOCAL_NED) carries, so
an in-process run and a lock-stepped UDP run apply the very same command
(``cosim.transport.messages.quantize_setpoint`` is the same rounding).

The loop knows nothing of what is behind ``plant`` or ``controller`` (in
process, or processes over UDP): only these calls. It tracks the run's
metrics at every sample (:func:`cosim.measure.metrics.sample_checks`, one compiled
pass), records telemetry every ``output_every`` samples and at the last one (and asks the plant
for its extras, ``plant.state(extra=True)``, only for those samples) and
stops early on a non-finite or runaway state (outcome "diverged").

Stopping on request (Ctrl-C, SIGTERM): a signal handler sets ``stop.requested``
(:class:`StopRequest`); the loop then makes the next sample its last one: it is
measured with its extras, controlled with H, recorded in the telemetry and
returned as ``final_*``, and ``error`` names its time. So the summary's
``final.*``, ``H_final``, the last telemetry row and the message are one
sample at one time. A ``KeyboardInterrupt`` raised anywhere in the loop (a
caller's own; a Ctrl-C over UDP; also one that compiled code turned into a
SystemError, :func:`cosim.errors.interruption`), also half-way through
recording a sample, rolls ``final_*``, the telemetry and H back to the last
sample recorded whole, for the same agreement.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numba
import numpy as np

from controllers.neighbours import SparseGeometry, lose_edges, min_separation

from cosim.errors import interruption
from cosim.measure.metrics import containment_error, desired_distance, sample_checks
from cosim.output.telemetry import TelemetryBuffer

__all__ = ["LoopResult", "StopRequest", "run_loop", "sample_numbers", "setpoint_precision"]


def setpoint_precision(u_mps2: np.ndarray) -> np.ndarray:
    """The command as a float32 set-point carries it (returned as float64)."""
    return np.asarray(u_mps2, dtype=np.float32).astype(np.float64)


class StopRequest:
    """Asks a running loop to stop at its next sample (set from a signal handler).

    ``signum``: the first signal received (None: none); ``count``: how many;
    ``phase``: what the run is doing, which decides what a signal does besides being
    counted (:func:`cosim.run.handle_signals`): "run" (the loop in process, and the
    writing of the data after any loop) nothing more, the loop stops at its next sample;
    "interrupt" (a UDP run's start-up and loop, whose waits can be long) it raises
    KeyboardInterrupt; "extras" (the recording and the figures) it raises RunAborted.
    """

    def __init__(self):
        self.signum: int | None = None
        self.count = 0
        self.phase = "run"

    @property
    def requested(self) -> bool:
        return self.count > 0

    def request(self, signum: int | None) -> None:
        """Ask the run to stop; ``signum``: the signal that asks (None: no signal)."""
        if self.signum is None:
            self.signum = signum
        self.count += 1

    def interrupt_if_requested(self) -> None:
        """Raise KeyboardInterrupt if a signal came in the "interrupt" phase.

        The handler's own KeyboardInterrupt is lost when the signal lands inside a
        finaliser (``__del__``, a weakref callback: Python drops what they raise and
        goes on), which loading compiled code runs by the thousand; the waits of a UDP
        run call this, so such a signal still ends it.
        """
        if self.count and self.phase == "interrupt":
            raise KeyboardInterrupt


@dataclass
class LoopResult:
    """What the loop measured. ``error`` is a one-line reason when it stopped early."""

    steps_done: int
    sim_time_s: float
    wall_time_s: float
    telemetry: TelemetryBuffer
    min_sep_m: float
    min_sep_t_s: float
    H: list[float] = field(default_factory=list)
    final_pos_m: np.ndarray | None = None
    final_vel_mps: np.ndarray | None = None
    final_u_mps2: np.ndarray | None = None
    final_adj: np.ndarray | None = None
    initial_adj: np.ndarray | None = None
    edges_broken_ever: int = 0
    intrusion_steps: int = 0
    first_intrusion_t_s: float | None = None
    diverged: bool = False
    interrupted: bool = False
    error: str | None = None

    def note(self, t_s: float, sep_m: float, intruded: bool) -> None:
        """Keep the smallest separation and count the malicious agent's intrusions."""
        if sep_m < self.min_sep_m:
            self.min_sep_m, self.min_sep_t_s = sep_m, t_s
        if intruded:
            self.intrusion_steps += 1
            if self.first_intrusion_t_s is None:
                self.first_intrusion_t_s = t_s


def _divergence(finite: bool, speed_max_mps: float, limit_mps: float, t_s: float) -> str | None:
    """Why the run diverged at this sample (one line), or None."""
    # a NaN or inf anywhere in u or the velocities makes their sum non-finite
    if not finite:
        return f"non-finite state or command at t = {t_s:.3f} s"
    if speed_max_mps > limit_mps:
        return f"speed {speed_max_mps:.3g} m/s above divergence_speed_mps at t = {t_s:.3f} s"
    return None


def _distances(cage_radius_m, malicious: int, s: int) -> np.ndarray:
    """(s,) desired distances of ``malicious``'s Layer 2
    (cosim.measure.metrics.desired_distance)."""
    d = desired_distance(cage_radius_m, malicious)
    return np.full(s, float(d)) if np.ndim(d) == 0 else np.ascontiguousarray(d, dtype=float)


def _swarm_row(info, st, malicious: int, l2: tuple, cage_radius_m, sep: float,
               groups=()) -> dict:
    """The swarm metrics of one recorded sample (one row of swarm.parquet): the first
    malicious agent's estimate, H and containment error, and with several malicious
    agents (``groups``: (id, Layer 2) each) every one's as ``<name>.<id>``. ``l2``: the
    first malicious agent's Layer-2 ids (s,) intp and their desired distances (s,), m
    (:func:`_distances`), made once a run."""
    u, k_hat = info.u_mps2, info.k_hat
    spread, contain, u_max = sample_numbers(np.ascontiguousarray(st.pos_m),
                                             np.ascontiguousarray(st.vel_mps),
                                             np.ascontiguousarray(u), malicious, *l2)
    row = {
        "H": info.H,
        "k_hat_v": np.nan if k_hat is None else k_hat[0],
        "k_hat_a": np.nan if k_hat is None else k_hat[1],
        "k_hat_r": np.nan if k_hat is None else k_hat[2],
        "velocity_spread_mps": spread,
        "containment_error_m": contain,
        "malicious_accel_mps2": float(np.linalg.norm(u[malicious])),
        "max_control_mps2": u_max,
        "min_separation_m": sep,
        "malicious_n_neighbours": int(_adj_row(info.geo, malicious).sum()),
    }
    if len(groups) > 1:
        for i, layer2 in groups:
            kh = info.k_hat_each.get(i)
            row[f"H.{i}"] = info.H_each.get(i, np.nan)
            for c, name in enumerate("var"):
                row[f"k_hat_{name}.{i}"] = np.nan if kh is None else kh[c]
            row[f"containment_error_m.{i}"] = containment_error(st.pos_m, i, list(layer2),
                                                                cage_radius_m)
    return row


@numba.njit(cache=True, nogil=True)
def _nanmax(a, b):
    """max(a, b), NaN if either is (as numpy's max propagates it)."""
    if math.isnan(a) or math.isnan(b):
        return math.nan
    return max(a, b)


@numba.njit(cache=True, nogil=True)
def sample_numbers(pos_m, vel_mps, u_mps2, malicious, layer2, radius_m):
    """(velocity_spread, containment_error, max |u_i|) of one sample in one compiled call:
    :func:`cosim.measure.metrics.velocity_spread`,
    :func:`cosim.measure.metrics.containment_error` and
    ``max(np.linalg.norm(u, axis=1))`` with numpy's order of operations (the mean over the
    agents summed in id order, each row's squares in component order), to the bit.
    Positions (N, m) m, velocities (N, m) m/s, u (N, m) m/s^2; layer2 (s,) ids and
    radius_m (s,) their desired distances, m."""
    n, m = vel_mps.shape
    mean = np.zeros(m)
    for i in range(n):
        for c in range(m):
            mean[c] += vel_mps[i, c]
    for c in range(m):
        mean[c] = mean[c] / n
    worst = -math.inf
    for i in range(n):
        s2 = 0.0
        for c in range(m):
            d = vel_mps[i, c] - mean[c]
            s2 += d * d
        worst = _nanmax(worst, s2)
    contain = -math.inf
    for a in range(layer2.shape[0]):
        j = layer2[a]
        s2 = 0.0
        for c in range(m):
            d = pos_m[j, c] - pos_m[malicious, c]
            s2 += d * d
        contain = _nanmax(contain, abs(math.sqrt(s2) - radius_m[a]))
    u_max = -math.inf
    for i in range(n):
        s2 = 0.0
        for c in range(m):
            s2 += u_mps2[i, c] * u_mps2[i, c]
        u_max = _nanmax(u_max, math.sqrt(s2))
    return math.sqrt(worst), contain, u_max


def _adj_row(geo, i: int) -> np.ndarray:
    return geo.adj_row(i) if isinstance(geo, SparseGeometry) else geo.adj[i]


@numba.njit(cache=True, nogil=True)
def _finite_speed(u_mps2, vel_mps):
    """(finite, speed_max_mps) as :func:`cosim.measure.metrics.sample_checks` computes them."""
    total = 0.0
    v2max = 0.0
    for i in range(vel_mps.shape[0]):
        v2 = 0.0
        for c in range(vel_mps.shape[1]):
            total += u_mps2[i, c] + vel_mps[i, c]
            v2 += vel_mps[i, c] * vel_mps[i, c]
        v2max = max(v2max, v2)
    return math.isfinite(total), math.sqrt(v2max)


class _Checks:
    """The run loop's per-sample bookkeeping from the first sample's geometry on:
    :func:`cosim.measure.metrics.sample_checks` on an all-pairs geometry, :class:`_SparseChecks`
    on a :class:`controllers.neighbours.SparseGeometry`."""

    def __init__(self, geo0, malicious: int, not_l2: np.ndarray):
        self.initial_adj = geo0.adj.copy()
        self.malicious, self.not_l2 = malicious, not_l2
        self.sparse = _SparseChecks(geo0) if isinstance(geo0, SparseGeometry) else None
        self.broken = None if self.sparse else np.zeros_like(self.initial_adj)

    def __call__(self, geo, u_mps2, vel_mps):
        """(min_sep_m, intruded, finite, speed_max_mps) of this sample."""
        u, vel = np.ascontiguousarray(u_mps2), np.ascontiguousarray(vel_mps)
        if self.sparse is not None:
            return self.sparse(geo, self.malicious, self.not_l2, u, vel)
        return sample_checks(geo.dist_m, geo.adj, self.initial_adj, self.broken,
                             self.malicious, self.not_l2, u, vel)

    def broken_count(self) -> int:
        """Initial edges broken at some sample."""
        if self.sparse is not None:
            return self.sparse.broken_count()
        return int(np.triu(self.broken, 1).sum())


class _SparseChecks:
    """:func:`cosim.measure.metrics.sample_checks` on a
    :class:`controllers.neighbours.SparseGeometry`:
    the same results, in O(N k) (the initial edges kept as a CSR, each with a broken flag)."""

    def __init__(self, geo0: SparseGeometry):
        rows = np.repeat(np.arange(geo0.n), np.diff(geo0.indptr))[geo0.edge]
        self.e_rows = rows
        self.e_indices = np.ascontiguousarray(geo0.indices[geo0.edge])
        self.e_indptr = np.zeros(geo0.n + 1, dtype=np.intp)
        np.cumsum(np.bincount(rows, minlength=geo0.n), out=self.e_indptr[1:])
        self.broken = np.zeros(len(self.e_indices), dtype=bool)

    def __call__(self, geo: SparseGeometry, malicious: int, not_l2: np.ndarray, u, vel):
        sep = min_separation(geo.pos_m, geo.indptr, geo.indices, geo.dist, geo.R_m)
        lose_edges(geo.indptr, geo.indices, geo.edge, self.e_indptr, self.e_indices,
                   self.broken)
        intruded = bool((geo.adj_row(malicious) & not_l2).any())
        finite, speed_max = _finite_speed(u, vel)
        return sep, intruded, finite, speed_max

    def broken_count(self) -> int:
        """Initial edges (i < j) broken at some sample."""
        return int((self.broken & (self.e_indices > self.e_rows)).sum())


def run_loop(plant, controller, *, n_steps: int, dt_s: float, output_every: int,
             malicious: int, layer2, cage_radius_m, divergence_speed_mps: float,
             progress=None, stop: StopRequest | None = None, groups=(),
             journal=None, live=None, viewer=None) -> LoopResult:
    """Run ``n_steps`` control samples; see the module docstring. ``journal``
    (cosim.output.journal.Journal): the samples also go to disk as the run goes; ``live``
    (cosim.output.live.LiveRecording): and to the recording; ``viewer``
    (cosim.net.viewer.ViewerOut): and to a MAVLink viewer."""
    tel = TelemetryBuffer(plant.n_agents, plant.dim, controller.roles)
    tel.journal = journal
    tel.followers = [f for f in (live, viewer) if f is not None]
    l2 = list(layer2)
    not_l2 = np.ones(plant.n_agents, dtype=bool)
    not_l2[l2] = False
    l2_row = (np.asarray(l2, dtype=np.intp), _distances(cage_radius_m, malicious, len(l2)))
    res = LoopResult(0, 0.0, 0.0, tel, np.inf, 0.0)
    checks = None
    final_geo = None
    wall0 = time.perf_counter()
    halt = stop is not None and stop.requested
    st = plant.state()
    n = 0
    last_rec = None   # (n, pos, vel, u, geo) of the last recorded sample
    n_rec = 0         # samples recorded whole: in the telemetry and in res.H
    try:
        for n in range(n_steps + 1):
            record = n % output_every == 0 or halt or n == n_steps   # the last one too
            info = controller.step(st.pos_m, st.vel_mps, dt_s, want_H=record)
            u = info.u_mps2
            geo = info.geo
            if checks is None:
                checks = _Checks(geo, malicious, not_l2)
                res.initial_adj = checks.initial_adj
            sep, intruded, finite, speed_max = checks(geo, u, st.vel_mps)
            res.note(n * dt_s, sep, intruded)
            if record:
                swarm = _swarm_row(info, st, malicious, l2_row, cage_radius_m, sep, groups)
                tel.add(n, n * dt_s, st.pos_m, st.vel_mps, u, st.extra, swarm)
                res.H.append(info.H)
                last_rec, n_rec = (n, st.pos_m, st.vel_mps, u, geo), n_rec + 1
            res.final_pos_m, res.final_vel_mps, res.final_u_mps2 = st.pos_m, st.vel_mps, u
            final_geo = geo   # its (N, N) edges are taken once, after the loop
            res.steps_done = n
            if record and progress is not None:
                progress(n * dt_s, time.perf_counter() - wall0, swarm)
            res.error = _divergence(finite, speed_max, divergence_speed_mps, n * dt_s)
            if res.error is not None:
                res.diverged = True
                break
            if halt:
                res.interrupted, res.error = True, f"interrupted at t = {n * dt_s:.3f} s"
                break
            if n == n_steps:
                break
            plant.step(setpoint_precision(u))
            halt = stop is not None and stop.requested
            st = plant.state(extra=halt or (n + 1) % output_every == 0 or n + 1 == n_steps)
    except (KeyboardInterrupt, Exception) as exc:  # noqa: BLE001 - reported, data kept
        if interruption(exc) is not None:
            # raised anywhere, also half-way through recording a sample (over UDP a Ctrl-C
            # is a KeyboardInterrupt; or the SystemError compiled code made of one): the
            # telemetry and H end at the last sample recorded whole
            tel.truncate(n_rec)
            del res.H[n_rec:]
            if last_rec is not None:   # the last sample recorded whole is the final one
                (res.steps_done, res.final_pos_m, res.final_vel_mps, res.final_u_mps2,
                 final_geo) = last_rec
            res.interrupted = True
            res.error = f"interrupted at t = {res.steps_done * dt_s:.3f} s"
        else:
            res.diverged = True
            res.error = f"{type(exc).__name__} at t = {n * dt_s:.3f} s: {exc}"
    res.wall_time_s = time.perf_counter() - wall0
    res.sim_time_s = res.steps_done * dt_s
    res.final_adj = None if final_geo is None else final_geo.adj
    res.edges_broken_ever = 0 if checks is None else checks.broken_count()
    return res

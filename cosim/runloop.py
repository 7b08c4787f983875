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
metrics at every sample (:func:`cosim.metrics.sample_checks`, one compiled
pass), records telemetry every ``output_every`` samples (and asks the plant
for its extras, ``plant.state(extra=True)``, only for those samples) and
stops early on a non-finite or runaway state (outcome "diverged").
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .metrics import containment_error, sample_checks, velocity_spread
from .telemetry import TelemetryBuffer

__all__ = ["LoopResult", "run_loop", "setpoint_precision"]


def setpoint_precision(u_mps2: np.ndarray) -> np.ndarray:
    """The command as a float32 set-point carries it (returned as float64)."""
    return np.asarray(u_mps2, dtype=np.float32).astype(np.float64)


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


def run_loop(plant, controller, *, n_steps: int, dt_s: float, output_every: int,
             malicious: int, layer2, cage_radius_m: float, divergence_speed_mps: float,
             progress=None) -> LoopResult:
    """Run ``n_steps`` control samples; see the module docstring."""
    tel = TelemetryBuffer(plant.n_agents, plant.dim, controller.roles)
    l2 = list(layer2)
    not_l2 = np.ones(plant.n_agents, dtype=bool)
    not_l2[l2] = False
    res = LoopResult(0, 0.0, 0.0, tel, np.inf, 0.0)
    broken = None
    wall0 = time.perf_counter()
    st = plant.state()
    n = 0
    try:
        for n in range(n_steps + 1):
            record = n % output_every == 0
            info = controller.step(st.pos_m, st.vel_mps, dt_s, want_H=record)
            u = info.u_mps2
            geo = info.geo
            if res.initial_adj is None:
                res.initial_adj = geo.adj.copy()
                broken = np.zeros_like(geo.adj)
            sep, intruded, finite, speed_max = sample_checks(
                geo.dist_m, geo.adj, res.initial_adj, broken, malicious, not_l2,
                np.ascontiguousarray(u), np.ascontiguousarray(st.vel_mps))
            if sep < res.min_sep_m:
                res.min_sep_m, res.min_sep_t_s = sep, n * dt_s
            if intruded:
                res.intrusion_steps += 1
                if res.first_intrusion_t_s is None:
                    res.first_intrusion_t_s = n * dt_s
            if record:
                spread = velocity_spread(st.vel_mps)
                swarm = {
                    "H": info.H,
                    "k_hat_v": np.nan if info.k_hat is None else info.k_hat[0],
                    "k_hat_a": np.nan if info.k_hat is None else info.k_hat[1],
                    "k_hat_r": np.nan if info.k_hat is None else info.k_hat[2],
                    "velocity_spread_mps": spread,
                    "containment_error_m": containment_error(st.pos_m, malicious, l2,
                                                             cage_radius_m),
                    "malicious_accel_mps2": float(np.linalg.norm(u[malicious])),
                    "max_control_mps2": float(np.max(np.linalg.norm(u, axis=1))),
                    "min_separation_m": sep,
                    "malicious_n_neighbours": int(geo.adj[malicious].sum()),
                }
                tel.add(n, n * dt_s, st.pos_m, st.vel_mps, u, st.extra, swarm)
                res.H.append(info.H)
                if progress is not None:
                    progress(n * dt_s, time.perf_counter() - wall0, swarm)
            res.final_pos_m, res.final_vel_mps, res.final_u_mps2 = st.pos_m, st.vel_mps, u
            res.final_adj = geo.adj
            res.steps_done = n
            # a NaN or inf anywhere in u or the velocities makes their sum non-finite
            if not finite:
                res.diverged, res.error = True, f"non-finite state or command at t = {n * dt_s:.3f} s"
                break
            if speed_max > divergence_speed_mps:
                res.diverged = True
                res.error = (f"speed {speed_max:.3g} m/s above divergence_speed_mps at "
                             f"t = {n * dt_s:.3f} s")
                break
            if n == n_steps:
                break
            plant.step(setpoint_precision(u))
            st = plant.state(extra=(n + 1) % output_every == 0)
    except KeyboardInterrupt:
        res.interrupted, res.error = True, f"interrupted at t = {n * dt_s:.3f} s"
    except Exception as exc:  # noqa: BLE001 - reported, and everything recorded is kept
        res.diverged = True
        res.error = f"{type(exc).__name__} at t = {n * dt_s:.3f} s: {exc}"
    res.wall_time_s = time.perf_counter() - wall0
    res.sim_time_s = res.steps_done * dt_s
    res.edges_broken_ever = 0 if broken is None else int(np.triu(broken, 1).sum())
    return res

"""The run loop's side of a UDP run: the plant and controller objects it is given, and the
run's report (``summary.json`` ``counters.net``)."""
from __future__ import annotations

import numpy as np

from controllers.swarm import StepInfo
from cosim.plants.base import PlantState

__all__ = ["RX_DROPS", "InterruptedStart", "RemoteController", "RemoteSwarmPlant"]

RX_DROPS = ("not_mavlink_bytes", "mavlink1", "truncated", "unsupported_flags", "unknown_msg",
            "bad_crc", "bad_signature", "replayed", "unsigned", "decode_error",
            "wrong_target", "stale", "duplicate", "rx_errors", "rx_kernel_drops")


def plant_counters(net: dict, n: int) -> dict:
    """Per-UAV plant counts (lists of N) from the plant processes' reports, and ``net``."""
    plants = net["per_process"]["plants"]
    out: dict = {}
    for key in ("fallback_steps", "held_steps", "late_setpoints", "lost_setpoints",
                "setpoints_applied"):
        out[key] = [int(p.get(key, 0)) for p in plants]
    merged: dict[str, list[int]] = {}
    for i, p in enumerate(plants):
        for k, v in (p.get("plant_counters") or {}).items():
            merged.setdefault(k, [0] * n)[i] = int(np.sum(v))
    out.update(merged)
    out["net"] = net
    return out


class RemoteSwarmPlant:
    """The run loop's plant: the N plant processes (``state()`` gathers step n)."""

    def __init__(self, swarm):
        self.swarm = swarm
        self.n_agents, self.dim = swarm.n, swarm.dim

    def state(self, extra: bool = True) -> PlantState:
        return self.swarm.gather_states(extra)

    def step(self, accel_cmd_mps2) -> None:
        self.swarm.advance()

    def counters(self) -> dict:
        """Per-UAV plant counts (lists of N) and the UDP run's report under ``net``."""
        return plant_counters(self.swarm.net_report(), self.n_agents)

    def close(self) -> None:
        self.swarm.close()


class RemoteController:
    """The run loop's controller: relays the states, returns the controllers' set-points."""

    def __init__(self, swarm):
        self.swarm = swarm
        self.roles = swarm.local.roles
        self.layers = swarm.local.layers

    def step(self, pos_m, vel_mps, dt_s, want_H: bool = True) -> StepInfo:
        return self.swarm.control(pos_m, vel_mps, dt_s, want_H)


class InterruptedStart:
    """The run loop's plant after a Ctrl-C or SIGTERM during the UDP start-up: the
    initial state (step 0, recorded with the recorder's own law), then the interruption,
    so that the run writes its telemetry and summary (outcome interrupted, exit 130).
    ``report``: the UDP run's report so far (processes stopped and reaped)."""

    def __init__(self, init, report: dict):
        self.pos, self.vel = np.array(init.pos_m, dtype=float), np.array(init.vel_mps, dtype=float)
        self.n_agents, self.dim = self.pos.shape
        self.report = report

    def state(self, extra: bool = True) -> PlantState:
        return PlantState(self.pos.copy(), self.vel.copy())

    def step(self, accel_cmd_mps2) -> None:
        raise KeyboardInterrupt

    def counters(self) -> dict:
        return {"net": self.report}

    def close(self) -> None:
        pass   # the processes are stopped and reaped already (start_swarm)

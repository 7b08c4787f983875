"""What the residual detector's threshold and hold time must separate: the residuals of
normal agents and of a malicious one, under the conventional law (a2) before any flag.

For each plant, case (no malicious agent, flight_13uav's repulsive UAV 6, the collide type
(0.8, 40, 0)) and seed it runs flight_13uav under ``--controller paper-detect`` with a
threshold no residual reaches (so every UAV stays on (a2)), keeps every sample's residual
(:class:`controllers.detect.ResidualDetector`), and prints, for each hold time, the largest
held residual (the smallest over a hold window) of the agents that are not malicious, and
UAV 6's held residual over the first window and the first time it exceeds each threshold.

    python bench/detect_threshold.py [--plants ideal,pointmass] [--seeds 1,2,3] [--duration 20]
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from controllers.registry import preset
from controllers.swarm import SwarmController
from cosim.config.initial import initial_state
from cosim.plants.registry import make_plant
from cosim.run import with_command_limit
from cosim.loop.runloop import setpoint_precision
from cosim.config.scenario import apply_overrides, load_scenario

CASES = {"free": ["malicious.k_v=1.0", "malicious.k_a=1.0", "malicious.k_r=1.0"],
         "repulsive": [], "collide": ["malicious.k_a=40.0", "malicious.k_r=0.0"]}
HOLDS_S = (0.02, 0.1, 0.2, 0.5, 1.0, 2.0, 3.0)
THRESHOLDS = (0.1, 0.5, 1.0, 2.0, 5.0)


def residuals(plant_kind: str, case: str, seed: int, duration_s: float) -> tuple:
    """(dt_s, (steps, N) residuals) of one run with no flag."""
    sc = load_scenario("scenarios/flight_13uav.toml")
    if CASES[case]:
        sc = apply_overrides(sc, CASES[case])
    init = initial_state(sc, seed)
    dt = 1.0 / sc.sim.control_rate_hz
    cfg = with_command_limit(preset(sc.flocking_config(), "paper-detect"), sc, plant_kind)
    cfg = replace(cfg, detect=replace(cfg.detect, threshold_mps2=1e300, hold_s=dt))
    ctrl = SwarmController(cfg, init.pos_m, init.vel_mps)
    plant = make_plant(plant_kind, sc, init, dt, seed)
    try:
        for _ in range(int(round(duration_s / dt))):
            st = plant.state()
            info = ctrl.step(st.pos_m, st.vel_mps, dt)
            if ctrl.law.detector.history is None:
                ctrl.law.detector.history = []
            plant.step(setpoint_precision(info.u_mps2))
    finally:
        plant.close()
    return dt, np.array(ctrl.law.detector.history)


def held(r: np.ndarray, k: int) -> np.ndarray:
    """(steps - k + 1, N): the smallest residual over each window of k samples."""
    w = np.lib.stride_tricks.sliding_window_view(r, k, axis=0)
    return w.min(axis=-1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", default="ideal,pointmass")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--duration", type=float, default=20.0)
    a = ap.parse_args()
    for plant in a.plants.split(","):
        for case in CASES:
            for seed in (int(s) for s in a.seeds.split(",")):
                dt, r = residuals(plant, case, seed, a.duration)
                normal = np.arange(r.shape[1]) != 6 if case != "free" else slice(None)
                for h in HOLDS_S:
                    k = max(1, int(np.ceil(h / dt - 1e-9)))
                    hr = held(r, k)
                    peak = hr[:, normal].max()
                    line = (f"{plant:9s} {case:9s} seed {seed:2d} hold {h:4.2f} s: normal peak "
                            f"{peak:8.3g} m/s^2")
                    if case != "free":
                        first = [np.flatnonzero(hr[:, 6] > t) for t in THRESHOLDS]
                        times = ["never" if len(f) == 0 else f"{(f[0] + k) * dt:.2f}"
                                 for f in first]
                        line += (f"; UAV 6 first window {hr[0, 6]:8.3g}, first above "
                                 + ", ".join(f"{t:g}: {x}" for t, x in zip(THRESHOLDS, times)))
                    print(line, flush=True)


if __name__ == "__main__":
    main()

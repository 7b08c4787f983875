"""One run of a scenario: build plant and controllers, run the loop, write outputs.

Outputs in the run directory: ``summary.json`` (always, also after a failure),
``telemetry.parquet`` and ``swarm.parquet`` (see :mod:`cosim.telemetry`).
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controllers.swarm import SwarmController, preset

from .errors import ScenarioError
from .initial import initial_state
from .metrics import altitude_deviation, classify, containment_error, velocity_spread
from .plants.registry import plant_names
from .plants.registry import make_plant as _registry_make_plant
from .runloop import run_loop
from .scenario import Scenario

__all__ = ["RunOptions", "execute", "default_out_dir", "energy_bound_Q"]

PLANTS = plant_names()  # the registry's names at import (cosim.plants.registry)


@dataclass
class RunOptions:
    plant: str | None = None
    controller: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    out_dir: Path | None = None
    transport: str = "inproc"
    allow_violations: bool = False
    progress: object = None
    net: dict | None = None  # --transport udp settings (cosim.net.orchestrator.NetOptions)
    record: bool = True      # DIR/recording.rrd (cosim.recording)
    report: bool = False     # PNG figures in DIR (cosim.report); `cosim run` turns it on


def default_out_dir(sc: Scenario, opts: RunOptions) -> Path:
    plant = opts.plant or sc["sim"]["plant"]
    ctrl = opts.controller or sc["sim"]["controller"]
    seed = sc["scenario"]["seed"] if opts.seed is None else opts.seed
    return Path("runs") / f"{sc.name}-{ctrl}-{plant}-seed{seed}"


def energy_bound_Q(pos_m, vel_mps, R_m: float) -> float:
    """Q_bar of Section II-A: the paper's lower bound for E.

    .. math:: \\bar Q = \\tfrac12 \\sum_i v_i^T(0) v_i(0)
        + \\tfrac{N(N-1)}{2} \\max_{ij} \\bar V_{ij}(|x_{ij}(0)|)

    with the max over the pairs that are neighbours at t = 0.
    """
    n = len(pos_m)
    d = np.linalg.norm(pos_m[:, None] - pos_m[None], axis=-1)
    iu = np.triu_indices(n, 1)
    r = d[iu][(d[iu] > 0) & (d[iu] < R_m)]
    vbar = (R_m**2 - r**2) / r**2 + r**2 / (R_m**2 - r**2)
    return float(0.5 * np.sum(vel_mps**2) + n * (n - 1) / 2 * (vbar.max() if r.size else 0.0))


def _make_plant(kind: str, sc: Scenario, init, dt_s: float, seed: int | None = None,
                uav_ids=None):
    return _registry_make_plant(kind, sc, init, dt_s, seed, uav_ids)


def _max_increase(H) -> float:
    h = np.asarray([x for x in H if math.isfinite(x)])
    if h.size == 0:
        return float("nan")
    return float(np.max(h - np.minimum.accumulate(h)))


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


def execute(sc: Scenario, opts: RunOptions) -> tuple[dict, int]:
    """Run ``sc`` with ``opts``; returns (summary, exit code). Writes into opts.out_dir."""
    plant_kind = opts.plant or sc["sim"]["plant"]
    controller = opts.controller or sc["sim"]["controller"]
    seed = sc["scenario"]["seed"] if opts.seed is None else int(opts.seed)
    duration = sc["scenario"]["duration_s"] if opts.duration_s is None else opts.duration_s
    if duration <= 0:
        raise ScenarioError("--duration must be > 0")
    out = Path(opts.out_dir or default_out_dir(sc, opts))
    out.mkdir(parents=True, exist_ok=True)
    rate = sc["sim"]["control_rate_hz"]
    dt = 1.0 / rate
    n_steps = int(round(duration * rate))
    output_every = rate // sc["sim"]["output_rate_hz"]

    init = initial_state(sc, seed, opts.allow_violations)
    cfg = preset(sc.flocking_config(), controller)
    ctrl = SwarmController(cfg, init.pos_m, init.vel_mps)
    from .transports import start_transport  # noqa: PLC0415

    plant, loop_ctrl = start_transport(opts.transport, sc, opts, init, ctrl, plant_kind,
                                       controller, seed, dt, out)
    try:
        res = run_loop(plant, loop_ctrl, n_steps=n_steps, dt_s=dt, output_every=output_every,
                       malicious=cfg.malicious, layer2=ctrl.layers.layer2,
                       cage_radius_m=cfg.cage_radius_m,
                       divergence_speed_mps=sc["outcome"]["divergence_speed_mps"],
                       progress=opts.progress)
        counters = plant.counters()
    finally:
        plant.close()
    res.telemetry.write(out)

    l2 = list(ctrl.layers.layer2)
    i_f = cfg.malicious
    fin_pos, fin_vel = res.final_pos_m, res.final_vel_mps
    spread = velocity_spread(fin_vel)
    cont = containment_error(fin_pos, i_f, l2, cfg.cage_radius_m)
    nb_final = np.flatnonzero(res.final_adj[i_f])
    from controllers.graph import components

    comps = components(np.delete(np.delete(res.final_adj, i_f, 0), i_f, 1))
    alt_samples = res.telemetry.extra.get("alt_m")
    alt_dev = altitude_deviation(np.array(alt_samples)) if alt_samples else None
    outcome = classify(diverged=res.diverged or res.error is not None and not res.interrupted,
                       min_sep_m=res.min_sep_m, malicious_nbrs_final=nb_final, layer2=l2,
                       containment_m=cont, spread_mps=spread, thresholds=sc["outcome"],
                       altitude_dev_m=alt_dev)
    init_edges = np.triu(res.initial_adj, 1)
    summary = {
        "scenario": sc.name,
        "scenario_file": sc.path,
        "plant": plant_kind,
        "controller": controller,
        "transport": opts.transport,
        "seed": seed,
        "duration_s": duration,
        "control_rate_hz": rate,
        "sim_time_s": res.sim_time_s,
        "wall_time_s": res.wall_time_s,
        "real_time_factor": res.sim_time_s / res.wall_time_s if res.wall_time_s > 0 else None,
        "n_agents": sc.n,
        "sensing_radius_m": cfg.R_m,
        "edge_add_radius_m": cfg.R_add_m,
        "cage": {"radius_m": cfg.cage_radius_m, "members": [int(j) for j in ctrl.cage.members],
                 "offsets_m": np.asarray(ctrl.cage.offsets_m).tolist()},
        "malicious": [i_f],
        "layer2": l2,
        "layer3": list(ctrl.layers.layer3),
        "outcome": outcome,
        "error": res.error,
        "final": {
            "velocity_spread_mps": spread,
            "containment_error_m": cont,
            "malicious_accel_mps2": float(np.linalg.norm(res.final_u_mps2[i_f])),
            "max_control_mps2": float(np.max(np.linalg.norm(res.final_u_mps2, axis=1))),
            "malicious_neighbours": [int(j) for j in nb_final],
            "components": comps,
            "positions_m": fin_pos.tolist(),
            "velocities_mps": fin_vel.tolist(),
        },
        "min_separation_m": res.min_sep_m,
        "min_separation_t_s": res.min_sep_t_s,
        # largest |altitude - initial altitude| over the output samples, m (aircraft plants)
        "altitude_deviation_max_m": None if alt_dev is None else _num(alt_dev),
        "edges_initial": int(init_edges.sum()),
        "edges_lost": int((init_edges & ~np.triu(res.final_adj, 1)).sum()),
        "edges_broken_ever": res.edges_broken_ever,
        "malicious_intrusion": {
            "steps": res.intrusion_steps,
            "first_t_s": res.first_intrusion_t_s,
        },
        "lyapunov": {
            "H0": _num(res.H[0]) if res.H else None,
            "H_final": _num(res.H[-1]) if res.H else None,
            "max_increase": _num(_max_increase(res.H)),
            "H_bar": _num(ctrl.H_bar) if ctrl.H_bar is not None else None,
        },
        "estimate": {
            "k_hat": None if ctrl.estimator is None else ctrl.estimator.k_hat.tolist(),
            "k_true": ctrl.k_true.tolist(),
        },
        "energy_bound": {
            "E": cfg.E,
            "Q_bar": energy_bound_Q(init.pos_m, init.vel_mps, cfg.R_m),
        },
        "assumption_violations": init.violations,
        "counters": counters,
        "initial": {"positions_m": init.pos_m.tolist(), "velocities_mps": init.vel_mps.tolist()},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if opts.record:
        from .recording import write_recording  # noqa: PLC0415 - rerun only when recording

        try:
            write_recording(out / "recording.rrd", res.telemetry.arrays(), summary)
        except Exception as exc:  # noqa: BLE001 - the run's own outputs are kept
            print(f"cosim: recording not written: {type(exc).__name__}: {exc}", file=sys.stderr)
    if opts.report:
        from .report import write_report  # noqa: PLC0415 - matplotlib only when reporting

        try:
            write_report(out)
        except Exception as exc:  # noqa: BLE001 - the run's own outputs are kept
            print(f"cosim: figures not written: {type(exc).__name__}: {exc}", file=sys.stderr)
    code = 0 if res.error is None else (130 if res.interrupted else 1)
    return summary, code

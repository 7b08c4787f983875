"""Real-time factor of ``--transport udp`` (lock step) beside ``--transport inproc``.

    python bench/bench_udp.py                                   # paper_13uav, ideal, 2 s
    python bench/bench_udp.py scenarios/flight_13uav.toml --plant jsbsim --duration 10
    python bench/bench_udp.py scenarios/flight_13uav.toml --plant jsbsim --spawn exec  # as before
    python bench/bench_udp.py scenarios/flight_13uav.toml --plant jsbsim --duration 10 \
        --uavs-per-process 1,13 --repeat 2       # processes vs hosts, alternated, one table

Both runs use the same scenario, plant, seed and duration, one after the
other in this process. The RTF is simulated time over the run loop's wall
time (summary.json ``real_time_factor``; for udp this excludes starting the
2N processes, printed separately). It also checks that the two runs end at
the same positions (lock step reproduces inproc) and prints the per-step
cost and where it goes (the controllers' own compute time, from their
reports).

``--uavs-per-process K[,K...]`` (``[net].uavs_per_process``: one process hosts K UAVs'
plants, another their controllers) runs the UDP case once per K, and ``--repeat R`` R
times in turn (K1, K2, K1, K2, ...: the machine's load drifts alike over each), then
prints one line per K with the median CPU per step, start-up, and their ratios to the
first K. A per-UAV report's ``loop_cpu_s`` is its share of its host's CPU, so the CPU
per step is their sum plus the orchestrator's.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.net.common import free_base_port  # noqa: E402
from cosim.run import RunOptions, execute  # noqa: E402
from cosim.config.scenario import load_scenario  # noqa: E402


def _opts(**kw) -> RunOptions:
    for field in ("record", "report"):
        if field in RunOptions.__dataclass_fields__:
            kw[field] = False
    return RunOptions(**kw)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/paper_13uav.toml")
    ap.add_argument("--plant", default=None)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--spawn", choices=("fork", "exec"), default=None,
                    help="how the processes are started ([net].spawn; default fork: from a "
                         "fork server that loaded the stack once; exec: each a fresh python)")
    ap.add_argument("--uavs-per-process", default="1", metavar="K[,K...]",
                    help="UAVs per plant process and per controller process; several: "
                         "one UDP run each, in turn (default 1)")
    ap.add_argument("--repeat", type=int, default=1, metavar="R",
                    help="run the UDP cases R times, alternated (default 1)")
    args = ap.parse_args(argv)
    ks = [int(x) for x in args.uavs_per_process.split(",")]
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sc = load_scenario(args.scenario)
    rows: dict[int, list[dict]] = {k: [] for k in ks}
    with tempfile.TemporaryDirectory() as tmp:
        ref, code = execute(sc, _opts(plant=args.plant, duration_s=args.duration,
                                      out_dir=Path(tmp) / "inproc"))
        if code:
            print(f"run failed: inproc {ref['error']!r}")
            return 1
        for r in range(args.repeat):
            for k in ks:
                print(f"-- uavs per process {k} (round {r + 1} of {args.repeat}); "
                      f"load average {os.getloadavg()[0]:.2f}", flush=True)
                row = _udp_case(sc, args, ref, k, Path(tmp) / f"udp-{k}-{r}")
                if row is None:
                    return 1
                rows[k].append(row)
    if len(ks) > 1 or args.repeat > 1:
        _table(rows, ks)
    return 0


def _udp_case(sc, args, ref, k: int, out: Path) -> dict | None:
    t = time.perf_counter()
    udp, code_udp = execute(sc, _opts(plant=args.plant, duration_s=args.duration,
                                      out_dir=out, transport="udp",
                                      net={"base_port": free_base_port(sc.n),
                                           "spawn": args.spawn, "uavs_per_process": k}))
    total = time.perf_counter() - t
    if code_udp:
        print(f"run failed: udp {udp['error']!r}")
        return None
    n_steps = round(udp["sim_time_s"] * udp["control_rate_hz"])
    net = udp["counters"]["net"]
    ctrl_s = [c.get("compute_s", 0.0) for c in net["per_process"]["controllers"]]
    dpos = np.max(np.abs(np.array(udp["final"]["positions_m"])
                         - np.array(ref["final"]["positions_m"])))
    start_stop = total - udp["wall_time_s"]
    print(f"{sc.name}, {ref['plant']} plant, {sc.n} UAVs, {udp['control_rate_hz']} Hz, "
          f"{udp['sim_time_s']:g} s simulated ({n_steps} steps); {os.cpu_count()} CPUs; "
          f"{k} UAV(s) per process")
    print(f"  inproc        RTF {ref['real_time_factor']:8.3f}x   "
          f"{1e3 * ref['wall_time_s'] / n_steps:7.3f} ms/step")
    print(f"  udp lockstep  RTF {udp['real_time_factor']:8.3f}x   "
          f"{1e3 * udp['wall_time_s'] / n_steps:7.3f} ms/step   "
          f"(+ {start_stop:.1f} s to start and stop {net['processes']} processes)")
    print(f"  udp/inproc wall time per step: {udp['wall_time_s'] / ref['wall_time_s']:.1f}x; "
          f"controller compute {1e3 * np.mean(ctrl_s) / n_steps:.3f} ms/step/UAV "
          f"x {len(ctrl_s)} UAVs")
    plants, ctrls = net["per_process"]["plants"], net["per_process"]["controllers"]

    def ms(reports, key):  # mean CPU ms per step and UAV
        vals = [r.get(key) for r in reports if r.get(key) is not None]
        return 1e3 * float(np.mean(vals)) / n_steps if vals else float("nan")

    def total_ms(reports, key):  # CPU ms per step of all of them
        return 1e3 * sum(r.get(key) or 0.0 for r in reports) / n_steps

    cpu = {"plant": ms(plants, "loop_cpu_s"), "controller": ms(ctrls, "loop_cpu_s")}
    orch = 1e3 * net["router"].get("loop_cpu_s", float("nan")) / n_steps
    cpu_all = total_ms(plants, "loop_cpu_s") + total_ms(ctrls, "loop_cpu_s") + orch
    print(f"  CPU ms/step per UAV: plant {cpu['plant']:.3f} (physics "
          f"{ms(plants, 'plant_cpu_s'):.3f}), controller {cpu['controller']:.3f} (law "
          f"{ms(ctrls, 'law_cpu_s'):.3f}); orchestrator (router + run loop) {orch:.3f}; "
          f"all {net['processes']} processes + orchestrator {cpu_all:.1f} ms CPU/step = "
          f"{cpu_all / (os.cpu_count() or 1):.1f} ms on {os.cpu_count()} CPUs")
    tot = net["link_totals"]
    drops = {k: tot[k] for k in ("stale", "duplicate", "replayed", "rx_kernel_drops", "unsigned",
                                 "bad_signature", "truncated") if tot.get(k)}
    print(f"  messages {tot['tx_messages']} ({tot['tx_messages'] / n_steps:.0f}/step) + relayed "
          f"batches {net['router']['relay_datagrams']} datagrams "
          f"({net['router']['relay_datagrams'] / n_steps:.0f}/step), "
          f"dropped {net['rx_dropped_total']} {drops or ''}; re-sent states "
          f"{sum(p.get('resends', 0) for p in net['per_process']['plants'])}, set-points "
          f"{sum(c.get('resends', 0) for c in net['per_process']['controllers'])}")
    print(f"  final positions differ by {dpos:.3g} m; outcome {ref['outcome']} / "
          f"{udp['outcome']}; load average {os.getloadavg()[0]:.1f}", flush=True)
    return {"cpu_ms": cpu_all, "start_stop_s": start_stop, "processes": net["processes"],
            "wall_ms": 1e3 * udp["wall_time_s"] / n_steps,
            "ratio": ref["wall_time_s"] / udp["wall_time_s"], "dpos": dpos}


def _table(rows: dict[int, list[dict]], ks: list[int]) -> None:
    """One line per K: medians over the rounds, and ratios to the first K."""
    med = {k: {f: float(np.median([r[f] for r in rows[k]])) for f in rows[k][0]} for k in ks}
    base = med[ks[0]]
    print(f"\n  K   processes  CPU ms/step  start+stop s  wall ms/step  inproc/udp  "
          f"(medians of {len(rows[ks[0]])}; ratios to K = {ks[0]})")
    for k in ks:
        m = med[k]
        print(f"  {k:<3d} {m['processes']:9.0f}  {m['cpu_ms']:11.2f}  {m['start_stop_s']:12.2f}  "
              f"{m['wall_ms']:12.3f}  {m['ratio']:10.3f}   "
              f"CPU x{m['cpu_ms'] / base['cpu_ms']:.2f}, "
              f"start+stop x{m['start_stop_s'] / base['start_stop_s']:.2f}, "
              f"max |dpos| {max(r['dpos'] for r in rows[k]):.3g} m")


if __name__ == "__main__":
    sys.exit(main())

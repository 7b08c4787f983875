"""Real-time factor of ``--transport udp`` (lock step) beside ``--transport inproc``.

    python bench/bench_udp.py                                   # paper_13uav, ideal, 2 s
    python bench/bench_udp.py scenarios/flight_13uav.toml --plant jsbsim --duration 10
    python bench/bench_udp.py scenarios/flight_13uav.toml --plant jsbsim --spawn exec  # as before

Both runs use the same scenario, plant, seed and duration, one after the
other in this process. The RTF is simulated time over the run loop's wall
time (summary.json ``real_time_factor``; for udp this excludes starting the
2N processes, printed separately). It also checks that the two runs end at
the same positions (lock step reproduces inproc) and prints the per-step
cost and where it goes (the controllers' own compute time, from their
reports).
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
    args = ap.parse_args(argv)
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sc = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        ref, code = execute(sc, _opts(plant=args.plant, duration_s=args.duration,
                                      out_dir=Path(tmp) / "inproc"))
        t = time.perf_counter()
        udp, code_udp = execute(sc, _opts(plant=args.plant, duration_s=args.duration,
                                          out_dir=Path(tmp) / "udp", transport="udp",
                                          net={"base_port": free_base_port(sc.n),
                                               "spawn": args.spawn}))
        total = time.perf_counter() - t
    if code or code_udp:
        print(f"run failed: inproc {ref['error']!r}, udp {udp['error']!r}")
        return 1
    n_steps = round(udp["sim_time_s"] * udp["control_rate_hz"])
    net = udp["counters"]["net"]
    ctrl_s = [c.get("compute_s", 0.0) for c in net["per_process"]["controllers"]]
    dpos = np.max(np.abs(np.array(udp["final"]["positions_m"])
                         - np.array(ref["final"]["positions_m"])))
    print(f"{sc.name}, {ref['plant']} plant, {sc.n} UAVs, {udp['control_rate_hz']} Hz, "
          f"{udp['sim_time_s']:g} s simulated ({n_steps} steps); {os.cpu_count()} CPUs")
    print(f"  inproc        RTF {ref['real_time_factor']:8.3f}x   "
          f"{1e3 * ref['wall_time_s'] / n_steps:7.3f} ms/step")
    print(f"  udp lockstep  RTF {udp['real_time_factor']:8.3f}x   "
          f"{1e3 * udp['wall_time_s'] / n_steps:7.3f} ms/step   "
          f"(+ {total - udp['wall_time_s']:.1f} s to start and stop {net['processes']} processes)")
    print(f"  udp/inproc wall time per step: {udp['wall_time_s'] / ref['wall_time_s']:.1f}x; "
          f"controller compute {1e3 * np.mean(ctrl_s) / n_steps:.3f} ms/step/process "
          f"x {len(ctrl_s)} processes")
    plants, ctrls = net["per_process"]["plants"], net["per_process"]["controllers"]

    def ms(reports, key):  # mean CPU ms per step and process
        vals = [r.get(key) for r in reports if r.get(key) is not None]
        return 1e3 * float(np.mean(vals)) / n_steps if vals else float("nan")

    cpu = {"plant": ms(plants, "loop_cpu_s"), "controller": ms(ctrls, "loop_cpu_s")}
    orch = 1e3 * net["router"].get("loop_cpu_s", float("nan")) / n_steps
    cpu_all = sc.n * (cpu["plant"] + cpu["controller"]) + orch
    print(f"  CPU ms/step: plant {cpu['plant']:.3f} (physics {ms(plants, 'plant_cpu_s'):.3f}) "
          f"x {len(plants)}, controller {cpu['controller']:.3f} (law "
          f"{ms(ctrls, 'law_cpu_s'):.3f}) x {len(ctrls)}, orchestrator (router + run loop) "
          f"{orch:.3f}; all {cpu_all:.1f} ms CPU/step = {cpu_all / (os.cpu_count() or 1):.1f} ms "
          f"on {os.cpu_count()} CPUs")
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
          f"{udp['outcome']}; load average {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

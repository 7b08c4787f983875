"""The lock step over an impaired network: ``--transport udp --impair ...`` beside inproc.

    python bench/bench_impair.py                  # flight_13uav, JSBSim, the whole 60 s
    python bench/bench_impair.py --duration 5 --impair loss=0.2,dup=0.05,reorder=0.1

Runs the scenario in process, then over UDP lock step with every link impaired
(default: 20 % loss, 5 % duplication, 10 % reordering), one after the other in
this process, and prints both wall times, the largest difference of the final
positions (the lock step must absorb the impairment: <= 1e-6 m), both
outcomes, what the impairment did per link class (cosim.net.impair) and what
the lock step did about it (re-sends, re-forwarded batches, frames the
receivers dropped). Exit 1 if the runs differ by more than 1e-6 m or in
outcome.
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
from cosim.net.impair import parse_impair_spec  # noqa: E402
from cosim.run import RunOptions, execute  # noqa: E402
from cosim.config.scenario import apply_overrides, check_impair_table, load_scenario  # noqa: E402

DEFAULT_IMPAIR = "loss=0.2,dup=0.05,reorder=0.1"


def _opts(**kw) -> RunOptions:
    return RunOptions(record=False, report=False, **kw)


def _print_impair(udp: dict, n_steps: int) -> None:
    net = udp["counters"]["net"]
    for cls, c in net["impair"]["by_class"].items():
        rate = c["dropped"] / c["sent"] if c["sent"] else float("nan")
        print(f"  {cls:9s} sent {c['sent']:6d} ({c['sent'] / n_steps:5.1f}/step)  dropped "
              f"{c['dropped']:5d} ({rate:.3f})  duplicated {c['duplicated']:4d}  reordered "
              f"{c['reordered']:4d}  corrupted {c['corrupted']:3d}  delayed {c['delayed']:5d}")
    tot = net["link_totals"]
    drops = {k: tot[k] for k in ("bad_crc", "bad_signature", "truncated", "replayed",
                                 "duplicate", "stale") if tot.get(k)}
    r = net["router"]
    plants, ctrls = net["per_process"]["plants"], net["per_process"]["controllers"]
    print(f"  lock step: re-sent states {sum(p.get('resends', 0) for p in plants)}, set-points "
          f"{sum(c.get('resends', 0) for c in ctrls)}; batches re-forwarded "
          f"{r.get('reforwards', 0)}; receivers dropped {drops}")
    c = udp["counters"]
    print(f"  set-points applied {min(c['setpoints_applied'])}-{max(c['setpoints_applied'])} "
          f"per UAV; fallback steps {sum(c['fallback_steps'])}, lost {sum(c['lost_setpoints'])}, "
          f"controllers lost {len(net['controllers_lost'])}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/flight_13uav.toml")
    ap.add_argument("--plant", default="jsbsim")
    ap.add_argument("--duration", type=float, default=None, help="default: the scenario's")
    ap.add_argument("--impair", default=DEFAULT_IMPAIR, help="as cosim run --impair")
    args = ap.parse_args(argv)
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    sc = load_scenario(args.scenario)
    impaired = apply_overrides(sc, {"net.impair": check_impair_table(
        "--impair: ", parse_impair_spec(args.impair))})
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        ref, code = execute(sc, _opts(plant=args.plant, duration_s=args.duration,
                                      out_dir=Path(tmp) / "inproc"))
        t_ref = time.perf_counter() - t
        t = time.perf_counter()
        udp, code_udp = execute(impaired, _opts(plant=args.plant, duration_s=args.duration,
                                                out_dir=Path(tmp) / "udp", transport="udp",
                                                net={"base_port": free_base_port(sc.n)}))
        t_udp = time.perf_counter() - t
    if code or code_udp:
        print(f"run failed: inproc {ref['error']!r}, udp {udp['error']!r}")
        return 1
    n_steps = round(udp["sim_time_s"] * udp["control_rate_hz"])
    dpos = float(np.max(np.abs(np.array(udp["final"]["positions_m"])
                               - np.array(ref["final"]["positions_m"]))))
    print(f"{sc.name}, {ref['plant']} plant, {sc.n} UAVs, {udp['sim_time_s']:g} s simulated "
          f"({n_steps} steps); --impair {args.impair}; {os.cpu_count()} CPUs")
    print(f"  inproc          wall {t_ref:7.1f} s (run loop {ref['wall_time_s']:.1f} s, "
          f"{ref['real_time_factor']:.2f}x real time)")
    print(f"  udp, impaired   wall {t_udp:7.1f} s (run loop {udp['wall_time_s']:.1f} s, "
          f"{udp['real_time_factor']:.2f}x real time, "
          f"{1e3 * udp['wall_time_s'] / n_steps:.1f} ms/step)")
    _print_impair(udp, n_steps)
    same = dpos <= 1e-6 and udp["outcome"] == ref["outcome"]
    print(f"  final positions differ by {dpos:.3g} m; outcome {ref['outcome']} / "
          f"{udp['outcome']}: {'equal' if same else 'DIFFERENT'}; load average "
          f"{os.getloadavg()[0]:.1f}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

"""Late set-points of a real-time UDP run, with and without cores kept busy by others.

    python bench/bench_realtime.py                     # flight_13uav, JSBSim, 60 s, K = 13, no load
    python bench/bench_realtime.py --uavs-per-process 1,13 --busy 0,1 --duration 60
    flock /work/udp.lock python bench/bench_realtime.py ...   # on a machine others share

Each case is one ``cosim run SCENARIO --plant P --transport udp --clock realtime
--duration D --uavs-per-process K`` in a child process; ``--busy B`` starts B
processes that each keep a core busy (``python -c "while 1: pass"``) for the run
and ends them after it. The cases run in turn (every K with every B, ``--repeat``
times), so a drift of the machine's load falls alike on each. One line per run:
the load average (1 min, ``os.getloadavg``) before it, the processes, the outcome,
the real-time factor, and the plants' counters summed over the UAVs (summary.json
``counters.net.per_process.plants``): set-points applied on time, held, late
(received after their period ended), fallback steps, overruns (a period ended more
than a period late), the router's steps relayed with filled states, and how early the set-points on
time came (``setpoint_margin_ms``, pooled over the UAVs: the 1st percentile and the
median, in whole ms before the end of their period).
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

PLANT_KEYS = ("steps", "setpoints_applied", "held_steps", "late_setpoints", "fallback_steps",
              "overruns")


def _case(args, k: int, busy: int, out: Path) -> dict:
    hogs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(busy)]
    load = os.getloadavg()[0]
    try:
        cmd = [sys.executable, "-m", "cosim", "run", args.scenario, "--transport", "udp",
               "--clock", "realtime", "--duration", str(args.duration), "--out", str(out),
               "--uavs-per-process", str(k), "--quiet", "--no-record", "--no-report"]
        if args.plant:
            cmd += ["--plant", args.plant]
        done = subprocess.run(cmd, capture_output=True, text=True)
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    if done.returncode != 0:
        raise SystemExit(f"cosim run failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    s = json.loads((out / "summary.json").read_text())
    net = s["counters"]["net"]
    plants = net["per_process"]["plants"]
    row = {"K": k, "busy": busy, "load": load, "processes": net["processes"],
           "outcome": s["outcome"], "rtf": s["real_time_factor"]}
    for key in PLANT_KEYS:
        row[key] = sum(int(p.get(key) or 0) for p in plants)
    row["filled"] = net["router"].get("states_filled", 0)
    hist = [sum(col) for col in zip(*(p.get("setpoint_margin_ms") or [] for p in plants))]
    row["margin_p01_ms"], row["margin_p50_ms"] = (_quantile(hist, q) for q in (0.01, 0.5))
    return row


def _quantile(hist: list[int], q: float) -> int | str:
    """The bin (whole ms) below which a fraction ``q`` of the counts of ``hist`` lie."""
    total, acc = sum(hist), 0
    for m, c in enumerate(hist):
        acc += c
        if total and acc >= q * total:
            return m
    return "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="scenarios/flight_13uav.toml")
    ap.add_argument("--plant", default="jsbsim")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--uavs-per-process", default="13", metavar="K[,K...]")
    ap.add_argument("--busy", default="0", metavar="B[,B...]",
                    help="processes each keeping a core busy during the run (default 0)")
    ap.add_argument("--repeat", type=int, default=1, metavar="R")
    args = ap.parse_args(argv)
    ks = [int(x) for x in args.uavs_per_process.split(",")]
    busies = [int(x) for x in args.busy.split(",")]
    os.environ.setdefault("JSBSIM_DEBUG", "0")
    cols = ("K", "busy", "load", "processes", "outcome", "rtf", *PLANT_KEYS, "filled",
            "margin_p01_ms", "margin_p50_ms")
    print(" ".join(f"{c:>12}" for c in cols), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for r, (k, busy) in itertools.product(range(args.repeat), itertools.product(ks, busies)):
            row = _case(args, k, busy, Path(tmp) / f"k{k}-b{busy}-{r}")
            print(" ".join(f"{row[c]:>12.3f}" if isinstance(row[c], float) else f"{row[c]:>12}"
                           for c in cols), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

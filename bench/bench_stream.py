"""What a run with its recording costs, by wall clock and by CPU: for comparing versions.

Usage: python bench/bench_stream.py [--scenario scenarios/paper_13uav.toml]
       [--plant P] [--duration S] [--repeats 3] [--live ADDRESS]
Runs ``execute`` ``--repeats`` times with the recording on and the figures off (as
``cosim run SCENARIO --no-report``) and prints the medians of the whole call's wall time,
of its CPU time (this process, every thread: rerun encodes and writes in threads of its
own) and of the loop's real-time factor. The CPU time is the steadier figure on a shared
machine. To compare two checkouts, run it alternately with ``PYTHONPATH`` set to each
(the script uses only ``execute`` and ``RunOptions``' long-standing fields).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.config.scenario import load_scenario
from cosim.run import RunOptions, execute

ROOT = Path(__file__).resolve().parents[1]


def one(sc, plant, duration_s, live) -> tuple[float, float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        opts = RunOptions(out_dir=Path(tmp), plant=plant, duration_s=duration_s, record=True,
                          report=False)
        if live is not None:
            from cosim.output.live import parse_live

            opts.live = parse_live(live)
        w0, c0 = time.perf_counter(), time.process_time()
        s, _ = execute(sc, opts)
        return time.perf_counter() - w0, time.process_time() - c0, s["real_time_factor"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_13uav.toml"))
    ap.add_argument("--plant")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--live", help="also stream to this viewer (rerun+http://HOST:PORT/proxy)")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    runs = [one(sc, a.plant, a.duration, a.live) for _ in range(a.repeats)]
    wall, cpu, rtf = (statistics.median(r[k] for r in runs) for k in range(3))
    print(f"{sc.name} {a.plant or sc['sim']['plant']}: wall {wall:.3f} s, CPU {cpu:.3f} s, "
          f"loop {rtf:.2f}x real time (medians of {a.repeats}; wall "
          f"{', '.join(f'{r[0]:.2f}' for r in runs)}; CPU "
          f"{', '.join(f'{r[1]:.2f}' for r in runs)})")


if __name__ == "__main__":
    main()

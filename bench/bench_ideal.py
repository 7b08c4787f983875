"""Real-time factor of paper_13uav on the ideal plant (in-process).

Usage: python bench/bench_ideal.py [--repeats 3] [--duration 75]
Prints the median real-time factor (sim time / wall time of the run loop) at
the scenario's step (500 Hz; the convergence test halves it) and at half that
step, by the wall clock and per CPU second of this process (steadier on a
shared machine). Target on the 2-core machine: >= 4x real time at the
scenario's step.
"""
from __future__ import annotations

import argparse
import re
import statistics
import tempfile
import time
from pathlib import Path

from cosim.run import RunOptions, execute
from cosim.config.scenario import parse_scenario

ROOT = Path(__file__).resolve().parents[1]


def rtf(rate_hz: int, duration_s: float) -> tuple[float, float]:
    """(wall-clock RTF of the run loop, sim time / CPU time of the whole run)."""
    text = (ROOT / "scenarios" / "paper_13uav.toml").read_text()
    text = re.sub(r"(?m)^control_rate_hz = .*$", f"control_rate_hz = {rate_hz}", text)
    sc = parse_scenario(text, "paper_13uav.toml")
    with tempfile.TemporaryDirectory() as tmp:
        c0 = time.process_time()
        s, _ = execute(sc, RunOptions(out_dir=Path(tmp), duration_s=duration_s, record=False))
        cpu = time.process_time() - c0
    return s["real_time_factor"], s["sim_time_s"] / cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=75.0)
    a = ap.parse_args()
    for rate in (500, 1000):
        runs = [rtf(rate, a.duration) for _ in range(a.repeats)]
        wall = [r[0] for r in runs]
        cpu = [r[1] for r in runs]
        print(f"paper_13uav ideal, {rate} Hz step, {a.duration:.0f} s: real-time factor "
              f"median {statistics.median(wall):.2f}x wall-clock (runs: "
              f"{', '.join(f'{r:.2f}' for r in wall)}), {statistics.median(cpu):.2f}x per "
              f"CPU second")


if __name__ == "__main__":
    main()

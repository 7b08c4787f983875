"""What the rerun recording costs: the same run with and without DIR/recording.rrd.

Usage: python bench/bench_recording.py [--scenario scenarios/paper_13uav.toml]
       [--duration 75] [--repeats 3]
Runs ``execute`` alternately with ``record=False`` and ``record=True`` (same
scenario, seed and duration) and prints the medians of the whole call's wall
time, their difference, and the size of the .rrd; then the median time of
``write_recording`` alone on that run's telemetry (the cost without the noise
of two whole runs; rerun already imported).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def one(sc, duration_s: float, record: bool, keep: Path | None = None) -> tuple[float, int]:
    with tempfile.TemporaryDirectory() as tmp:
        out = keep or Path(tmp)
        t0 = time.perf_counter()
        execute(sc, RunOptions(out_dir=out, duration_s=duration_s, record=record))
        wall = time.perf_counter() - t0
        rrd = out / "recording.rrd"
        return wall, rrd.stat().st_size if rrd.exists() else 0


def write_only(run_dir: Path, repeats: int) -> list[float]:
    from cosim.output.recording import write_recording
    from cosim.output.rundir import load_run

    summary, data = load_run(run_dir)
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        write_recording(run_dir / "again.rrd", data, summary)
        out.append(time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper_13uav.toml"))
    ap.add_argument("--duration", type=float, default=75.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    off, on, size = [], [], 0
    keep = Path(tempfile.mkdtemp())
    for _ in range(a.repeats):
        off.append(one(sc, a.duration, False)[0])
        w, size = one(sc, a.duration, True, keep)
        on.append(w)
    alone = write_only(keep, a.repeats)
    m_off, m_on = statistics.median(off), statistics.median(on)
    print(f"{sc.name}, {a.duration:g} s simulated, {a.repeats} repeats (medians of the whole run)")
    print(f"  without recording  {m_off:7.2f} s   (runs: {', '.join(f'{x:.2f}' for x in off)})")
    print(f"  with recording     {m_on:7.2f} s   (runs: {', '.join(f'{x:.2f}' for x in on)})")
    print(f"  recording costs    {m_on - m_off:7.2f} s   ({100 * (m_on - m_off) / m_off:.1f} % "
          f"of the run); recording.rrd {size / 1e6:.1f} MB")
    print(f"  write_recording alone {statistics.median(alone):.2f} s   (runs: "
          f"{', '.join(f'{x:.2f}' for x in alone)})")
    import shutil

    shutil.rmtree(keep, ignore_errors=True)


if __name__ == "__main__":
    main()

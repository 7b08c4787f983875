"""How long ``cosim sweep`` takes to exit after a signal, with a run in flight.

A study of two runs of paper_13uav on a LocalCluster of 2 workers: one of 1 s, one of
100000 s that cannot end first. Once the first row is in results.parquet (and
``--settle`` seconds more, so that the long run is well under way), SIGTERM goes to the
sweep process; the figure is the time from the signal to its exit (wall clock, this
process's monotonic clock). Each repeat is a fresh sweep in a temporary directory; the
median and the range are printed, with the load average before and after.

    python bench/bench_sweep_stop.py [--repeats 5] [--settle 1.0] [--signal TERM|INT]
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "paper_13uav.toml"


def one_stop(tmp: Path, settle_s: float, signum: int) -> tuple[float, int]:
    """(seconds from the signal to the sweep's exit, its exit code)."""
    study = tmp / "s.toml"
    study.write_text(f'[study]\nname = "stop"\nbase = "{BASE}"\n'
                     '[set]\n"sim.output_rate_hz" = 10\n'
                     '[grid]\n"scenario.duration_s" = [1.0, 100000.0]\n')
    out = tmp / "out"
    proc = subprocess.Popen([sys.executable, "-m", "cosim.cli.sweep", str(study), "--workers",
                             "2", "--out", str(out), "--quiet"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        while not (out / "results.parquet").exists():
            if proc.poll() is not None:
                raise SystemExit(f"the sweep exited ({proc.returncode}) before its first row: "
                                 f"{proc.stderr.read()}")
            time.sleep(0.05)
        time.sleep(settle_s)
        t0 = time.monotonic()
        proc.send_signal(signum)
        proc.communicate()
        return time.monotonic() - t0, proc.returncode
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--settle", type=float, default=1.0, metavar="S",
                    help="seconds between the first row and the signal (default: 1)")
    ap.add_argument("--signal", choices=("TERM", "INT"), default="TERM")
    args = ap.parse_args()
    if args.repeats < 1 or not 0 <= args.settle <= 600:   # also refuses NaN
        ap.error(f"--repeats must be at least 1 and --settle 0 to 600 s, got {args.repeats}, "
                 f"{args.settle}")
    signum = getattr(signal, f"SIG{args.signal}")
    print(f"load average before: {os.getloadavg()}")
    took = []
    for r in range(args.repeats):
        with tempfile.TemporaryDirectory(prefix="bench_sweep_stop-") as d:
            s, code = one_stop(Path(d), args.settle, signum)
        print(f"  repeat {r + 1}: exit {code} after {s:.2f} s", flush=True)
        took.append(s)
    print(f"SIG{args.signal} to exit: median {statistics.median(took):.2f} s "
          f"(min {min(took):.2f}, max {max(took):.2f}) over {len(took)} sweeps")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()

"""flight_13uav on JSBSim in-process, beside the same 13 JSBSim models stepped bare.

Usage: python bench/bench_flight.py [--repeats 3] [--duration 60] [--scenario FILE]

Alternates, ``--repeats`` times: (a) ``flight_13uav`` with ``--plant jsbsim``
in-process (controllers at 50 Hz, the FBL layer, JSBSim at the scenario's
physics rate; no recording, no figures), timing the run loop; (b) 13 trimmed
JSBSim models stepped bare at the same physics rate for the same simulated
time (bench/bench_jsbsim_bare.py's swarm). Prints both medians and the median of
the per-pair ratios (each of two runs adjacent in time: the machine's speed drifts).
Targets on the 2-core machine: (a) >= 20x real time, (a)/(b) >= 0.4.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_jsbsim_bare import check_airborne, make_swarm, time_swarm  # noqa: E402

from cosim.run import RunOptions, execute  # noqa: E402
from cosim.scenario import load_scenario  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "flight_13uav.toml",
                    help="scenario file (default scenarios/flight_13uav.toml)")
    a = ap.parse_args()
    if a.repeats < 1 or not a.duration > 0:
        ap.error(f"--repeats must be at least 1 and --duration > 0 s, got {a.repeats}, "
                 f"{a.duration}")
    sc = load_scenario(a.scenario)
    rate = sc["flight"]["physics_rate_hz"]
    full, bare = [], []
    for _ in range(a.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            s, code = execute(sc, RunOptions(plant="jsbsim", duration_s=a.duration,
                                             out_dir=Path(tmp), record=False, report=False))
        if code:
            raise SystemExit(f"flight_13uav on jsbsim failed: {s['error']}")
        full.append(s["real_time_factor"])
        fdms = make_swarm(sc.n, rate, None)
        n_steps = int(round(a.duration * rate))
        wall, _ = time_swarm(fdms, n_steps)
        check_airborne(fdms)
        bare.append(n_steps / rate / wall)
    f, b = statistics.median(full), statistics.median(bare)
    print(f"flight_13uav, jsbsim, in-process, {a.duration:g} s: real-time factor median "
          f"{f:.1f}x (runs {', '.join(f'{x:.1f}' for x in full)})")
    print(f"13 JSBSim models bare at {rate} Hz, same run: median {b:.1f}x "
          f"(runs {', '.join(f'{x:.1f}' for x in bare)})")
    ratios = [x / y for x, y in zip(full, bare)]
    print(f"ratio full / bare: {statistics.median(ratios):.2f}, the median of the {a.repeats} "
          f"pairs adjacent in time ({min(ratios):.2f}-{max(ratios):.2f}); of the medians "
          f"{f / b:.2f}")


if __name__ == "__main__":
    main()

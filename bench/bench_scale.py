"""Real-time factor against the number of UAVs, for generated swarms (cosim.config.generate).

Usage: python bench/bench_scale.py [--sizes 13,50,100,200,500,1000] [--duration 10]
                                   [--jsbsim-sizes 13,50,100] [--jsbsim-duration 10] [--pairs 5]
                                   [--max-steps N] [--neighbours auto|dense|sparse]

Cases, each on a generated lattice (``cosim generate --n N --layout lattice``), in
process, no recording and no figures, one run each:

* ideal plant at 50 Hz with the flight gains (``--from scenarios/flight_13uav.toml``,
  ``--plant ideal``): a step a flight computer takes;
* ideal plant at 500 Hz with the paper's gains (``--from scenarios/paper_13uav.toml``);
* JSBSim (``--from scenarios/flight_13uav.toml --plant jsbsim``) beside the same N JSBSim
  models stepped bare at the same physics rate for the same simulated time
  (bench/bench_jsbsim_bare.py's swarm), in the same run: ``--pairs`` times each, in
  process then bare, so that each ratio is of two runs adjacent in time (this machine's
  speed drifts 10-30 % over minutes); the table shows the median run of each, the ratio
  line the median of the per-pair ratios with their range.

For large N a case may be shortened so that it runs at most ``--max-steps`` control steps
times 100 UAVs of work (the duration actually run is printed). Prints one table
(N, simulated s, run-loop wall s, real-time factor, the CPU seconds of the whole run, and
the run loop's own CPU seconds per simulated second, from the first to the last telemetry
sample: steadier on a shared machine, and free of the set-up and output writing that do
not grow with the duration) and the growth exponent p of wall (and CPU) time per
simulated second ~ N^p fitted by least squares on log-log from N = 100 to 1000.
``--neighbours`` forces the all-pairs or the candidate-pair geometry
(:mod:`controllers.neighbours`; default: chosen by N, candidate pairs above 64 UAVs).
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from controllers import neighbours  # noqa: E402
from cosim.config.generate import generate  # noqa: E402
from cosim.run import RunOptions, execute  # noqa: E402
from cosim.config.scenario import parse_scenario  # noqa: E402

FLIGHT = REPO / "scenarios" / "flight_13uav.toml"
PAPER = REPO / "scenarios" / "paper_13uav.toml"


def _scenario(n: int, base: Path):
    return parse_scenario(generate(n, layout="lattice", seed=1, base_scenario_path=base),
                          f"generated lattice {n} from {base.name}")


class _LoopClock:
    """The run's progress callback: CPU time at the first and the last telemetry sample,
    i.e. of the run loop alone (stepping, control, checks, telemetry), without the set-up
    and the writing of the outputs."""

    def __init__(self):
        self.first = self.last = None
        self.t_first = self.t_last = 0.0

    def __call__(self, t_s, wall_s, swarm) -> None:
        now = time.process_time()
        if self.first is None:
            self.first, self.t_first = now, t_s
        self.last, self.t_last = now, t_s

    def cpu_per_sim_s(self) -> float:
        dt = self.t_last - self.t_first
        return (self.last - self.first) / dt if dt > 0 else float("nan")


def run_case(n: int, base: Path, plant: str, duration_s: float) -> dict:
    """One in-process run; its simulated time, run-loop wall time, real-time factor, the
    whole run's CPU time and the run loop's CPU time per simulated second."""
    sc = _scenario(n, base)
    clock = _LoopClock()
    with tempfile.TemporaryDirectory() as tmp:
        c0 = time.process_time()
        s, code = execute(sc, RunOptions(plant=plant, duration_s=duration_s, out_dir=Path(tmp),
                                         record=False, report=False, progress=clock))
        cpu = time.process_time() - c0
    if code and s.get("error"):
        raise SystemExit(f"N = {n} {plant} from {base.name} failed: {s['error']}")
    return {"sim_s": s["sim_time_s"], "wall_s": s["wall_time_s"], "cpu_s": cpu,
            "loop_cpu_per_s": clock.cpu_per_sim_s(),
            "rtf": s["real_time_factor"], "outcome": s["outcome"]}


def run_bare(n: int, rate_hz: int, duration_s: float) -> dict:
    from bench_jsbsim_bare import check_airborne, make_swarm, time_swarm  # noqa: PLC0415

    fdms = make_swarm(n, rate_hz, None)
    steps = int(round(duration_s * rate_hz))
    wall, cpu = time_swarm(fdms, steps)
    check_airborne(fdms)
    return {"sim_s": steps / rate_hz, "wall_s": wall, "cpu_s": cpu,
            "rtf": steps / rate_hz / wall}


def growth_exponent(rows: list[tuple[int, dict]], lo: int = 100, hi: int = 1000,
                    key: str = "wall_s", per_sim: bool = True) -> float:
    """Least-squares slope of log(``key`` s per simulated s) against log N, lo <= N <= hi
    (``per_sim`` False: ``key`` is already per simulated second)."""
    pts = [(math.log(n), math.log(r[key] / (r["sim_s"] if per_sim else 1.0)))
           for n, r in rows if lo <= n <= hi]
    if len(pts) < 2:
        return float("nan")
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    return (sum((x - mx) * (y - my) for x, y in pts)
            / sum((x - mx) ** 2 for x, _ in pts))


def _duration(n: int, rate_hz: int, duration_s: float, max_steps: int) -> float:
    """``duration_s``, shortened so that steps * N <= max_steps * 100."""
    steps = duration_s * rate_hz
    cap = max_steps * 100 / n
    return duration_s if steps <= cap else max(1.0, round(cap / rate_hz, 1))


def _at_least_one(text: str) -> int:
    """argparse type: an integer >= 1 (else the one-line usage error, exit 2)."""
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return k


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="13,50,100,200,500,1000")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--jsbsim-sizes", default="13,50,100")
    ap.add_argument("--jsbsim-duration", type=float, default=10.0)
    ap.add_argument("--pairs", type=_at_least_one, default=5,
                    help="JSBSim: in-process and bare runs, alternated, this many times each")
    ap.add_argument("--max-steps", type=int, default=5000,
                    help="shorten a case above this many control steps x 100 UAVs")
    ap.add_argument("--neighbours", choices=neighbours.MODES, default="auto")
    a = ap.parse_args(argv)
    neighbours.FORCE = None if a.neighbours == "auto" else a.neighbours
    sizes = [int(x) for x in a.sizes.split(",") if x]
    jsizes = [int(x) for x in a.jsbsim_sizes.split(",") if x]
    t0 = time.perf_counter()
    for base in (FLIGHT, PAPER):   # compile / load the numba kernels outside the timings
        run_case(13, base, "ideal", 0.2)
    table: dict[str, list[tuple[int, dict]]] = {}
    for label, base, rate in (("ideal 50 Hz, flight gains", FLIGHT, 50),
                              ("ideal 500 Hz, paper gains", PAPER, 500)):
        rows = table.setdefault(label, [])
        for n in sizes:
            dur = _duration(n, rate, a.duration, a.max_steps)
            r = run_case(n, base, "ideal", dur)
            rows.append((n, r))
            print(f"{label}: N = {n}: {r['sim_s']:.1f} s in {r['wall_s']:.1f} s "
                  f"({r['cpu_s']:.1f} CPU s), {r['rtf']:.2f}x, run loop "
                  f"{r['loop_cpu_per_s']:.4f} CPU s per sim s ({r['outcome']})", flush=True)
    phys = _scenario(13, FLIGHT)["flight"]["physics_rate_hz"]
    pairs: dict[int, list[tuple[float, float]]] = {}
    for n in jsizes:
        rs, bs = [], []
        for _ in range(a.pairs):   # in process, then bare, adjacent in time
            r = run_case(n, FLIGHT, "jsbsim", a.jsbsim_duration)
            b = run_bare(n, phys, a.jsbsim_duration)
            rs.append(r)
            bs.append(b)
            pairs.setdefault(n, []).append((r["rtf"] / b["rtf"],
                                            b["cpu_s"] / b["sim_s"] / r["loop_cpu_per_s"]))
        r = min(rs, key=lambda x: abs(x["rtf"] - statistics.median(y["rtf"] for y in rs)))
        b = min(bs, key=lambda x: abs(x["rtf"] - statistics.median(y["rtf"] for y in bs)))
        table.setdefault("jsbsim in process", []).append((n, r))
        table.setdefault(f"jsbsim bare, {phys} Hz", []).append((n, b))
        wall = [w for w, _ in pairs[n]]
        cpu = [c for _, c in pairs[n]]
        print(f"jsbsim: N = {n}: in process {r['rtf']:.2f}x, bare {b['rtf']:.2f}x (medians of "
              f"{a.pairs}); ratio per pair by the wall clock {statistics.median(wall):.2f} "
              f"({min(wall):.2f}-{max(wall):.2f}), by CPU time {statistics.median(cpu):.2f} "
              f"({min(cpu):.2f}-{max(cpu):.2f})", flush=True)
    print()
    print("| case | N | simulated s | wall s | real-time factor | CPU s (whole run) "
          "| run-loop CPU s per sim s | sim s per run-loop CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    for label, rows in table.items():
        for n, r in rows:
            lc = r.get("loop_cpu_per_s", r["cpu_s"] / r["sim_s"])
            print(f"| {label} | {n} | {r['sim_s']:.1f} | {r['wall_s']:.1f} | {r['rtf']:.2f} "
                  f"| {r['cpu_s']:.2f} | {lc:.4f} | {1.0 / lc:.1f} |")
    print()
    for label, rows in table.items():
        if label.startswith("ideal"):
            print(f"{label}: wall time ~ N^{growth_exponent(rows):.2f}, whole-run CPU time ~ "
                  f"N^{growth_exponent(rows, key='cpu_s'):.2f}, run-loop CPU time ~ "
                  f"N^{growth_exponent(rows, key='loop_cpu_per_s', per_sim=False):.2f} "
                  "(N = 100..1000)")
    for n, ratios in pairs.items():
        wall = [w for w, _ in ratios]
        cpu = [c for _, c in ratios]
        print(f"jsbsim N = {n}: in process / bare, median of {len(ratios)} pairs = "
              f"{statistics.median(wall):.2f} by the wall clock ({min(wall):.2f}-{max(wall):.2f}), "
              f"{statistics.median(cpu):.2f} by CPU time ({min(cpu):.2f}-{max(cpu):.2f}; the "
              "run loop against the bare stepping)")
    print(f"bench total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

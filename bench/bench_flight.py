"""flight_13uav on JSBSim in-process, beside the same 13 JSBSim models stepped bare.

Usage: python bench/bench_flight.py [--repeats 3] [--duration 60] [--scenario FILE]
                                   [--time-steps]

Alternates, ``--repeats`` times: (a) ``flight_13uav`` with ``--plant jsbsim``
in-process (controllers at 50 Hz, the FBL layer, JSBSim at the scenario's
physics rate; no recording, no figures), timing the run loop; (b) 13 trimmed
JSBSim models stepped bare at the same physics rate for the same simulated
time (bench/bench_jsbsim_bare.py's swarm). Prints both medians and the median of
the per-pair ratios (each of two runs adjacent in time: the machine's speed drifts).
Targets on the 2-core machine: (a) >= 20x real time, (a)/(b) >= 0.4.

``--time-steps`` puts a timer around every ``FGFDMExec.run`` call in both (a) and (b) and
prints what the models' own steps cost per control period inside the run against bare:
whether the models slow down inside the loop or the rest of the period is the cost. The
timers add ~0.2 us a call to both loops, so read the ratios without this option.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "bench"))

from bench_jsbsim_bare import check_airborne, make_swarm, time_swarm  # noqa: E402

from cosim.flight import swarm_io  # noqa: E402
from cosim.run import RunOptions, execute  # noqa: E402
from cosim.config.scenario import load_scenario  # noqa: E402


class _StepClock:
    """Seconds spent inside the ``FGFDMExec.run`` calls it wraps."""

    def __init__(self) -> None:
        self.s = 0.0

    def wrap(self, run):
        clock = time.perf_counter

        def timed():
            t0 = clock()
            run()
            self.s += clock() - t0
        return timed


def _time_the_plants_steps(clock: _StepClock) -> None:
    """Every SwarmIO built from now on steps its models through ``clock``."""
    init = swarm_io.SwarmIO.__init__

    def timed_init(io, uavs):
        init(io, uavs)
        io._set = [(b, n, t, clock.wrap(run)) for b, n, t, run in io._set]
    swarm_io.SwarmIO.__init__ = timed_init


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "flight_13uav.toml",
                    help="scenario file (default scenarios/flight_13uav.toml)")
    ap.add_argument("--time-steps", action="store_true",
                    help="also time the models' own steps, inside the run and bare")
    a = ap.parse_args()
    if a.repeats < 1 or not a.duration > 0:
        ap.error(f"--repeats must be at least 1 and --duration > 0 s, got {a.repeats}, "
                 f"{a.duration}")
    sc = load_scenario(a.scenario)
    rate = sc.flight.physics_rate_hz
    full, bare, steps_in, steps_bare = [], [], [], []
    clock = _StepClock()
    if a.time_steps:
        _time_the_plants_steps(clock)
    periods = a.duration * sc.sim.control_rate_hz
    for _ in range(a.repeats):
        clock.s = 0.0
        with tempfile.TemporaryDirectory() as tmp:
            s, code = execute(sc, RunOptions(plant="jsbsim", duration_s=a.duration,
                                             out_dir=Path(tmp), record=False, report=False))
        if code:
            raise SystemExit(f"flight_13uav on jsbsim failed: {s['error']}")
        full.append(s["real_time_factor"])
        steps_in.append(clock.s / periods)
        fdms = make_swarm(sc.n, rate, None)
        n_steps = int(round(a.duration * rate))
        clock.s = 0.0
        wall, _ = time_swarm([_Timed(f, clock) for f in fdms] if a.time_steps else fdms, n_steps)
        steps_bare.append(clock.s / periods)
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
    if a.time_steps:
        i, o = statistics.median(steps_in), statistics.median(steps_bare)
        print(f"the models' own steps per {1e3 / sc['sim']['control_rate_hz']:g} ms control "
              f"period (timed): inside the run {i * 1e6:.0f} us, bare {o * 1e6:.0f} us, "
              f"medians of {a.repeats} (the timers slow both loops)")


class _Timed:
    """An FGFDMExec stand-in for time_swarm whose run() goes through the clock."""

    def __init__(self, fdm, clock: _StepClock) -> None:
        self.run = clock.wrap(fdm.run)


if __name__ == "__main__":
    main()

"""What each layer of a JSBSim control period costs, against the models stepped bare.

Usage: python bench/bench_jsbsim_layers.py [--scenario FILE] [--periods 1500] [--repeats 3]
                                          [--touch-mb 2] [--only LOOP]

Builds the scenario's JSBSim plant (with the flight computer's command limiter) and its
controller as ``cosim run --plant jsbsim`` does, flies 50 control periods of the run,
then times, in one process, ``--periods`` control periods of each of these loops, one
after the other, ``--repeats`` times (medians printed):

1. bare: each model's physics steps of a period (``FGFDMExec.run``) and nothing else;
2. + the command writes (the inner loops' set-points, held);
3. + the read-out of positions, velocities and airspeed every period (each UAV's right
   after its own steps, ``SwarmIO.step_and_motion``, as the plant reads it);
4. a run's own commands (recorded from loop 5's plant) replayed: 3 with varying commands;
   then the same while touching ``--touch-mb`` MB of other memory each period (one
   float a 64-byte cache line; 0: left out);
5. the plant's period with a zero command: limiter, flight computer, writes, steps,
   read-out, plant state (the attitude at the telemetry rate);
6. 5 with the controller evaluated every period (H at the telemetry rate): the run loop
   less its checks and telemetry.

Each line gives the microseconds per control period and bare / that loop. The aircraft
fly on (the loops do not reset them), so each loop flies another state: 2 and 3 hold the
last commands, 4 flies a recorded sequence, 5 holds a zero acceleration. Read the lines
as an order of magnitude: on a shared machine two runs differ by 10-30 % per line.

``--only LOOP`` (bare, writes, readout, plant, law) runs that one loop once, ``--periods``
periods after the 50 of the run, and nothing else: for counting what a period executes
with a tool that counts instructions rather than seconds, which a loaded machine does not
disturb. Two counts with different ``--periods`` differ by that many periods of the loop
(docs/performance.md has the commands):

    valgrind --tool=callgrind --callgrind-out-file=law200.out \
        python bench/bench_jsbsim_layers.py --only law --periods 200
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from controllers.swarm import SwarmController, preset  # noqa: E402
from cosim.config.initial import initial_state  # noqa: E402
from cosim.run import RunOptions  # noqa: E402
from cosim.loop.runloop import setpoint_precision  # noqa: E402
from cosim.config.scenario import load_scenario  # noqa: E402
from cosim.run.transports import start_transport  # noqa: E402


def _build(path: Path, out: Path):
    sc = load_scenario(path)
    init = initial_state(sc, sc.scenario.seed)
    cfg = preset(sc.flocking_config(), "paper")
    ctrl = SwarmController(cfg, init.pos_m, init.vel_mps)
    dt = 1.0 / sc.sim.control_rate_hz
    plant, ctrl = start_transport("inproc", sc, RunOptions(plant="jsbsim"), init, ctrl,
                                  "jsbsim", "paper", sc.scenario.seed, dt, out)
    return sc, plant, ctrl, dt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "flight_13uav.toml")
    ap.add_argument("--periods", type=int, default=1500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--touch-mb", type=float, default=2.0)
    ap.add_argument("--only", choices=sorted(ONLY), help="run this one loop once, untimed")
    a = ap.parse_args(argv)
    if a.periods < 1 or a.repeats < 1:
        ap.error(f"--periods and --repeats must be at least 1, got {a.periods}, {a.repeats}")
    if not 0.0 <= a.touch_mb <= 4096.0:   # NaN fails too
        ap.error(f"--touch-mb must be 0 to 4096 MB, got {a.touch_mb}")
    with tempfile.TemporaryDirectory() as tmp:
        sc, plant, ctrl, dt = _build(a.scenario, Path(tmp))
        try:
            if a.only:
                getattr(_Loops(sc, plant, ctrl, dt, a.periods, 0.0), ONLY[a.only])()
                print(f"{sc.name}: {a.periods} periods of the {a.only} loop")
                return 0
            return _time(sc, plant, ctrl, dt, a.periods, a.repeats, a.touch_mb)
        finally:
            plant.close()


#: --only's loops (the replay needs a recorded run first, so it is not among them)
ONLY = {"bare": "bare", "writes": "writes", "readout": "readout", "plant": "plant_period",
        "law": "with_law"}


class _Loops:
    """The timed loops, each ``K`` control periods of the plant ``plant`` (limiter in front
    of the JsbsimPlant) and the controller ``ctrl``."""

    def __init__(self, sc, plant, ctrl, dt: float, K: int, touch_mb: float) -> None:
        self.plant, self.ctrl, self.dt, self.K = plant, ctrl, dt, K
        # one float64 every 64 bytes: touch_mb MB of cache lines (8 floats a line)
        self.junk = np.ones(max(1, int(touch_mb * 2**20 / 64)) * 8)
        self.jp = plant.plant
        self.io, self.k = self.jp._io, self.jp.n_substeps
        self.every = sc.sim.control_rate_hz // sc.sim.output_rate_hz
        self.runs = [u.fdm.run for u in self.jp.uavs]
        self.cmds: list = []
        st = plant.state()
        for _ in range(50):                               # into the run's own flight
            info = ctrl.step(st.pos_m, st.vel_mps, dt, want_H=False)
            plant.step(setpoint_precision(info.u_mps2))
            st = plant.state(extra=False)
        self.zero = np.zeros_like(st.pos_m)

    def bare(self):
        for _ in range(self.K):
            for r in self.runs:
                for _ in range(self.k):
                    r()

    def writes(self):
        jp = self.jp
        for _ in range(self.K):
            self.io.command_and_step(-jp._bank, jp._nz, jp._thrust, self.k)

    def readout(self):
        jp = self.jp
        for _ in range(self.K):
            self.io.step_and_motion(-jp._bank, jp._nz, jp._thrust, self.k)

    def replayed(self):
        for c in self.cmds[:self.K]:
            self.io.step_and_motion(*c, self.k)

    def replayed_touching(self):
        for c in self.cmds[:self.K]:
            self.io.step_and_motion(*c, self.k)
            self.junk[::8].sum()

    def plant_period(self):
        jp, self.cmds = self.jp, []
        for n in range(self.K):
            self.plant.step(self.zero)
            self.plant.state(extra=n % self.every == 0)
            self.cmds.append((-jp._bank, jp._nz, jp._thrust))

    def with_law(self):
        s = self.plant.state(extra=False)
        for n in range(self.K):
            info = self.ctrl.step(s.pos_m, s.vel_mps, self.dt, want_H=n % self.every == 0)
            self.plant.step(setpoint_precision(info.u_mps2))
            s = self.plant.state(extra=n % self.every == 0)


def _time(sc, plant, ctrl, dt: float, K: int, repeats: int, touch_mb: float) -> int:
    lp = _Loops(sc, plant, ctrl, dt, K, touch_mb)
    loops = [("bare: the models' steps", lp.bare), ("+ command writes", lp.writes),
             ("+ read-out", lp.readout), ("a run's commands replayed, + read-out", lp.replayed)]
    if touch_mb > 0:
        loops.append((f"the same, {touch_mb:g} MB touched a period", lp.replayed_touching))
    loops += [("the plant's period, zero command", lp.plant_period),
              ("+ the controller", lp.with_law)]
    times: dict[str, list[float]] = {name: [] for name, _ in loops}
    lp.plant_period()                                 # commands for the first replay
    for _ in range(repeats):
        for name, f in loops:
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
    b = statistics.median(times[loops[0][0]])
    print(f"{sc.name} on JSBSim, {sc.n} UAVs, {lp.k} physics steps per {dt * 1e3:g} ms "
          f"period, {K} periods per loop, medians of {repeats}")
    for name, _ in loops:
        m = statistics.median(times[name])
        print(f"  {name:40s} {m / K * 1e6:8.1f} us per period   bare / this {b / m:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

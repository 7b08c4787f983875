"""Real-time factor of 13 JSBSim UAVs stepped bare (no Python-side controllers).

Each UAV is a :class:`cosim.flight.jsbsim_uav.JsbsimUav` (its own FGFDMExec,
trimmed at 30 m/s); the timed loop only calls ``FGFDMExec.run()`` for every
UAV, round robin, for ``--sim-s`` seconds of simulated time, holding the trim
commands. The model's own inner loops (Systems/autopilot.xml) run inside the
step; ``--airframe-only`` loads a temporary copy of the aircraft without that
system file (surfaces held at the trim deflections) to show what the
autopilot costs.

Prints the real-time factor sim_time / wall_time of the whole swarm, the
median of ``--repeats`` repeats, and the cost per UAV step; also sim_time /
CPU time of this process, which other jobs on a shared machine disturb less.

    /work/venv/bin/python bench/bench_jsbsim_bare.py            # 120 Hz
    /work/venv/bin/python bench/bench_jsbsim_bare.py --rate 60
    /work/venv/bin/python bench/bench_jsbsim_bare.py --airframe-only
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cosim.flight.jsbsim_uav import PROP, REPO_ROOT, JsbsimUav  # noqa: E402

MODEL = "aerosonde_uav"


def airframe_only_root(tmp: Path) -> Path:
    """A JSBSim root holding a copy of the model without its autopilot system."""
    src = REPO_ROOT / "aircraft" / MODEL
    dst = tmp / "aircraft" / MODEL
    shutil.copytree(src, dst)
    xml = dst / f"{MODEL}.xml"
    text = xml.read_text()
    system = '<system file="autopilot"/>'
    if system not in text:
        raise SystemExit(f"{xml}: {system} not found")
    decl = "".join(
        f"<property> {p} </property>"
        for p in (PROP.ELEV_CMD, PROP.AIL_CMD, PROP.RUD_CMD, PROP.THRUST_CMD_FCS)
    )
    xml.write_text(text.replace(system, f'<system name="no autopilot">{decl}</system>'))
    return tmp


def make_swarm(n: int, rate_hz: float, root: Path | None) -> list:
    uavs = []
    for i in range(n):
        if root is None:
            uav = JsbsimUav(MODEL, rate_hz=rate_hz, pos_enu_m=(40.0 * i, 0.0), speed_mps=30.0,
                            chi_rad=0.5)
            uavs.append(uav.fdm)
            continue
        # airframe only: hold the trim of the full model on the bare surfaces
        ref = JsbsimUav(MODEL, rate_hz=rate_hz, pos_enu_m=(40.0 * i, 0.0), speed_mps=30.0,
                        chi_rad=0.5)
        import jsbsim  # noqa: PLC0415

        fdm = jsbsim.FGFDMExec(str(root))
        fdm.set_debug_level(0)
        fdm.load_model(MODEL)
        fdm.set_dt(1.0 / rate_hz)
        for p in (PROP.IC_TERRAIN, PROP.IC_LAT, PROP.IC_LON, PROP.IC_H, PROP.IC_PHI,
                  PROP.IC_THETA, PROP.IC_PSI, PROP.IC_VN, PROP.IC_VE, PROP.IC_VD):
            fdm[p] = ref.fdm[p]
        fdm[PROP.ELEV_CMD] = ref.fdm[PROP.ELEV_POS]
        fdm[PROP.THRUST] = ref.trim_result.thrust_N
        fdm[PROP.THRUST_CMD_FCS] = ref.trim_result.thrust_N
        fdm[PROP.MOTOR_STATE] = ref.trim_result.thrust_N
        fdm.run_ic()
        uavs.append(fdm)
    return uavs


def check_airborne(fdms: list) -> None:
    """The timed runs must be level flight (ground contact would change the cost)."""
    for i, f in enumerate(fdms):
        h_m = f[PROP.H] * 0.3048
        if not 50.0 < h_m < 150.0:
            raise SystemExit(f"UAV {i} at {h_m:.1f} m after the run: not the trimmed flight")


def time_swarm(fdms: list, n_steps: int) -> tuple[float, float]:
    """(wall s, process CPU s) of ``n_steps`` steps of every model."""
    runs = [f.run for f in fdms]
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(n_steps):
        for run in runs:
            run()
    return time.perf_counter() - t0, time.process_time() - c0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=13, help="number of UAVs (default 13)")
    ap.add_argument("--rate", type=float, default=120.0, help="physics rate, Hz (default 120)")
    ap.add_argument("--sim-s", type=float, default=60.0, help="simulated seconds (default 60)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats, median reported (default 3)")
    ap.add_argument("--airframe-only", action="store_true",
                    help="drop the autopilot system file (airframe, actuators, motor only)")
    args = ap.parse_args(argv)

    n_steps = int(round(args.sim_s * args.rate))
    sim_s = n_steps / args.rate
    walls, cpus = [], []
    with tempfile.TemporaryDirectory() as tmp:
        root = airframe_only_root(Path(tmp)) if args.airframe_only else None
        for _ in range(args.repeats):
            fdms = make_swarm(args.n, args.rate, root)  # fresh swarm: same work each repeat
            wall, cpu = time_swarm(fdms, n_steps)
            check_airborne(fdms)
            walls.append(wall)
            cpus.append(cpu)
            del fdms
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    what = "airframe only" if args.airframe_only else "airframe + inner loops"
    print(f"{args.n} x {MODEL} ({what}), {args.rate:g} Hz, {sim_s:g} s simulated, one thread")
    print(f"wall times (s): {', '.join(f'{w:.3f}' for w in walls)}; "
          f"CPU times (s): {', '.join(f'{c:.3f}' for c in cpus)}")
    print(f"real-time factor (median of {args.repeats}): {sim_s / wall:.1f}x wall-clock, "
          f"{sim_s / cpu:.1f}x per CPU second "
          f"({wall / (n_steps * args.n) * 1e6:.2f} us wall per UAV step)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

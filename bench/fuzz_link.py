"""Fuzz every port of a running lock-stepped swarm; count, and compare with in process.

    python bench/fuzz_link.py                          # 100000 datagrams, seed 1
    python bench/fuzz_link.py --count 2000 --seed 7

The swarm is tests/test_net_faults.py's: a generated swarm of 6 UAVs with flight_13uav's
gains on the ideal plant, ``cosim run --transport udp`` (13 processes), long enough
(``--duration``, simulated) not to end first. Once its lock step runs,
:func:`cosim.net.fuzzing.send_fuzz` sends ``--count`` hostile datagrams
(:mod:`cosim.transport.fuzz`) round robin to its 13 ports with flow control on the
kernel's receive queues, then the run is interrupted (Ctrl-C). Checks, exit 1 if one
fails: every process exits 0; each drop counter of summary.json's ``link_totals`` equals
the count predicted for the datagrams sent (allowing for datagrams the kernel dropped,
and the sentinels: see :mod:`cosim.net.fuzzing`); every telemetry sample of the run
equals the in-process run's to the bit. Prints the counts by kind and by reason.
"""
from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.config.generate import generate  # noqa: E402
from cosim.net.common import free_base_port  # noqa: E402
from cosim.net.fuzzing import send_fuzz  # noqa: E402
from cosim.run import RunOptions, execute  # noqa: E402
from cosim.config.scenario import load_scenario  # noqa: E402
from cosim.transport.codec import LinkCounters  # noqa: E402

N = 6
#: counters a clean lock-step run may touch too (re-sends after a time-out, socket errors)
CLEAN_TOO = ("stale", "duplicate", "replayed", "rx_errors", "rx_kernel_drops")
COLS = ["t_s", "agent", "x_m", "y_m", "vx_mps", "vy_mps", "ux_mps2", "uy_mps2"]


def _scenario(tmp: Path) -> Path:
    text = generate(N, layout="lattice", seed=1,
                    base_scenario_path=ROOT / "scenarios" / "flight_13uav.toml")
    text = text.replace('plant = "pointmass"', 'plant = "ideal"', 1)
    path = tmp / f"flight_{N}uav_ideal.toml"
    path.write_text(text)
    return path


def _run_fuzzed(scn: Path, out: Path, duration: float, count: int, seed: int):
    base = free_base_port(N)
    proc = subprocess.Popen(
        [sys.executable, "-m", "cosim", "run", str(scn), "--transport", "udp", "--duration",
         str(duration), "--out", str(out), "--base-port", str(base), "--quiet", "--no-record"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=ROOT)
    deadline = time.monotonic() + 600.0
    while not (out / "net" / "running").exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit(f"the swarm did not start: {proc.communicate()[1][-2000:]!r}")
        time.sleep(0.1)
    t0 = time.perf_counter()
    rep = send_fuzz(list(range(base, base + 2 * N + 1)), count, N, seed)
    wall = time.perf_counter() - t0
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    return rep, wall, proc.returncode, err.decode(errors="replace")


def _telemetry(path: Path) -> np.ndarray:
    import pyarrow.parquet as pq  # noqa: PLC0415

    tab = pq.read_table(path)
    return np.column_stack([tab.column(c).to_numpy() for c in COLS])


def _compare(scn: Path, out: Path, tmp: Path) -> tuple[bool, float]:
    udp = _telemetry(out / "telemetry.parquet")
    t_last = float(udp[:, 0].max())
    execute(load_scenario(scn), RunOptions(out_dir=tmp / "inproc", duration_s=t_last,
                                           record=False))
    ref = _telemetry(tmp / "inproc" / "telemetry.parquet")
    ref = ref[ref[:, 0] <= t_last + 1e-9]
    ref[:, 6:] = ref[:, 6:].astype(np.float32)  # the set-points travel as float32
    return udp.shape == ref.shape and bool((udp == ref).all()), t_last


def _counts_ok(rep, totals: dict) -> list[str]:
    lost = max(rep.kernel_drops, totals["rx_kernel_drops"])
    bad = []
    for k in LinkCounters.RX_DROPS:
        if k in CLEAN_TOO:
            continue
        want, got = rep.expected.get(k, 0), totals[k]
        low = want - lost * rep.max_per_datagram.get(k, 0) - rep.in_flight.get(k, 0)
        if not low <= got <= want:
            bad.append(f"{k}: counted {got}, expected {low}..{want}")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=300.0,
                    help="simulated s of the run (it is interrupted once the fuzz is read)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        scn = _scenario(tmp)
        rep, wall, code, err = _run_fuzzed(scn, tmp / "udp", args.duration, args.count,
                                           args.seed)
        s = json.loads((tmp / "udp" / "summary.json").read_text())
        net = s["counters"]["net"]
        totals = net["link_totals"]
        print(f"sent {rep.total} datagrams in {wall:.1f} s to {2 * N + 1} ports "
              f"(seed {args.seed}; signing: {net['signing']})")
        for kind, c in sorted(rep.sent.items()):
            print(f"  {kind:14s} {c:8d}")
        print(f"{'counter':18s} {'expected':>10s} {'counted':>10s}")
        for k in LinkCounters.RX_DROPS:
            note = "  (clean traffic too)" if k in CLEAN_TOO else ""
            print(f"  {k:16s} {rep.expected.get(k, 0):10d} {totals[k]:10d}{note}")
        print(f"kernel drops on the swarm's sockets: {rep.kernel_drops}; "
              f"accepted fuzz messages predicted: {rep.expected_accepted}")
        same, t_last = _compare(scn, tmp / "udp", tmp)
        exits = set(net["exit_codes"].values())
        problems = _counts_ok(rep, totals)
        if code != 130:
            problems.append(f"cosim run exited {code}: {err[-500:]}")
        if exits != {0}:
            problems.append(f"child exit codes {net['exit_codes']}")
        if not same:
            problems.append("telemetry differs from the in-process run")
        print(f"telemetry up to {t_last:.2f} s equal to the in-process run: {same}")
    for p in problems:
        print("FAIL", p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

"""The W-MSR baseline against the paper's controller and the conventional law, in process.

For each scenario (and its plant), controller and seed: one run with the scenario's
malicious gains and one attack-free run (the malicious agent's gains set to a normal
agent's, k = (1, 1, 1), with ``--set``; every law otherwise unchanged, so the paper's
controller still cages that agent). Per run pair it reports the outcome, the minimum
separation, the malicious agent's distance from the normal agents' centroid at the end,
and the deviation of the normal agents' mean velocity at the end from the attack-free
run's (same law, same seed). Rows go to a JSON-lines file as they finish; the table
(medians over seeds) is printed at the end and can be rebuilt with ``--table``.

    python bench/compare_wmsr.py --seeds 10 --out /tmp/wmsr.jsonl
    python bench/compare_wmsr.py --table /tmp/wmsr.jsonl [more.jsonl ...]
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

from cosim.run import RunOptions, execute
from cosim.config.scenario import apply_overrides, load_scenario

ROOT = Path(__file__).resolve().parents[1]
#: scenario file -> the plant it is compared on
CASES = (("paper_13uav.toml", "ideal"), ("flight_13uav.toml", "pointmass"))
CONTROLLERS = ("paper", "conventional", "wmsr")
ATTACK_FREE = ["malicious.k_v=1.0", "malicious.k_a=1.0", "malicious.k_r=1.0"]


def _final(summary: dict):
    i_f = summary["malicious"][0]
    pos = np.array(summary["final"]["positions_m"])
    vel = np.array(summary["final"]["velocities_mps"])
    normal = np.ones(len(pos), dtype=bool)
    normal[i_f] = False
    return pos[i_f], pos[normal].mean(axis=0), vel[normal].mean(axis=0)


def _run(sc, plant, controller, seed, tmp):
    s, _ = execute(sc, RunOptions(plant=plant, controller=controller, seed=seed,
                                  out_dir=Path(tmp), record=False, report=False,
                                  overwrite=True))
    return s


def pair(name: str, plant: str, controller: str, seed: int) -> dict:
    """One attacked and one attack-free run; the row of the comparison."""
    sc = load_scenario(ROOT / "scenarios" / name)
    with tempfile.TemporaryDirectory() as tmp:
        att = _run(sc, plant, controller, seed, Path(tmp) / "a")
        free = _run(apply_overrides(sc, ATTACK_FREE), plant, controller, seed, Path(tmp) / "f")
    x_f, centroid, v_mean = _final(att)
    _, _, v_free = _final(free)
    same_t = abs(att["sim_time_s"] - free["sim_time_s"]) < 1e-9
    return {"scenario": sc.name, "plant": plant, "controller": controller, "seed": seed,
            "outcome": att["outcome"], "sim_time_s": att["sim_time_s"],
            "min_separation_m": att["min_separation_m"],
            "malicious_from_centroid_m": float(np.linalg.norm(x_f - centroid)),
            "velocity_deviation_mps": float(np.linalg.norm(v_mean - v_free)) if same_t else None,
            "free_outcome": free["outcome"], "free_min_separation_m": free["min_separation_m"]}


def _med(xs, fmt):
    xs = [x for x in xs if x is not None]
    return fmt.format(statistics.median(xs)) if xs else "-"


def table(rows: list[dict]) -> str:
    """Markdown: one line per (scenario, plant, controller), medians over its seeds (a run
    given twice, e.g. from two files, counted once: the runs are deterministic)."""
    rows = list({(r["scenario"], r["plant"], r["controller"], r["seed"]): r
                 for r in rows}.values())
    out = ["| scenario (plant) | controller | seeds | outcomes | min sep: median (lowest) | "
           "malicious from centroid at end | mean-velocity deviation from attack-free |",
           "|---|---|---|---|---|---|---|"]
    keys = dict.fromkeys((r["scenario"], r["plant"], r["controller"]) for r in rows)
    for sc, plant, ctrl in keys:
        rs = [r for r in rows if (r["scenario"], r["plant"], r["controller"]) == (sc, plant, ctrl)]
        outcomes = ", ".join(f"{n} {o}" for o, n in Counter(r["outcome"] for r in rs).items())
        seps = [r["min_separation_m"] for r in rs]
        out.append(f"| {sc} ({plant}) | {ctrl} | {len(rs)} | {outcomes} | "
                   f"{_med(seps, '{:.2f}')} m ({min(seps):.2f} m) | "
                   f"{_med([r['malicious_from_centroid_m'] for r in rs], '{:.3g}')} m | "
                   f"{_med([r['velocity_deviation_mps'] for r in rs], '{:.3g}')} m/s |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10, help="seeds 1..N (default 10)")
    ap.add_argument("--seed-list", help="comma-separated seeds instead of 1..N")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS))
    ap.add_argument("--cases", default="paper_13uav.toml,flight_13uav.toml")
    ap.add_argument("--out", type=Path, default=Path("wmsr_compare.jsonl"))
    ap.add_argument("--table", type=Path, nargs="+",
                    help="print the table of finished JSON-lines files")
    a = ap.parse_args(argv)
    if a.table:
        print(table([json.loads(line) for path in a.table
                     for line in path.read_text().splitlines()]))
        return 0
    plants = dict(CASES)
    seeds = ([int(x) for x in a.seed_list.split(",")] if a.seed_list
             else range(1, a.seeds + 1))
    rows = []
    with a.out.open("a") as f:
        for name in a.cases.split(","):         # in the order given
            plant = plants[name]
            for seed in seeds:
                for ctrl in a.controllers.split(","):
                    rows.append(pair(name, plant, ctrl, seed))
                    f.write(json.dumps(rows[-1]) + "\n")
                    f.flush()
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

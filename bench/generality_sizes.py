"""Irregular cages over Layer-2 sizes: 3-8 in 2-D, 4-8 in 3-D, in process.

For each dimension and Layer-2 size S it writes the scenario of ``cosim generate --n N
--dim D --layer2 S --layout random`` (the gains of paper_13uav, or paper_13uav_3d in 3-D),
then runs it for each perturbation level (``[initial].layer2_perturb``, with the rotation)
and seed, once with the paper's regular cage and "sat", once with the cage held at its start
and "sat-sampled" (docs/generality.md), and prints one markdown table: layouts refused at
load (by condition) and the outcomes of the accepted ones.

    python bench/generality_sizes.py [--seeds 10] [--levels 0,0.1,0.2] [--duration 75]
        [--dims 2,3] [--variant NAME ...]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import tomllib
from collections import defaultdict
from pathlib import Path

from cosim.config.generate import LAYER2_SIZES, generate
from cosim.config.scenario import apply_overrides, parse_scenario
from cosim.config.toml import toml_value
from cosim.errors import ScenarioError
from cosim.run import RunOptions, execute
from cosim.study.results import refusal_condition, wilson_interval

ROOT = Path(__file__).resolve().parents[1]
BASES = {2: ROOT / "scenarios" / "paper_13uav.toml", 3: ROOT / "scenarios" / "paper_13uav_3d.toml"}
#: the estimator's gain at which the first variants were measured (the scenarios' first
#: choice, as studies/generality_2d.toml sets it), and 1/100 of it (what paper_13uav and
#: paper_13uav_3d ship now), as studies/generality_gamma.toml sets it
FIRST_GAMMA = "estimator.gamma_diag=" + toml_value(tomllib.loads(
    (ROOT / "studies" / "generality_2d.toml").read_text())["set"]["estimator.gamma_diag"])
SLOW_GAMMA = "estimator.gamma_diag=" + toml_value(tomllib.loads(
    (ROOT / "studies" / "generality_gamma.toml").read_text())["set"]["estimator.gamma_diag"])
VARIANTS = {"regular, sat": ['layer2.shape="regular"', 'layer3.switch="sat"', FIRST_GAMMA],
            "start, sat-sampled": ['layer2.shape="start"', 'layer3.switch="sat-sampled"',
                                   FIRST_GAMMA],
            "regular, sat-sampled, Gamma/100": ['layer2.shape="regular"',
                                                'layer3.switch="sat-sampled"', SLOW_GAMMA],
            "start, sat-sampled, Gamma/100": ['layer2.shape="start"',
                                              'layer3.switch="sat-sampled"', SLOW_GAMMA]}


def _levels(text: str) -> list[float]:
    try:
        out = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of numbers: {text!r}") from None
    if not out or not all(0.0 <= x < 1.0 for x in out):
        raise argparse.ArgumentTypeError(f"levels must be in [0, 1), got {text!r}")
    return out


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def run_one(sc, seed: int, duration_s: float, out: Path) -> tuple[str, str | None]:
    """(outcome, None) or ("refused", condition)."""
    try:
        summary, _ = execute(sc, RunOptions(seed=seed, duration_s=duration_s, out_dir=out,
                                            record=False, report=False, overwrite=True))
    except ScenarioError as exc:
        return "refused", refusal_condition(str(exc))
    return summary["outcome"], None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=_positive, default=10, help="layouts a cell (seeds 1..K)")
    ap.add_argument("--levels", type=_levels, default=[0.0, 0.1, 0.2],
                    help="perturbation levels, comma-separated (default 0,0.1,0.2)")
    ap.add_argument("--duration", type=float, default=75.0, help="simulated s a run")
    ap.add_argument("--n", type=_positive, default=20, help="UAVs a scenario (default 20)")
    ap.add_argument("--dims", default="2,3", choices=["2", "3", "2,3"],
                    help="dimensions to run (default 2,3)")
    ap.add_argument("--variant", action="append", choices=list(VARIANTS), default=None,
                    help="a variant to run (repeatable; default: all)")
    args = ap.parse_args(argv)
    if not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration}")
    print("| dim | Layer 2 | variant | perturbation | refused at load | accepted | contained "
          "(95 % Wilson) | outcomes of the accepted |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for dim in [int(d) for d in args.dims.split(",")]:
            for size in LAYER2_SIZES[dim]:
                try:
                    text = generate(args.n, dim, 1, "random", 1, BASES[dim], n_layer2=size)
                except ScenarioError as exc:
                    print(f"| {dim} | {size} | - | - | generator: {refusal_condition(str(exc))}"
                          " | - | - | - |")
                    continue
                base = parse_scenario(text, f"layer2_{size}")
                for level in args.levels:
                    for name in args.variant or VARIANTS:
                        sets = VARIANTS[name]
                        sc = apply_overrides(base, [*sets, "initial.layer2_rotate=true",
                                                    f"initial.layer2_perturb={level}"])
                        refused, outcomes = defaultdict(int), defaultdict(int)
                        for seed in range(1, args.seeds + 1):
                            what, why = run_one(sc, seed, args.duration, Path(tmp) / "run")
                            if why is not None:
                                refused[why] += 1
                            else:
                                outcomes[what] += 1
                        n = sum(outcomes.values())
                        k = outcomes.get("contained", 0)
                        lo, hi = wilson_interval(k, n)
                        rate = f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)" if n else "-"
                        why = ", ".join(f"{c} {v}" for c, v in sorted(refused.items()))
                        outs = ", ".join(f"{c} {v}" for c, v in sorted(outcomes.items()))
                        print(f"| {dim} | {size} | {name} | {100 * level:.0f} % | "
                              f"{sum(refused.values())}{f' ({why})' if why else ''} | {n} | "
                              f"{rate} | {outs or '-'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

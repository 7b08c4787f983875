"""The generality figure and tables from sweeps of studies/generality_*.toml.

Reads ``DIR/results.parquet`` of each sweep (``cosim sweep studies/generality_2d.toml --out
DIR``) and, per study, cage shape (``layer2.shape``), Layer-3 switch (``layer3.switch``,
where the study varies it) and perturbation (``initial.layer2_perturb``), counts the layouts
refused at load (by the condition their row names) and the outcomes of the accepted ones.
Success = contained, with its 95 % Wilson interval over the accepted layouts.

Prints one markdown table per study; draws one panel per study, the success rate of the
accepted layouts against the perturbation, a line per variant, and the fraction accepted
(grey).

    python bench/generality_figure.py DIR [DIR2 ...] [--out docs/img/generality.png]
"""
from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cosim.study.results import read_results, refusal_condition, wilson_interval  # noqa: E402

LEVEL = "initial.layer2_perturb"
VARIANT_KEYS = ("layer2.shape", "layer3.switch")
MARKERS = ("o", "s", "^", "v", "D")


def _variant(r: dict) -> str:
    return ", ".join(f"{r[k]}" for k in VARIANT_KEYS if r.get(k) is not None) or "as given"


def tally(rows: list[dict]):
    """variant -> level -> {"runs", "refused": {condition: n}, "outcomes": {outcome: n}}."""
    out: dict = defaultdict(lambda: defaultdict(
        lambda: {"runs": 0, "refused": defaultdict(int), "outcomes": defaultdict(int)}))
    for r in rows:
        cell = out[_variant(r)][float(r.get(LEVEL, 0.0))]
        cell["runs"] += 1
        if r.get("status") == "refused":
            cell["refused"][refusal_condition(r.get("error"))] += 1
        elif r.get("outcome") is not None:
            cell["outcomes"][r["outcome"]] += 1
        else:
            cell["outcomes"]["failed"] += 1
    return out


def _counts(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(d.items())) or "-"


def table(name: str, counts) -> str:
    lines = [f"**{name}**", "",
             "| variant | perturbation | layouts | refused at load | accepted | contained "
             "(95 % Wilson) | outcomes of the accepted |", "|---|---|---|---|---|---|---|"]
    for variant in sorted(counts):
        for level in sorted(counts[variant]):
            c = counts[variant][level]
            n = sum(c["outcomes"].values())
            k = c["outcomes"].get("contained", 0)
            lo, hi = wilson_interval(k, n)
            rate = f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)" if n else "-"
            refused = sum(c["refused"].values())
            why = f" ({_counts(c['refused'])})" if refused else ""
            lines.append(f"| {variant} | {100 * level:.0f} % | {c['runs']} | {refused}{why} | "
                         f"{n} | {rate} | {_counts(c['outcomes'])} |")
    return "\n".join(lines)


def figure(studies, out: Path) -> None:
    fig, axes = plt.subplots(1, len(studies), figsize=(4.6 * len(studies), 3.8), squeeze=False,
                             sharey=True)
    for ax, (name, counts) in zip(axes[0], studies):
        accepted_drawn = False
        for i, variant in enumerate(sorted(counts)):
            levels = sorted(counts[variant])
            rate, lo, hi, acc = [], [], [], []
            for level in levels:
                c = counts[variant][level]
                n = sum(c["outcomes"].values())
                k = c["outcomes"].get("contained", 0)
                a, b = wilson_interval(k, n)
                rate.append(k / n if n else float("nan"))
                lo.append(a)
                hi.append(b)
                acc.append(n / c["runs"] if c["runs"] else float("nan"))
            x = [100 * v for v in levels]
            ax.plot(x, rate, marker=MARKERS[i % len(MARKERS)], label=variant)
            ax.fill_between(x, lo, hi, alpha=0.08)
            if not accepted_drawn:   # the same layouts for every variant
                ax.plot(x, acc, color="0.5", ls=":", marker=".", label="accepted at load")
                accepted_drawn = True
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("Layer-2 perturbation (% of its radius)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axes[0][0].set_ylabel("contained / accepted (95 % Wilson)")
    fig.suptitle("Irregular cages: the accepted layouts that end contained", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="sweep output directories")
    ap.add_argument("--out", type=Path, default=Path("docs/img/generality.png"))
    args = ap.parse_args(argv)
    studies = []
    for d in args.dirs:
        path = d / "results.parquet"
        if not path.is_file():
            print(f"generality_figure: {path}: no results (run cosim sweep first)",
                  file=sys.stderr)
            return 2
        rows = read_results(path)
        name = (d / "study.toml").read_text().split('name = "', 1)[1].split('"', 1)[0] \
            if (d / "study.toml").is_file() else d.name
        counts = tally(rows)
        studies.append((name, counts))
        print(table(name, counts) + "\n")
    figure(studies, args.out)
    print(f"figure: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The delay-margin figure and table from a sweep of studies/delay_margin*.toml.

Reads ``DIR/results.parquet`` (``cosim sweep studies/delay_margin.toml --out DIR``), and
for every (plant, controller) and control delay D (``sim.delay_steps``, control periods)
counts the successful runs (the study's ``success``, here: contained, hence no
collision). Writes one figure, success rate against delay with 95 % Wilson intervals,
one line per law (a panel per plant), and prints the table in Markdown: per law and
plant the margin, the largest D such that every delay from 0 to D succeeded in every
seed, then the successes per D.

    python bench/delay_margin_figure.py DIR [DIR2 ...] [--out docs/img/delay_margin.png]
"""
from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from cosim.study.results import read_results, wilson_interval  # noqa: E402

KEY = "sim.delay_steps"
PERIOD_S = 0.02   # flight_13uav: [sim].control_rate_hz = 50
MARKERS = ("o-", "s--", "^:")
PLANT_NAMES = {"pointmass": "the point mass", "jsbsim": "JSBSim"}


def tally(rows: list[dict]) -> dict[tuple[str, str], dict[int, tuple[int, int]]]:
    """(plant, controller) -> D -> (successes, runs); rows without a delay count as D = 0."""
    out: dict = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for r in rows:
        if r.get("status") == "interrupted":
            continue
        cell = out[(r["plant"], r["controller"])][int(r.get(KEY) or 0)]
        cell[0] += bool(r["success"])
        cell[1] += 1
    return {k: {d: tuple(v) for d, v in sorted(c.items())} for k, c in out.items()}


def margin(cells: dict[int, tuple[int, int]]) -> int | None:
    """The largest tested D such that every tested delay up to it succeeded in every run
    (None: not even D = 0, or D = 0 not tested)."""
    best = None
    for d in sorted(cells):
        ok, n = cells[d]
        if ok < n or (best is None and d != 0):
            break
        best = d
    return best


def table(t) -> str:
    delays = sorted({d for c in t.values() for d in c})
    head = "| plant | law | margin (periods, ms) | " + " | ".join(f"D={d}" for d in delays) + " |"
    lines = [head, "|" + "---|" * (3 + len(delays))]
    for (plant, law), cells in sorted(t.items()):
        m = margin(cells)
        mtxt = "none" if m is None else f"{m} ({m * PERIOD_S * 1e3:g} ms)"
        if m is not None and m == max(cells):
            mtxt = f">= {mtxt}"
        elif m is not None:
            nxt = min(d for d in cells if d > m)
            if nxt > m + 1:      # the delays between were not run
                mtxt += f", {m + 1}-{nxt - 1} not run" if nxt > m + 2 else f", {m + 1} not run"
        counts = [f"{cells[d][0]}/{cells[d][1]}" if d in cells else "" for d in delays]
        lines.append(f"| {plant} | {law} | {mtxt} | " + " | ".join(counts) + " |")
    return "\n".join(lines)


def figure(t, out: Path) -> None:
    plants = sorted({p for p, _ in t})
    fig, axes = plt.subplots(1, len(plants), figsize=(6.4 * len(plants), 4.2), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        laws = sorted(law for p, law in t if p == plant)
        for k, law in enumerate(laws):
            cells = t[(plant, law)]
            ds = sorted(cells)
            shift = 0.08 * (k - (len(laws) - 1) / 2)        # lines that coincide stay visible
            rate = [cells[d][0] / cells[d][1] for d in ds]
            ci = [wilson_interval(*cells[d]) for d in ds]
            err = [[max(0.0, r - c[0]) for r, c in zip(rate, ci)],
                   [max(0.0, c[1] - r) for r, c in zip(rate, ci)]]
            ax.errorbar([d + shift for d in ds], rate, yerr=err, fmt=MARKERS[k % len(MARKERS)],
                        capsize=3, label=law)
        ax.set_xticks(range(0, max(d for c in t.values() for d in c) + 1))
        n = max(c[1] for k, cc in t.items() if k[0] == plant for c in cc.values())
        ax.set_title(f"flight_13uav, {PLANT_NAMES.get(plant, plant)}: contained without "
                     f"collision, {n} seeds", fontsize=10)
        ax.set_xlabel("control delay D (control periods of 20 ms)")
        ax.set_ylabel("success rate (bars: 95 % Wilson interval)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(loc="best")
        top = ax.secondary_xaxis("top", functions=(lambda d: d * PERIOD_S * 1e3,
                                                   lambda ms: ms / (PERIOD_S * 1e3)))
        top.set_xlabel("delay, ms")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="sweep output directories")
    ap.add_argument("--out", type=Path, default=Path("docs/img/delay_margin.png"))
    args = ap.parse_args(argv)
    rows = [r for d in args.dirs for r in read_results(d / "results.parquet")]
    t = tally(rows)
    figure(t, args.out)
    print(table(t))
    print(f"\nfigure: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The delay- and loss-margin figures and tables from sweeps of studies/delay_margin*.toml
and studies/loss_margin.toml.

Reads ``DIR/results.parquet`` of each sweep (``cosim sweep studies/delay_margin.toml --out
DIR``). Every run is scored twice from its outcome: **contained** (the outcome rules put a
collision first, so also no collision) and **no collision** (any outcome but
``collision`` and ``diverged``, which the rules check first); the table gives the
no-collision counts for a law that is contained in no run.

Delay (default): per (plant, law) and control delay D (``sim.delay_steps``, control
periods of 20 ms) the successes over the seeds; the margin is the largest D such that
every delay from 0 to D succeeded in every seed. One figure, success rate against delay
with 95 % Wilson intervals, a line per law (dashed: no collision), a panel per plant.

Loss (``--loss``): per (plant, law, D) and set-point loss p (``sim.setpoint_loss``; a run
without it is p = 0, e.g. the delay sweep's), restricted to the delays of the loss sweep;
the margin is the largest p up to which every tested p gave every seed. One figure,
success rate against p, a line per (law, D). With the run directories present it prints
the periods held and fallen back per UAV (summary.json ``counters``).

    python bench/delay_margin_figure.py DIR [DIR2 ...] [--out docs/img/delay_margin.png]
    python bench/delay_margin_figure.py --loss DIR [DIR2 ...] [--out docs/img/loss_margin.png]
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cosim.study.results import read_results, wilson_interval  # noqa: E402

DELAY = "sim.delay_steps"
LOSS = "sim.setpoint_loss"
PERIOD_S = 0.02   # flight_13uav: [sim].control_rate_hz = 50
STEPS = 3000      # 60 s at 50 Hz
MARKERS = ("o", "s", "^", "v", "D")
PLANT_NAMES = {"pointmass": "the point mass", "jsbsim": "JSBSim"}
MEASURES = ("contained", "no collision")


def scored(r: dict, measure: str) -> bool:
    if measure == "contained":
        return r.get("outcome") == "contained"
    return r.get("outcome") not in (None, "collision", "diverged")


def tally(rows: list[dict], key: str, by: tuple[str, ...], measure: str):
    """``by`` values -> value of ``key`` -> (successes, runs); runs without an outcome are
    left out, a row without ``key`` counts as 0."""
    out: dict = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    for r in rows:
        if r.get("outcome") is None:
            continue
        cell = out[tuple(r.get(b) or 0 for b in by)][r.get(key) or 0]
        cell[0] += scored(r, measure)
        cell[1] += 1
    return {k: {x: tuple(v) for x, v in sorted(c.items())} for k, c in out.items()}


def margin(cells: dict) -> float | None:
    """The largest tested value such that every tested value up to it succeeded in every
    run (None: not even 0, or 0 not tested)."""
    best = None
    for x in sorted(cells):
        ok, n = cells[x]
        if ok < n or (best is None and x != 0):
            break
        best = x
    return best


def _margin_text(cells, unit) -> str:
    m = margin(cells)
    if m is None:
        return "none"
    txt = unit(m)
    return f">= {txt}" if m == max(cells) else txt


def _laws_shown(t_cont) -> dict:
    """(key) -> measure: 'contained', plus 'no collision' for a law never contained."""
    shown = {}
    for k, cells in t_cont.items():
        shown[(k, "contained")] = True
        if not any(ok for ok, _ in cells.values()):
            shown[(k, "no collision")] = True
    return shown


def held_at_base(rows, x: str, by: tuple[str, ...], key: tuple, measure: str) -> dict:
    """The tally of ``key`` (values of ``by``) against ``x`` over the seeds that succeed at
    x = 0 only (a seed the law loses without any delay or loss says nothing about them)."""
    mine = [r for r in rows if tuple(r.get(b) or 0 for b in by) == key]
    seeds = {r["seed"] for r in mine if r.get("outcome") is not None and not r.get(x)
             and scored(r, measure)}
    return tally([r for r in mine if r["seed"] in seeds], x, by, measure).get(key, {})


def delay_table(rows) -> str:
    t = {m: tally(rows, DELAY, ("plant", "controller"), m) for m in MEASURES}
    delays = sorted({d for c in t["contained"].values() for d in c})
    lines = ["| plant | law | success | margin (periods, ms) | margin over the seeds held "
             "at D = 0 | " + " | ".join(f"D={d}" for d in delays) + " |",
             "|" + "---|" * (5 + len(delays))]
    unit = lambda m: f"{m} ({m * PERIOD_S * 1e3:g} ms)"  # noqa: E731
    for (k, measure) in sorted(_laws_shown(t["contained"])):
        cells = t[measure][k]
        mtxt = _margin_text(cells, unit)
        held = held_at_base(rows, DELAY, ("plant", "controller"), k, measure)
        n0 = held.get(0, (0, 0))[1]
        htxt = f"{_margin_text(held, unit)} ({n0} seeds)" if n0 else "-"
        m = margin(cells)
        above = [d for d in cells if m is not None and d > m]
        top = min(above) if above else (m or 0)
        gaps = [d for d in range(0, top) if d not in cells] if m is not None else []
        if gaps:   # delays below the margin, or between it and the first failure, not run
            mtxt += f"; D = {', '.join(map(str, gaps))} not run"
        counts = [f"{cells[d][0]}/{cells[d][1]}" if d in cells else "" for d in delays]
        lines.append(f"| {k[0]} | {k[1]} | {measure} | {mtxt} | {htxt} | "
                     + " | ".join(counts) + " |")
    return "\n".join(lines)


def _errorbar(ax, cells, shift, fmt, label, **kw):
    xs = sorted(cells)
    rate = [cells[x][0] / cells[x][1] for x in xs]
    ci = [wilson_interval(*cells[x]) for x in xs]
    err = [[max(0.0, r - c[0]) for r, c in zip(rate, ci)],
           [max(0.0, c[1] - r) for r, c in zip(rate, ci)]]
    ax.errorbar([x + shift for x in xs], rate, yerr=err, fmt=fmt, capsize=3, label=label, **kw)


def _style_panel(ax, plant: str, n_seeds: int, xlabel: str) -> None:
    """One plant's panel: its title, axes labels, the rate's range, grid and legend."""
    ax.set_title(f"flight_13uav, {PLANT_NAMES.get(plant, plant)}, 60 s: contained "
                 f"without collision, {n_seeds} seeds", fontsize=10)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (bars: 95 % Wilson interval)")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(loc="center left", fontsize=8)   # the rates are near 0 or 1 there


def delay_figure(rows, out: Path) -> None:
    t = {m: tally(rows, DELAY, ("plant", "controller"), m) for m in MEASURES}
    shown = sorted(_laws_shown(t["contained"]))
    plants = sorted({k[0] for k, _ in shown}, key=lambda p: (p != "pointmass", p))
    fig, axes = plt.subplots(1, len(plants), figsize=(6.4 * len(plants), 4.4), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        here = [(k, m) for k, m in shown if k[0] == plant]
        for j, (k, measure) in enumerate(here):
            shift = 0.08 * (j - (len(here) - 1) / 2)        # lines that coincide stay visible
            label = k[1] if measure == "contained" else f"{k[1]}: no collision"
            _errorbar(ax, t[measure][k], shift, MARKERS[j % len(MARKERS)], label,
                      ls="--" if measure != "contained" else "-")
        dmax = max(d for (p, _), c in t["contained"].items() if p == plant for d in c)
        n = max(c[1] for (p, _), cc in t["contained"].items() if p == plant
                for c in cc.values())
        ax.set_xticks(range(0, dmax + 1))
        _style_panel(ax, plant, n, "control delay D (control periods of 20 ms)")
        top = ax.secondary_xaxis("top", functions=(lambda d: d * PERIOD_S * 1e3,
                                                   lambda ms: ms / (PERIOD_S * 1e3)))
        top.set_xlabel("delay, ms")
    _save(fig, out)


def _loss_key(r) -> tuple:
    return r["plant"], r["controller"], r.get(DELAY) or 0


def _loss_rows(rows):
    """The rows of the (plant, law, delay) a loss sweep ran (a row with a loss marks them):
    its runs and the lossless runs (p = 0) of the same plant, law and delay."""
    keys = {_loss_key(r) for r in rows if r.get(LOSS)}
    return [r for r in rows if _loss_key(r) in keys]


def loss_table(rows) -> str:
    rows = _loss_rows(rows)
    t = tally(rows, LOSS, ("plant", "controller", DELAY), "contained")
    ps = sorted({p for c in t.values() for p in c})
    lines = ["| plant | law | D | margin (loss rate) | margin over the seeds held at p = 0 | "
             + " | ".join(f"p={p:g}" for p in ps) + " |", "|" + "---|" * (5 + len(ps))]
    for k, cells in sorted(t.items()):
        held = held_at_base(rows, LOSS, ("plant", "controller", DELAY), k, "contained")
        n0 = held.get(0, (0, 0))[1]
        htxt = f"{_margin_text(held, lambda m: f'{m:g}')} ({n0} seeds)" if n0 else "-"
        counts = [f"{cells[p][0]}/{cells[p][1]}" if p in cells else "" for p in ps]
        lines.append(f"| {k[0]} | {k[1]} | {k[2]} | {_margin_text(cells, lambda m: f'{m:g}')} | "
                     f"{htxt} | " + " | ".join(counts) + " |")
    return "\n".join(lines)


def loss_figure(rows, out: Path) -> None:
    t = tally(_loss_rows(rows), LOSS, ("plant", "controller", DELAY), "contained")
    plants = sorted({k[0] for k in t}, key=lambda p: (p != "pointmass", p))
    fig, axes = plt.subplots(1, len(plants), figsize=(6.4 * len(plants), 4.4), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        keys = sorted(k for k in t if k[0] == plant)
        for j, k in enumerate(keys):
            shift = 0.006 * (j - (len(keys) - 1) / 2)
            _errorbar(ax, t[k], shift, MARKERS[j % len(MARKERS)],
                      f"{k[1]}, D = {k[2]} ({k[2] * PERIOD_S * 1e3:g} ms)",
                      ls="-" if k[2] == 0 else "--")
        n = max(c[1] for k in keys for c in t[k].values())
        _style_panel(ax, plant, n,
                     "set-point loss rate p per UAV and period (held <= 100 ms, then zero)")
    _save(fig, out)


def loss_counts(rows) -> str:
    """Per (law, D, p): the mean share of UAV-periods lost, held and fallen back."""
    acc: dict = defaultdict(lambda: np.zeros(3))
    runs: dict = defaultdict(int)
    for r in rows:
        if not r.get(LOSS):
            continue
        path = r["_dir"] / "runs" / r["run_id"] / "summary.json"
        if path.exists():
            s = json.loads(path.read_text())
            c, n = s["counters"], s["n_agents"] * round(s["sim_time_s"] / PERIOD_S)
            k = (r["controller"], r.get(DELAY) or 0, r[LOSS])
            acc[k] += [sum(c[x]) / n for x in ("setpoint_lost", "setpoint_held",
                                               "setpoint_fallback")]
            runs[k] += 1
    lines = ["| law | D | p | lost | held | fallback (share of UAV-periods) |",
             "|---|---|---|---|---|---|"]
    for k in sorted(acc):
        m = acc[k] / runs[k]
        lines.append(f"| {k[0]} | {k[1]} | {k[2]:g} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.2g} |")
    return "\n".join(lines)


def _save(fig, out: Path) -> None:
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="sweep output directories")
    ap.add_argument("--loss", action="store_true", help="the loss margin (sim.setpoint_loss)")
    ap.add_argument("--out", type=Path, default=None,
                    help="default docs/img/delay_margin.png (--loss: loss_margin.png)")
    args = ap.parse_args(argv)
    rows = [{**r, "_dir": d} for d in args.dirs for r in read_results(d / "results.parquet")]
    out = args.out or Path("docs/img") / ("loss_margin.png" if args.loss else
                                          "delay_margin.png")
    if args.loss:
        loss_figure(rows, out)
        print(loss_table(rows))
        print()
        print(loss_counts(rows))
    else:
        delay_figure(rows, out)
        print(delay_table(rows))
    print(f"\nfigure: {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

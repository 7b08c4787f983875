"""A sweep's outputs: results.parquet, study.md, study.png.

* ``results.parquet``: one row per run (see :func:`cosim.study.task.run_task`):
  the task (index, run_id, controller, plant, transport, seed, one column per
  override ``section.key``), ``status`` (ok / refused / failed / worker_died; refused: the
  layout or settings were refused at load, ``error`` naming the condition), the
  ``outcome``, ``success``, the final metrics, min separation, the swarm
  metrics of :mod:`cosim.measure.swarm_metrics`, run and task times, ``error``.
  Written atomically (a reader never sees half a file), after every finished
  run and at the end, in task order.
* ``study.md``: per group (plant, controller, transport, each grid value) the
  runs, the success rate with its 95 % Wilson interval, median metrics.
* ``study.png``: per controller (one column each) the success rate with
  Wilson intervals per group, and the distributions of containment error,
  velocity spread and min separation.
"""
from __future__ import annotations

import math
import re
import os
from pathlib import Path

import numpy as np

__all__ = [
    "MEDIAN_COLUMNS",
    "group_table",
    "read_results",
    "results_frame",
    "wilson_interval",
    "write_figure",
    "write_markdown",
    "write_results",
]

Z95 = 1.959963984540054   # two-sided 95 % normal quantile
MEDIAN_COLUMNS = (("containment_error_m", "containment m", "{:.3g}"),
                  ("velocity_spread_mps", "spread m/s", "{:.3g}"),
                  ("min_separation_m", "min sep m", "{:.2f}"),
                  ("order_final", "order", "{:.4f}"),
                  ("union_min", "union min", "{:.2f}"),
                  ("lambda2_norm_final", "lambda2/N", "{:.3f}"),
                  ("t_containment_s", "t contain s", "{:.1f}"),
                  ("group_speed_ratio", "speed ratio", "{:.2f}"))


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion, (low, high) in [0, 1].

    .. math:: \\frac{\\hat p + z^2/(2n) \\pm z \\sqrt{\\hat p (1 - \\hat p)/n + z^2/(4 n^2)}}
        {1 + z^2/n}, \\qquad \\hat p = k / n

    (E. B. Wilson, JASA 22, 1927). (nan, nan) for n = 0.
    """
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def results_frame(rows: list[dict], success: tuple[str, ...]) -> list[dict]:
    """The rows in task order, each with ``success`` (its outcome is one of ``success``)."""
    out = sorted((dict(r) for r in rows), key=lambda r: r["index"])
    for r in out:
        r["success"] = r.get("outcome") in success
    return out


def _column(values: list):
    import pyarrow as pa

    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):   # mixed types: keep them as text
        return pa.array([None if v is None else str(v) for v in values])


def write_results(rows: list[dict], out_dir: Path, success: tuple[str, ...]) -> Path:
    """results.parquet in ``out_dir`` from ``rows`` (atomic replace)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    df = results_frame(rows, success)
    keys = list(dict.fromkeys(k for r in df for k in r))
    table = pa.table({k: _column([r.get(k) for r in df]) for k in keys})
    path = Path(out_dir) / "results.parquet"
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def read_results(path: Path) -> list[dict]:
    """The rows of a results.parquet (``pandas.read_parquet`` reads it too)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def group_columns(df: list[dict], grid_keys) -> list[str]:
    """The columns a study's table groups by: those that vary, in a fixed order."""
    cols = [c for c in ("plant", "controller", "transport")
            if len({r.get(c) for r in df}) > 1]
    cols += [k for k in grid_keys if any(k in r for r in df)]
    return cols or ["controller"]


def _sort_key(values: tuple):
    return tuple((0, v) if isinstance(v, (int, float)) else (1, str(v)) for v in values)


def _median(rows: list[dict], col: str) -> float:
    vals = np.array([r[col] for r in rows if isinstance(r.get(col), (int, float))], dtype=float)
    vals = vals[np.isfinite(vals)]
    return float(np.median(vals)) if vals.size else math.nan


def group_table(df: list[dict], grid_keys) -> list[dict]:
    """One dict per group: the group's values, its rows, n, k, rate, Wilson (lo, hi), medians.

    Counted: runs that reached an outcome (status ok, which includes a run that
    diverged); runs refused at load as ``refused`` (with their conditions in ``refusals``,
    :func:`refusal_condition`), any other without an outcome as ``failed``.
    """
    cols = group_columns(df, grid_keys)
    groups: dict[tuple, list[dict]] = {}
    for r in df:
        groups.setdefault(tuple(r.get(c) for c in cols), []).append(r)
    out = []
    for values in sorted(groups, key=_sort_key):
        g = groups[values]
        has = [r for r in g if r.get("outcome") is not None]
        n, k = len(has), sum(bool(r["success"]) for r in has)
        lo, hi = wilson_interval(k, n)
        outcomes: dict[str, int] = {}
        for r in has:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        rec = {"group": dict(zip(cols, values)), "rows": has, "n": n, "k": k,
               "rate": k / n if n else math.nan, "lo": lo, "hi": hi,
               "refused": sum(r.get("status") == "refused" for r in g),
               "refusals": _count(refusal_condition(r.get("error")) for r in g
                                  if r.get("status") == "refused"),
               "outcomes": outcomes}
        rec["failed"] = len(g) - n - rec["refused"]
        rec.update({col: _median(has, col) for col, _, _ in MEDIAN_COLUMNS})
        out.append(rec)
    return out


#: the conditions a refusal names, by the words of its message (cosim.config.initial, cosim.run)
_CONDITIONS = (("no balance point", "no balance point"), ("saddle", "no balance point"),
               ("barrier of [layer3].guard", "barrier too stiff for the step"),
               ("omega*dt", "pair too stiff for the step"))


def refusal_condition(error: str | None) -> str:
    """The condition a refusal's message names, in a few words ("Assumption 4", ...)."""
    text = error or ""
    for words, name in _CONDITIONS:
        if words in text:
            return name
    m = re.search(r"Assumption (\d)", text)
    if m:
        return f"Assumption {m.group(1)}"
    return text.split(": ")[-1][:60] or "unknown"


def _count(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in items:
        out[x] = out.get(x, 0) + 1
    return out


def _fmt(v, f: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f.format(v)


def write_markdown(df, study, out_dir: Path, interrupted: bool = False,
                   command: str | None = None) -> Path:
    """study.md: the table a person can paste into a paper."""
    path = Path(out_dir) / "study.md"
    lines = [f"# Study {study.name}", ""]
    if study.description:
        lines += [study.description, ""]
    lines.append(f"Base scenario `{os.path.relpath(study.base_path)}`; success = "
                 f"{' or '.join(study.success)}; {len(study.tasks)} runs planned, "
                 f"{len(df)} finished{' (interrupted)' if interrupted else ''}.")
    if command:
        lines.append(f"Command: `{command}`.")
    lines.append("Success rate with its 95 % Wilson interval; medians over the runs with "
                 "an outcome; swarm metrics over the normal agents.")
    lines.append("")
    if not df:
        path.write_text("\n".join(lines + ["No run finished."]) + "\n")
        return path
    table = group_table(df, study.grid_keys)
    cols = list(table[0]["group"])
    head = cols + ["runs", "success", "95 % CI"] + [h for _, h, _ in MEDIAN_COLUMNS] + \
        ["refused", "failed", "outcomes"]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    for rec in table:
        cells = [str(rec["group"][c]) for c in cols]
        cells += [str(rec["n"]), f"{rec['k']}/{rec['n']} ({_fmt(rec['rate'] * 100, '{:.0f}')} %)"
                  if rec["n"] else "-",
                  f"{_fmt(rec['lo'] * 100, '{:.0f}')}-{_fmt(rec['hi'] * 100, '{:.0f}')} %"
                  if rec["n"] else "-"]
        cells += [_fmt(rec[c], f) for c, _, f in MEDIAN_COLUMNS]
        refused = str(rec["refused"])
        if rec["refusals"]:
            why = sorted(rec["refusals"].items())
            refused += " (" + ", ".join(f"{k} {v}" for k, v in why) + ")"
        cells += [refused, str(rec["failed"]),
                  ", ".join(f"{k} {v}" for k, v in sorted(rec["outcomes"].items()))]
        lines.append("| " + " | ".join(cells) + " |")
    path.write_text("\n".join(lines) + "\n")
    return path


def _label(group: dict, skip: str) -> str:
    return ", ".join(f"{v}" if k in ("plant", "transport") else f"{k.split('.')[-1]}={v}"
                     for k, v in group.items() if k != skip) or "all"


def write_figure(df, study, out_dir: Path) -> Path | None:
    """study.png: one column per controller; success rate and three distributions."""
    if not df:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ctrls = sorted({r["controller"] for r in df})
    rows = (("success", "success rate (95 % Wilson)"),
            ("containment_error_m", "final containment error, m"),
            ("velocity_spread_mps", "final velocity spread, m/s"),
            ("min_separation_m", "min separation, m"))
    fig, axes = plt.subplots(len(rows), len(ctrls), figsize=(5.0 * len(ctrls), 12.0),
                             squeeze=False)
    for c, ctrl in enumerate(ctrls):
        sub = [r for r in df if r["controller"] == ctrl]
        table = group_table(sub, study.grid_keys)
        labels = [_label(rec["group"], "controller") for rec in table]
        x = np.arange(len(table))
        ax = axes[0, c]
        rate = np.array([rec["rate"] for rec in table])
        err = np.clip(np.array([[rec["rate"] - rec["lo"], rec["hi"] - rec["rate"]]
                                for rec in table]).T, 0.0, None)   # rounding at 0 and 1
        ax.errorbar(x, rate, yerr=err, fmt="o", capsize=4)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{ctrl}")
        ax.set_ylabel(rows[0][1])
        for r, (col, label) in enumerate(rows[1:], start=1):
            ax = axes[r, c]
            data = []
            for rec in table:
                vals = np.array([r[col] for r in rec["rows"]
                                 if isinstance(r.get(col), (int, float))], dtype=float)
                data.append(vals[np.isfinite(vals)])
            for i, vals in enumerate(data):
                if vals.size:
                    ax.boxplot(vals, positions=[i], widths=0.5)
            if col == "containment_error_m" and any((d > 0).any() for d in data if d.size):
                ax.set_yscale("log")
            ax.set_ylabel(label)
        for r in range(len(rows)):
            axes[r, c].set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
            axes[r, c].set_xlim(-0.6, len(table) - 0.4)
    fig.suptitle(f"study {study.name}: {len(df)} runs")
    fig.tight_layout()
    path = Path(out_dir) / "study.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path

"""The detection study's table from ``cosim sweep`` output directories.

Reads every ``DIR/runs/*/summary.json`` of the sweeps given (studies/detect_*.toml) and
prints one Markdown row per (study, plant, the runs' ``malicious.*`` overrides): runs, runs
with a false positive, the malicious agent detected (with the 95 % Wilson interval of
``cosim sweep``), the median and largest detection latency, the flagged agent's group
contained at the end (its Layer 2 at the detection, ``detections[].contained_at_end``;
Wilson interval), the outcomes, and the largest held residual of the never-malicious agents
against the threshold. With ``--figure OUT`` it also draws the detection figure: per
group, each run's detection latency (left), and the rates with their 95 % Wilson intervals
(right): the malicious agent detected, its group contained after detection, and the runs
with a false positive.

    python bench/detect_table.py DIR [DIR ...] [--figure docs/img/detection.png]
"""
from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from cosim.study.results import wilson_interval


def _rate(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)"


def groups_of(dirs: list[Path]) -> dict:
    """(study, plant, the runs' malicious.* overrides) -> the runs' summaries."""
    groups = defaultdict(list)
    for d in dirs:
        for f in sorted(Path(d).glob("runs/*/summary.json")):
            s = json.loads(f.read_text())
            sets = ", ".join(o for o in s["overrides"] if o.startswith("malicious."))
            groups[(Path(d).name, s["plant"], sets)].append(s)
    return groups


def _counts(runs: list[dict]) -> dict:
    return {"n": len(runs),
            "fp": sum(1 for s in runs if s["detect"]["false_positives"] > 0),
            "has_mal": any(s["detect"]["onsets_s"] for s in runs),
            "lat": [s["detection_latency_s"] for s in runs
                    if s["detection_latency_s"] is not None],
            "cont": sum(1 for s in runs if any(e["malicious"] and e.get("contained_at_end")
                                               for e in s["detections"]))}


def rows(dirs: list[Path]) -> list[str]:
    groups = groups_of(dirs)
    out = ["| study | plant | UAV 6's gains set | runs | runs with a false positive "
           "| malicious detected (95 % Wilson) | median (max) latency "
           "| contained after detection (95 % Wilson) "
           "| outcomes | largest held residual of normal agents / threshold |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for (study, plant, sets), runs in sorted(groups.items()):
        c = _counts(runs)
        n, fp, has_mal, lat, cont = c["n"], c["fp"], c["has_mal"], c["lat"], c["cont"]
        peak = max(s["detect"]["peak_held_residual_normal_mps2"] or 0.0 for s in runs)
        thr = runs[0]["detect"]["threshold_mps2"]
        outcomes = ", ".join(f"{k} {v}" for k, v in Counter(s["outcome"] for s in runs)
                             .most_common())
        det = _rate(len(lat), n) if has_mal else "(none malicious)"
        lat_txt = f"{np.median(lat):.2f} s ({max(lat):.2f} s)" if lat else "-"
        cont_txt = _rate(cont, n) if has_mal else "-"
        label = sets or "the scenario's"
        out.append(f"| {study} | {plant} | {label} | {n} | {fp} | {det} | {lat_txt} "
                   f"| {cont_txt} | {outcomes} | {peak:.3g} / {thr:g} m/s^2 |")
    return out


#: UAV 6's (k_a, k_r) in the detection studies -> what kind of malicious agent it is
KINDS = {(0.0, 10.0): "repulsive", (40.0, 0.0): "collide", (0.0, 0.0): "velocity only",
         (40.0, 10.0): "repulsive and collide", (1.0, 1.0): "none malicious"}


def _label(study: str, plant: str, sets: str) -> str:
    gains = dict(x.replace("malicious.", "").split("=") for x in sets.split(", ") if x)
    kind = KINDS.get((float(gains.get("k_a", "nan")), float(gains.get("k_r", "nan"))), "")
    text = ", ".join(f"{k} {float(v):g}" for k, v in gains.items()) or "scenario's gains"
    return f"{PLANTS.get(plant, plant)}, {kind}\n({text})" if kind else \
        f"{PLANTS.get(plant, plant)} ({text})"


PLANTS = {"ideal": "ideal", "pointmass": "point mass", "jsbsim": "JSBSim"}


def figure(dirs: list[Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted(groups_of(dirs).items(), key=lambda kv: (kv[0][1] != "ideal", kv[0]))
    fig, (ax_l, ax_r) = plt.subplots(1, 2, figsize=(13, 0.6 * len(groups) + 2.4),
                                     layout="constrained", sharey=True)
    ys = np.arange(len(groups))[::-1]
    rng = np.random.default_rng(0)   # vertical jitter of the latency dots only
    for y, (_, runs) in zip(ys, groups):
        c = _counts(runs)
        if c["lat"]:
            ax_l.scatter(c["lat"], y + rng.uniform(-0.18, 0.18, len(c["lat"])), s=12,
                         color="tab:red", alpha=0.6, lw=0)
            ax_l.plot([np.median(c["lat"])] * 2, [y - 0.3, y + 0.3], color="k", lw=1.5)
        for k, (key, color, name) in enumerate((("det", "tab:red", "malicious agent detected"),
                                                ("cont", "tab:green", "contained after "
                                                 "detection"),
                                                ("fp", "tab:gray", "runs with a false "
                                                 "positive"))):
            if key != "fp" and not c["has_mal"]:
                continue
            hits = len(c["lat"]) if key == "det" else c[key]
            lo, hi = wilson_interval(hits, c["n"])
            r = hits / c["n"]
            yy = y + 0.22 * (1 - k)
            ax_r.errorbar([r], [yy], xerr=[[max(0.0, r - lo)], [max(0.0, hi - r)]], fmt="o",
                          color=color,
                          capsize=3, ms=5, label=name)
        ax_r.text(1.02, y, f"{c['n']} runs", va="center", fontsize=8, color="0.3")
    labels = [_label(*k) for k, _ in groups]
    ax_l.set_yticks(ys, labels, fontsize=8)
    ax_l.set_xlabel("detection latency (s; bar: median)")
    ax_l.set_title("when the malicious UAV is flagged, each run", fontsize=10)
    ax_l.grid(alpha=0.3)
    ax_r.set_xlim(-0.03, 1.15)
    ax_r.set_xlabel("share of runs (bars: 95 % Wilson interval)")
    ax_r.set_title("detected, contained after detection, false positives", fontsize=10)
    ax_r.grid(alpha=0.3)
    handles, names = ax_r.get_legend_handles_labels()
    seen = dict(zip(names, handles))
    fig.legend(seen.values(), seen.keys(), fontsize=8, loc="outside lower center", ncol=3)
    fig.suptitle("paper-detect on flight_13uav: UAV 6 malicious (k_v 0.8 and the (k_a, k_r) "
                 "given) or none malicious (k = 1, 1, 1)", fontsize=11)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    print(f"figure: {out}")


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="sweep output directories")
    ap.add_argument("--figure", type=Path, default=None, help="also draw the figure here")
    args = ap.parse_args()
    empty = [str(d) for d in args.dirs if not any(Path(d).glob("runs/*/summary.json"))]
    if empty:
        ap.error(f"no runs/*/summary.json under {', '.join(empty)} (a cosim sweep --out DIR)")
    print("\n".join(rows(args.dirs)))
    if args.figure is not None:
        figure(args.dirs, args.figure)

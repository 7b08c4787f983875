"""The detection study's table from ``cosim sweep`` output directories.

Reads every ``DIR/runs/*/summary.json`` of the sweeps given (studies/detect_*.toml) and
prints one Markdown row per (study, plant, the runs' ``malicious.*`` overrides): runs, runs
with a false positive, the malicious agent detected (with the 95 % Wilson interval of
``cosim sweep``), the median and largest detection latency, the flagged agent's group
contained at the end (its Layer 2 at the detection, ``detections[].contained_at_end``;
Wilson interval), the outcomes, and the largest held residual of the never-malicious agents
against the threshold.

    python bench/detect_table.py DIR [DIR ...]
"""
from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

from cosim.study.results import wilson_interval


def _rate(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)"


def rows(dirs: list[Path]) -> list[str]:
    groups = defaultdict(list)
    for d in dirs:
        for f in sorted(Path(d).glob("runs/*/summary.json")):
            s = json.loads(f.read_text())
            sets = ", ".join(o for o in s["overrides"] if o.startswith("malicious."))
            groups[(Path(d).name, s["plant"], sets)].append(s)
    out = ["| study | plant | UAV 6's gains set | runs | runs with a false positive "
           "| malicious detected (95 % Wilson) | median (max) latency "
           "| contained after detection (95 % Wilson) "
           "| outcomes | largest held residual of normal agents / threshold |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for (study, plant, sets), runs in sorted(groups.items()):
        n = len(runs)
        fp = sum(1 for s in runs if s["detect"]["false_positives"] > 0)
        has_mal = any(s["detect"]["onsets_s"] for s in runs)
        lat = [s["detection_latency_s"] for s in runs if s["detection_latency_s"] is not None]
        cont = sum(1 for s in runs if any(e["malicious"] and e.get("contained_at_end")
                                          for e in s["detections"]))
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


if __name__ == "__main__":
    print("\n".join(rows([Path(a) for a in sys.argv[1:]])))

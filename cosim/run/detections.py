"""What a detecting law found, for summary.json: each flag with its latency and the cage
built around it (``detections``), the first true flag's latency (``detection_latency_s``)
and the detector's settings and counts (``detect``).

A law detects if it has ``events`` (one dict per flag: ``agent``, ``t_s``, ...) and a
``detector`` (:class:`controllers.detect.ResidualDetector`); for any other law every
entry is None. Whether a flag is true comes from the scenario, not from the law: an agent
is malicious from the first time it runs (a3) with gains other than a normal agent's.
"""
from __future__ import annotations

from cosim.measure.metrics import per_malicious

__all__ = ["detection_summary", "onsets"]


def onsets(cfg) -> dict[int, float]:
    """When each agent first acts maliciously, s: runs (a3) with gains other than a normal
    agent's (:data:`~controllers.malicious.NORMAL_GAINS`), through ``[malicious].schedule``'s
    gain steps and role moves."""
    from controllers.malicious import acting_agent, scheduled_gains

    out: dict[int, float] = {}
    for a in cfg.malicious_agents():
        times = sorted({0.0, *(t for t, _ in a.gains_schedule), *(t for t, _ in a.role_schedule)})
        for t0 in times:
            g = scheduled_gains(a.gains, a.gains_schedule, t0)
            if not g.is_normal():
                out.setdefault(acting_agent(a, t0), float(t0))
    return out


def detection_summary(ctrl, res, cfg, containment_tol_m: float):
    """summary.json's ``detections``, ``detection_latency_s`` and ``detect`` for a law that
    detects (``ctrl.law.events``), else (None, None, None)."""
    law = ctrl.law
    if not hasattr(law, "events") or law.detector is None:
        return None, None, None
    first_acts = onsets(cfg)
    built = {g.agent: g for g in law.groups}
    out = []
    for e in law.events:
        d = dict(e)
        onset = first_acts.get(e["agent"])
        d["malicious"] = onset is not None and onset <= e["t_s"]
        d["latency_s"] = e["t_s"] - onset if d["malicious"] else None
        g = built.get(e["agent"])
        if g is not None and res.final_adj is not None:
            pm = per_malicious(res.final_pos_m, res.final_adj, [(g.agent, g.layer2)],
                               cfg.cage_radius_m, containment_tol_m)[0]
            d["containment_error_m"] = pm["containment_error_m"]
            d["contained_at_end"] = pm["contained"]
            d["k_hat"] = g.estimator.k_hat.tolist()
        out.append(d)
    first = {}
    for d in out:
        if d["malicious"]:
            first.setdefault(d["agent"], d["latency_s"])
    latency = first.get(cfg.malicious) if cfg.malicious in first else next(
        iter(first.values()), None)
    det = law.detector
    never = [i for i in range(ctrl.n) if i not in first_acts]
    info = {"threshold_mps2": det.config.threshold_mps2, "hold_s": det.config.hold_s,
            "command_limit_mps2": det.config.command_limit_mps2,
            "hold_steps": det.hold, "onsets_s": {str(k): v for k, v in first_acts.items()},
            "false_positives": sum(1 for d in out if not d["malicious"]),
            "missed": sorted(set(first_acts) - set(first)),
            "peak_held_residual_normal_mps2": (float(det.peak_held_mps2[never].max())
                                               if never else None),
            "peak_held_residual_mps2": det.peak_held_mps2.tolist()}
    return out, latency, info

"""The run summary (``summary.json``): one typed, versioned record of a run.

:class:`RunSummary` is what :func:`cosim.run.execute` writes, what ``cosim
report`` reads and what the recorder is given (as ``to_dict()``). Its JSON form
keeps every key of the summaries written before it had a version, plus
``schema_version``, ``run_id``, ``overrides``, ``outcome_estimate`` and
``interrupted_by``; keys added since version 1 (the swarm metrics, the detections, the
provenance: ``cosim_version``, ``git_commit``, ``git_dirty``, ``versions``,
``scenario_text``) have defaults, so a version-1 summary without them still reads.

``RunSummary.from_dict`` refuses a summary of another version with a one-line
:class:`SummaryVersionError` naming the version found and the one read here.
Units are in the key names (SI); positions and velocities are (N, dim) lists,
local ENU.
"""
from __future__ import annotations

import json
import os
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

__all__ = [
    "OUTCOMES",
    "SCHEMA_VERSION",
    "Estimate",
    "FinalState",
    "Lyapunov",
    "RunSummary",
    "SummaryVersionError",
    "read_summary",
    "write_json_atomic",
]

#: version of the JSON layout; bump it when a key changes meaning or goes away
SCHEMA_VERSION = 1

#: every value of ``outcome`` (the rules: cosim.measure.metrics; ``interrupted``: Ctrl-C or
#: SIGTERM; ``killed``: a run that ended without writing its summary, recovered from its
#: journal by ``cosim recover``, cosim.run.recover)
OUTCOMES = ("diverged", "collision", "altitude_lost", "escaped", "fragmented", "runaway",
            "contained", "not_converged", "interrupted", "killed")


class SummaryVersionError(ValueError):
    """A summary.json of a version this cosim does not read (one-line message)."""


@dataclass
class FinalState:
    """The run's last sample (the same sample as the last telemetry row)."""

    velocity_spread_mps: float
    containment_error_m: float
    malicious_accel_mps2: float
    max_control_mps2: float
    malicious_neighbours: list[int]
    #: connected components of the normal agents' graph, as UAV ids (malicious left out)
    components: list[list[int]]
    positions_m: list
    velocities_mps: list
    #: 3-D: the malicious agent strictly inside the convex hull of Layer 2 at the end
    #: (cosim.measure.metrics.malicious_in_hull); None in 2-D
    malicious_in_hull: bool | None = None
    #: one entry per malicious agent (cosim.measure.metrics.per_malicious, plus its k_hat, k_true,
    #: H_bar, accel and cage); with several, the keys above are the worst agent's
    #: (cosim.measure.metrics.worst_malicious; malicious_accel_mps2 the largest, malicious_in_hull
    #: all of them)
    per_malicious: list[dict] | None = None
    #: the normal agents' group speed at the end over their mean initial speed
    #: (cosim.measure.metrics.group_speed_ratio; above [outcome].runaway_speed_ratio: runaway)
    group_speed_ratio: float | None = None


@dataclass
class Lyapunov:
    H0: float | None
    H_final: float | None
    max_increase: float | None
    H_bar: float | None


@dataclass
class Estimate:
    k_hat: list[float] | None
    k_true: list[float]


@dataclass
class RunSummary:
    """One run; the JSON keys are the field names (nested records as objects)."""

    scenario: str
    scenario_file: str
    plant: str
    controller: str
    transport: str
    seed: int
    duration_s: float
    control_rate_hz: int
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float | None
    n_agents: int
    sensing_radius_m: float
    edge_add_radius_m: float | None
    cage: dict
    malicious: list[int]
    layer2: list[int]
    layer3: list[int]
    outcome: str
    error: str | None
    final: FinalState
    min_separation_m: float
    min_separation_t_s: float
    altitude_deviation_max_m: float | None
    edges_initial: int
    edges_lost: int
    edges_broken_ever: int
    malicious_intrusion: dict
    lyapunov: Lyapunov
    estimate: Estimate
    energy_bound: dict
    assumption_violations: list[str]
    counters: dict
    initial: dict
    schema_version: int = SCHEMA_VERSION
    #: the run's id, stamped on every output (figure titles, the recording)
    run_id: str = ""
    #: the scenario keys changed for this run (``cosim run --set``), ``section.key=VALUE``
    overrides: list[str] = field(default_factory=list)
    #: for an interrupted run: what the outcome would have been had it ended there
    outcome_estimate: str | None = None
    #: "SIGINT" or "SIGTERM" for an interrupted run
    interrupted_by: str | None = None
    # the swarm metrics researchers report, over the normal agents (cosim.measure.swarm_metrics)
    swarm_metrics: dict | None = None
    #: [sim].delay_steps: set-points applied this many control periods late (cosim.loop.delay)
    delay_steps: int = 0
    #: --controller paper-detect (controllers.paper_detect): one entry per flag (agent, t_s,
    #: residual_mps2, layer2 or the refusal, whether the agent was malicious then, latency_s
    #: from its onset, its group's containment at the end); None for the other laws
    detections: list[dict] | None = None
    #: the first malicious agent's detection time minus its onset (the first time its gains
    #: differ from (1, 1, 1)), s; None: not detected or no malicious agent
    detection_latency_s: float | None = None
    #: the detector's settings and margins: threshold_mps2, hold_s, false_positives, missed,
    #: the largest held residual of the agents that are never malicious
    detect: dict | None = None
    # provenance (cosim.output.provenance): what made the run, and what to run it again from
    #: the package's version (``cosim --version``)
    cosim_version: str | None = None
    #: the commit of the checkout cosim ran from; None for an installed cosim
    git_commit: str | None = None
    #: the checkout differed from git_commit (tracked files changed, or new files in the
    #: code's directories); None without a commit
    git_dirty: bool | None = None
    #: versions of python, numpy, jsbsim, pymavlink, rerun (None: not installed)
    versions: dict | None = None
    #: the scenario as it ran, as TOML (defaults filled in, overrides applied;
    #: cosim.config.scenario.Scenario.resolved_toml): ``cosim rerun`` runs it
    scenario_text: str | None = None
    #: the run was allowed to start from an initial state that violates Assumptions 2-4
    #: (``--allow-assumption-violations``)
    allow_assumption_violations: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "summary.json") -> RunSummary:
        """Read a summary's JSON form; refuses another schema_version in one line."""
        if not isinstance(d, dict):
            raise SummaryVersionError(f"{where}: not a cosim run summary")
        version = d.get("schema_version")
        if version != SCHEMA_VERSION:
            found = ("no schema_version (written by an older cosim, before version 1)"
                     if version is None else f"schema_version {version!r}")
            raise SummaryVersionError(f"{where} has {found}; this cosim reads version "
                                      f"{SCHEMA_VERSION}: run the scenario again")
        names = {f.name for f in fields(cls)}
        missing = [f.name for f in fields(cls) if f.name not in d
                   and f.default is MISSING and f.default_factory is MISSING]
        if missing:
            raise SummaryVersionError(f"{where} has no {', '.join(map(repr, missing))} "
                                      "(written by an older cosim?): run the scenario again")
        kw = {k: v for k, v in d.items() if k in names}
        try:
            kw["final"] = FinalState(**d["final"])
            kw["lyapunov"] = Lyapunov(**d["lyapunov"])
            kw["estimate"] = Estimate(**d["estimate"])
        except TypeError as exc:
            raise SummaryVersionError(f"{where}: malformed record ({exc})") from None
        return cls(**kw)


def write_json_atomic(path: Path, obj: dict) -> None:
    """Write JSON to ``path`` through a temporary file, so a reader never sees half of it."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=2) + "\n")
    os.replace(tmp, path)


def read_summary(path: Path) -> RunSummary:
    """RunSummary from a summary.json file (SummaryVersionError, one line, if it is not one)."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SummaryVersionError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    return RunSummary.from_dict(d, str(path))

"""``cosim rerun DIR``: a run again, from its summary.json alone.

The scenario is the summary's ``scenario_text`` (the scenario as it ran, defaults filled
in and the overrides applied), so neither the scenario file nor the working directory
matters; the options are the ones the run recorded: plant, controller, transport, seed,
duration, the overrides (applied again, so the new summary lists them too) and
``--allow-assumption-violations``. In process the same options give the same telemetry,
to the bit.
"""
from __future__ import annotations

from pathlib import Path

from cosim.config.scenario import Scenario, apply_overrides
from cosim.errors import ScenarioError
from cosim.output.summary import RunSummary, SummaryVersionError, read_summary
from cosim.run.execute import RunOptions
from cosim.run.transports import get_transport

__all__ = ["default_rerun_dir", "rerun_plan"]


def default_rerun_dir(run_dir: Path) -> Path:
    """``DIR-rerun``, next to DIR (never DIR itself: the run it repeats is kept)."""
    run_dir = Path(run_dir)
    return run_dir.parent / f"{run_dir.name}-rerun"


def _summary_of(run_dir: Path) -> RunSummary:
    path = Path(run_dir) / "summary.json"
    if not path.is_file():
        raise ScenarioError(f"{run_dir}: no summary.json (not a run directory of cosim run)")
    try:
        return read_summary(path)
    except SummaryVersionError as exc:
        raise ScenarioError(str(exc)) from None


def rerun_plan(run_dir: Path, out_dir: Path | None = None) -> tuple[Scenario, RunOptions]:
    """(scenario, options) that run the run of ``run_dir`` again into ``out_dir`` (default
    :func:`default_rerun_dir`). ScenarioError, one line: no readable summary of this
    version, one without ``scenario_text`` (written before it was recorded), a run over a
    networked transport (its network options are not in the summary), or ``out_dir``
    being ``run_dir`` (the run would replace the one it repeats)."""
    out = Path(out_dir) if out_dir is not None else default_rerun_dir(run_dir)
    if out.resolve() == Path(run_dir).resolve():
        raise ScenarioError(f"--out {out}: is the run being repeated, which it would replace; "
                            "choose another --out")
    s = _summary_of(run_dir)
    where = f"{Path(run_dir) / 'summary.json'}"
    if s.scenario_text is None:
        raise ScenarioError(f"{where} has no scenario_text (written by a cosim before it was "
                            "recorded): run the scenario again with cosim run")
    if get_transport(s.transport).networked:
        raise ScenarioError(f"{where}: a --transport {s.transport} run cannot be run again "
                            "from its summary (its network options are not recorded): run "
                            "the scenario again with cosim run")
    sc = apply_overrides(s.scenario_text, list(s.overrides), src=f"{where} (scenario_text)")
    opts = RunOptions(plant=s.plant, controller=s.controller, duration_s=s.duration_s,
                      seed=s.seed, transport=s.transport,
                      allow_violations=s.allow_assumption_violations
                      or bool(s.assumption_violations),
                      out_dir=out)
    return sc, opts

"""One run of a scenario: build plant and controllers, run the loop, write outputs.

Outputs in the run directory: ``summary.json`` (always, also after a failure or
an interruption; :class:`cosim.output.summary.RunSummary`), ``telemetry.parquet`` and
``swarm.parquet`` (see :mod:`cosim.output.telemetry`; made from the journal's streams,
the run holding a window of samples in memory), then ``recording.rrd`` and the
figures unless turned off (the end of both reads the Parquet files).

Every check of the scenario, the options and the output directory happens
before anything is created (:func:`execute`). Signals (:func:`handle_signals`,
installed by :func:`execute` on the main thread): the first SIGINT or SIGTERM
stops the loop at its next sample (over UDP, where a wait can be long, it is a
KeyboardInterrupt in the start-up and the loop: the loop ends at the last
sample it recorded whole, :mod:`cosim.loop.runloop`); the telemetry and
summary.json (outcome ``interrupted``) are written, the recording and figures
skipped, exit 130. A signal after the loop waits for the telemetry and
summary.json; one while the recording or the figures are written abandons
them (:class:`RunAborted`), keeping what was written.
"""
from __future__ import annotations

import logging
import contextlib
import hashlib
import secrets
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from controllers.registry import check_law_runs
from controllers.swarm import SwarmController, preset

from cosim.loop.delay import DelayedPlant
from cosim.run.detections import detection_summary
from cosim.errors import EXIT_INTERRUPTED, RunAborted, ScenarioError
from cosim.config.initial import initial_state, unresolved_barrier, unresolved_pairs
from cosim.loop.loss import SetpointLoss, check_setpoint_loss, hold_steps
from cosim.measure.metrics import final_verdict, finite_or_none, max_increase, per_malicious
from cosim.plants.registry import get_plant
from cosim.output.rundir import prepare_run_dir, run_identity
from cosim.loop.runloop import StopRequest, run_loop
from cosim.measure import swarm_metrics
from cosim.config.scenario import Scenario, check_run_values
from cosim.run.transports import get_transport, refuse_idle_options, start_transport
from cosim.output.journal import FLUSH_S, Journal
from cosim.output.provenance import provenance
from cosim.output.summary import Estimate, FinalState, Lyapunov, RunSummary, write_json_atomic

__all__ = [
    "EXIT_INTERRUPTED",
    "RunAborted",
    "RunOptions",
    "StopRequest",
    "default_out_dir",
    "energy_bound_Q",
    "execute",
    "handle_signals",
    "new_run_id",
]

log = logging.getLogger(__name__)



@dataclass
class RunOptions:
    plant: str | None = None
    controller: str | None = None
    duration_s: float | None = None
    seed: int | None = None
    out_dir: Path | None = None
    transport: str = "inproc"
    allow_violations: bool = False
    progress: object = None
    net: dict | None = None  # --transport udp settings (cosim.net.orchestrator.NetOptions)
    record: bool = True      # DIR/recording.rrd (cosim.output.recording)
    report: bool = False     # PNG figures in DIR (cosim.output.report); `cosim run` turns it on
    overwrite: bool = False  # use a directory that holds another run (its outputs removed)
    stop: StopRequest | None = field(default=None, repr=False)  # signals' (execute's own)
    run_id: str | None = None  # default: new_run_id()
    #: the longest wall time between two writes of the journal, s (cosim.output.journal)
    flush_s: float = FLUSH_S
    #: --live: stream the recording to a rerun viewer (cosim.output.live.LiveTarget)
    live: object = None


def new_run_id(sc: Scenario) -> str:
    """A run's id: scenario name, UTC time of the start, 6 random hex digits."""
    return f"{sc.name}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{secrets.token_hex(3)}"


def default_out_dir(sc: Scenario, opts: RunOptions) -> Path:
    """``runs/<scenario>-<controller>-<plant>-seed<N>``, plus what else makes the run differ:
    ``-<duration>s`` (not the scenario's), ``-<transport>`` (not inproc), ``-set<hash>``
    (``--set`` overrides)."""
    plant = opts.plant or sc.sim.plant
    ctrl = opts.controller or sc.sim.controller
    seed = sc.scenario.seed if opts.seed is None else opts.seed
    name = f"{sc.name}-{ctrl}-{plant}-seed{seed}"
    if opts.duration_s is not None and opts.duration_s != sc.scenario.duration_s:
        name += f"-{opts.duration_s:g}s"
    if get_transport(opts.transport).marks_run_dir:
        name += f"-{opts.transport}"
    if sc.overrides:
        name += "-set" + hashlib.sha1("\n".join(sc.overrides).encode()).hexdigest()[:6]
    return Path("runs") / name


@contextlib.contextmanager
def handle_signals(stop: StopRequest):
    """SIGINT and SIGTERM ask ``stop`` to stop the run (main thread only; restored after).

    In ``stop.phase == "interrupt"`` (a UDP run's start-up and loop) a signal also raises
    KeyboardInterrupt, in ``"extras"`` (recording, figures) RunAborted
    (:class:`cosim.loop.runloop.StopRequest`). Such a KeyboardInterrupt that lands in a
    finaliser, where Python drops it, is not printed ("Exception ignored ..." and a
    traceback): the request is recorded and the run's waits act on it
    (:meth:`StopRequest.interrupt_if_requested`).
    """
    def _handler(signum, frame):
        stop.request(signum)
        if stop.phase == "extras":
            raise RunAborted(signum)
        if stop.phase == "interrupt":
            raise KeyboardInterrupt

    prev_hook = sys.unraisablehook

    def _hook(unraisable):
        if not (unraisable.exc_type is KeyboardInterrupt and stop.requested
                and stop.phase == "interrupt"):
            prev_hook(unraisable)

    prev = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    sys.unraisablehook = _hook
    try:
        yield stop
    finally:
        sys.unraisablehook = prev_hook
        for s, h in prev.items():
            signal.signal(s, h)


def energy_bound_Q(pos_m, vel_mps, R_m: float) -> float:
    """Q_bar of Section II-A: the paper's lower bound for E.

    .. math:: \\bar Q = \\tfrac12 \\sum_i v_i^T(0) v_i(0)
        + \\tfrac{N(N-1)}{2} \\max_{ij} \\bar V_{ij}(|x_{ij}(0)|)

    with the max over the pairs that are neighbours at t = 0.
    """
    n = len(pos_m)
    d = np.linalg.norm(pos_m[:, None] - pos_m[None], axis=-1)
    iu = np.triu_indices(n, 1)
    r = d[iu][(d[iu] > 0) & (d[iu] < R_m)]
    vbar = (R_m**2 - r**2) / r**2 + r**2 / (R_m**2 - r**2)
    return float(0.5 * np.sum(vel_mps**2) + n * (n - 1) / 2 * (vbar.max() if r.size else 0.0))


#: the override that --impair makes (cosim.cli): the only one --transport udp takes
IMPAIR_OVERRIDE = "net.impair="


#: above this many agents the per-sample Laplacian spectra (O(N^3) each) are not computed
SWARM_METRICS_MAX_N = 300


def _series(sc: Scenario, i_f, R_m: float):
    """The per-sample swarm series (cosim.measure.swarm_metrics.series) of (S, N, m)
    samples, for swarm.parquet; None above :data:`SWARM_METRICS_MAX_N` agents."""
    if sc.n > SWARM_METRICS_MAX_N:
        return None
    coll = sc.outcome.collision_distance_m

    def series(pos_m, vel_mps):
        return swarm_metrics.series(pos_m, vel_mps, malicious=i_f, R_m=R_m,
                                    collision_distance_m=coll)
    return series


def _swarm_metrics(out: Path, sc: Scenario, i_f, R_m: float) -> dict | None:
    """order, safety, union, lambda_2/N and the times to containment and to order over the
    telemetry samples (:func:`cosim.measure.swarm_metrics.summarise`), from the per-sample
    series of the run's swarm.parquet (one row a sample); None above
    :data:`SWARM_METRICS_MAX_N` agents or without samples."""
    import pyarrow.parquet as pq

    sw = pq.read_table(out / "swarm.parquet")
    if sc.n > SWARM_METRICS_MAX_N or sw.num_rows == 0:
        return None
    col = {c: sw.column(c).to_numpy() for c in sw.column_names}
    m = swarm_metrics.summarise(
        col["t_s"], None, None, malicious=i_f, R_m=R_m,
        collision_distance_m=sc.outcome.collision_distance_m,
        containment_error_m=col.get("containment_error_m"),
        containment_tol_m=sc.outcome.containment_tol_m,
        per_sample={k: col[k] for k in swarm_metrics.SERIES})
    return {k: finite_or_none(v) for k, v in m.items()}


@dataclass
class _Plan:
    """A run's resolved settings (every check done, nothing created yet)."""

    plant_kind: str
    controller: str
    seed: int
    duration_s: float
    out: Path
    rate_hz: int
    n_steps: int
    output_every: int
    delay_steps: int = 0   # [sim].delay_steps: set-points applied this many periods late


def _plan(sc: Scenario, opts: RunOptions) -> _Plan:
    plant_kind = opts.plant or sc.sim.plant
    controller = opts.controller or sc.sim.controller
    dims = get_plant(plant_kind).dims
    if sc.dim not in dims:   # before anything is created
        raise ScenarioError(f"{sc.path}: [scenario].dim: {sc.dim} is not flown by the "
                            f"{plant_kind!r} plant (dim {' or '.join(map(str, dims))} only): "
                            "use --plant ideal or pointmass")
    check_run_values(sc, duration_s=opts.duration_s, seed=opts.seed)
    seed = sc.scenario.seed if opts.seed is None else int(opts.seed)
    duration = sc.scenario.duration_s if opts.duration_s is None else float(opts.duration_s)
    rate = sc.sim.control_rate_hz
    delay = sc.sim.delay_steps
    transport = get_transport(opts.transport)
    refuse_idle_options(opts.transport, opts.net)   # never an option silently ignored
    if delay > 0 and not transport.in_process:
        raise ScenarioError(f"[sim].delay_steps = {delay}: the control delay is in-process only "
                            f"(--transport inproc), not --transport {opts.transport}")
    check_law_runs(controller, sc.n, opts.transport, transport.in_process)  # the law's limits
    check_setpoint_loss(sc.sim, opts.transport, transport.in_process)   # cosim.loop.loss
    if transport.networked or transport.loop_viewer:  # checked before anything is created
        from cosim.net.options import NetOptions

        NetOptions.merged(sc["net"], opts.net)
    impair = [o for o in sc.overrides if o.startswith(IMPAIR_OVERRIDE)]
    if impair and not transport.networked:
        raise ScenarioError("--impair / --set net.impair: the network impairment is for "
                            "--transport udp only")
    return _Plan(plant_kind, controller, seed, duration,
                 Path(opts.out_dir or default_out_dir(sc, opts)), rate,
                 int(round(duration * rate)), rate // sc.sim.output_rate_hz, delay)


def _check_integrable(sc: Scenario, p: _Plan, init, allow_violations: bool) -> None:
    """A plant that integrates the command as it is (not an aircraft's flight computer,
    which limits it): no pair of neighbours, and no Layer-3 UAV in a malicious agent's
    barrier, may start too stiff for the step (:func:`cosim.config.initial.unresolved_pairs`,
    :func:`~cosim.config.initial.unresolved_barrier`). Refused like an assumption, or
    recorded among init.violations with --allow-assumption-violations."""
    if get_plant(p.plant_kind).aircraft:
        return
    ids, dt_s = [a.id for a in sc.malicious_agents()], 1.0 / p.rate_hz
    found = unresolved_pairs(init.pos_m, ids, sc.R_m, sc.swarm.potential_E, dt_s)
    l3 = sc.layer3
    if l3.guard == "barrier":
        found += unresolved_barrier(init.pos_m, ids, sc.R_m, sc.R_m + l3.guard_width_m,
                                    l3.guard_weight, dt_s)
    if found and not allow_violations:
        raise ScenarioError(f"{sc.path}: " + "; ".join(found)
                            + " (pass --allow-assumption-violations to run it anyway)")
    init.violations.extend(found)


def with_command_limit(cfg, sc: Scenario, plant_kind: str):
    """The detector's command limit: ``[detect].command_limit_mps2``, else on an aircraft
    plant the flight computer's ``[flight].accel_limit_mps2`` (the ideal plant has none)."""
    if cfg.detect.command_limit_mps2 is not None or not get_plant(plant_kind).aircraft:
        return cfg
    lim = (sc["flight"] or {}).get("accel_limit_mps2")
    return cfg if lim is None else replace(cfg, detect=replace(cfg.detect,
                                                               command_limit_mps2=float(lim)))


def _identity(sc: Scenario, opts: RunOptions, p: _Plan) -> dict:
    return run_identity({"scenario": sc.name, "controller": p.controller,
                         "plant": p.plant_kind, "transport": opts.transport, "seed": p.seed,
                         "duration_s": p.duration_s, "overrides": list(sc.overrides)})


def execute(sc: Scenario, opts: RunOptions) -> tuple[dict, int]:
    """Run ``sc`` with ``opts``; returns (summary as a dict, exit code). Writes into the
    run directory (opts.out_dir, else :func:`default_out_dir`).

    Raises ScenarioError (nothing created) for a bad option, initial state or
    output directory; :class:`RunAborted` for a signal during the recording or
    the figures (the summary and telemetry are written by then).

    On the main thread the run handles SIGINT and SIGTERM from the start of its
    transport until it returns (:func:`handle_signals`, with ``opts.stop`` or a
    StopRequest of its own); off it, signals are not the run's.
    """
    p = _plan(sc, opts)
    dt = 1.0 / p.rate_hz
    init = initial_state(sc, p.seed, opts.allow_violations)
    _check_integrable(sc, p, init, opts.allow_violations)
    cfg = with_command_limit(preset(sc.flocking_config(), p.controller), sc, p.plant_kind)
    ctrl = SwarmController(cfg, init.pos_m, init.vel_mps)
    ident = _identity(sc, opts, p)
    run_id = opts.run_id or new_run_id(sc)
    if opts.live is not None:   # a viewer that listens, before anything is created
        from cosim.output.live import resolve_live

        opts = replace(opts, live=resolve_live(opts.live))
    out = prepare_run_dir(p.out, ident, opts.overwrite)
    with _signals_of_the_run(opts) as opts:
        return _run(sc, opts, p, dt, init, cfg, ctrl, run_id, out)


@contextlib.contextmanager
def _signals_of_the_run(opts: RunOptions):
    """``opts`` with the StopRequest in force (None off the main thread), its handler
    installed until the run returns."""
    if threading.current_thread() is not threading.main_thread():
        yield opts
        return
    if opts.stop is None:
        opts = replace(opts, stop=StopRequest())
    with handle_signals(opts.stop):
        yield opts


def _run(sc: Scenario, opts: RunOptions, p: _Plan, dt: float, init, cfg, ctrl, run_id: str,
         out: Path) -> tuple[dict, int]:
    """:func:`execute` from the start of the transport on. A signal in the loop stops it at
    its next sample (over UDP the transport makes it a KeyboardInterrupt until the loop
    ends: the loop ends at the last sample recorded whole, :mod:`cosim.loop.runloop`); from
    there until summary.json is written (over UDP: the processes stopped, at most their
    grace period, and their reports read) it waits for the telemetry and the summary, then
    makes the exit code 130 and skips the extras; during the extras it abandons them."""
    stop = opts.stop
    plant, loop_ctrl = start_transport(opts.transport, sc, opts, init, ctrl, p.plant_kind,
                                       p.controller, p.seed, dt, out)
    if p.delay_steps:   # zero acceleration until the first set-point leaves the line
        plant = DelayedPlant(plant, p.delay_steps)
    sim = sc.sim
    if sim["setpoint_loss"] > 0:   # lost before the delay line: held, then zero (cosim.loop.loss)
        plant = SetpointLoss(plant, sim["setpoint_loss"], hold_steps(sim["setpoint_hold_ms"], dt),
                             p.seed, sim["setpoint_loss_burst_periods"])
    start = _start_record(sc, opts, p, ctrl, cfg, init, run_id)
    journal = Journal(out, start, opts.flush_s)
    live = _live_recording(out, start, sc, opts, p, plant, journal)
    viewer = _loop_viewer(sc, opts, p, plant)
    try:
        res = run_loop(plant, loop_ctrl, n_steps=p.n_steps, dt_s=dt, output_every=p.output_every,
                       malicious=cfg.malicious, layer2=ctrl.groups[0].layer2,
                       groups=[(g.id, g.layer2) for g in ctrl.groups],
                       cage_radius_m=_desired_distances(ctrl, cfg),
                       divergence_speed_mps=sc.outcome.divergence_speed_mps,
                       progress=opts.progress, stop=stop, journal=journal, live=live,
                       viewer=viewer)
    except BaseException:
        journal.close(remove=False)   # what it holds is recoverable (cosim recover)
        if live is not None:          # and the recording to its last batch
            live.close()
        plant.close()
        raise
    finally:
        if viewer is not None:
            viewer.close()
        if stop is not None:
            stop.phase = "run"   # the data first: a signal from here on waits for them
    ids = list(ctrl.layers.malicious_ids())
    try:
        counters = plant.counters()   # over UDP: stops, reaps and reads the processes
    finally:
        plant.close()
    i_f = cfg.malicious if len(ids) == 1 else ids
    res.telemetry.write(out, run_id, series=_series(sc, i_f, cfg.R_m))
    metrics = _swarm_metrics(out, sc, i_f, cfg.R_m)
    summary = _summary(sc, opts, p, res, ctrl, cfg, init, counters, run_id, metrics)
    write_json_atomic(out / "summary.json", summary.to_dict())
    journal.close(remove=True)   # the run's own files hold it all now
    signalled = stop is not None and stop.requested
    if signalled and live is not None:   # skipped with the figures (cosim record DIR)
        live.close(remove=True)
    if not signalled:
        _write_extras(out, res, summary, opts, stop, live)
    code = 0 if res.error is None else (EXIT_INTERRUPTED if res.interrupted else 1)
    if signalled:
        code = EXIT_INTERRUPTED
    return summary.to_dict(), code


def _live_recording(out: Path, start: dict, sc: Scenario, opts: RunOptions, p: _Plan, plant,
                    journal: Journal):
    """The run's recording as it goes (cosim.output.live): to DIR/recording.rrd unless
    ``--no-record``, to the ``--live`` viewer; None for neither. Its batches are the
    journal's (at least every ``--flush-s``), with a viewer at least every
    :data:`cosim.output.live.LIVE_FLUSH_S`."""
    if not opts.record and opts.live is None:
        return None
    from cosim.output.live import LiveRecording

    return LiveRecording(out, start, plant.dim, p.output_every / p.rate_hz, file=opts.record,
                         target=opts.live, flush_s=journal.flush_s, duration_s=p.duration_s)


def _loop_viewer(sc: Scenario, opts: RunOptions, p: _Plan, plant):
    """``--telemetry-out`` (or ``[net].telemetry_out``) sent by the run loop, for a
    transport whose ``loop_viewer`` it is (cosim.net.viewer); else None."""
    net = opts.net or {}
    addr = net.get("telemetry_out") or (sc["net"] or {}).get("telemetry_out")
    if not addr or not get_transport(opts.transport).loop_viewer:
        return None
    from cosim.net.viewer import viewer_for_run

    extras = ("alt_m",) if get_plant(p.plant_kind).aircraft else ()
    return viewer_for_run(sc, addr, round(1e6 / p.rate_hz), p.output_every,
                          wire_extras=extras, pace=net.get("telemetry_pace") or "realtime")


def _write_extras(out: Path, res, summary: RunSummary, opts: RunOptions, stop,
                  live=None) -> None:
    """The recording and the figures; a signal meanwhile abandons them (RunAborted)."""
    if stop is not None:
        stop.phase = "extras"
    if live is not None:
        try:
            live.finish(_whole_run(out, summary), summary.to_dict())
        except Exception as exc:  # noqa: BLE001 - the run's own outputs are kept
            live.close(remove=True)
            log.error("cosim: recording not written: %s: %s", type(exc).__name__, exc)
        except BaseException:     # RunAborted: no recording cut short under its name
            live.close(remove=True)
            raise
    if opts.report:
        from cosim.output.report import write_report

        try:
            write_report(out)
        except Exception as exc:  # noqa: BLE001 - the run's own outputs are kept
            log.error("cosim: figures not written: %s: %s", type(exc).__name__, exc)


def _whole_run(out: Path, summary: RunSummary) -> dict:
    """Every sample of the run, as TelemetryBuffer.arrays() gives them, from its Parquet
    files (the buffer holds the last ones only)."""
    import pyarrow.parquet as pq

    from cosim.output.rundir import table_arrays

    return table_arrays(out, summary.n_agents, pq.read_table(out / "telemetry.parquet"),
                        pq.read_table(out / "swarm.parquet"))


def _desired_distances(ctrl, cfg):
    """delta_bar for regular cages (the float every containment error has used), else
    {malicious id: its Layer 2's desired distances} (controllers.cage.Cage.desired_distances)."""
    if all(g.cage.shape == "regular" for g in ctrl.groups):
        return cfg.cage_radius_m
    return {g.id: g.cage.desired_distances(g.layer2) for g in ctrl.groups}


def _fixed_fields(sc: Scenario, opts: RunOptions, p: _Plan, cfg, init, run_id: str) -> dict:
    """The summary's keys that the run does not change: what ran and how, the initial
    state, the provenance."""
    return dict(
        scenario=sc.name, scenario_file=sc.path, plant=p.plant_kind, controller=p.controller,
        transport=opts.transport, seed=p.seed, duration_s=p.duration_s,
        control_rate_hz=p.rate_hz, delay_steps=p.delay_steps, n_agents=sc.n,
        sensing_radius_m=cfg.R_m, edge_add_radius_m=cfg.R_add_m,
        energy_bound={"E": cfg.E, "Q_bar": energy_bound_Q(init.pos_m, init.vel_mps, cfg.R_m)},
        assumption_violations=init.violations,
        initial={"positions_m": init.pos_m.tolist(), "velocities_mps": init.vel_mps.tolist()},
        run_id=run_id, overrides=list(sc.overrides), scenario_text=sc.resolved_toml(),
        allow_assumption_violations=opts.allow_violations, **provenance())


def _layer_fields(ctrl, cfg) -> dict:
    """The summary's layers and cage (a detecting law's are the ones it has built)."""
    return dict(cage={"radius_m": cfg.cage_radius_m,
                      "members": [int(j) for j in ctrl.cage.members],
                      "offsets_m": np.asarray(ctrl.cage.offsets_m).tolist()},
                malicious=list(ctrl.layers.malicious_ids()), layer2=list(ctrl.layers.layer2),
                layer3=list(ctrl.layers.layer3))


def _start_record(sc: Scenario, opts: RunOptions, p: _Plan, ctrl, cfg, init,
                  run_id: str) -> dict:
    """The journal's start record (cosim.output.journal): the summary's keys known before
    the loop, and under ``recovery`` what cosim recover needs besides the samples."""
    start = {**_fixed_fields(sc, opts, p, cfg, init, run_id), **_layer_fields(ctrl, cfg)}
    desired = _desired_distances(ctrl, cfg)
    start["recovery"] = {
        "groups": [[int(g.id), [int(j) for j in g.layer2]] for g in ctrl.groups],
        "desired_distances_m": (float(desired) if not isinstance(desired, dict) else
                                {str(k): np.asarray(v).tolist() for k, v in desired.items()}),
        "k_true": [g.k_true.tolist() for g in ctrl.groups],
        "H_bar": [finite_or_none(g.H_bar) if g.H_bar is not None else None for g in ctrl.groups],
        "estimator": ctrl.estimator is not None,
        "output_every": p.output_every, "dt_s": 1.0 / p.rate_hz,
        "outcome": dict(sc.outcome),
        "cage_entries": [{"members": [int(j) for j in g.cage.members],
                          "offsets_m": np.asarray(g.cage.offsets_m).tolist()}
                         for g in ctrl.groups],
    }
    return start


def _per_malicious(ctrl, res, cfg, containment_tol_m: float) -> list[dict]:
    """:func:`cosim.measure.metrics.per_malicious` at the end of the run, with each malicious
    agent's k_hat, k_true, H_bar (None without an estimator), acceleration (m/s^2) and cage
    (members, offsets_m)."""
    groups = [(g.id, g.layer2) for g in ctrl.groups]
    each = per_malicious(res.final_pos_m, res.final_adj, groups, _desired_distances(ctrl, cfg),
                         containment_tol_m)
    for e, g in zip(each, ctrl.groups):
        e["k_hat"] = None if g.estimator is None else g.estimator.k_hat.tolist()
        e["k_true"] = g.k_true.tolist()
        e["H_bar"] = None if g.H_bar is None else float(g.H_bar)
        e["malicious_accel_mps2"] = float(np.linalg.norm(res.final_u_mps2[g.id]))
        e["cage"] = {"members": [int(j) for j in g.cage.members],
                     "offsets_m": np.asarray(g.cage.offsets_m).tolist()}
    return each


def _summary(sc, opts, p: _Plan, res, ctrl, cfg, init, counters, run_id: str,
             metrics: dict | None) -> RunSummary:
    fin_pos, fin_vel = res.final_pos_m, res.final_vel_mps
    ids = list(ctrl.layers.malicious_ids())
    each = _per_malicious(ctrl, res, cfg, sc.outcome.containment_tol_m)
    accel = max(float(np.linalg.norm(res.final_u_mps2[i])) for i in ids)
    alt_dev = res.telemetry.altitude_deviation_m()
    v = final_verdict(each, fin_pos, fin_vel, res.final_adj, ids, init.vel_mps,
                      diverged=res.diverged or res.error is not None and not res.interrupted,
                      min_sep_m=res.min_sep_m, altitude_dev_m=alt_dev,
                      thresholds=sc.outcome)
    verdict, worst = v["outcome"], v["worst"]
    stop = opts.stop
    init_edges = np.triu(res.initial_adj, 1)
    detections, latency, detect = detection_summary(ctrl, res, cfg,
                                                    sc.outcome.containment_tol_m)
    return RunSummary(
        detections=detections, detection_latency_s=latency, detect=detect,
        swarm_metrics=metrics,
        **_fixed_fields(sc, opts, p, cfg, init, run_id), **_layer_fields(ctrl, cfg),
        sim_time_s=res.sim_time_s, wall_time_s=res.wall_time_s,
        real_time_factor=res.sim_time_s / res.wall_time_s if res.wall_time_s > 0 else None,
        outcome="interrupted" if res.interrupted else verdict,
        error=res.error,
        final=FinalState(
            velocity_spread_mps=v["velocity_spread"],
            containment_error_m=worst["containment_error_m"], malicious_accel_mps2=accel,
            max_control_mps2=float(np.max(np.linalg.norm(res.final_u_mps2, axis=1))),
            malicious_neighbours=[int(j) for j in worst["malicious_neighbours"]],
            components=v["components"], malicious_in_hull=v["enclosed"], per_malicious=each,
            group_speed_ratio=finite_or_none(v["group_speed_ratio"]),
            positions_m=fin_pos.tolist(), velocities_mps=fin_vel.tolist()),
        min_separation_m=res.min_sep_m, min_separation_t_s=res.min_sep_t_s,
        # largest |altitude - initial altitude| over the output samples, m (aircraft plants)
        altitude_deviation_max_m=None if alt_dev is None else finite_or_none(alt_dev),
        edges_initial=int(init_edges.sum()),
        edges_lost=int((init_edges & ~np.triu(res.final_adj, 1)).sum()),
        edges_broken_ever=res.edges_broken_ever,
        malicious_intrusion={"steps": res.intrusion_steps,
                             "first_t_s": res.first_intrusion_t_s},
        lyapunov=Lyapunov(
            H0=finite_or_none(res.H[0]) if res.H else None,
            H_final=finite_or_none(res.H[-1]) if res.H else None,
            max_increase=finite_or_none(max_increase(res.H)),
            H_bar=finite_or_none(ctrl.H_bar) if ctrl.H_bar is not None else None),
        estimate=Estimate(
            k_hat=None if ctrl.estimator is None else ctrl.estimator.k_hat.tolist(),
            k_true=ctrl.k_true.tolist()),
        counters=counters,
        outcome_estimate=verdict if res.interrupted else None,
        # None for an interruption no signal asked for (a caller's KeyboardInterrupt)
        interrupted_by=(signal.Signals(stop.signum).name if res.interrupted and stop is not None
                        and stop.signum is not None else None))

"""A rerun recording of a run (``DIR/recording.rrd``), for replay in the rerun viewer.

Logged as the run goes, a batch of samples at a time (:class:`RunRecording`, driven by
:mod:`cosim.output.live`: ``send_columns``, one call per entity and batch), what needs
the whole run at its end; :func:`write_recording` logs every sample of a finished run as
one batch (``cosim record DIR``): the same recording. It costs a fraction of the run
(``bench/bench_recording.py``, ``bench/bench_stream.py``).

Timelines: ``sim_time`` (a duration, the simulated time of each telemetry
sample) and ``step`` (the control sample index). There is no wall-clock
timeline: nothing is logged with ``log()`` on a time (only static data), and
the recording properties (which carry the wall-clock start time) are not
sent; only the recording's name ("<scenario> / <controller> / <plant> /
seed <N>") is. The recording id is the run's id (``run_id`` of summary.json,
:func:`recording_id`): two runs of one scenario and seed open side by side as
two recordings of that name, never merged into one (the viewer merges the
data of recordings that share an id).

Frames. Logged values are the telemetry's own, local ENU in metres (x east,
y north), so what the viewer shows on hover is telemetry.parquet. Rerun's 2-D
views draw +y downwards; in 2-D, ``/world`` carries a static mirror
(``Transform3D(scale=(1, -1, 1))``) and the map view has the root as its
origin, so the mirror applies and the map is north up, east right, as in the
report's figures. (A view does not apply its own origin's transform, and a moving
transform on a view's origin is not applied to entities outside it: the view
around the malicious agent therefore gets its own subtree ``/follow`` of
positions relative to that agent, under the same mirror.)

Entities (one per kind of item, every UAV an instance of it, in id order: the
viewer loads a recording chunk by chunk, so few entities load fast)::

    /world                 2-D: the north-up mirror; 3-D: ViewCoordinates RIGHT_HAND_Z_UP
    /world/grid            LineStrips: metre grid over the whole flight (static), with
    /world/grid/labels     Points: its values, "x 500 m" / "y 500 m"
    /world/uav             Points2D (Points3D in 3-D): positions, labels "0".."12",
                           colour by layer (static labels/colours/radii)
    /world/uav/path        LineStrips: each UAV's whole path (static, faint; the overview)
    /world/uav/trail       LineStrips: the last TRAIL_S seconds of each path
    /world/uav/velocity    Arrows: velocities (scaled by ARROW_S seconds)
    /world/uav/wings       LineStrips: wings by roll and yaw (plants that report them)
    /world/edges           LineStrips: the neighbour edges not touching the malicious
                           agent (0 < |x_ij| < R, with the run's edge hysteresis
                           evaluated at the samples), grey
    /world/edges/malicious LineStrips: the malicious agent's edges, red, drawn on top
    /world/cage            LineStrips: the desired cage, the regular polygon of radius
                           delta_bar around the malicious agent (x_if + x*_{j i_f});
                           in 3-D the edges of its vertices' convex hull (the octahedron)
    /world/cage/vertices   Points: its vertices (drawn over the UAVs)
    /follow                2-D: the same mirror; everything below relative to the
                           malicious agent (x - x_if), m
    /follow/uav            Points: the UAVs (labels, colours as /world/uav)
    /follow/uav/wings, /follow/edges, /follow/edges/malicious, /follow/cage,
    /follow/cage/vertices  as under /world
    /follow/grid           LineStrips + labels: a FOLLOW_GRID_M grid, "+10 m E" / "-10 m N"
    /plots/velocity/{x,y[,z]}              Fig. 4 velocities, m/s (a series per UAV)
    /plots/control/{x,y[,z]}               Fig. 4 control efforts, m/s^2
    /plots/altitude/z                      3-D only: every UAV's z, m (a series per UAV)
    /plots/distance_to_malicious/uav       Fig. 5, m (Layer 2 and any UAV that was
                                           ever a neighbour of the malicious agent)
    /plots/distance_to_malicious/target    delta_bar (12 m in the paper)
    /plots/estimate/{k_v,k_a,k_r}/{k_hat,k_true}
    /plots/lyapunov/{H,H_bar}
                                           with several malicious agents each of these
                                           three per agent, under .../uav<id>/ (e.g.
                                           /plots/estimate/uav5/k_r/k_hat)
    /plots/metrics/<name>                  the swarm metrics of swarm.parquet (with
                                           several malicious agents also each one's
                                           containment_error_m.<id>)
    /plots/metrics_log10/<name>            log10 of those that span > LOG_DECADES decades
    /plots/plant/<name>                    per-agent plant extras (JSBSim/point-mass:
                                           attitude, airspeed, ...)
    /info                                  TextDocument: what the run was and its outcome

The default blueprint: on the left the map (north up, the whole flight, a
metre grid) above the view around the malicious agent (fixed bounds of
+-FOLLOW_HALF_M, no trails); on the right the run's description above a
few tabs of time series (one quantity per plot, its unit in the title, the
whole run on the time axis plus a margin on the right where the legend sits).
In 3-D both scene views are 3-D views (z up, a line grid at z = 0: the map's spacing
from the flight's x-y extent, FOLLOW_GRID_M around the malicious agent, whose view
looks at it from a fixed eye), and an Altitude tab holds the z series.
"""
from __future__ import annotations

import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cosim.measure.swarm_metrics import neighbours_with_hysteresis, pair_distances

__all__ = ["LAYER_COLORS", "LAYER_NAMES", "TRAIL_S", "RunRecording", "agent_colors",
           "cage_edges", "malicious_agents", "name_stream", "open_stream",
           "provisional_blueprint", "record_run_dir", "recording_id", "recording_name",
           "roles_of", "running_text", "start_summary", "write_recording", "write_run_recording"]

# Layer colours (RGB 0-255), shared with the report's figures.
LAYER_COLORS = {1: (214, 39, 40), 2: (31, 119, 180), 3: (44, 160, 44)}
LAYER_NAMES = {1: "malicious", 2: "Layer 2", 3: "Layer 3"}
EDGE_COLOR = (150, 150, 150)
GRID_COLOR = (200, 200, 200)
CAGE_COLOR = (255, 160, 0)
# distinct colours for single-quantity plots (matplotlib's tab10)
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
TRAIL_S = 4.0          # trail length, s
TRAIL_HZ = 5.0         # trail points per second (plus the current position)
PATH_HZ = 2.0          # points per second of the static whole-flight paths
ARROW_S = 0.25         # velocity arrows drawn as the displacement in this time, m
WING_HALF_M = 3.0      # drawn half-span of the attitude glyph, m (about 2x the UAV's)
FOLLOW_HALF_M = 35.0   # the view around the malicious agent shows +-this, m
FOLLOW_GRID_M = 10.0   # grid spacing of that view, m
LEGEND_MARGIN = 0.3    # time axis runs to (1 + this) x the run: the legend sits there
TRANSIENT_S = 1.0      # a plot's axis may leave out the first this many seconds (transient)
LOG_DECADES = 2.0      # a positive metric spanning more decades is plotted as log10
# draw order in 2-D views (higher on top)
DRAW = {"grid": 0.0, "path": 5.0, "trail": 10.0, "edges": 15.0, "cage": 20.0,
        "malicious_edges": 25.0, "wings": 28.0, "velocity": 29.0, "uav": 30.0,
        "vertices": 35.0}
NAMESPACE = uuid.UUID("6f0a7c1e-3b0e-4c55-9d5c-0c0515a1f10c")


def recording_id(run_id: str | None, scenario: str, controller: str, plant: str,
                 seed: int) -> str:
    """The run's id; for a summary without one (written by an older version), an id
    derived from scenario, controller, plant and seed."""
    if run_id:
        return str(run_id)
    return str(uuid.uuid5(NAMESPACE, f"cosim/{scenario}/{controller}/{plant}/seed{seed}"))


def recording_name(scenario: str, controller: str, plant: str, seed: int) -> str:
    """The name the viewer lists the recording under."""
    return f"{scenario} / {controller} / {plant} / seed {seed}"


def agent_colors(roles) -> np.ndarray:
    """(N, 3) uint8: each agent its layer's colour, shaded so agents of a layer differ."""
    roles = np.asarray(roles)
    out = np.zeros((len(roles), 3))
    for layer, base in LAYER_COLORS.items():
        idx = np.flatnonzero(roles == layer)
        for k, i in enumerate(idx):
            # from 30 % darker to 35 % lighter across the layer
            f = 0.0 if len(idx) == 1 else -0.3 + 0.65 * k / (len(idx) - 1)
            c = np.asarray(base, dtype=float)
            out[i] = c + (255 - c) * f if f > 0 else c * (1 + f)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _strips(rr, points: np.ndarray, lens) -> object:
    """LineStrip2D/3D arrow array of strips laid end to end in ``points`` (P, m).

    Built directly (offsets + flat float32 values): rerun's own converter walks
    every strip in Python, which took ~5 s for a 75 s run's trails.
    """
    import pyarrow as pa

    m = points.shape[-1]
    batch = rr.components.LineStrip3DBatch if m == 3 else rr.components.LineStrip2DBatch
    dtype = batch._ARROW_DATATYPE
    inner = pa.FixedSizeListArray.from_arrays(
        pa.array(np.ascontiguousarray(points, dtype=np.float32).reshape(-1)),
        type=dtype.value_type)
    offsets = pa.array(np.concatenate([[0], np.cumsum(lens)]).astype(np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=dtype)


def _nice_step(span: float, lines: int = 6) -> float:
    """A 1-2-5 x 10^k spacing giving about ``lines`` grid lines over ``span``."""
    raw = max(span, 1e-9) / lines
    base = 10.0 ** np.floor(np.log10(raw))
    return float(base * min((s for s in (1, 2, 5, 10) if s * base >= raw), default=10))


def _robust_range(t: np.ndarray, y: np.ndarray) -> tuple[float, float] | None:
    """A y-axis range that the start-up transient (the t = 0 control burst) does not set.

    ``t`` (S,) s, ``y`` (S,) or (S, N). The range of the samples after
    min(TRANSIENT_S, a quarter of the run), padded by a tenth; None (let the
    viewer fit everything) unless the whole run spans more than three times that.
    """
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    if len(t) < 10 or not np.isfinite(y).any():
        return None
    late = y[t >= min(TRANSIENT_S, 0.25 * float(t[-1]))]
    late = late[np.isfinite(late)]
    if not len(late):
        return None
    lo, hi = float(late.min()), float(late.max())
    span = hi - lo
    if not span > 0 or float(np.nanmax(y) - np.nanmin(y)) <= 3 * span:
        return None
    return lo - 0.1 * span, hi + 0.1 * span


@dataclass
class _Plot:
    """One time-series view of the default blueprint."""

    name: str
    origin: str
    legend: bool = False                     # show the legend (in the right-hand margin)
    y_range: tuple[float, float] | None = None


@dataclass
class _Layout:
    """What the logging functions found worth a view, grouped by tab (in order)."""

    tabs: dict[str, list[_Plot]] = field(default_factory=dict)

    def add(self, tab: str, plot: _Plot) -> None:
        self.tabs.setdefault(tab, []).append(plot)


class _Writer:
    """A recording stream, the run's time index, and the 2-D/3-D archetypes."""

    def __init__(self, rr, rec, t: np.ndarray, steps: np.ndarray, m: int) -> None:
        self.rr, self.rec, self.t, self.steps, self.S = rr, rec, t, steps, len(t)
        self.m, self.three_d = m, m == 3
        self.Points = rr.Points3D if self.three_d else rr.Points2D
        self.Strips = rr.LineStrips3D if self.three_d else rr.LineStrips2D
        self.Arrows = rr.Arrows3D if self.three_d else rr.Arrows2D

    def index(self):
        # whole nanoseconds, rounded: given float seconds rerun truncates (4.1 s -> 4.099999999)
        ns = np.round(np.asarray(self.t, dtype=float) * 1e9).astype("timedelta64[ns]")
        return [self.rr.TimeColumn("sim_time", duration=ns),
                self.rr.TimeColumn("step", sequence=self.steps)]

    def static(self, ent: str, arch) -> None:
        self.rec.log(ent, arch, static=True)

    def columns(self, ent: str, cols) -> None:
        if self.S:
            self.rec.send_columns(ent, indexes=self.index(), columns=cols)

    def order(self, what: str) -> dict:
        """The draw_order keyword for a 2-D archetype (3-D archetypes have none)."""
        return {} if self.three_d else {"draw_order": DRAW[what]}

    def series(self, ent: str, values, colors, names, width: float = 1.5) -> None:
        """Line series on one entity: ``values`` (S,) one series, or (S, K) K series with
        ``colors`` (K, 3) and ``names`` (K,) (one entity per plot: the viewer loads a
        recording chunk by chunk, and an entity per UAV made that minutes in a browser)."""
        self.series_static(ent, colors, names, width)
        self.series_columns(ent, values)

    def series_static(self, ent: str, colors, names, width: float = 1.5) -> None:
        """The series' look: a colour (K, 3) and a name (K,) each (K = 1: a str)."""
        names = [names] if isinstance(names, str) else list(names)
        colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        self.static(ent, self.rr.SeriesLines(colors=colors, names=names,
                                             widths=[width] * len(names)))

    def series_columns(self, ent: str, values) -> None:
        """The series' values at the samples: (S,) or (S, K)."""
        v = np.asarray(values, float)
        v = v[:, None] if v.ndim == 1 else v
        self.columns(ent, self.rr.Scalars.columns(scalars=v.reshape(-1))
                     .partition([v.shape[1]] * self.S))


def _info_text(meta: dict) -> str:
    run_id = meta.get("run_id")
    name = recording_name(meta['scenario'], meta['controller'], meta['plant'], meta['seed'])
    rows = [f"## {name}",
            f"outcome **{meta.get('outcome', '?')}** after {meta.get('duration_s')} s simulated "
            f"(transport {meta.get('transport', 'inproc')}"
            + (f", run {run_id}" if run_id else "") + "). "
            + _malicious_text(meta) + f", Layer 2 {list(meta['layer2'])} (blue), "
            f"Layer 3 green; sensing radius R = {meta['R_m']:.4g} m; desired cage "
            f"(orange) of radius {meta['cage_radius_m']:.4g} m. "
            + ("Map: 3-D, x east, y north, z up, metres; the Altitude tab plots z. "
             if meta.get("dim") == 3 else "Map: north up, x east, y north, metres. ")
            + "UAV colours as in the report's figures; "
            "Fig. 4's legend lists them.",
            ]
    return "\n\n".join(rows)


def _malicious_text(meta: dict) -> str:
    ids = [a["id"] for a in meta.get("agents") or [{"id": meta["malicious"]}]]
    if len(ids) == 1:
        return f"Malicious UAV {ids[0]} (red)"
    return (f"Malicious UAVs {', '.join(map(str, ids))} (red; each has its own Layer 2, cage "
            f"and plots; the view around a malicious agent follows UAV {ids[0]})")


def roles_of(summary: dict) -> np.ndarray:
    """(N,) layer of every agent (1 malicious, 2, 3) from a run's summary."""
    roles = np.full(int(summary["n_agents"]), 3, dtype=np.int8)
    roles[list(summary["layer2"])] = 2
    roles[list(summary["malicious"])] = 1
    return roles


def _meta(summary: dict) -> dict:
    cage = summary.get("cage") or {}
    return {
        "scenario": summary["scenario"], "controller": summary["controller"],
        "plant": summary["plant"], "seed": summary["seed"],
        "transport": summary.get("transport", "inproc"), "outcome": summary.get("outcome"),
        "duration_s": summary.get("duration_s"), "roles": roles_of(summary),
        "run_id": summary.get("run_id"),
        "malicious": int(summary["malicious"][0]), "layer2": list(summary["layer2"]),
        "R_m": float(summary["sensing_radius_m"]),
        "R_add_m": summary.get("edge_add_radius_m"),
        "cage_radius_m": float(cage.get("radius_m", np.nan)),
        "cage_offsets_m": cage.get("offsets_m"), "cage_members": cage.get("members"),
        "k_true": (summary.get("estimate") or {}).get("k_true"),
        "H_bar": (summary.get("lyapunov") or {}).get("H_bar"),
        # the cages of the malicious agents after the first: [(id, offsets_m), ...]
        "other_cages": [(int(e["id"]), (e.get("cage") or {}).get("offsets_m"))
                        for e in ((summary.get("final") or {}).get("per_malicious") or [])[1:]],
        "agents": malicious_agents(summary),
    }


def malicious_agents(summary: dict) -> list[dict]:
    """What the per-malicious-agent plots need, one dict per malicious agent: ``id``, the
    swarm.parquet column ``suffix`` ("" for a single agent, ``.<id>`` for several), the
    entity path segment ``seg`` ("" or ``/uav<id>``), a title prefix ``who``, its
    ``layer2``, ``k_true`` and ``H_bar``."""
    ids = [int(i) for i in summary["malicious"]]
    each = {int(e["id"]): e for e in (summary.get("final") or {}).get("per_malicious") or []}
    if len(ids) == 1 or not all(i in each for i in ids):
        return [{"id": ids[0], "suffix": "", "seg": "", "who": "",
                 "layer2": list(summary["layer2"]),
                 "k_true": (summary.get("estimate") or {}).get("k_true"),
                 "H_bar": (summary.get("lyapunov") or {}).get("H_bar")}]
    return [{"id": i, "suffix": f".{i}", "seg": f"/uav{i}", "who": f"UAV {i}: ",
             "layer2": list(each[i].get("layer2") or []), "k_true": each[i].get("k_true"),
             "H_bar": each[i].get("H_bar")} for i in ids]


def write_run_recording(run_dir: Path, data: dict, summary: dict) -> Path:
    """``run_dir/recording.rrd`` of the run (:func:`write_recording`), through
    ``recording.partial.rrd``: a recording cut short never takes the name of a whole one."""
    run_dir = Path(run_dir)
    partial = run_dir / "recording.partial.rrd"
    try:
        write_recording(partial, data, summary)
        return partial.replace(run_dir / "recording.rrd")
    finally:
        partial.unlink(missing_ok=True)


def record_run_dir(run_dir: Path) -> Path:
    """``cosim record DIR``: the recording of a run directory from its files alone
    (summary.json, telemetry.parquet, swarm.parquet; :func:`cosim.output.rundir.load_run`),
    the same one the run writes from memory (a ``--no-record``, interrupted or failed run,
    or one whose recording was lost). Raises :class:`cosim.output.rundir.NotARunDir`."""
    from cosim.output.rundir import load_run

    summary, data = load_run(run_dir)
    return write_run_recording(run_dir, data, summary)


def write_recording(path: Path, data: dict, summary: dict) -> Path:
    """Write the recording of one run to ``path`` (an .rrd file); returns the path.

    The same recording as a run logs as it goes (:class:`RunRecording`), from its
    samples at once.

    Parameters
    ----------
    data : the telemetry as :meth:`cosim.output.telemetry.TelemetryBuffer.arrays` gives it:
        ``step`` (S,), ``t_s`` (S,), ``pos_m``/``vel_mps``/``u_mps2`` (S, N, m), plant
        extras (S, N) or (S, N, k), ``swarm.<name>`` (S,).
    summary : the run's summary (summary.json): scenario, controller, plant, seed,
        layers, ``sensing_radius_m``, ``edge_add_radius_m``, ``cage`` (``radius_m``,
        ``members``, ``offsets_m``), ``estimate.k_true``, ``lyapunov.H_bar``, outcome.
    """
    import rerun as rr

    path = Path(path)
    t = np.asarray(data["t_s"], dtype=float)
    tmp = path.with_name(path.name + ".part")
    rec = open_stream(summary)
    rec.set_sinks(rr.FileSink(str(tmp)))
    name_stream(rec, summary)
    log = RunRecording(rec, summary, data["pos_m"].shape[2], _median_dt(t))
    log.add(data, 0)
    log.finish(data, summary)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)
    return path


def open_stream(summary: dict):
    """A rerun RecordingStream for the run of ``summary`` (its id, no properties but its
    name; the name is sent with the first sink, ``rec.set_sinks(...)``, see
    :func:`name_stream`)."""
    import rerun as rr

    key = (summary["scenario"], summary["controller"], summary["plant"], summary["seed"])
    rec = rr.RecordingStream("cosim", recording_id=recording_id(summary.get("run_id"), *key),
                             send_properties=False)
    return rec


def name_stream(rec, summary: dict) -> None:
    """Send the recording's name (:func:`recording_name`) on ``rec``, once it has sinks."""
    rec.send_recording_name(recording_name(summary["scenario"], summary["controller"],
                                           summary["plant"], summary["seed"]))


def _median_dt(t: np.ndarray) -> float:
    """The output period of the samples ``t`` (s): the median step, 0 for one sample."""
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def _stream_key(meta: dict) -> tuple:
    """What the samples logged as the run went depend on: a run whose layers changed on
    the way (a detecting law builds them when it flags) is written again at the end."""
    return (meta["roles"].tolist(), meta["malicious"], meta["layer2"], meta["R_m"],
            meta["R_add_m"], meta["cage_offsets_m"], meta["other_cages"],
            [(a["id"], a["suffix"], a["seg"], a["layer2"]) for a in meta["agents"]])


class RunRecording:
    """The recording of one run, logged a batch of samples at a time.

    :meth:`add` logs the samples' time-dependent entities (the scene, the edges, the
    cage, the view around the malicious agent, the Fig. 4, altitude, estimate, H,
    swarm-metric and plant series), each entity's static data with the first batch;
    :meth:`finish` logs what needs the whole run (the map's grid and the paths, Fig. 5,
    the reference lines, the metrics computed after the run, the description) and the
    blueprint. A run logs its batches as it goes (:mod:`cosim.output.live`);
    :func:`write_recording` one batch of every sample: the same recording.

    ``summary``: the run's summary, or at the start of a run its start record with
    :func:`start_summary`; ``m``: 2 or 3; ``dt_s``: the output period, s.
    """

    def __init__(self, rec, summary: dict, m: int, dt_s: float) -> None:
        import rerun as rr

        self.rr, self.rec, self.m = rr, rec, m
        self.meta = _meta(summary)
        self.meta["dim"] = m
        self.key = _stream_key(self.meta)
        self.dt_s = float(dt_s)
        self.back = max(1, round(TRAIL_S / self.dt_s)) if self.dt_s > 0 else 1
        self.done = 0                        # samples logged
        self.adj = {"/world": None, "/follow": None}   # the last sample's adjacency
        self.ever: dict[int, np.ndarray] = {}          # malicious id: ever its neighbours
        self.streamed: set[str] = set()      # series logged batch by batch
        self.started = False

    def history(self) -> int:
        """The first sample :meth:`add`'s next batch must start at (the trails' history)."""
        return max(0, self.done - self.back)

    def add(self, data: dict, first: int) -> None:
        """Log the samples ``data`` (arrays as :func:`write_recording` takes, samples
        ``first`` ... of the run, ``first`` at most :meth:`history`) not logged yet."""
        k = self.done - first
        new = {key: np.asarray(v)[k:] for key, v in data.items()}
        if not len(new["t_s"]):
            return
        w = _Writer(self.rr, self.rec, new["t_s"], new["step"], self.m)
        if not self.started:
            self._statics(w, new)
        h0 = self.history()
        _log_scene(w, new, np.asarray(data["pos_m"])[h0 - first:], self.done, h0, self.dt_s)
        adj = _log_edges(w, "/world", new["pos_m"], self.meta, self.adj["/world"])
        self.adj["/world"] = adj[-1]
        for agent in self.meta["agents"]:
            i_f = agent["id"]
            ever = adj[:, i_f, :].any(axis=0)
            self.ever[i_f] = ever if i_f not in self.ever else self.ever[i_f] | ever
        _log_cage(w, "/world", new["pos_m"], self.meta)
        self.adj["/follow"] = _log_follow(w, new, self.meta, self.adj["/follow"])[-1]
        _log_fig4(w, new)
        if w.three_d:
            w.series_columns("/plots/altitude/z", new["pos_m"][:, :, 2])
        for ent, values, _, _ in _streamed_series(new, self.meta):
            if ent in self.streamed:
                w.series_columns(ent, values)
        for key in _plant_keys(new, new["pos_m"].shape[1]):
            w.series_columns(f"/plots/plant/{key}", new[key])
        self.done += len(new["t_s"])

    def _statics(self, w: _Writer, data: dict) -> None:
        """The static data of the entities :meth:`add` logs (once, with the first batch)."""
        meta, (S, N, _) = self.meta, data["pos_m"].shape
        colors = agent_colors(meta["roles"])
        _scene_statics(w, meta, N, colors)
        _follow_statics(w, meta, N, colors)
        for root in ("/world", "/follow"):
            if S and "roll_rad" in data and "yaw_rad" in data:
                w.static(f"{root}/uav/wings", w.Strips.from_fields(
                    colors=colors, radii=[0.25] * N, **w.order("wings")))
            if S:
                _edge_statics(w, root)
                _cage_statics(w, root, meta)
        names = [f"UAV {i}" for i in range(N)]
        for key in ("velocity", "control"):
            for ax in "xyz"[:self.m]:
                w.series_static(f"/plots/{key}/{ax}", colors, names)
        if w.three_d:
            w.series_static("/plots/altitude/z", colors, names)
        for ent, values, color, label in _streamed_series(data, meta):
            if np.any(np.isfinite(values)):     # else decided on the whole run (finish)
                w.series_static(ent, color, label)
                self.streamed.add(ent)
        for key in _plant_keys(data, N):
            w.series_static(f"/plots/plant/{key}", colors, names)
        self.started = True

    def finish(self, data: dict, summary: dict) -> bool:
        """Log what needs the whole run (``data``: every sample, as :meth:`add` takes;
        ``summary``: the run's summary) and the blueprint. False (nothing logged) when the
        run's layers are not those its samples were logged with: write it again
        (:func:`write_recording`)."""
        import rerun.blueprint as rrb

        meta = _meta(summary)
        meta["dim"] = self.m
        if _stream_key(meta) != self.key:
            return False
        t = np.asarray(data["t_s"], dtype=float)
        w = _Writer(self.rr, self.rec, t, np.asarray(data["step"], dtype=np.int64), self.m)
        if not self.started:
            self._statics(w, data)
        pos = data["pos_m"]
        layout = _Layout()
        w.static("/info", self.rr.TextDocument(_info_text(meta),
                                               media_type=self.rr.MediaType.MARKDOWN))
        if not w.three_d:
            _log_grids(w, pos)
        _log_paths(w, pos, meta, self.dt_s)
        _layout_fig4(w, data, layout)
        if w.three_d:
            layout.add("Altitude", _Plot("altitude z of every UAV (m, up)", "/plots/altitude/z",
                                         legend=True))
        if w.S:
            _log_fig5(w, pos, self.ever, meta, layout)
        _log_estimate(w, data, meta, layout, self.streamed)
        _log_metrics(w, data, meta, layout, self.streamed)
        _layout_plant(w, data, layout)
        t_end = float(t[-1]) if w.S else 1.0
        meta["grid_m"] = _map_grid_step(pos)
        self.rec.send_blueprint(_blueprint(rrb, w.three_d, meta, layout, t_end),
                                make_active=True, make_default=True)
        return True


def running_text(log: RunRecording):
    """The description of a run that has begun (a live viewer's until the run's own)."""
    meta = dict(log.meta, outcome="(running: the outcome at the end)")
    return log.rr.TextDocument(_info_text(meta), media_type=log.rr.MediaType.MARKDOWN)


def provisional_blueprint(log: RunRecording, data: dict, duration_s: float):
    """The blueprint of a run that has begun (a live viewer's until :meth:`RunRecording.finish`
    sends the run's): the views of what :meth:`RunRecording.add` logs, from the first
    batch ``data``, the time axes over the run's ``duration_s``."""
    import rerun.blueprint as rrb

    meta = dict(log.meta)
    w = _Writer(log.rr, None, np.asarray(data["t_s"], dtype=float),
                np.asarray(data["step"], dtype=np.int64), log.m)
    layout = _Layout()
    _layout_fig4(w, data, layout)
    if w.three_d:
        layout.add("Altitude", _Plot("altitude z of every UAV (m, up)", "/plots/altitude/z",
                                     legend=True))
    for agent in meta["agents"]:
        layout.add("Distance", _Plot(f"Fig. 5: distance from UAV {agent['id']} (m) (at the "
                                     "end of the run)",
                                     "/plots/distance_to_malicious" + agent["seg"], legend=True))
    for ent, _, _, label in _streamed_series(data, meta):
        if ent in log.streamed:
            tab = "Metrics" if ent.startswith("/plots/metrics/") else "Estimate, H"
            layout.add(tab, _Plot(label, ent.rsplit("/", 1)[0] if tab != "Metrics" else ent))
    _layout_plant(w, data, layout)
    meta["grid_m"] = _map_grid_step(data["pos_m"])
    return _blueprint(rrb, w.three_d, meta, layout, float(duration_s))


def start_summary(start: dict) -> dict:
    """A summary for :class:`RunRecording` from a run's journal start record
    (:mod:`cosim.output.journal`: the summary's keys known at the start, ``recovery``):
    each malicious agent's Layer 2, gains, H_bar and cage as the run begins."""
    rec = start["recovery"]
    each = [{"id": int(i), "layer2": list(l2), "k_true": kt, "H_bar": hb, "cage": cage}
            for (i, l2), kt, hb, cage in zip(rec["groups"], rec["k_true"], rec["H_bar"],
                                              rec["cage_entries"])]
    return {**start, "final": {"per_malicious": each},
            "estimate": {"k_true": rec["k_true"][0]},
            "lyapunov": {"H_bar": rec["H_bar"][0]}}


# --- the scene ------------------------------------------------------------------------


def _scene_statics(w: _Writer, meta: dict, N: int, colors) -> None:
    """The map's frame and the UAVs' points, trails and velocity arrows (static parts)."""
    rr = w.rr
    if w.three_d:
        w.static("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    else:
        w.static("/world", rr.Transform3D(scale=[1.0, -1.0, 1.0]))
    ent = "/world/uav"
    w.static(ent, w.Points.from_fields(colors=colors, radii=[0.8] * N,
                                       labels=[f"{i}" for i in range(N)],
                                       show_labels=[True], **w.order("uav")))
    w.static(ent + "/trail", w.Strips.from_fields(colors=colors, radii=[0.15] * N,
                                                  **w.order("trail")))
    w.static(ent + "/velocity", w.Arrows.from_fields(colors=colors, radii=[0.12] * N,
                                                     **w.order("velocity")))


def _log_scene(w: _Writer, data: dict, pos_h: np.ndarray, lo: int, h0: int,
               dt: float) -> None:
    """Every UAV's position, trail, velocity and wing at the batch's samples (the run's
    ``lo`` ...). ``pos_h`` (H, N, m): the positions from the run's sample ``h0`` on (the
    trails' history, :meth:`RunRecording.history`)."""
    rr = w.rr
    pos, vel = data["pos_m"], data["vel_mps"]
    S, N, m = pos.shape
    ent = "/world/uav"
    per_row = [N] * S
    w.columns(ent, w.Points.columns(positions=pos.reshape(-1, m)).partition(per_row))
    # every sample's N trails laid end to end: sample-major, then UAV, then trail point
    tidx, tlen = _trail_rows(lo, lo + S, h0, dt)
    offs = np.concatenate([[0], np.cumsum(tlen)[:-1]])
    rows = np.concatenate([np.tile(np.arange(o, o + n), N) for o, n in zip(offs, tlen)])
    uavs = np.concatenate([np.repeat(np.arange(N), n) for n in tlen])
    w.columns(ent + "/trail", w.Strips.columns(
        strips=_strips(rr, pos_h[tidx[rows], uavs], np.repeat(tlen, N))).partition(per_row))
    w.columns(ent + "/velocity", w.Arrows.columns(
        origins=pos.reshape(-1, m), vectors=(vel * ARROW_S).reshape(-1, m)).partition(per_row))
    _log_wings(w, "/world", pos, data)


def _trail_rows(lo: int, hi: int, h0: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The trails of the run's samples ``lo:hi``: each one's sample indices counted from
    sample ``h0`` (at most TRAIL_S before ``lo``), flat, and their number per sample. A
    sample's trail is the same whichever batch it is logged in."""
    stride = max(1, round(1.0 / (TRAIL_HZ * dt_s))) if dt_s > 0 else 1
    back = max(1, round(TRAIL_S / dt_s)) if dt_s > 0 else 1
    idx, lens = [], np.empty(hi - lo, dtype=np.int64)
    for n, k in enumerate(range(lo, hi)):
        pts = [*range(max(0, k - back), k, stride), k]
        idx.extend(p - h0 for p in pts)
        lens[n] = len(pts)
    return np.asarray(idx, dtype=np.int64), lens


def _log_paths(w: _Writer, pos: np.ndarray, meta: dict, dt: float) -> None:
    """Each UAV's whole path, static and faint (the overview)."""
    S, N, _ = pos.shape
    if not S:
        return
    colors = agent_colors(meta["roles"])
    faint = (colors.astype(float) * 0.35 + 255 * 0.65).astype(np.uint8)
    pstride = max(1, round(1.0 / (PATH_HZ * dt))) if dt > 0 else 1
    paths = [np.vstack([pos[::pstride, i], pos[-1:, i]]) for i in range(N)]
    w.static("/world/uav/path", w.Strips(strips=paths, colors=faint, radii=[0.5] * N,
                                          **w.order("path")))


def _follow_statics(w: _Writer, meta: dict, N: int, colors) -> None:
    """The frame, the grid and the UAVs' points of the view around the malicious agent."""
    rr = w.rr
    if w.three_d:
        w.static("/follow", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    else:
        w.static("/follow", rr.Transform3D(scale=[1.0, -1.0, 1.0]))
        k = np.arange(-np.floor(FOLLOW_HALF_M / FOLLOW_GRID_M),
                      np.floor(FOLLOW_HALF_M / FOLLOW_GRID_M) + 1) * FOLLOW_GRID_M
        _grid(rr, w, "/follow/grid", k, k, lambda x: f"{x:+g} m E", lambda y: f"{y:+g} m N")
    w.static("/follow/uav", w.Points.from_fields(colors=colors, radii=[0.8] * N,
                                                 labels=[f"{i}" for i in range(N)],
                                                 show_labels=[True], **w.order("uav")))


def _log_follow(w: _Writer, data: dict, meta: dict, adj_prev) -> np.ndarray:
    """The scene around the malicious agent, in its own subtree ``/follow``; the
    adjacency of the batch's last sample (the edges' hysteresis goes on from it).

    Positions relative to the malicious agent (``pos - pos[:, i_f]``), with the
    same north-up mirror (2-D) at ``/follow`` as ``/world`` has: logged as data,
    not as a moving transform on a view's origin, which rerun's 2-D view does not
    apply to the entities outside that origin's subtree.
    """
    pos = data["pos_m"]
    S, N, m = pos.shape
    rel = pos - pos[:, int(meta["malicious"])][:, None, :]
    w.columns("/follow/uav", w.Points.columns(positions=rel.reshape(-1, m))
              .partition([N] * S))
    adj = _log_edges(w, "/follow", rel, meta, adj_prev)
    _log_cage(w, "/follow", rel, meta)
    _log_wings(w, "/follow", rel, data)
    return adj


def _grid(rr, w: _Writer, ent: str, xs, ys, xlab, ylab) -> None:
    """Static grid lines at ``xs`` (vertical) and ``ys`` (horizontal), labelled at their ends."""
    x0, x1, y0, y1 = xs[0], xs[-1], ys[0], ys[-1]
    strips = [[(x, y0), (x, y1)] for x in xs] + [[(x0, y), (x1, y)] for y in ys]
    w.static(ent, rr.LineStrips2D(strips, colors=[GRID_COLOR], radii=rr.Radius.ui_points(0.6),
                                  draw_order=DRAW["grid"]))
    pts = [(x, y0) for x in xs] + [(x0, y) for y in ys]
    labels = [xlab(x) for x in xs] + [ylab(y) for y in ys]
    w.static(ent + "/labels", rr.Points2D(pts, labels=labels, show_labels=True,
                                          colors=[(120, 120, 120)],
                                          radii=rr.Radius.ui_points(1.5),
                                          draw_order=DRAW["grid"]))


def _map_grid_step(pos: np.ndarray) -> float:
    """The map grid's spacing, m: about six lines over the whole flight's x-y extent."""
    fin = pos[np.isfinite(pos).all(axis=2)] if len(pos) else np.zeros((0, 2))
    if not len(fin):
        return 1.0
    return _nice_step(float(max(fin[:, :2].max(axis=0) - fin[:, :2].min(axis=0))))


def _log_grids(w: _Writer, pos: np.ndarray) -> None:
    """The map's grid over the whole flight (2-D only)."""
    rr = w.rr
    if len(pos):
        fin = pos[np.isfinite(pos).all(axis=2)]
        lo, hi = (fin.min(axis=0), fin.max(axis=0)) if len(fin) else (np.zeros(2), np.ones(2))
        step = _nice_step(float(max(hi - lo)))
        xs = np.arange(np.floor(lo[0] / step), np.ceil(hi[0] / step) + 1) * step
        ys = np.arange(np.floor(lo[1] / step), np.ceil(hi[1] / step) + 1) * step
        _grid(rr, w, "/world/grid", xs, ys, lambda x: f"x {x:g} m", lambda y: f"y {y:g} m")


def _log_wings(w: _Writer, root: str, pos: np.ndarray, data: dict) -> None:
    """Each UAV's wing as seen in the scene, for plants that report roll and yaw.

    Drawn WING_HALF_M each side, shortened by cos(roll) in the top-down
    projection; in 3-D the tips also rise and fall with the roll (JSBSim's
    sign: roll > 0 is right wing down; yaw is the ENU heading chi).
    """
    if not w.S or "roll_rad" not in data or "yaw_rad" not in data:
        return
    S, N, m = pos.shape
    roll = np.asarray(data["roll_rad"], dtype=float)          # (S, N)
    yaw = np.asarray(data["yaw_rad"], dtype=float)
    left = np.zeros((S, N, m))
    left[..., 0], left[..., 1] = -np.sin(yaw), np.cos(yaw)
    half = WING_HALF_M * np.cos(roll)[..., None] * left
    if w.three_d:
        half[..., 2] = WING_HALF_M * np.sin(roll)              # left tip up for roll > 0
    tips = np.stack([pos + half, pos - half], axis=2)                      # (S, N, 2, m)
    w.columns(f"{root}/uav/wings", w.Strips.columns(
        strips=_strips(w.rr, tips.reshape(-1, m), np.full(S * N, 2))).partition([N] * S))


_EDGE_KINDS = (("edges", EDGE_COLOR, "edges", 0.1),
               ("edges/malicious", LAYER_COLORS[1], "malicious_edges", 0.18))


def _edge_statics(w: _Writer, root: str) -> None:
    for ent, color, what, radius in _EDGE_KINDS:
        w.static(f"{root}/{ent}", w.Strips.from_fields(colors=[color], radii=[radius],
                                                       **w.order(what)))


def _log_edges(w: _Writer, root: str, pos: np.ndarray, meta: dict, adj_prev=None) -> np.ndarray:
    """Neighbour edges at the batch's samples (the malicious agent's apart, on top); their
    adjacency (S, N, N), the hysteresis going on from ``adj_prev`` (N, N), the adjacency
    of the sample before the batch (None: the batch starts the run)."""
    _, N, m = pos.shape
    i_f = int(meta["malicious"])
    adj = neighbours_with_hysteresis(pair_distances(pos), float(meta["R_m"]),
                                     meta.get("R_add_m"), adj_prev)
    iu, ju = np.triu_indices(N, 1)
    mal = (iu == i_f) | (ju == i_f)
    for (ent, _, _, _), sel in zip(_EDGE_KINDS, (~mal, mal)):
        e = adj[:, iu[sel], ju[sel]]                               # (S, P)
        kk, pp = np.nonzero(e)
        seg = np.stack([pos[kk, iu[sel][pp]], pos[kk, ju[sel][pp]]], axis=1)   # (E, 2, m)
        w.columns(f"{root}/{ent}", w.Strips.columns(
            strips=_strips(w.rr, seg.reshape(-1, m), np.full(len(seg), 2)))
            .partition(e.sum(axis=1)))
    return adj


def cage_edges(off: np.ndarray) -> np.ndarray | None:
    """(E, 2) vertex index pairs: the edges of the convex hull of 3-D cage offsets ``off``
    (s, 3), m (the 12 edges of the paper's octahedron; a hull facet of more than three
    vertices also gives its triangulation's diagonals); None for a flat or degenerate
    cage (drawn as a polygon instead)."""
    from scipy.spatial import ConvexHull, QhullError

    off = np.asarray(off, dtype=float)
    if len(off) < 4 or not np.isfinite(off).all():
        return None
    try:
        hull = ConvexHull(off)
    except QhullError:
        return None
    tri = np.sort(hull.simplices, axis=1)
    pairs = np.vstack([tri[:, [0, 1]], tri[:, [0, 2]], tri[:, [1, 2]]])
    return np.unique(pairs, axis=0)


def _cages(root: str, meta: dict, m: int):
    """(entity, malicious id, offsets (s, m) m) of each malicious agent's desired cage (the
    first's at ``cage``, the others' at ``cage_uav<id>``), those with vertices only."""
    out = []
    for ent, i_f, offsets_m in ((f"{root}/cage", int(meta["malicious"]),
                                 meta.get("cage_offsets_m")),
                                *((f"{root}/cage_uav{i}", i, o)
                                  for i, o in meta.get("other_cages") or [])):
        off = np.asarray(offsets_m or np.zeros((0, m)), dtype=float)
        if not len(off):
            continue
        if off.shape[1] < m:
            off = np.hstack([off, np.zeros((len(off), m - off.shape[1]))])
        out.append((ent, i_f, off[:, :m]))
    return out


def _cage_statics(w: _Writer, root: str, meta: dict) -> None:
    for ent, _, off in _cages(root, meta, w.m):
        w.static(ent, w.Strips.from_fields(colors=[CAGE_COLOR], radii=[0.12],
                                           **w.order("cage")))
        w.static(f"{ent}/vertices",
                 w.Points.from_fields(colors=[CAGE_COLOR] * len(off), radii=[0.4] * len(off),
                                      **w.order("vertices")))


def _log_cage(w: _Writer, root: str, pos: np.ndarray, meta: dict) -> None:
    """The desired cage around each malicious agent at the batch's samples: in 2-D the
    polygon of the offsets, in 3-D the edges of their convex hull (:func:`cage_edges`)."""
    S, _, m = pos.shape
    if not S:
        return
    for ent, i_f, off in _cages(root, meta, m):
        pairs = cage_edges(off) if m == 3 else None
        if pairs is None:
            order = np.argsort(np.arctan2(off[:, 1], off[:, 0]))
            ring = off[np.append(order, order[0])]                 # closed polygon
            w.columns(ent, w.Strips.columns(strips=pos[:, i_f][:, None, :] + ring[None]))
        else:                                                      # the polyhedron's edges
            seg = pos[:, i_f][:, None, None, :] + off[pairs][None]           # (S, E, 2, m)
            w.columns(ent, w.Strips.columns(
                strips=_strips(w.rr, seg.reshape(-1, m), np.full(S * len(pairs), 2)))
                .partition([len(pairs)] * S))
        verts = pos[:, i_f][:, None, :] + off[None]                # (S, s, m)
        w.columns(f"{ent}/vertices",
                  w.Points.columns(positions=verts.reshape(-1, m)).partition([len(off)] * S))


# --- time series ----------------------------------------------------------------------

_FIG4 = (("Velocity", "velocity", "vel_mps", "m/s"), ("Control", "control", "u_mps2", "m/s^2"))


def _log_fig4(w: _Writer, data: dict) -> None:
    """Fig. 4 at the batch's samples: every UAV's velocity and control components."""
    for _, key, col, _ in _FIG4:
        arr = data[col]
        for k, ax in enumerate("xyz"[:arr.shape[2]]):
            w.series_columns(f"/plots/{key}/{ax}", arr[:, :, k])


def _layout_fig4(w: _Writer, data: dict, layout: _Layout) -> None:
    """Fig. 4's plots, one per component, their axes kept off the start-up transient."""
    for tab, key, col, unit in _FIG4:
        arr = data[col]
        m = arr.shape[2]
        for k, ax in enumerate("xyz"[:m]):
            rng = _robust_range(w.t, arr[:, :, k])
            name = f"Fig. 4: {key} {ax} ({unit})"
            if rng is not None:
                name += (f"; peaks off the scale ({np.nanmin(arr[:, :, k]):.4g} to "
                         f"{np.nanmax(arr[:, :, k]):.4g})")
            layout.add(tab, _Plot(name, f"/plots/{key}/{ax}", legend=k == m - 1, y_range=rng))


def _log_fig5(w: _Writer, pos: np.ndarray, ever: dict, meta: dict, layout: _Layout) -> None:
    """Fig. 5: distances between each malicious agent and its (ever-)neighbours (``ever``:
    malicious id -> (N,) bool, a neighbour at some sample)."""
    colors = agent_colors(meta["roles"])
    delta = float(meta["cage_radius_m"])
    for agent in meta["agents"]:
        i_f = agent["id"]
        root = "/plots/distance_to_malicious" + agent["seg"]
        d = np.linalg.norm(pos - pos[:, i_f][:, None, :], axis=-1)          # (S, N)
        was = np.flatnonzero(ever[i_f])
        shown = sorted({int(j) for j in agent["layer2"]} | {int(j) for j in was} - {i_f})
        w.series(f"{root}/uav", d[:, shown], colors[shown], [f"UAV {j}" for j in shown])
        w.series(f"{root}/target", np.full(w.S, delta), (0, 0, 0), f"target {delta:g} m",
                 width=1.0)
        layout.add("Distance", _Plot(f"Fig. 5: distance from UAV {i_f} (m)", root,
                                     legend=True))


def _same_scale(values: np.ndarray, ref: float) -> bool:
    """Whether a reference line can share a plot with ``values`` and leave them readable:
    the two together span at most ten times the values' own largest magnitude."""
    v = values[np.isfinite(values)]
    if not len(v):
        return True
    mag = max(float(np.max(np.abs(v))), 1e-12)
    return max(float(v.max()), ref) - min(float(v.min()), ref) <= 10 * mag


def _streamed_series(data: dict, meta: dict):
    """(entity, values (S,), colour, name) of the one-series plots logged as the run goes:
    each malicious agent's k_hat and H, the swarm metrics the loop records."""
    out = []
    for agent in meta["agents"]:
        seg, suffix = agent["seg"], agent["suffix"]
        for name in ("k_v", "k_a", "k_r"):
            key = f"swarm.k_hat_{name[-1]}{suffix}"
            if key in data:
                out.append((f"/plots/estimate{seg}/{name}/k_hat", data[key], PALETTE[0],
                            f"{name} estimate"))
        if f"swarm.H{suffix}" in data:
            out.append((f"/plots/lyapunov{seg}/H", data[f"swarm.H{suffix}"], PALETTE[4], "H"))
    for name, color, label in _metric_looks(data, meta):
        out.append((f"/plots/metrics/{name}", data["swarm." + name], color, label))
    return out


def _log_estimate(w: _Writer, data: dict, meta: dict, layout: _Layout,
                  streamed: set) -> None:
    """k_hat against k (each gain its own plot) and H (against H_bar if on its scale), for
    each malicious agent (several: the titles name the agent); the series not in
    ``streamed`` logged here."""
    for agent in meta["agents"]:
        seg, suffix, who = agent["seg"], agent["suffix"], agent["who"]
        k_true = agent.get("k_true")
        for k, name in enumerate(("k_v", "k_a", "k_r")):
            key = f"swarm.k_hat_{name[-1]}{suffix}"
            if key not in data or not np.any(np.isfinite(data[key])):
                continue
            v = np.asarray(data[key], float)
            root = f"/plots/estimate{seg}/{name}"
            if f"{root}/k_hat" not in streamed:
                w.series(f"{root}/k_hat", v, PALETTE[0], f"{name} estimate")
            title = f"{who}{name}: estimate of the malicious gain"
            legend = False
            if k_true is not None:
                true = float(k_true[k])
                if _same_scale(v, true):
                    w.series(f"{root}/k_true", np.full(w.S, true), PALETTE[3],
                             f"{name} true", width=1.0)
                    legend = True
                else:
                    title += f" (true {true:.4g}, off this scale)"
            layout.add("Estimate, H", _Plot(title, root, legend=legend))
        key = f"swarm.H{suffix}"
        if key in data and np.any(np.isfinite(data[key])):
            H = np.asarray(data[key], float)
            root = f"/plots/lyapunov{seg}"
            if f"{root}/H" not in streamed:
                w.series(f"{root}/H", H, PALETTE[4], "H")
            title, legend = f"{who}energy function H of (H)", False
            H_bar = agent.get("H_bar")
            if H_bar is not None:
                if _same_scale(H, float(H_bar)):
                    w.series(f"{root}/H_bar", np.full(w.S, float(H_bar)), (0, 0, 0),
                             "H_bar", width=1.0)
                    legend = True
                else:
                    title += f" (bound H_bar = {float(H_bar):.4g}, off this scale)"
            layout.add("Estimate, H", _Plot(title, root, legend=legend))


def _unit(name: str) -> str:
    for suffix, unit in (("_mps2", "m/s^2"), ("_mps", "m/s"), ("_rad", "rad"), ("_m", "m"),
                         ("_N", "N"), ("_s", "s")):
        if name.endswith(suffix):
            return unit
    return ""


def _label(name: str) -> str:
    """'containment_error_m' -> 'containment error (m)'."""
    unit = _unit(name)
    base = name[: -len(name.rsplit("_", 1)[1]) - 1] if unit else name
    return base.replace("_", " ") + (f" ({unit})" if unit else "")


def _metric_looks(data: dict, meta: dict) -> list[tuple[str, tuple, str]]:
    """(name, colour, label) of every swarm metric in ``data``, in its order (the loop's
    own first, then those computed after the run: the colours of the first do not depend
    on the second). With several malicious agents each one's containment error has a plot
    of its own (the unsuffixed column, the first agent's, is not drawn twice) and the first
    agent's other metrics say whose they are."""
    many = len(meta["agents"]) > 1
    first = meta["agents"][0]["id"]
    names = [k[len("swarm."):] for k in data
             if k.startswith("swarm.") and not k.startswith(("swarm.k_hat", "swarm.H"))]
    if many:
        names = [n for n in names if n != "containment_error_m"]
    out = []
    for n, name in enumerate(names):
        base, _, who = name.partition(".")
        label = _label(base) + (f", UAV {who}" if who else "")
        if many and not who and base.startswith("malicious_"):
            label += f", UAV {first}"
        out.append((name, PALETTE[n % len(PALETTE)], label))
    return out


def _log_metrics(w: _Writer, data: dict, meta: dict, layout: _Layout, streamed: set) -> None:
    """The swarm metrics, one plot each in its own colour; log10 where they span decades
    (the series not in ``streamed`` logged here)."""
    for name, color, label in _metric_looks(data, meta):
        v = np.asarray(data["swarm." + name], float)
        if f"/plots/metrics/{name}" not in streamed:
            w.series(f"/plots/metrics/{name}", v, color, label)
        fin = v[np.isfinite(v)]
        if len(fin) and fin.min() > 0 and np.log10(fin.max() / fin.min()) > LOG_DECADES:
            w.series(f"/plots/metrics_log10/{name}", np.log10(v), color, "log10 " + label)
            layout.add("Metrics", _Plot(f"log10 of {label}", f"/plots/metrics_log10/{name}"))
        else:
            layout.add("Metrics", _Plot(label, f"/plots/metrics/{name}"))


def _plant_keys(data: dict, N: int) -> list[str]:
    """The per-agent plant extras (S, N) of ``data``, in its order."""
    return [key for key, v in data.items()
            if key not in ("step", "t_s", "pos_m", "vel_mps", "u_mps2")
            and not key.startswith("swarm.") and np.ndim(v) == 2 and np.shape(v)[1] == N]


def _layout_plant(w: _Writer, data: dict, layout: _Layout) -> None:
    """A plot per plant extra, in the state's and the commands' tabs."""
    for key in _plant_keys(data, data["pos_m"].shape[1]):
        tab = "Plant commands" if "_cmd" in key else "Plant state"
        layout.add(tab, _Plot(_label(key), f"/plots/plant/{key}",
                              y_range=_robust_range(w.t, np.asarray(data[key]))))


# --- the default blueprint ------------------------------------------------------------


def _scene_views(rrb, three_d: bool, meta: dict, n_agents: int):
    """The map (the whole flight, north up) and the view around the malicious agent."""
    i_f = meta["malicious"]
    if three_d:
        grid_m = float(meta.get("grid_m") or 10.0)
        map_view = rrb.Spatial3DView(
            name=f"Map (3-D: x east, y north, z up; grid {grid_m:g} m at z = 0; UAV ids as "
            "labels)", origin="/world",
            line_grid=rrb.LineGrid3D(visible=True, spacing=grid_m))
        r = FOLLOW_HALF_M
        follow = rrb.Spatial3DView(
            name=f"Around UAV {i_f} (3-D, z up): desired cage orange, its edges red",
            origin="/follow",
            line_grid=rrb.LineGrid3D(visible=True, spacing=FOLLOW_GRID_M),
            eye_controls=rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital,
                                           position=(1.6 * r, -1.6 * r, 1.0 * r),
                                           look_target=(0.0, 0.0, 0.0), eye_up=(0.0, 0.0, 1.0)))
        return map_view, follow
    map_view = rrb.Spatial2DView(
        name="Map (north up, grid in m; UAV ids as labels)", origin="/",
        contents=["+ /world/**"])
    follow = rrb.Spatial2DView(
        name=f"Around UAV {i_f}: desired cage orange, its edges red (north up)",
        origin="/", contents=["+ /follow/**"],
        visual_bounds=rrb.VisualBounds2D(x_range=[-FOLLOW_HALF_M, FOLLOW_HALF_M],
                                         y_range=[-FOLLOW_HALF_M, FOLLOW_HALF_M]))
    return map_view, follow


def _time_series(rrb, p: _Plot, t_end: float):
    """One plot: the whole run on the time axis, plus the legend's margin when it has one."""
    end = t_end * (1 + LEGEND_MARGIN) if p.legend else t_end
    axis_x = rrb.TimeAxis(link="Independent", view_range=rrb.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
        end=rrb.TimeRangeBoundary.absolute(seconds=end)))
    kw = {} if p.y_range is None else {"axis_y": rrb.ScalarAxis(range=p.y_range)}
    return rrb.TimeSeriesView(name=p.name, origin=p.origin, axis_x=axis_x,
                              plot_legend=rrb.PlotLegend(corner="RightTop", visible=p.legend),
                              **kw)


def _tab(rrb, name: str, plots: list[_Plot], t_end: float):
    views = [_time_series(rrb, p, t_end) for p in plots]
    if len(views) <= 3:
        return rrb.Horizontal(*views, name=name)
    return rrb.Grid(*views, grid_columns=2 if len(views) == 4 else 3, name=name)


def _blueprint(rrb, three_d: bool, meta: dict, layout: _Layout, t_end: float):
    """The map above the follow view on the left; the run's description above the tabs."""
    map_view, follow = _scene_views(rrb, three_d, meta, len(meta["roles"]))
    scene = rrb.Vertical(map_view, follow, row_shares=[1, 1])
    tabs = rrb.Tabs(*[_tab(rrb, name, plots, t_end) for name, plots in layout.tabs.items()])
    right = rrb.Vertical(rrb.TextDocumentView(name="Run", origin="/info"), tabs,
                         row_shares=[1, 3])
    return rrb.Blueprint(rrb.Horizontal(scene, right, column_shares=[2, 3]),
                         rrb.TimePanel(timeline="sim_time", state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"),
                         collapse_panels=False)

"""A rerun recording of a run (``DIR/recording.rrd``), for replay in the rerun viewer.

Written once at the end of a run from the in-memory telemetry, in batches
(``send_columns``: one call per entity for the whole run), so it costs a
fraction of the run (``bench/bench_recording.py``).

Timelines: ``sim_time`` (a duration, the simulated time of each telemetry
sample) and ``step`` (the control sample index). There is no wall-clock
timeline: nothing is logged with ``log()`` on a time (only static data), and
the recording properties (which carry the wall-clock start time) are not
sent. The recording id is derived from scenario, controller, plant and seed
(:func:`recording_id`), so two runs of the same scenario and seed open as
the same recording and can be compared in one viewer.

Entities (``NN`` is the UAV id, two digits)::

    /world/uav/NN          Points2D (Points3D in 3-D): position, label "UAV NN",
                           colour by layer (static label/colour/radius)
    /world/uav/NN/trail    LineStrips: the last TRAIL_S seconds of its path
    /world/uav/NN/velocity Arrows: its velocity (scaled by ARROW_S seconds)
    /world/edges           LineStrips: the neighbour edges (0 < |x_ij| < R, with the
                           run's edge hysteresis evaluated at the samples); edges
                           of the malicious agent drawn red
    /world/cage            LineStrips: the desired cage, the regular polygon of radius
                           delta_bar around the malicious agent (x_if + x*_{j i_f})
    /world/cage/vertices   Points: its vertices, labelled with the member they belong to
    /world/follow          Transform3D: translation = the malicious agent's position
                           (the "around the malicious agent" view uses it as origin)
    /plots/velocity/{x,y[,z]}/uavNN        Fig. 4 velocities, m/s
    /plots/control/{x,y[,z]}/uavNN         Fig. 4 control efforts, m/s^2
    /plots/distance_to_malicious/uavNN     Fig. 5, m (Layer 2 and any UAV that was
                                           ever a neighbour of the malicious agent)
    /plots/distance_to_malicious/target    delta_bar (12 m in the paper)
    /plots/estimate/{k_v,k_a,k_r}/{k_hat,k_true}
    /plots/lyapunov/{H,H_bar}
    /plots/metrics/<name>                  the swarm metrics of swarm.parquet
    /plots/plant/<name>/uavNN              per-agent plant extras (JSBSim/point-mass:
                                           attitude, airspeed, ...)
    /info                                  TextDocument: what the run was and its outcome

A default blueprint lays out a map view, a view that follows the malicious
agent, and the time-series panels.
"""
from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np

__all__ = ["write_recording", "recording_id", "roles_of", "agent_colors", "LAYER_COLORS", "LAYER_NAMES",
           "TRAIL_S"]

# Layer colours (RGB 0-255), shared with the report's figures.
LAYER_COLORS = {1: (214, 39, 40), 2: (31, 119, 180), 3: (44, 160, 44)}
LAYER_NAMES = {1: "malicious", 2: "Layer 2", 3: "Layer 3"}
EDGE_COLOR = (150, 150, 150)
CAGE_COLOR = (255, 160, 0)
TRAIL_S = 4.0          # trail length, s
TRAIL_HZ = 5.0         # trail points per second (plus the current position)
ARROW_S = 0.25         # velocity arrows drawn as the displacement in this time, m
WING_HALF_M = 3.0      # drawn half-span of the attitude glyph, m (about 2x the UAV's)
NAMESPACE = uuid.UUID("6f0a7c1e-3b0e-4c55-9d5c-0c0515a1f10c")


def recording_id(scenario: str, controller: str, plant: str, seed: int) -> str:
    """Stable id: the same for every run of this scenario, controller, plant and seed."""
    return str(uuid.uuid5(NAMESPACE, f"cosim/{scenario}/{controller}/{plant}/seed{seed}"))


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


def _edges(pos: np.ndarray, R_m: float, R_add_m: float | None) -> np.ndarray:
    """(S, N, N) adjacency at the samples, with the controller's hysteresis."""
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    adj = (d < R_m) & (d > 0)
    if R_add_m is not None and R_add_m < R_m:
        for k in range(1, len(adj)):
            adj[k] &= adj[k - 1] | (d[k] < R_add_m)
    return adj


def _trail_index(n_samples: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Flat sample indices of every sample's trail, and the number per sample."""
    stride = max(1, int(round(1.0 / (TRAIL_HZ * dt_s)))) if dt_s > 0 else 1
    back = max(1, int(round(TRAIL_S / dt_s))) if dt_s > 0 else 1
    idx, lens = [], np.empty(n_samples, dtype=np.int64)
    for k in range(n_samples):
        pts = [*range(max(0, k - back), k, stride), k]
        idx.extend(pts)
        lens[k] = len(pts)
    return np.asarray(idx, dtype=np.int64), lens


def _strips(rr, points: np.ndarray, lens) -> "object":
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


def _info_text(meta: dict) -> str:
    rows = [f"# {meta.get('scenario')}",
            "",
            f"* controller **{meta.get('controller')}**, plant **{meta.get('plant')}**, "
            f"seed {meta.get('seed')}, transport {meta.get('transport', 'inproc')}",
            f"* outcome **{meta.get('outcome', '?')}**",
            f"* malicious UAV {meta['malicious']}, Layer 2 {list(meta['layer2'])}, "
            f"sensing radius R = {meta['R_m']:.4g} m, cage radius {meta['cage_radius_m']:.4g} m",
            f"* {meta.get('duration_s')} s simulated",
            "",
            "Colours: red = malicious, blue = Layer 2, green = Layer 3; orange = desired cage.",
            ]
    return "\n".join(rows)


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
        "malicious": int(summary["malicious"][0]), "layer2": list(summary["layer2"]),
        "R_m": float(summary["sensing_radius_m"]),
        "R_add_m": summary.get("edge_add_radius_m"),
        "cage_radius_m": float(cage.get("radius_m", np.nan)),
        "cage_offsets_m": cage.get("offsets_m"), "cage_members": cage.get("members"),
        "k_true": (summary.get("estimate") or {}).get("k_true"),
        "H_bar": (summary.get("lyapunov") or {}).get("H_bar"),
    }


def write_recording(path: Path, data: dict, summary: dict) -> Path:
    """Write the recording of one run to ``path`` (an .rrd file); returns the path.

    Parameters
    ----------
    data : the telemetry as :meth:`cosim.telemetry.TelemetryBuffer.arrays` gives it:
        ``step`` (S,), ``t_s`` (S,), ``pos_m``/``vel_mps``/``u_mps2`` (S, N, m), plant
        extras (S, N) or (S, N, k), ``swarm.<name>`` (S,).
    summary : the run's summary (summary.json): scenario, controller, plant, seed,
        layers, ``sensing_radius_m``, ``edge_add_radius_m``, ``cage`` (``radius_m``,
        ``members``, ``offsets_m``), ``estimate.k_true``, ``lyapunov.H_bar``, outcome.
    """
    meta = _meta(summary)
    import rerun as rr
    import rerun.blueprint as rrb

    path = Path(path)
    t = np.asarray(data["t_s"], dtype=float)
    steps = np.asarray(data["step"], dtype=np.int64)
    pos, vel, u = data["pos_m"], data["vel_mps"], data["u_mps2"]
    S, N, m = pos.shape
    roles = np.asarray(meta["roles"])
    colors = agent_colors(roles)
    i_f = int(meta["malicious"])
    three_d = m == 3
    Points = rr.Points3D if three_d else rr.Points2D
    Strips = rr.LineStrips3D if three_d else rr.LineStrips2D
    Arrows = rr.Arrows3D if three_d else rr.Arrows2D

    rid = recording_id(meta["scenario"], meta["controller"], meta["plant"], meta["seed"])
    rec = rr.RecordingStream("cosim", recording_id=rid, send_properties=False)
    tmp = path.with_name(path.name + ".part")
    rec.save(tmp)

    def index(rows=None):
        sel = slice(None) if rows is None else rows
        return [rr.TimeColumn("sim_time", duration=t[sel]),
                rr.TimeColumn("step", sequence=steps[sel])]

    def series(ent: str, values, color, name: str, width: float = 1.5) -> None:
        rec.log(ent, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)
        if S:
            rec.send_columns(ent, indexes=index(),
                             columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

    rec.log("/info", rr.TextDocument(_info_text(meta), media_type=rr.MediaType.MARKDOWN),
            static=True)
    if three_d:
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # --- scene: UAVs, trails, velocity arrows
    dt = float(np.median(np.diff(t))) if S > 1 else 0.0
    tidx, tlen = _trail_index(S, dt)
    for i in range(N):
        ent = f"/world/uav/{i:02d}"
        rec.log(ent, Points.from_fields(colors=[colors[i]], radii=[0.8], labels=[f"UAV {i}"],
                                        show_labels=[True]), static=True)
        rec.log(ent + "/trail", Strips.from_fields(colors=[colors[i]], radii=[0.15]),
                static=True)
        rec.log(ent + "/velocity", Arrows.from_fields(colors=[colors[i]], radii=[0.12]),
                static=True)
        if not S:
            continue
        rec.send_columns(ent, indexes=index(), columns=Points.columns(positions=pos[:, i]))
        rec.send_columns(ent + "/trail", indexes=index(),
                         columns=Strips.columns(strips=_strips(rr, pos[tidx, i], tlen)))
        rec.send_columns(ent + "/velocity", indexes=index(),
                         columns=Arrows.columns(origins=pos[:, i], vectors=vel[:, i] * ARROW_S))

    # --- attitude (plants that report roll and yaw, e.g. JSBSim): each UAV's wing
    # as seen in the scene, drawn WING_HALF_M each side, shortened by cos(roll) in
    # the top-down projection; in 3-D the tips also rise and fall with the roll
    # (JSBSim's sign: roll > 0 is right wing down; yaw is the ENU heading chi).
    if S and "roll_rad" in data and "yaw_rad" in data:
        roll = np.asarray(data["roll_rad"], dtype=float)          # (S, N)
        yaw = np.asarray(data["yaw_rad"], dtype=float)
        left = np.zeros((S, N, m))
        left[..., 0], left[..., 1] = -np.sin(yaw), np.cos(yaw)
        half = WING_HALF_M * np.cos(roll)[..., None] * left
        if three_d:
            half[..., 2] = WING_HALF_M * np.sin(roll)              # left tip up for roll > 0
        for i in range(N):
            ent = f"/world/uav/{i:02d}/wings"
            rec.log(ent, Strips.from_fields(colors=[colors[i]], radii=[0.25]), static=True)
            tips = np.stack([pos[:, i] + half[:, i], pos[:, i] - half[:, i]], axis=1)
            rec.send_columns(ent, indexes=index(), columns=Strips.columns(strips=tips))

    # --- neighbour edges
    if S:
        adj = _edges(pos, float(meta["R_m"]), meta.get("R_add_m"))
        iu, ju = np.triu_indices(N, 1)
        e = adj[:, iu, ju]                                     # (S, P)
        kk, pp = np.nonzero(e)
        seg = np.stack([pos[kk, iu[pp]], pos[kk, ju[pp]]], axis=1)   # (E, 2, m)
        mal = (iu[pp] == i_f) | (ju[pp] == i_f)
        ecol = np.where(mal[:, None], np.array(LAYER_COLORS[1]), np.array(EDGE_COLOR))
        lens = e.sum(axis=1)
        rec.log("/world/edges", Strips.from_fields(radii=[0.1]), static=True)
        rec.send_columns("/world/edges", indexes=index(),
                         columns=Strips.columns(strips=_strips(rr, seg.reshape(-1, m),
                                                               np.full(len(seg), 2)),
                                                colors=ecol.astype(np.uint8)).partition(lens))

    # --- the desired cage around the malicious agent
    off = np.asarray(meta.get("cage_offsets_m") or np.zeros((0, m)), dtype=float)
    members = list(meta.get("cage_members") or [])
    if S and len(off):
        if off.shape[1] < m:
            off = np.hstack([off, np.zeros((len(off), m - off.shape[1]))])
        off = off[:, :m]
        ang = np.arctan2(off[:, 1], off[:, 0])
        order = np.argsort(ang)
        ring = off[np.append(order, order[0])]                 # closed polygon
        cage = pos[:, i_f][:, None, :] + ring[None]            # (S, s+1, m)
        rec.log("/world/cage", Strips.from_fields(colors=[CAGE_COLOR], radii=[0.12]),
                static=True)
        rec.send_columns("/world/cage", indexes=index(), columns=Strips.columns(strips=cage))
        verts = pos[:, i_f][:, None, :] + off[None]            # (S, s, m)
        rec.log("/world/cage/vertices",
                Points.from_fields(colors=[CAGE_COLOR] * len(off), radii=[0.45] * len(off),
                                   labels=[f"x*({j})" for j in members] or None,
                                   show_labels=[False] * len(off)),
                static=True)
        rec.send_columns("/world/cage/vertices", indexes=index(),
                         columns=Points.columns(positions=verts.reshape(-1, m))
                         .partition([len(off)] * S))
    if S:
        tr = np.zeros((S, 3))
        tr[:, :m] = pos[:, i_f]
        rec.send_columns("/world/follow", indexes=index(),
                         columns=rr.Transform3D.columns(translation=tr))

    # --- Fig. 4: velocities and control efforts
    axes = "xyz"[:m]
    for k, ax in enumerate(axes):
        for i in range(N):
            series(f"/plots/velocity/{ax}/uav{i:02d}", vel[:, i, k], colors[i], f"v{ax} UAV {i}")
            series(f"/plots/control/{ax}/uav{i:02d}", u[:, i, k], colors[i], f"u{ax} UAV {i}")

    # --- Fig. 5: distances between the malicious agent and its neighbours
    if S:
        d = np.linalg.norm(pos - pos[:, i_f][:, None, :], axis=-1)          # (S, N)
        ever = np.flatnonzero((adj[:, i_f, :]).any(axis=0))
        shown = sorted(set(int(j) for j in meta["layer2"]) | set(int(j) for j in ever))
        for j in shown:
            series(f"/plots/distance_to_malicious/uav{j:02d}", d[:, j], colors[j],
                   f"|x{i_f} - x{j}|")
        delta = float(meta["cage_radius_m"])
        series("/plots/distance_to_malicious/target", np.full(S, delta), (0, 0, 0),
               f"target {delta:g} m", width=1.0)

    # --- estimate, H, metrics
    k_true = meta.get("k_true")
    for k, name in enumerate(("k_v", "k_a", "k_r")):
        key = f"swarm.k_hat_{name[-1]}"
        if key in data and np.any(np.isfinite(data[key])):
            series(f"/plots/estimate/{name}/k_hat", data[key], (31, 119, 180), f"{name} estimate")
            if k_true is not None:
                series(f"/plots/estimate/{name}/k_true", np.full(S, float(k_true[k])),
                       (214, 39, 40), f"{name} true", width=1.0)
    if "swarm.H" in data and np.any(np.isfinite(data["swarm.H"])):
        series("/plots/lyapunov/H", data["swarm.H"], (148, 103, 189), "H")
        if meta.get("H_bar") is not None:
            series("/plots/lyapunov/H_bar", np.full(S, float(meta["H_bar"])), (0, 0, 0),
                   "H_bar", width=1.0)
    for key, v in data.items():
        if key.startswith("swarm.") and not key.startswith(("swarm.k_hat", "swarm.H")):
            name = key[len("swarm."):]
            series(f"/plots/metrics/{name}", v, (80, 80, 80), name)
    extras = []
    for key, v in data.items():
        if key in ("step", "t_s", "pos_m", "vel_mps", "u_mps2") or key.startswith("swarm."):
            continue
        v = np.asarray(v)
        if v.ndim == 2 and v.shape[1] == N:
            extras.append(key)
            for i in range(N):
                series(f"/plots/plant/{key}/uav{i:02d}", v[:, i], colors[i], f"{key} UAV {i}")

    rec.send_blueprint(_blueprint(rrb, three_d, meta, extras), make_active=True,
                       make_default=True)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, path)
    return path


def _blueprint(rrb, three_d: bool, meta: dict, extras=()):
    """Map and follow views on the left, time-series panels on the right."""
    View = rrb.Spatial3DView if three_d else rrb.Spatial2DView
    i_f = meta["malicious"]
    scene = rrb.Vertical(
        View(name="Map", origin="/world"),
        View(name=f"Around UAV {i_f} (desired cage in orange)", origin="/world/follow",
             contents="/world/**"),
        row_shares=[1, 1],
    )
    ts = rrb.TimeSeriesView
    fig4 = rrb.Tabs(
        ts(name="Velocity x (m/s)", origin="/plots/velocity/x"),
        ts(name="Velocity y (m/s)", origin="/plots/velocity/y"),
        *([ts(name="Velocity z (m/s)", origin="/plots/velocity/z")] if three_d else []),
        name="Fig. 4 velocities",
    )
    ctl = rrb.Tabs(
        ts(name="Control x (m/s^2)", origin="/plots/control/x"),
        ts(name="Control y (m/s^2)", origin="/plots/control/y"),
        *([ts(name="Control z (m/s^2)", origin="/plots/control/z")] if three_d else []),
        name="Fig. 4 control efforts",
    )
    dist = ts(name=f"Fig. 5 distance to UAV {i_f} (m)", origin="/plots/distance_to_malicious")
    est = rrb.Tabs(
        ts(name="k_v: estimate vs true", origin="/plots/estimate/k_v"),
        ts(name="k_a: estimate vs true", origin="/plots/estimate/k_a"),
        ts(name="k_r: estimate vs true", origin="/plots/estimate/k_r"),
        ts(name="Lyapunov H", origin="/plots/lyapunov"),
        ts(name="Swarm metrics", origin="/plots/metrics"),
        *[ts(name=f"Plant: {k}", origin=f"/plots/plant/{k}") for k in extras],
        rrb.TextDocumentView(name="Run", origin="/info"),
    )
    plots = rrb.Vertical(rrb.Horizontal(fig4, ctl), rrb.Horizontal(dist, est))
    return rrb.Blueprint(rrb.Horizontal(scene, plots, column_shares=[2, 3]),
                         rrb.TimePanel(timeline="sim_time", state="expanded"),
                         rrb.SelectionPanel(state="collapsed"),
                         collapse_panels=False)

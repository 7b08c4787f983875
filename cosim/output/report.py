"""PNG figures of a finished run, after the paper's Figs. 4-6, and a comparison page.

``write_report(DIR)`` reads DIR/summary.json, telemetry.parquet and
swarm.parquet and writes into DIR:

* ``fig4_velocities_controls.png``: velocity components and control efforts of
  every UAV over time (Fig. 4); control efforts on a symmetric-log axis (the
  malicious agent's first accelerations are ~1e3 m/s^2, the settled ones ~1e-3);
  in 3-D a first row with every UAV's altitude z.
* ``fig5_distances.png``: distances between neighbouring UAVs (every pair that
  is a neighbour pair at some sample, grey) with the malicious agent's
  neighbours highlighted, the target delta_bar (12 m) and R marked (Fig. 5).
* ``fig6_flocking_t4.png``: the flocking pattern at t = 4 s (Fig. 6): positions by
  layer, ids, neighbour edges, velocity arrows and the desired cage; in 3-D a
  second, 3-D panel (mplot3d) with the cage as the edges of its vertices' hull.
* ``fig_estimate_lyapunov.png``: k_hat against k, H against H_bar, swarm metrics
  (paper controller only; the conventional law has no estimate and no H).

``write_comparison(DIR, DIR2)`` writes ``DIR/comparison_<DIR2 name>.png``: one
page comparing two runs (the paper controller and the conventional baseline).

Figures are drawn with matplotlib's Agg canvas (no display needed).
"""
from __future__ import annotations

import math

from pathlib import Path

import numpy as np

from cosim.measure.swarm_metrics import neighbours_with_hysteresis, pair_distances
from cosim.output.recording import (LAYER_COLORS, LAYER_NAMES, agent_colors, cage_edges,
                                    malicious_agents, roles_of)
from cosim.output.rundir import NotARunDir, load_run

__all__ = ["FIGURES", "SNAPSHOT_T_S", "NotARunDir", "check_run", "uav_markers", "write_comparison",
           "write_report"]

FIGURES = ("fig4_velocities_controls.png", "fig5_distances.png", "fig6_flocking_t4.png",
           "fig_estimate_lyapunov.png")
SNAPSHOT_T_S = 4.0   # the paper's Fig. 6
ZOOM_S = 5.0         # the transient, Fig. 4 right column
# distinct colours for the malicious agent's neighbours in Fig. 5 (Layer 3 ones dashed)
NEIGHBOUR_COLORS = ("#1f77b4", "#9467bd", "#8c564b", "#17becf", "#e377c2", "#bcbd22",
                    "#ff7f0e", "#7f7f7f")
DPI = 120


def _figure(w_in: float, h_in: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w_in, h_in), dpi=DPI, layout="constrained")


def _rgb(c) -> tuple:
    return tuple(np.asarray(c, dtype=float) / 255.0)


def _title(s: dict) -> str:
    """The run's line under a figure's title; the run id on a line of its own when the whole
    would not fit a 10-inch figure (a long scenario name)."""
    what = (f"{s['scenario']}: {s['controller']} controller, {s['plant']} plant, "
            f"seed {s['seed']}  (outcome: {s['outcome']})")
    run = f"run {s.get('run_id') or '?'}"
    return f"{what}  {run}" if len(what) + len(run) <= 110 else f"{what}\n{run}"


def _finite_lim(lo, hi, pad_frac=0.0):
    """(lo, hi) padded, or None when either is not finite (a run that blew up)."""
    lo, hi = float(lo), float(hi)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    pad = pad_frac * max(hi - lo, 1e-9)
    if hi - lo + 2 * pad <= 0:
        pad = max(abs(lo), 1.0) * 0.05
    return lo - pad, hi + pad


def _set_lim(setter, lim) -> None:
    if lim is not None:
        setter(*lim)


def _nanrange(y) -> tuple[float, float]:
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    return (float(y.min()), float(y.max())) if y.size else (np.nan, np.nan)


def _layer_legend(ax, loc="best", extra=()):
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=_rgb(LAYER_COLORS[k]), lw=2, label=LAYER_NAMES[k])
               for k in (1, 2, 3)]
    ax.legend(handles=[*handles, *extra], loc=loc, fontsize=8, framealpha=0.85)


def _agents_legend(fig, ax, roles, colors):
    """One legend entry per UAV, grouped by layer, to the right of the figure's axes (a
    figure legend: the constrained layout gives it a column of its own instead of
    stretching the row of ``ax`` to its height; up to 30 entries a column)."""
    from matplotlib.lines import Line2D

    order = sorted(range(len(roles)), key=lambda i: (roles[i], i))
    handles = [Line2D([], [], color=_rgb(colors[i]), lw=2,
                      label=f"UAV {i} ({LAYER_NAMES[int(roles[i])]})") for i in order]
    fig.legend(handles=handles, loc="outside right upper", fontsize=8, frameon=False,
               title="UAV (layer)", title_fontsize=8, ncols=max(1, math.ceil(len(order) / 30)))


def _plot_agents(ax, t, y, roles, colors, i_f):
    for i in np.argsort(-np.asarray(roles), kind="stable"):   # malicious drawn last (on top)
        ax.plot(t, y[:, i], color=_rgb(colors[i]), lw=1.6 if i == i_f else 1.0)


def _ylim_normal(ax, t, y, roles, i_f, t0, t1, unit):
    """y-limits that fit every UAV, unless the malicious agent runs far off the normal
    ones' range (the baseline's escape): then fit the normal UAVs and say so."""
    sel = (t >= t0) & (t <= t1)
    normal = np.asarray(roles) != 1
    lo, hi = _nanrange(y[sel][:, normal])
    if not np.isfinite(lo):
        return
    span = max(hi - lo, 1.0)
    mlo, mhi = _nanrange(y[sel, i_f])
    if not np.isfinite(mlo) or (mlo >= lo - span and mhi <= hi + span):
        lo, hi = min(lo, mlo) if np.isfinite(mlo) else lo, max(hi, mhi) if np.isfinite(mhi) else hi
    else:
        ax.text(0.01, 0.97, f"UAV {i_f} off the scale (range {mlo:.3g} to {mhi:.3g} {unit})",
                transform=ax.transAxes, fontsize=8, color=_rgb(LAYER_COLORS[1]), va="top")
    _set_lim(ax.set_ylim, _finite_lim(lo, hi, 0.05))


def fig4(s: dict, a: dict, path: Path) -> Path:
    t, vel, u = a["t_s"], a["vel_mps"], a["u_mps2"]
    roles, i_f = roles_of(s), int(s["malicious"][0])
    colors = agent_colors(roles)
    m = vel.shape[2]
    zoom = min(ZOOM_S, float(t[-1]))
    alt = m == 3                     # 3-D: every UAV's altitude z on top
    n_rows = 2 * m + alt
    fig = _figure(12, 2.3 * n_rows + 0.8)
    grid = fig.subplots(n_rows, 2, squeeze=False)
    rows = [(a["pos_m"], 2, "$z$ (m, up)", "altitude z", False)] if alt else []
    rows += [(vel, k, f"$v_{{{ax}}}$ (m/s)", f"velocity, {ax} component", False)
             for k, ax in enumerate("xyz"[:m])]
    rows += [(u, k, f"$u_{{{ax}}}$ (m/s$^2$, symlog)", f"control effort, {ax} component", True)
             for k, ax in enumerate("xyz"[:m])]
    for r, (y, k, ylabel, title, symlog) in enumerate(rows):
        for c, (t0, t1) in enumerate(((t[0], t[-1]), (t[0], zoom))):
            ax = grid[r, c]
            _plot_agents(ax, t, y[:, :, k], roles, colors, i_f)
            if symlog:
                ax.set_yscale("symlog", linthresh=1.0)
            else:
                _ylim_normal(ax, t, y[:, :, k], roles, i_f, t0, t1, "m" if y is a["pos_m"]
                             else "m/s")
            ax.set_xlim(t0, t1)
            ax.set_ylabel(ylabel)
            ax.set_title(title + ("" if c == 0 else f", first {zoom:g} s"), fontsize=10)
            ax.grid(alpha=0.3)
            if r == len(rows) - 1 or r == m - 1 + alt:
                ax.set_xlabel("time t (s)")
    _agents_legend(fig, grid[0, 1], roles, colors)
    what = "altitudes, velocities" if alt else "velocities"
    fig.suptitle(f"Fig. 4: {what} and control efforts of UAVs 0-{len(roles) - 1} "
                 f"(malicious UAV {i_f} drawn thicker)\n{_title(s)}", fontsize=11)
    fig.savefig(path)
    return path


def _neighbour_pairs(s: dict, a: dict):
    """(S, N, N) adjacency at the samples and the distances (S, N, N)."""
    pos = a["pos_m"]
    d = pair_distances(pos)
    return neighbours_with_hysteresis(d, float(s["sensing_radius_m"]),
                                      s.get("edge_add_radius_m")), d


def _distances_axes(ax, s, a, adj, d, title=True, legend=True):
    t = a["t_s"]
    roles = roles_of(s)
    groups = [(a["id"], [int(j) for j in a["layer2"]]) for a in malicious_agents(s)]
    ids = {i for i, _ in groups}
    N = len(roles)
    delta, R = float(s["cage"]["radius_m"]), float(s["sensing_radius_m"])
    iu, ju = np.triu_indices(N, 1)
    ever = adj[:, iu, ju].any(axis=0)
    others = 0
    for p in np.flatnonzero(ever):
        i, j = iu[p], ju[p]
        if i in ids or j in ids:
            continue
        # drawn only while they are neighbours (NaN elsewhere), as in a neighbour plot
        y = np.where(adj[:, i, j], d[:, i, j], np.nan)
        ax.plot(t, y, color="0.72", lw=0.7, zorder=1)
        others += 1
    from matplotlib.lines import Line2D

    handles = []
    drawn = set()
    for i_f, layer2 in groups:   # each malicious agent's neighbours in colour
        nbrs = sorted(set(layer2) | set(int(j) for j in np.flatnonzero(adj[:, i_f, :].any(axis=0))))
        for j in nbrs:
            if (min(i_f, j), max(i_f, j)) in drawn:
                continue
            drawn.add((min(i_f, j), max(i_f, j)))
            y = np.where(adj[:, i_f, j], d[:, i_f, j], np.nan)
            lay = LAYER_NAMES[int(roles[j])]
            col = NEIGHBOUR_COLORS[(len(drawn) - 1) % len(NEIGHBOUR_COLORS)]
            ls = "-" if roles[j] == 2 else "--"
            ax.plot(t, y, color=col, lw=1.8, ls=ls, zorder=3)
            handles.append(Line2D([], [], color=col, lw=1.8, ls=ls,
                                  label=f"UAV {i_f}-{j} ({lay})"))
    ax.axhline(delta, color="k", ls=(0, (4, 3)), lw=1.3, zorder=5)
    ax.axhline(R, color="k", ls=":", lw=1.0, zorder=2)
    handles += [Line2D([], [], color="k", ls=(0, (4, 3)), lw=1.3,
                       label=f"target $\\bar\\delta$ = {delta:g} m"),
                Line2D([], [], color="k", ls=":", lw=1.0, label=f"sensing radius R = {R:.2f} m"),
                Line2D([], [], color="0.72", lw=0.7, label=f"other neighbour pairs ({others})")]
    ax.set_ylim(0, R * 1.08)
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("distance between neighbours (m)")
    ax.grid(alpha=0.3)
    if legend:
        ax.legend(handles=handles, fontsize=7, loc="lower center", ncol=3, framealpha=0.9,
                  title=(f"distances to the malicious UAV {groups[0][0]}" if len(groups) == 1
                         else "distances to the malicious UAVs "
                         + ", ".join(str(i) for i, _ in groups))
                  + " (coloured) and the others",
                  title_fontsize=7)
    return handles


def fig5(s: dict, a: dict, path: Path, adj=None, d=None) -> Path:
    if adj is None:
        adj, d = _neighbour_pairs(s, a)
    fig = _figure(10, 5)
    ax = fig.subplots()
    _distances_axes(ax, s, a, adj, d)
    fig.suptitle("Fig. 5: distances between neighbouring UAVs (plotted while they are "
                 "neighbours)\n" + _title(s), fontsize=11)
    fig.savefig(path)
    return path


def _centre_and_far(pos, normal, i_f: int, R_m: float) -> tuple[np.ndarray, bool]:
    """Centre of the normal UAVs (finite ones) and whether the malicious one is out of view
    (far away, or not finite)."""
    p = pos[normal, :2]
    ok = np.isfinite(p).all(axis=1)
    if not ok.any():
        return np.zeros(2), True
    c = p[ok].mean(axis=0)
    span = np.abs(p[ok] - c).max() + 10.0
    m = pos[i_f, :2]
    return c, bool(not np.isfinite(m).all() or np.abs(m - c).max() > span + R_m)


def _draw_uavs(ax, pos, roles, far: bool, colors: dict) -> None:
    """Each UAV's marker (:func:`uav_markers`) and id, where its position is finite."""
    for i, r, marker, size in uav_markers(roles, far):
        if not np.isfinite(pos[i, :2]).all():
            continue
        ax.scatter(pos[i, 0], pos[i, 1], s=size, color=colors[r],
                   edgecolor="k", lw=0.6, zorder=4, marker=marker)
        ax.annotate(str(i), pos[i, :2], xytext=(5, 5), textcoords="offset points", fontsize=9,
                    zorder=5)


def _cages(s: dict) -> list[tuple[int, dict]]:
    """(malicious id, cage {members, offsets_m}) of every malicious agent: the summary's
    ``final.per_malicious`` (written for one malicious agent too), else (a summary written
    before it existed) its one ``cage``."""
    each = (s.get("final") or {}).get("per_malicious") or []
    if each:
        return [(int(e["id"]), e.get("cage") or {}) for e in each]
    return [(int(s["malicious"][0]), s.get("cage") or {})]


def _draw_cage(ax, pos, i_f: int, cage: dict, R: float) -> None:
    """The desired cage around malicious UAV ``i_f`` (dashed ring, vertices, a dotted line
    from each member to its vertex) and its sensing circle of radius R (m)."""
    off = np.asarray(cage.get("offsets_m") or [], dtype=float)
    if not off.size:
        return
    off = off[:, :2]
    order = np.argsort(np.arctan2(off[:, 1], off[:, 0]))
    ring = pos[i_f, :2] + off[np.append(order, order[0])]
    ax.plot(ring[:, 0], ring[:, 1], ls="--", color="orange", lw=1.5, zorder=2)
    verts = pos[i_f, :2] + off
    ax.scatter(verts[:, 0], verts[:, 1], marker="x", color="darkorange", s=40, zorder=2)
    for j, v in zip(cage.get("members", []), verts):
        ax.plot([pos[j, 0], v[0]], [pos[j, 1], v[1]], ls=":", color="darkorange", lw=1.0)
    circ = np.linspace(0, 2 * np.pi, 100)
    ax.plot(pos[i_f, 0] + R * np.cos(circ), pos[i_f, 1] + R * np.sin(circ),
            color=_rgb(LAYER_COLORS[1]), lw=0.6, ls=":", alpha=0.6, zorder=1)


def _pattern_axes(ax, s, a, adj, k: int, legend=True, arrows=True):
    """Flocking pattern at sample k: edges, cage, UAVs by layer, ids."""
    pos, vel = a["pos_m"][k], a["vel_mps"][k]
    roles, i_f = roles_of(s), int(s["malicious"][0])
    N = len(roles)
    from matplotlib.lines import Line2D

    normal = np.asarray(roles) != 1
    c, far = _centre_and_far(pos, normal, i_f, float(s["sensing_radius_m"]))
    iu, ju = np.triu_indices(N, 1)
    for p in np.flatnonzero(adj[k, iu, ju]):
        i, j = iu[p], ju[p]
        mal = roles[i] == 1 or roles[j] == 1
        ax.plot(pos[[i, j], 0], pos[[i, j], 1], color=_rgb(LAYER_COLORS[1]) if mal else "0.6",
                lw=1.3 if mal else 0.8, zorder=1)
    if not far:
        for m_id, one in _cages(s):
            _draw_cage(ax, pos, m_id, one, float(s["sensing_radius_m"]))
    cage = s.get("cage") or {}
    who = f"UAV {i_f}" if len(s["malicious"]) == 1 else "UAVs " + ", ".join(
        str(int(i)) for i in s["malicious"])
    colors = {k_: _rgb(col) for k_, col in LAYER_COLORS.items()}
    _draw_uavs(ax, pos, roles, far, colors)
    if arrows:
        ax.quiver(pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], angles="xy", scale_units="xy",
                  scale=4.0, width=0.003, color="0.3", zorder=3, alpha=0.7)
    pts = pos[:, :2] if not far else pos[normal, :2]
    if arrows:
        with np.errstate(invalid="ignore", over="ignore"):   # non-finite: dropped below
            pts = np.vstack([pts, pts + (vel[:, :2] if not far else vel[normal, :2]) / 4.0])
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not pts.size:   # nothing finite to show (a run that went non-finite)
        pts = np.zeros((1, 2))
    lo, hi = pts.min(axis=0) - 4.0, pts.max(axis=0) + 4.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    if far and np.isfinite(pos[i_f, :2]).all():
        rel = pos[i_f, :2] - c
        dist = float(np.linalg.norm(rel))
        ax.annotate("", xy=c + rel / dist * 0.45 * (hi - lo).min(), xytext=c,
                    arrowprops=dict(arrowstyle="->", color=colors[1], lw=2))
        ax.set_title(f"malicious UAV {i_f} (out of view) is {dist / 1000:.1f} km away, in "
                     "the direction of the red arrow", fontsize=8, color=colors[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    if legend:
        h = [Line2D([], [], marker="^", ls="", color=colors[1], mec="k",
                    label=f"malicious {who}"),
             Line2D([], [], marker="o", ls="", color=colors[2], mec="k", label="Layer 2"),
             Line2D([], [], marker="o", ls="", color=colors[3], mec="k", label="Layer 3"),
             Line2D([], [], color="0.6", lw=0.8, label="neighbour edge"),
             Line2D([], [], color=colors[1], lw=1.3, label=f"edge of {who}"),
             Line2D([], [], color="orange", ls="--", lw=1.5,
                    label=f"desired cage ($\\bar\\delta$ = {float(cage.get('radius_m', 0)):g} m)"
                    + (f"\n(the paper's goal; not used\nby the {s.get('controller')} law)"
                       if not _law_flag(s, "cage") else "")),
             Line2D([], [], marker="x", ls=":", color="darkorange",
                    label="desired vertex of a Layer-2 UAV"),
             Line2D([], [], color=colors[1], ls=":", lw=0.6, label=f"R around {who}")]
        if arrows:
            h.append(Line2D([], [], color="0.3", lw=1, label="velocity (0.25 s of travel)"))
        ax.legend(handles=h, fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0),
                  frameon=False)


def _law_flag(s: dict, flag: str) -> bool:
    """``flag`` of the run's law in the law registry; True for a law not registered in this
    process (a figure then claims nothing about it)."""
    from controllers.registry import LAWS

    name = s.get("controller")
    return True if name not in LAWS else bool(getattr(LAWS.get(name), flag))


def uav_markers(roles, far: bool = False) -> list[tuple[int, int, str, int]]:
    """(UAV id, layer, marker, size in pt^2) of every UAV drawn in a pattern (Fig. 6):
    the malicious UAV (layer 1) a larger triangle, the others circles; ``far``: the
    malicious UAV is out of view and not drawn."""
    out = []
    for i, r in enumerate(int(x) for x in roles):
        if far and r == 1:
            continue
        out.append((i, r, "^" if r == 1 else "o", 90 if r == 1 else 60))
    return out


def _pattern_axes_3d(ax, s, a, adj, k: int) -> None:
    """Flocking pattern at sample k in 3-D (an mplot3d axes): edges, the desired cage's
    hull edges and vertices around the malicious UAV, the UAVs by layer with their ids;
    equal scales on x, y, z (m, local ENU)."""
    pos = a["pos_m"][k]
    roles, i_f = roles_of(s), int(s["malicious"][0])
    iu, ju = np.triu_indices(len(roles), 1)
    for p in np.flatnonzero(adj[k, iu, ju]):
        i, j = iu[p], ju[p]
        mal = i_f in (i, j)
        ax.plot(*pos[[i, j]].T, color=_rgb(LAYER_COLORS[1]) if mal else "0.6",
                lw=1.3 if mal else 0.8, gid="edge_malicious" if mal else "edge")
    off = np.asarray((s.get("cage") or {}).get("offsets_m") or [], dtype=float)
    shown = pos[np.isfinite(pos).all(axis=1)]
    if off.size and off.shape[1] == 3 and np.isfinite(pos[i_f]).all():
        verts = pos[i_f] + off
        edges = cage_edges(off)
        for e in [] if edges is None else edges:
            ax.plot(*verts[list(e)].T, ls="--", color="orange", lw=1.2, gid="cage")
        ax.scatter(*verts.T, marker="x", color="darkorange", s=40, gid="cage_vertices")
    colors = {k_: _rgb(col) for k_, col in LAYER_COLORS.items()}
    for i, r, marker, size in uav_markers(roles):
        if np.isfinite(pos[i]).all():
            ax.scatter(*pos[i], s=size, color=colors[r], edgecolor="k", lw=0.6, marker=marker,
                       depthshade=False, gid=f"uav{i}")
            ax.text(*pos[i], f" {i}", fontsize=8)
    if len(shown):
        c = (shown.max(axis=0) + shown.min(axis=0)) / 2
        half = float((shown.max(axis=0) - shown.min(axis=0)).max()) / 2 + 4.0
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
        ax.set_zlim(c[2] - half, c[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m, east)")
    ax.set_ylabel("y (m, north)")
    ax.set_zlabel("z (m, up)")
    ax.set_title("in 3-D (cage: the hull of the desired vertices)", fontsize=10)


def fig6(s: dict, a: dict, path: Path, adj=None) -> Path:
    if adj is None:
        adj, _ = _neighbour_pairs(s, a)
    t = a["t_s"]
    k = int(np.argmin(np.abs(t - SNAPSHOT_T_S)))
    three_d = a["pos_m"].shape[2] == 3
    fig = _figure(15.5 if three_d else 8.5, 6.5)
    if three_d:
        ax = fig.add_subplot(1, 2, 1)
        _pattern_axes(ax, s, a, adj, k)
        ax.set_title("seen from above (x-y)", fontsize=10)
        _pattern_axes_3d(fig.add_subplot(1, 2, 2, projection="3d"), s, a, adj, k)
    else:
        ax = fig.subplots()
        _pattern_axes(ax, s, a, adj, k)
    note = "" if abs(t[k] - SNAPSHOT_T_S) < 1e-6 else f" (run ends before {SNAPSHOT_T_S:g} s)"
    fig.suptitle(f"Fig. 6: flocking pattern at t = {t[k]:.2f} s{note}\n" + _title(s),
                 fontsize=11)
    fig.savefig(path)
    return path


def _each_malicious(s: dict, a: dict) -> list[tuple[int, str, list]]:
    """(id, column suffix, true k) per malicious agent whose columns swarm.parquet has
    (``<name>.<id>``, several malicious agents), else the first's (suffix "")."""
    ids = [int(i) for i in s["malicious"]]
    k_true = {int(e["id"]): e.get("k_true")
              for e in (s.get("final") or {}).get("per_malicious") or []}
    if len(ids) > 1 and all(f"swarm.k_hat_v.{i}" in a for i in ids):
        return [(i, f".{i}", k_true.get(i) or [np.nan] * 3) for i in ids]
    return [(ids[0], "", (s.get("estimate") or {}).get("k_true") or [np.nan] * 3)]


def _estimate_axes(axes, s: dict, a: dict, agents, colors) -> None:
    """The top row of fig_estimate: k_hat against k, one panel per gain."""
    t, many = a["t_s"], len(agents) > 1
    for k, (ax, name, sym) in enumerate(zip(axes, "var", ("k_v", "k_a", "k_r"))):
        drawn = False
        for j, (i, suffix, k_true) in enumerate(agents):
            col = colors[j % len(colors)]
            who = f", UAV {i}" if many else ""
            y = a.get(f"swarm.k_hat_{name}{suffix}")
            if y is not None and np.any(np.isfinite(y)):
                ax.plot(t, y, color=col, lw=1.4, label=f"estimate $\\hat{{k}}_{name}${who}")
                drawn = True
            ax.axhline(k_true[k], color=_rgb(LAYER_COLORS[1]) if not many else col, ls="--",
                       lw=1.2, label=f"true ${sym}$ = {k_true[k]:g}{who}")
        if drawn and name == "r":
            ax.set_yscale("symlog", linthresh=1.0)
        if not drawn:
            ax.text(0.5, 0.5, f"no estimator\n({s.get('controller')} law)", transform=ax.transAxes,
                    ha="center", va="center", color="0.4")
        ax.set_title(f"${sym}$" + (" (symlog)" if name == "r" else ""), fontsize=10)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)


def fig_estimate(s: dict, a: dict, path: Path) -> Path:
    t = a["t_s"]
    fig = _figure(12, 7)
    grid = fig.subplots(2, 3, sharex=True)
    agents = _each_malicious(s, a)
    many = len(agents) > 1
    colors = [_rgb(LAYER_COLORS[2])] if not many else list(NEIGHBOUR_COLORS)
    _estimate_axes(grid[0], s, a, agents, colors)
    ax = grid[1, 0]
    Hs = [(i, a.get(f"swarm.H{suffix}")) for i, suffix, _ in agents]
    Hs = [(i, H) for i, H in Hs if H is not None and np.any(np.isfinite(H))]
    if Hs and many:
        for j, (i, H) in enumerate(Hs):
            ax.semilogy(t, H, color=colors[j % len(colors)], lw=1.4, label=f"H, UAV {i}")
        ax.legend(fontsize=8)
    elif Hs:
        H = Hs[0][1]
        ax.semilogy(t, H, color="purple", lw=1.4, label="H")
        hb = (s.get("lyapunov") or {}).get("H_bar")
        if hb is not None:
            ax.axhline(hb, color="k", ls="--", lw=1.0, label=f"$\\bar H$ = {hb:.4g}")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"no H ({s.get('controller')} law)", transform=ax.transAxes, ha="center",
                va="center", color="0.4")
    ax.set_title("energy function H (log scale)", fontsize=10)
    ax.grid(alpha=0.3)
    ax = grid[1, 1]
    ax.semilogy(t, a["swarm.velocity_spread_mps"], label="velocity spread (m/s)")
    for i, suffix, _ in agents:
        ax.semilogy(t, a[f"swarm.containment_error_m{suffix}"],
                    label="containment error (m)" + (f", UAV {i}" if many else ""))
    ax.set_title("convergence", fontsize=10)
    ax.set_ylabel("m/s, m (log scale)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    ax = grid[1, 2]
    ax.plot(t, a["swarm.min_separation_m"], color="k", lw=1.2, label="min separation (m)")
    ax.set_ylabel("m")
    ax2 = ax.twinx()
    ax2.step(t, a["swarm.malicious_n_neighbours"], color=_rgb(LAYER_COLORS[1]), lw=1.0,
             where="post", label=f"neighbours of UAV {s['malicious'][0]}")
    ax2.set_ylabel(f"neighbours of UAV {s['malicious'][0]}", color=_rgb(LAYER_COLORS[1]))
    nn = _nanrange(a["swarm.malicious_n_neighbours"])[1]
    ax2.set_ylim(0, max(6.0, nn + 1 if np.isfinite(nn) else 0.0))
    ax.set_title("separation and neighbours of the malicious agent", fontsize=10)
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    for ax in grid[1]:
        ax.set_xlabel("time t (s)")
        ax.set_xlim(t[0], t[-1])
    first = "" if len(s["malicious"]) == 1 else (
        f" (each of the {len(s['malicious'])} malicious agents)" if many else
        f" (the first, UAV {int(s['malicious'][0])}, of {len(s['malicious'])} malicious agents;"
        " the others' final k_hat: summary.json final.per_malicious)")
    fig.suptitle("Estimate of the malicious agent's gains, energy function H and swarm metrics"
                 + first + "\n" + _title(s), fontsize=11)
    fig.savefig(path)
    return path


#: summary.json keys the figures need beyond what load_run checks (older runs lack some)
_FIGURE_KEYS = ("sensing_radius_m", "cage", "final")


def _load_for_figures(d: Path) -> tuple[dict, dict]:
    s, a = load_run(d)
    missing = [k for k in _FIGURE_KEYS if k not in s]
    if missing:
        raise NotARunDir(f"{d}/summary.json has no {', '.join(repr(k) for k in missing)} "
                         "(written by an older cosim?): run the scenario again for its figures")
    if len(a["t_s"]) == 0:
        raise NotARunDir(f"{d}: the run recorded no telemetry sample")
    return s, a


def check_run(run_dir) -> None:
    """Raise :class:`NotARunDir` (one line) unless ``run_dir`` is a run with figures to draw."""
    _load_for_figures(Path(run_dir))


def _commit(paths: list[Path], partials: list[Path]) -> list[Path]:
    """All the figures at once: the partial files renamed (or, on failure, removed)."""
    for tmp, final in zip(partials, paths):
        tmp.replace(final)
    return paths


def write_report(run_dir) -> list[Path]:
    """Write the figures of a finished run into ``run_dir``; returns their paths.

    All four or none: each is drawn into a partial file, and the four are renamed
    once every one is drawn. Raises :class:`NotARunDir` (one-line message) for a
    directory that is not a run.
    """
    d = Path(run_dir)
    s, a = _load_for_figures(d)
    adj, dist = _neighbour_pairs(s, a)
    paths = [d / f for f in FIGURES]
    partials = [d / (f[:-4] + ".partial.png") for f in FIGURES]
    try:
        fig4(s, a, partials[0])
        fig5(s, a, partials[1], adj, dist)
        fig6(s, a, partials[2], adj)
        fig_estimate(s, a, partials[3])
        return _commit(paths, partials)
    finally:
        for p in partials:
            p.unlink(missing_ok=True)


def _label(s: dict) -> str:
    return f"{s['controller']} controller: {s['outcome']}"


def write_comparison(run_dir, other_dir) -> Path:
    """One page comparing two runs (e.g. the paper controller and the conventional
    baseline); written as ``run_dir/comparison_<other_dir name>.png``."""
    d1, d2 = Path(run_dir), Path(other_dir)
    s1, a1 = _load_for_figures(d1)
    s2, a2 = _load_for_figures(d2)
    runs = [(s1, a1), (s2, a2)]
    fig = _figure(13, 15)
    gs = fig.add_gridspec(4, 2, height_ratios=[1, 1, 0.8, 1.4])
    t_end = max(a1["t_s"][-1], a2["t_s"][-1])
    for c, (s, a) in enumerate(runs):
        adj, dist = _neighbour_pairs(s, a)
        ax = fig.add_subplot(gs[0, c])
        _distances_axes(ax, s, a, adj, dist)
        ax.set_title(f"{_label(s)}\ndistances between neighbours (Fig. 5)", fontsize=10)
        ax.set_xlim(0, t_end)
        ax = fig.add_subplot(gs[1, c])
        i_f = int(s["malicious"][0])
        sp = np.linalg.norm(a["vel_mps"], axis=2)
        roles = roles_of(s)
        _plot_agents(ax, a["t_s"], sp, roles, agent_colors(roles), i_f)
        _ylim_normal(ax, a["t_s"], sp, roles, i_f, a["t_s"][0], a["t_s"][-1], "m/s")
        ax.set_ylabel("speed |v| (m/s)")
        ax.set_xlabel("time t (s)")
        ax.set_xlim(0, t_end)
        ax.grid(alpha=0.3)
        _layer_legend(ax, loc="lower right")
        ax.set_title("speeds of all UAVs (malicious thicker)", fontsize=10)
        ax = fig.add_subplot(gs[3, c])
        k = len(a["t_s"]) - 1
        _pattern_axes(ax, s, a, adj, k, legend=c == 1, arrows=False)
        ax.set_title(f"pattern at the end, t = {a['t_s'][k]:.1f} s\n" + ax.get_title(),
                     fontsize=10)
    # shared metrics panel across both runs
    ax = fig.add_subplot(gs[2, 0])
    ax3 = fig.add_subplot(gs[2, 1])
    for (s, a), ls in zip(runs, ("-", "--")):
        ax.semilogy(a["t_s"], a["swarm.velocity_spread_mps"], ls=ls, color="k",
                    label=f"{s['controller']}: velocity spread (m/s)")
        ce = a["swarm.containment_error_m"]
        ax.semilogy(a["t_s"], ce, ls=ls, color=_rgb(LAYER_COLORS[2]),
                    label=f"{s['controller']}: containment error (m)")
        ax3.step(a["t_s"], a["swarm.malicious_n_neighbours"], where="post", ls=ls,
                 label=f"{s['controller']}", lw=1.3)
    ax.set_xlabel("time t (s)")
    ax.set_xlim(0, t_end)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title("convergence (containment error: Layer 2 to the desired cage)", fontsize=10)
    i_f = int(s1["malicious"][0])
    ax3.set_ylabel(f"neighbours of UAV {i_f}")
    ax3.set_xlabel("time t (s)")
    ax3.set_xlim(0, t_end)
    ax3.grid(alpha=0.3)
    ax3.legend(fontsize=8)
    ax3.set_title(f"number of UAVs that UAV {i_f} senses (4 = the cage; 0 = escaped)",
                  fontsize=10)
    rows = []
    for s, _ in runs:
        f = s["final"]
        mi = s.get("malicious_intrusion") or {}
        first = mi.get("first_t_s")
        rows.append(f"{s['controller']:>13}: outcome {s['outcome']}, containment error "
                    f"{f['containment_error_m']:.3g} m, velocity spread "
                    f"{f['velocity_spread_mps']:.3g} m/s, min separation "
                    f"{s['min_separation_m']:.2f} m, edges lost {s['edges_lost']}, "
                    f"first intrusion " + ("none" if first is None else f"t = {first:.1f} s"))
    fig.suptitle(f"{s1['scenario']} vs {s2['scenario']} ({s1['plant']} plant, seed "
                 f"{s1['seed']}; runs {s1.get('run_id') or '?'} and {s2.get('run_id') or '?'})"
                 "\n" + "\n".join(rows), fontsize=10, family="monospace")
    path = d1 / f"comparison_{d2.name}.png"
    partial = d1 / f"comparison_{d2.name}.partial.png"
    try:
        fig.savefig(partial)
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
    return path

"""Where a generated scenario's UAVs start: the layouts of ``cosim generate``.

The malicious agent(s) at the origin (several on the x axis), Layer 2 on a regular
polygon (2-D) or a balanced set on the sphere (3-D) around each, and Layer 3 grown from
Layer 2 outwards on a lattice, on rings or at random, so that the graph without the
malicious agents is connected (Assumption 2). Positions are (N, dim) arrays, m (ENU),
malicious first, then Layer 2, then Layer 3; :mod:`cosim.config.generate` writes them into
a scenario file.
"""
from __future__ import annotations

import math

import numpy as np

from cosim.errors import ScenarioError
from cosim.plants.registry import get_plant

__all__ = ["l2_per_group", "positions", "positions_several"]

_L2_PER_GROUP = 4    # --malicious K > 1: the square of Layer 2 around each malicious agent
_L2_PER_GROUP_3D = 6  # ... and in 3-D the regular octahedron


def l2_per_group(dim: int) -> int:
    return _L2_PER_GROUP if dim == 2 else _L2_PER_GROUP_3D


def _layer2(n: int, radius_m: float, count: int | None = None) -> np.ndarray:
    """(k, 2) Layer-2 positions on a regular polygon, first vertex at bearing 0; k =
    ``count`` (``--layer2``) or min(4, N - 2)."""
    k = min(4, n - 2) if count is None else int(count)
    ang = 2.0 * math.pi * np.arange(k) / k
    return radius_m * np.column_stack([np.cos(ang), np.sin(ang)])


def _grow_connected(pts: np.ndarray, layer2: np.ndarray, count: int, R_m: float,
                    spacing_m: float, dist) -> np.ndarray:
    """``count`` of the candidate points ``pts`` (K, m), in their order, each within R of
    Layer 2 or of a point already taken, so the graph without UAV 0 is connected
    (Assumption 2); ``dist`` maps offsets (K, m) to distances (K,), m. (count, m)."""
    reach = np.zeros(len(pts), dtype=bool)
    for q in layer2:
        reach |= dist(pts - q) < R_m
    taken = np.zeros(len(pts), dtype=bool)
    out = []
    for _ in range(count):
        free = np.flatnonzero(reach & ~taken)
        if free.size == 0:
            break
        k = free[0]
        taken[k] = True
        out.append(pts[k])
        reach |= dist(pts - pts[k]) < R_m
    if len(out) < count:
        raise ScenarioError(f"--layout lattice cannot satisfy Assumption 2 (graph without "
                            f"UAV 0 connected): only {len(out)} of {count} Layer-3 agents are "
                            f"within R of the swarm at spacing {spacing_m:g} m; try a smaller "
                            "--spacing")
    return np.array(out, dtype=float).reshape(-1, pts.shape[1])


def _lattice(count: int, hole_m: float, spacing_m: float, layer2: np.ndarray,
             R_m: float) -> np.ndarray:
    """``count`` square-lattice points with |p| >= hole_m, (count, 2).

    Grown from Layer 2: each step takes, of the lattice points within R of a UAV already
    placed, the one nearest the origin (ties by bearing), so the graph is connected.
    """
    side = int(math.ceil(math.sqrt(count + math.pi * (hole_m / spacing_m + 2) ** 2))) + 2
    ij = np.arange(-side, side + 1)
    pts = spacing_m * np.array([(i, j) for i in ij for j in ij], dtype=float)
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = r >= hole_m
    pts, r = pts[keep], r[keep]
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(r, 9)))
    return _grow_connected(pts[order], layer2, count, R_m, spacing_m,
                           lambda d: np.hypot(*d.T))


def _ring(count: int, hole_m: float, spacing_m: float) -> np.ndarray:
    """``count`` points on rings of radius hole_m + k spacing_m, spacing_m apart, (count, 2)."""
    out: list[tuple[float, float]] = []
    radius = hole_m
    while len(out) < count:
        m = max(3, int(math.floor(2.0 * math.pi * radius / spacing_m)))
        step = 2.0 * math.pi / m
        for a in range(min(m, count - len(out))):
            out.append((radius * math.cos(a * step), radius * math.sin(a * step)))
        radius += spacing_m
    return np.array(out, dtype=float)


def _stiff_band(sc) -> float:
    """Where a pair of neighbours becomes too stiff for the step, m (below R):
    :func:`cosim.config.initial.unresolved_pairs` refuses a pair started there on a plant that
    integrates the command itself, so the random layouts of such a base place none there
    (an aircraft base: no band)."""
    from controllers.potentials import stiff_band_start

    from cosim.config.initial import OMEGA_DT_LIMIT

    if get_plant(sc["sim"]["plant"]).aircraft:
        return math.inf

    return stiff_band_start(sc.R_m, sc["swarm"]["potential_E"],
                            1.0 / sc["sim"]["control_rate_hz"], OMEGA_DT_LIMIT)


def _rejected(p, placed, d_min: float, band_m: float, R_m: float) -> bool:
    """Whether candidate ``p`` is closer than ``d_min`` to a UAV placed, or in [band_m, R)."""
    d = [math.dist(p, q) for q in placed]
    return min(d) < d_min or any(band_m <= x < R_m for x in d)


def _random(count: int, hole_m: float, spacing_m: float, centres: np.ndarray,
            anchors: list, R_m: float, seed: int, band_m: float = math.inf,
            first: list = ()) -> np.ndarray:
    """``count`` Layer-3 points, (count, m), grown at random outwards from the ``anchors``
    (every Layer-2 UAV, (m,) each) and the points placed: each step draws a UAV placed, a
    distance (up to 0.95 R from a Layer-2 UAV, up to the spacing from a Layer-3 one) and a
    direction (a bearing in 2-D, uniform on the sphere in 3-D), and keeps the point if it is
    at least ``hole_m`` from every malicious agent (``centres``, (C, m)), no closer than 0.5
    spacing to a UAV placed, nor in [band_m, R) of one (:func:`_stiff_band`). ``first``: the
    points placed before any draw (the links between groups, :func:`_midpoints`)."""
    rng = np.random.default_rng(seed)
    d_min = 0.5 * spacing_m
    dim = centres.shape[1]
    placed = [np.asarray(p, dtype=float) for p in anchors]
    n_anchors = len(placed)
    out = [np.asarray(p, dtype=float) for p in first]
    placed += out
    for _ in range(200 * count + 1000):
        if len(out) == count:
            break
        a = int(rng.integers(len(placed)))
        reach_hi = 0.95 * R_m if a < n_anchors else spacing_m
        dist = rng.uniform(d_min, reach_hi)
        if dim == 2:
            bearing = rng.uniform(0.0, 2.0 * math.pi)
            p = placed[a] + dist * np.array([math.cos(bearing), math.sin(bearing)])
        else:   # normalised normal draws
            u = rng.normal(size=3)
            p = placed[a] + dist * u / np.linalg.norm(u)
        if not _outside(p[None, :], centres, hole_m)[0]:
            continue
        if _rejected(p, placed, d_min, band_m, R_m):
            continue
        placed.append(p)
        out.append(p)
    if len(out) < count:
        raise ScenarioError(f"--layout random cannot satisfy Assumption 2 (graph without "
                            f"the malicious agents connected): placed {len(out)} of {count} "
                            f"Layer-3 agents (spacing {spacing_m:g} m); try another --seed or "
                            "--spacing")
    return np.array(out, dtype=float).reshape(-1, dim)


def _check_spacing(sc, layout: str, spacing_m: float | None) -> float:
    """The Layer-3 spacing (default 2/3 R), refused when it cannot connect or collides."""
    R = sc.R_m
    spacing = (2.0 / 3.0) * R if spacing_m is None else float(spacing_m)
    if not 0 < spacing < R:
        raise ScenarioError(f"--spacing: must be in (0, R = {R:g} m) for a connected "
                            f"layout, got {spacing:g}")
    d_min = spacing if layout != "random" else 0.5 * spacing
    if not d_min > sc["outcome"]["collision_distance_m"]:
        raise ScenarioError(f"--spacing {spacing:g}: the {layout} layout would place UAVs "
                            f"{d_min:g} m apart, not above [outcome].collision_distance_m "
                            f"({sc['outcome']['collision_distance_m']:g} m)")
    return spacing


def _radii(sc, layout: str, spacing_m: float | None) -> tuple[float, float, float, float]:
    """R (m); the hole around a malicious agent that Layer 3 keeps out of (R plus the
    barrier guard's width, else 1 m); the Layer-3 spacing (m); the Layer-2 radius (m)."""
    R = sc.R_m
    l3 = sc["layer3"]
    margin = l3["guard_width_m"] if l3 is not None and l3["guard"] == "barrier" else 1.0
    spacing = _check_spacing(sc, layout, spacing_m)
    return R, R + margin, spacing, min(0.9 * sc["layer2"]["cage_radius_m"], 0.45 * R)


def positions(n: int, layout: str, seed: int, sc, spacing_m: float | None, dim: int = 2,
               n_layer2: int | None = None):
    """(N, dim) positions (malicious first, then Layer 2, then Layer 3) and the role names."""
    R, hole, spacing, r2 = _radii(sc, layout, spacing_m)
    if dim == 3:
        layer2 = _layer2_3d(n, r2, n_layer2)
        count = n - 1 - len(layer2)
        layer3 = (_lattice_3d(count, hole, spacing, layer2, R) if layout == "lattice"
                  else _random(count, hole, spacing, np.zeros((1, 3)), list(layer2), R, seed,
                               _stiff_band(sc)))
    else:
        layer2 = _layer2(n, r2, n_layer2)
        count = n - 1 - len(layer2)
        if layout == "lattice":
            layer3 = _lattice(count, hole, spacing, layer2, R)
        elif layout == "ring":
            layer3 = _ring(count, hole, spacing)
        else:
            layer3 = _random(count, hole, spacing, np.zeros((1, 2)), list(layer2), R, seed,
                             _stiff_band(sc))
    pos = np.vstack([np.zeros((1, dim)), layer2, layer3.reshape(-1, dim)])
    roles = ["malicious"] + ["Layer 2"] * len(layer2) + ["Layer 3"] * count
    return pos, roles, len(layer2), spacing


# ---------------------------------------------------------------- several malicious agents
def positions_several(n: int, k: int, layout: str, seed: int, sc, spacing_m: float | None,
                       dim: int = 2):
    """(N, dim) positions for ``k`` > 1 malicious agents (ids 0..k-1), their Layer 2 (4 each in
    2-D, the square of the single case around each; 6 in 3-D, the octahedron), then Layer 3;
    and the role names.

    The malicious agents sit on the x axis ``2 (R + margin)`` apart: every Layer-3 UAV is
    at least R + margin from each of them, a Layer-2 UAV is within r2 < R/2 of its own one
    and farther than R from the others, so no normal UAV senses two malicious agents and
    none senses another; one Layer-3 UAV fits between two neighbouring groups on the axis,
    within R of both their Layer 2, so Layer 3 links them (Assumption 2).
    """
    R, hole, spacing, r2 = _radii(sc, layout, spacing_m)
    per = l2_per_group(dim)
    centres = np.column_stack([2.0 * hole * np.arange(k), np.zeros((k, dim - 1))])
    shape = _layer2(per + 2, r2) if dim == 2 else _layer2_3d(per + 2, r2)
    groups = [c + shape for c in centres]
    count = n - k * (1 + per)
    if layout == "lattice":
        layer3 = _lattice_several(count, hole, spacing, centres, groups, R)
    else:
        layer3 = _random(count, hole, spacing, centres, [p for grp in groups for p in grp],
                         R, seed, _stiff_band(sc), first=_midpoints(centres, count, "random"))
    pos = np.vstack([centres, *groups, layer3.reshape(-1, dim)])
    roles = (["malicious"] * k
             + [f"Layer 2 of {g}" for g in range(k) for _ in range(per)]
             + ["Layer 3"] * count)
    return pos, roles, k * per, spacing


def _outside(pts: np.ndarray, centres: np.ndarray, hole_m: float) -> np.ndarray:
    """(K,) bool: the points (K, m) at least ``hole_m`` from every centre (C, m)."""
    d = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=-1)
    return d.min(axis=1) >= hole_m


def _midpoints(centres: np.ndarray, count: int, layout: str) -> list[np.ndarray]:
    """The first Layer-3 UAVs: one midway between each two neighbouring malicious agents, at
    R + margin from both and within R of both their Layer 2 (it links the groups)."""
    mids = [0.5 * (centres[g] + centres[g + 1]) for g in range(len(centres) - 1)]
    if count < len(mids):
        raise ScenarioError(f"--layout {layout}: {len(mids)} Layer-3 agents needed to link "
                            f"the groups, {count} given; try a larger --n")
    return mids


def _lattice_several(count: int, hole_m: float, spacing_m: float, centres: np.ndarray,
                     groups: list, R_m: float) -> np.ndarray:
    """``count`` Layer-3 points, (count, m): the midpoints (:func:`_midpoints`), then points
    of a square (2-D) or cubic (3-D) lattice through the first midpoint, outside every
    malicious agent's hole, grown as :func:`_lattice` does (each within R of a UAV placed;
    nearest the axis segment through the malicious agents first; ties by y, then x, then
    z)."""
    mids = _midpoints(centres, count, "lattice")
    dim = centres.shape[1]
    span = float(centres[-1, 0])
    ij = np.arange(-(side := _lattice_side(count, hole_m, spacing_m, span, dim)), side + 1)
    if dim == 2:
        grid = np.array([(i, j) for i in ij for j in ij], dtype=float)
    else:
        grid = np.stack(np.meshgrid(ij, ij, ij, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = mids[0] + spacing_m * grid.astype(float)
    pts = pts[_outside(pts, centres, hole_m)]
    near_mid = np.linalg.norm(pts[:, None] - np.array(mids)[None], axis=-1).min(axis=1)
    pts = pts[near_mid >= 0.5 * spacing_m]
    dx = np.clip(pts[:, 0], 0.0, span) - pts[:, 0]
    if dim == 2:
        seg = np.hypot(dx, pts[:, 1])
        order = np.lexsort((pts[:, 1], pts[:, 0], np.round(seg, 9)))
        dist = lambda d: np.hypot(*d.T)  # noqa: E731 - as in 2-D before 3-D was added
    else:
        seg = np.sqrt(dx ** 2 + pts[:, 1] ** 2 + pts[:, 2] ** 2)
        order = np.lexsort((pts[:, 2], pts[:, 0], pts[:, 1], np.round(seg, 9)))
        dist = lambda d: np.linalg.norm(d, axis=1)  # noqa: E731
    seed = np.vstack([np.vstack(groups), np.array(mids)])
    rest = _grow_connected(pts[order], seed, count - len(mids), R_m, spacing_m, dist)
    return np.vstack([np.array(mids), rest.reshape(-1, dim)])


def _lattice_side(count: int, hole_m: float, spacing_m: float, span_m: float, dim: int) -> int:
    """Half the side, in lattice steps, of a grid holding ``count`` points outside the holes."""
    if dim == 2:
        side = int(math.ceil(math.sqrt(count + math.pi * (hole_m / spacing_m + 2) ** 2))) + 2
    else:
        shell = (4.0 / 3.0) * math.pi * (hole_m / spacing_m + 2) ** 3
        side = int(math.ceil((count + shell) ** (1.0 / 3.0))) + 2
    return side + int(math.ceil(span_m / spacing_m))


# ---------------------------------------------------------------- 3-D (--dim 3)
def _layer2_3d(n: int, radius_m: float, count: int | None = None) -> np.ndarray:
    """Layer 2 in R^3: a regular octahedron (6 UAVs) for N >= 8, else a regular tetrahedron
    (4), radius ``radius_m`` (``count`` (``--layer2``) other than 4 or 6: the balanced set on
    the sphere of :func:`controllers.cage3d.template_3d`), so the malicious agent is strictly
    inside their hull and the desired cage (controllers.cage3d) fits them exactly. The octahedron is
    :func:`controllers.cage3d.template_3d`'s (vertices on the axes); the tetrahedron is
    turned to have a vertex on +x, next to the lattice's axis points (its vertices on the
    cube diagonals would be farther than R from every lattice point outside the hole)."""
    from controllers.cage3d import template_3d

    if count is not None and count != 4:
        return radius_m * template_3d(int(count))
    if n >= 8 and count is None:
        return radius_m * template_3d(6)
    a = 2.0 * math.pi * np.arange(3) / 3.0 + 0.5 * math.pi
    ring = (2.0 * math.sqrt(2.0) / 3.0) * np.column_stack([np.cos(a), np.sin(a)])
    rest = np.column_stack([np.full(3, -1.0 / 3.0), ring])
    return radius_m * np.vstack([[1.0, 0.0, 0.0], rest])


def _lattice_3d(count: int, hole_m: float, spacing_m: float, layer2: np.ndarray,
                R_m: float) -> np.ndarray:
    """``count`` cubic-lattice points with |p| >= hole_m, (count, 3), grown from Layer 2 as
    :func:`_lattice` does (nearest the origin first among those within R of a UAV placed;
    ties by height, then bearing)."""
    shell = (4.0 / 3.0) * math.pi * (hole_m / spacing_m + 2) ** 3
    side = int(math.ceil((count + shell) ** (1.0 / 3.0))) + 2
    ij = np.arange(-side, side + 1)
    g = np.stack(np.meshgrid(ij, ij, ij, indexing="ij"), axis=-1).reshape(-1, 3)
    pts = spacing_m * g.astype(float)
    r = np.linalg.norm(pts, axis=1)
    keep = r >= hole_m
    pts, r = pts[keep], r[keep]
    order = np.lexsort((np.arctan2(pts[:, 1], pts[:, 0]), np.round(pts[:, 2], 9),
                        np.round(r, 9)))
    return _grow_connected(pts[order], layer2, count, R_m, spacing_m,
                           lambda d: np.linalg.norm(d, axis=1))

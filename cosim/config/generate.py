"""Generated scenarios: N agents whose initial positions satisfy Assumptions 2-4.

:func:`generate` places the malicious agent (id 0) at the origin, its Layer 2 on a
regular polygon around it and Layer 3 outside its sensing disc, copies every other
section (gains, rates, plant, outcome rules) from a base scenario, and returns TOML
text in the format of ``scenarios/paper_13uav.toml``. The text is parsed back and its
initial state checked with the project's own checks (:func:`cosim.config.initial.initial_state`,
which runs :func:`controllers.layers.check_assumptions` and the ``[swarm].layer2`` list)
before it is returned, so a layout that cannot satisfy the assumptions is refused.

Geometry (planar with ``dim=2``, ENU, m; R the sensing radius of the base scenario):

* UAV 0, malicious, at (0, 0).
* Layer 2: ``min(4, N - 2)`` UAVs (N >= 5: two would hold a repulsive agent on a saddle)
  at radius ``0.9 * cage_radius_m`` (clipped below R/2,
  so that opposite vertices are within R: Assumption 4), bearings 0, 90, 180, 270 deg.
* Layer 3: at least ``R + margin`` from UAV 0 (``margin`` = the Layer-3 guard width when
  the base uses the barrier guard, else 1 m), so no Layer-3 UAV is in its sensing disc.

  - ``lattice``: points of a square lattice of ``spacing_m`` outside that radius, nearest
    the origin first among those within R of a UAV already placed (spacing < R / sqrt 2
    gives 8 neighbours to an interior UAV).
  - ``ring``: concentric rings ``spacing_m`` apart from that radius outwards, each filled
    with points ``spacing_m`` apart along it (the last ring may be partial).
  - ``random``: each new UAV placed at a random bearing and distance from a randomly
    chosen UAV already placed (``numpy.random.default_rng(seed)``), at least
    ``0.5 * spacing_m`` from every other UAV; connected by construction.

In 3-D (``dim=3``, N >= 6; an ideal-plant base, or an aircraft base with the climb damping
``[swarm].climb_damping_per_s`` without which a 3-D aircraft flock drifts in height, docs/results.md
"3-D") UAV 0 is at the origin,
Layer 2 on a regular octahedron (6 UAVs, N >= 8; that of
:func:`controllers.cage3d.template_3d`) or a regular tetrahedron (4 UAVs, a vertex on +x)
of the same radius, so that UAV 0 is strictly inside their hull
(in 3-D a planar Layer 2 makes its balance point a saddle: see controllers.cage3d);
the octahedron's opposite vertices are 2 x radius < 0.9 R apart (Assumption 4). Layer 3
on a cubic ``lattice`` (grown from Layer 2 as in 2-D; spacing 2/3 R has face and edge
diagonals within R) or ``random`` (directions uniform on the sphere); ``ring`` is planar
and refused. The check on write adds, in 3-D, UAV 0 strictly inside the hull of Layer 2
at its start and the desired cage's members pairwise within R.

Several malicious agents (``malicious=K`` > 1, ids 0..K-1): each with its own Layer 2 (the
square of 4 in 2-D, the octahedron of 6 in 3-D), the malicious agents 2 (R + margin)
apart on the x axis, a Layer-3 UAV midway between each two; the checks above are made
for each malicious agent with its own Layer 2.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from cosim.config.layouts import l2_per_group, positions, positions_several
from cosim.errors import ScenarioError
from cosim.plants.registry import get_plant

__all__ = ["generate", "default_command", "LAYOUTS", "MIN_N", "MAX_N", "MAVLINK_MAX_N", "toml_text"]

LAYOUTS = ("lattice", "ring", "random")
MIN_N = 5            # malicious + 3 Layer 2 (2 hold a repulsive agent on a saddle) + 1 Layer 3
MIN_N_3D = 6         # --dim 3: malicious + 4 Layer 2 (a tetrahedron: a hull with an interior) + 1
MAX_N = 2000         # in process: the (N, N, m) pair arrays of the O(N^2) search (64 MB each)
MAVLINK_MAX_N = 255  # MAVLink 2 system ids 1..255: the limit of --transport udp only
MALICIOUS_ID = 0
DEFAULT_BASE = "scenarios/paper_13uav.toml"

_LAYER2_SHAPE = {(3, 4): " on a regular tetrahedron", (3, 6): " on a regular octahedron"}
_SECTION_ORDER = ("scenario", "swarm", "initial", "malicious", "layer2", "estimator",
                  "layer3", "sim", "flight", "outcome", "net")


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


def toml_text(data: dict, header: str, positions_m: np.ndarray, roles: list[str]) -> str:
    """TOML text of ``data`` (section -> key -> value); positions written one row a line."""
    lines = [header.rstrip("\n"), ""]
    for section in _SECTION_ORDER:
        table = data.get(section)
        if table is None:
            continue
        lines.append(f"[{section}]")
        for key, value in table.items():
            if section == "initial" and key == "positions_m":
                lines.append("positions_m = [")
                for i, (p, role) in enumerate(zip(positions_m, roles, strict=True)):
                    row = ", ".join(f"{round(float(c), 3) + 0.0:10.3f}" for c in p)
                    lines.append(f"  [{row}],  # {i:<4d} {role}")
                lines.append("]")
            else:
                lines.append(f"{key} = {_fmt(value)}")
        lines.append("")
    return "\n".join(lines)


#: --layer2 S: the Layer-2 sizes the generator makes (3-D: a hull with an interior needs 4)
LAYER2_SIZES = {2: range(3, 9), 3: range(4, 9)}


def _refuse_cage(n: int, dim: int, malicious: int, n_layer2, perturb: float,
                 rotate: bool) -> None:
    """--layer2, --perturb and --rotate: one line each for a value out of range."""
    if n_layer2 is not None:
        sizes = LAYER2_SIZES.get(dim, range(0))
        if malicious > 1:
            raise ScenarioError("--layer2: with --malicious K > 1 each Layer 2 has its own "
                                "fixed size (4 in 2-D, 6 in 3-D)")
        if n_layer2 not in sizes:
            raise ScenarioError(f"--layer2: must be in {sizes.start}..{sizes.stop - 1} with "
                                f"--dim {dim}, got {n_layer2}")
        if n < n_layer2 + 2:
            raise ScenarioError(f"--layer2 {n_layer2}: needs --n >= {n_layer2 + 2} (the "
                                f"malicious agent, its Layer 2 and one Layer-3 UAV), got {n}")
    if not (0.0 <= perturb < 1.0):   # also NaN
        raise ScenarioError(f"--perturb: must be in [0, 1) (a fraction of the Layer-2 "
                            f"radius), got {perturb:g}")


def _refuse_unsupported(n: int, dim: int, malicious: int, layout: str) -> None:
    if dim not in (2, 3):
        raise ScenarioError(f"--dim: must be 2 or 3, got {dim}")
    if malicious < 1:
        raise ScenarioError(f"--malicious: must be >= 1, got {malicious}")
    if malicious > 1:
        _refuse_several(n, dim, malicious, layout)
    if dim == 2 and not MIN_N <= n <= MAX_N:
        raise ScenarioError(f"--n: must be in {MIN_N}..{MAX_N} (a malicious agent, 3 Layer-2 "
                            f"and 1 Layer-3 at least: between 2, a repulsive one sits on a "
                            f"saddle; at most {MAX_N} in process), got {n}")
    if dim == 3 and not MIN_N_3D <= n <= MAX_N:
        raise ScenarioError(f"--n: must be in {MIN_N_3D}..{MAX_N} with --dim 3 (a malicious "
                            "agent, 4 Layer-2 on a tetrahedron around it and 1 Layer-3 at "
                            f"least; at most {MAX_N} in process), got {n}")
    if layout not in LAYOUTS:
        raise ScenarioError(f"--layout: must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    if dim == 3 and layout == "ring":
        raise ScenarioError("--layout ring: the rings are planar; with --dim 3 use lattice "
                            "or random")


def _refuse_several(n: int, dim: int, k: int, layout: str) -> None:
    """--malicious K > 1: lattice or random, room for K groups (1 + Layer 2 each) and one more."""
    if layout == "ring":
        raise ScenarioError(f"--malicious {k}: --layout ring circles one malicious agent; "
                            "use lattice or random")
    per = l2_per_group(dim)
    if not k * (1 + per) + 1 <= n <= MAX_N:
        raise ScenarioError(f"--n: --malicious {k} needs {k * (1 + per) + 1}.."
                            f"{MAX_N} UAVs ({per} Layer-2 around each malicious "
                            f"agent and 1 Layer-3 at least), got {n}")


def _load_base(base_scenario_path, dim: int = 2) -> tuple[dict, object]:
    from cosim.config.scenario import load_scenario

    p = Path(base_scenario_path)
    sc = load_scenario(p)  # validates (and names) the file
    raw = tomllib.loads(p.read_text())
    if dim == 2 and sc.dim != 2:
        raise ScenarioError(f"--from {p}: [scenario].dim = {sc.dim}; only planar bases")
    if dim == 3 and get_plant(sc["sim"]["plant"]).aircraft and \
            sc["swarm"]["climb_damping_per_s"] is None:
        raise ScenarioError(f"--dim 3 --from {p}: [sim].plant = {sc['sim']['plant']!r} without "
                            "[swarm].climb_damping_per_s: a 3-D aircraft flock drifts in height "
                            "without it (docs/results.md, 3-D); use a 3-D aircraft base such as "
                            "scenarios/flight_13uav_3d.toml, or an ideal-plant base")
    if sc["layer2"] is None:
        raise ScenarioError(f"--from {p}: needs a [layer2] section (the cage radius)")
    return raw, sc


def default_command(n, dim, malicious, layout, seed, base_scenario_path, spacing_m,
                    duration_s, out, n_layer2=None, perturb=0.0, rotate=False) -> str:
    """The ``cosim generate`` command line that reproduces these arguments."""
    cmd = f"cosim generate --n {n} --dim {dim} --malicious {malicious} --layout {layout}"
    cmd += f" --seed {seed} --from {base_scenario_path}"
    if spacing_m is not None:
        cmd += f" --spacing {spacing_m:g}"
    if duration_s is not None:
        cmd += f" --duration {duration_s:g}"
    if n_layer2 is not None:
        cmd += f" --layer2 {n_layer2}"
    if perturb:
        cmd += f" --perturb {perturb:g}"
    if rotate:
        cmd += " --rotate"
    return cmd + (f" --write {out}" if out else "")


def generate(n: int, dim: int = 2, malicious: int = 1, layout: str = "lattice",
             seed: int = 1, base_scenario_path: str | Path = DEFAULT_BASE, *,
             spacing_m: float | None = None, duration_s: float | None = None,
             name: str | None = None, command: str | None = None,
             n_layer2: int | None = None, perturb: float = 0.0, rotate: bool = False) -> str:
    """TOML text of an N-agent scenario with the gains of ``base_scenario_path``.

    ``seed`` seeds the random layout and becomes ``[scenario].seed`` (the initial speeds
    and headings). ``spacing_m`` is the Layer-3 spacing (default 2/3 R); ``duration_s``
    overrides the base's duration. ``command`` is written in the header (default: the
    equivalent ``cosim generate`` command line). Irregular cages: ``n_layer2`` Layer-2 UAVs
    (:data:`LAYER2_SIZES`; default 4 in 2-D, 6 or 4 in 3-D) on a regular polygon or set on
    the sphere, and ``perturb`` / ``rotate`` written as ``[initial].layer2_perturb`` /
    ``layer2_rotate`` (applied when the scenario loads, seeded by its seed, and checked
    here like the rest).

    Raises
    ------
    ScenarioError (one line) for an unsupported or bad argument, a base that does not
    load, or a layout whose initial state violates Assumptions 2-4 (naming which).
    """
    _refuse_unsupported(n, dim, malicious, layout)
    _refuse_cage(n, dim, malicious, n_layer2, perturb, rotate)
    raw, sc = _load_base(base_scenario_path, dim)
    if malicious > 1:
        pos, roles, n_l2, spacing = positions_several(n, malicious, layout, seed, sc,
                                                       spacing_m, dim)
    else:
        pos, roles, n_l2, spacing = positions(n, layout, seed, sc, spacing_m, dim, n_layer2)
    data = {k: dict(v) for k, v in raw.items()}
    name = name or f"generated_{layout}_{n}"
    data["scenario"].update(
        name=name, dim=int(dim), seed=int(seed),
        description=f"{n} UAVs on a generated {layout}{' in 3-D' if dim == 3 else ''} "
                    "(UAV 0 malicious), gains of "
                    f"{Path(base_scenario_path).name}")
    if duration_s is not None:
        if not duration_s > 0:
            raise ScenarioError(f"--duration: must be > 0, got {duration_s:g}")
        data["scenario"]["duration_s"] = float(duration_s)
    ids = MALICIOUS_ID if malicious == 1 else list(range(malicious))
    first_l2 = 1 if malicious == 1 else malicious
    data["swarm"].update(n_agents=n, malicious=ids,
                         layer2=list(range(first_l2, first_l2 + n_l2)))
    data["initial"]["positions_m"] = None  # written row by row by toml_text
    if perturb or rotate:
        data["initial"].update(layer2_perturb=float(perturb), layer2_rotate=bool(rotate))
    command = command or default_command(n, dim, malicious, layout, seed,
                                         base_scenario_path, spacing_m, duration_s, None,
                                         n_layer2, perturb, rotate)
    if malicious > 1:
        data["scenario"]["description"] = (
            f"{n} UAVs on a generated {layout}{' in 3-D' if dim == 3 else ''} (UAVs "
            f"0-{malicious - 1} malicious), gains of "
            f"{Path(base_scenario_path).name}")
        header = _header_several(command, n, dim, malicious, layout, spacing,
                                 base_scenario_path)
    else:
        header = _header(command, n, dim, layout, spacing, n_l2, base_scenario_path)
    text = toml_text(data, header, pos, roles)
    _check(text, name)
    return text


def _header_several(command, n, dim, k, layout, spacing, base) -> str:
    per = l2_per_group(dim)
    shape = " on a regular octahedron" if dim == 3 else ""
    return (f"# Generated: {command}\n"
            f"# {n} UAVs, {layout} layout{' in 3-D' if dim == 3 else ''}, Layer-3 spacing "
            f"{spacing:.3f} m; UAVs 0-{k - 1} "
            f"malicious, each with its own Layer 2\n# of {per}{shape} (UAVs {k}-"
            f"{k + per - 1} around UAV 0, the next {per} around UAV 1, "
            "...), 2 (R + margin) apart on the x axis.\n"
            f"# Every other value is copied from {base} (see its comments for the reasons);"
            "\n# [malicious] holds for every malicious agent unless a [malicious.<id>] table "
            "is added.\n# Initial positions checked against Assumptions 2-4 when written, and "
            "no normal UAV within R\n# of two malicious agents, no malicious agent within R "
            "of another.")


def _header(command, n, dim, layout, spacing, n_l2, base_scenario_path) -> str:
    return (f"# Generated: {command}\n"
              f"# {n} UAVs, {layout} layout, Layer-3 spacing {spacing:.3f} m; UAV 0 malicious,"
              f" Layer 2 = UAVs 1-{n_l2}{_LAYER2_SHAPE.get((dim, n_l2), '')}.\n"
              f"# Every other value is copied from {base_scenario_path} (see its comments"
              " for the reasons).\n"
              "# Initial positions checked against Assumptions 2-4 when written"
              + (";\n# in 3-D also UAV 0 strictly inside the hull of Layer 2 with a positive "
                 "stiffness there,\n# and the desired cage's members pairwise within R."
                 if dim == 3 else "."))


def _check(text: str, src: str) -> None:
    """Parse ``text`` back and check its initial state (Assumptions 2-4, Layer 2 list)."""
    from cosim.config.initial import initial_state
    from cosim.config.scenario import parse_scenario

    sc = parse_scenario(text, src)
    try:
        init = initial_state(sc, sc["scenario"]["seed"])
    except ScenarioError as exc:
        msg = str(exc).split(" (pass --allow")[0]
        raise ScenarioError(f"the generated layout cannot satisfy the assumptions: {msg}; "
                            "try another --spacing or --layout") from None
    if sc.dim == 3:
        _check_3d(sc, init.pos_m)


def _check_3d(sc, pos_m: np.ndarray) -> None:
    """3-D: each malicious agent strictly inside the hull of its Layer 2 (the Layer-2 UAVs
    within R of it) at its start, with a positive stiffness there in every direction (a
    minimum of its repulsion, not a saddle: controllers.balance.stiffness), and the
    desired cage's members pairwise within R (hat-V of (b3) is finite only there)."""
    from controllers.balance import stiffness
    from controllers.cage3d import make_cage_3d

    from cosim.measure.metrics import malicious_in_hull

    every_l2 = np.asarray(sc["swarm"]["layer2"])
    for agent in sc.malicious_agents():
        i_f = agent.id
        near = np.linalg.norm(pos_m[every_l2] - pos_m[i_f], axis=1) < sc.R_m
        l2 = [int(j) for j in every_l2[near]]
        if not malicious_in_hull(pos_m, i_f, l2):
            raise ScenarioError(f"the generated layout cannot hold UAV {i_f} in 3-D: it is not "
                                f"strictly inside the convex hull of its Layer 2 {l2}")
        k = stiffness(pos_m[i_f], pos_m[l2], sc.R_m, sc["swarm"]["potential_E"],
                              agent.gains.k_a, agent.gains.k_r)
        if not k.min() > 0.0:
            raise ScenarioError(f"the generated layout cannot hold UAV {i_f} in 3-D: its start "
                                f"is a saddle of its repulsion (stiffness {k.min():.3g} "
                                "1/s^2)")
        try:
            make_cage_3d(pos_m, i_f, l2, sc["layer2"]["cage_radius_m"], R_m=sc.R_m)
        except ValueError as exc:
            raise ScenarioError(f"--from: [layer2].cage_radius_m: {exc}") from None

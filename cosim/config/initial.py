"""The initial state of a scenario: positions from the file, seeded speeds and headings."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.layers import check_assumptions, layer_conflicts
from controllers.potentials import barrier_stiffness, pair_stiffness, stiff_band_start
from controllers.balance import NoBalancePoint, balance_point, not_at_rest

from cosim.errors import ScenarioError
from cosim.config.scenario import Scenario

__all__ = ["InitialState", "initial_state", "perturb_layer2"]

#: the stream of numpy.random.default_rng([seed, _CAGE_STREAM]) that perturbs Layer 2, apart
#: from the speeds' and headings' default_rng(seed)
_CAGE_STREAM = 29


@dataclass
class InitialState:
    """pos_m, vel_mps: (N, dim) ENU; speed_mps, heading_rad: (N,); violations: list of str."""

    pos_m: np.ndarray
    vel_mps: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    violations: list[str]


def perturb_layer2(pos_m: np.ndarray, i_f: int, members, fraction: float, rotate: bool,
                   rng: np.random.Generator) -> np.ndarray:
    """An irregular cage: ``members``' offsets from ``i_f`` turned and perturbed.

    Each member's offset :math:`y_j = x_j - x_{i_f}` becomes :math:`Q y_j + f |y_j| u_j`:
    Q a rotation drawn uniformly (the identity unless ``rotate``; a uniform angle in 2-D,
    scipy's uniform random rotation in 3-D), :math:`u_j` a direction uniform on the circle
    or sphere, f = ``fraction``. ``pos_m`` (N, m), m; returns a copy.
    """
    from scipy.spatial.transform import Rotation

    pos = np.array(pos_m, dtype=float)
    members = [int(j) for j in members]
    y = pos[members] - pos[i_f]
    m = pos.shape[1]
    if rotate:
        if m == 2:
            a = rng.uniform(0.0, 2.0 * np.pi)
            q = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        else:
            q = Rotation.random(random_state=rng).as_matrix()
        y = y @ q.T
    u = rng.normal(size=y.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos[members] = pos[i_f] + y + fraction * np.linalg.norm(y, axis=1, keepdims=True) * u
    return pos


def _irregular_cages(sc: Scenario, pos: np.ndarray, ids, seed: int) -> np.ndarray:
    """[initial].layer2_perturb / layer2_rotate applied to each malicious agent's
    neighbours at t = 0 (the given positions), in id order, from one seeded stream."""
    ini = sc["initial"]
    if not ini["layer2_perturb"] and not ini["layer2_rotate"]:
        return pos
    rng = np.random.default_rng([seed, _CAGE_STREAM])
    given = pos.copy()
    for i_f in ids:
        d = np.linalg.norm(given - given[i_f], axis=1)
        members = [j for j in range(sc.n) if j not in ids and d[j] < sc.R_m]
        pos = perturb_layer2(pos, i_f, members, ini["layer2_perturb"], ini["layer2_rotate"],
                             rng)
    return pos


#: the stability limit of semi-implicit Euler for an oscillation omega: omega dt < 2
OMEGA_DT_LIMIT = 2.0
#: up to this many agents :func:`unresolved_pairs` looks at every pair
_DENSE_PAIRS_UP_TO = 300


def unresolved_pairs(pos_m: np.ndarray, malicious, R_m: float, E: float,
                     dt_s: float) -> list[str]:
    """Pairs of normal agents that start so close to R that the step cannot integrate them.

    Near R the attraction of (E1) is steep (V = E at R): two neighbours r apart oscillate
    about each other at :math:`\\omega = \\sqrt{2 V''(r)}`
    (:func:`controllers.potentials.pair_stiffness`), and semi-implicit Euler at step dt
    is unstable for :math:`\\omega\\, dt \\ge 2`: such a pair is flung together at
    up to 1e4-1e5 m/s^2 in its first steps (continuous time would hold it: it is the
    sampled integration that fails). One sentence for the worst such pair, or none.
    It holds for a plant that integrates the command itself (the ideal one, which
    cosim.run checks with it); an aircraft's flight computer limits the command.
    ``pos_m`` (N, m), m.
    """
    normal = np.ones(len(pos_m), dtype=bool)
    normal[np.atleast_1d(np.asarray(malicious, dtype=np.intp))] = False
    if len(pos_m) > _DENSE_PAIRS_UP_TO:   # O(N k) from a k-d tree, not an (N, N) matrix
        from scipy.spatial import cKDTree

        pairs = cKDTree(pos_m).query_pairs(R_m, output_type="ndarray")
        iu, ju = pairs[:, 0], pairs[:, 1]
    else:                                 # (importing scipy.spatial costs ~0.1-0.2 s)
        iu, ju = np.triu_indices(len(pos_m), 1)
    r = np.linalg.norm(pos_m[iu] - pos_m[ju], axis=1)
    keep = (r < R_m) & normal[iu] & normal[ju]
    if not keep.any():
        return []
    iu, ju, r = iu[keep], ju[keep], r[keep]
    omega_dt = np.sqrt(2.0 * np.maximum(pair_stiffness(r, R_m, E), 0.0)) * dt_s
    k = int(np.argmax(omega_dt))
    if omega_dt[k] < OMEGA_DT_LIMIT:
        return []
    start = stiff_band_start(R_m, E, dt_s, OMEGA_DT_LIMIT)
    n_bad = int(np.sum(omega_dt >= OMEGA_DT_LIMIT))
    return [f"UAVs {iu[k]} and {ju[k]} start {r[k]:.3f} m apart, {R_m - r[k]:.3g} m inside "
            f"R = {R_m:g} m, where the attraction of (E1) is too stiff for the step: "
            f"omega*dt = {omega_dt[k]:.3g} >= {OMEGA_DT_LIMIT:g} at {1.0 / dt_s:g} Hz "
            f"({n_bad} such pair(s)); start every pair of neighbours below {start:.3f} m"]


def unresolved_barrier(pos_m: np.ndarray, malicious, R_m: float, rho_m: float,
                       weight: float, dt_s: float) -> list[str]:
    """Layer-3 agents that start in a malicious agent's barrier (``[layer3].guard =
    "barrier"``) so close to its sensing disc that the step cannot integrate them.

    The barrier W is unbounded at R (:func:`controllers.potentials.barrier_potential`);
    an agent at d oscillates in it at :math:`\\omega = \\sqrt{W''(d)}`, and semi-implicit
    Euler is unstable for :math:`\\omega\\, dt \\ge 2`. Measured: paper_13uav's Layer 2
    turned and 30 % off regular (seed 46) left UAV 11 0.0316 m outside R (omega dt =
    2.015): its first command was 1.6e4 m/s^2 and the swarm diverged at 0.37 s; started
    1.3e-5 m farther out the same run was contained. Past the limit rounding decides.
    Layer 3 = the normal agents within R of no malicious agent. One sentence for the worst
    such agent, or none. ``pos_m`` (N, m), m; ``rho_m`` the barrier's outer radius R +
    ``[layer3].guard_width_m``.
    """
    ids = np.atleast_1d(np.asarray(malicious, dtype=np.intp))
    d = np.linalg.norm(pos_m[:, None, :] - pos_m[None, ids, :], axis=2)    # (N, M)
    layer3 = (d >= R_m).all(axis=1)
    layer3[ids] = False
    if not layer3.any():
        return []
    d3 = d[layer3]
    omega_dt = np.sqrt(np.minimum(barrier_stiffness(d3, R_m, rho_m, weight), 1e300)) * dt_s
    k, m = np.unravel_index(int(np.argmax(omega_dt)), omega_dt.shape)
    if omega_dt[k, m] < OMEGA_DT_LIMIT:
        return []
    # the distance outside R below which omega dt >= the limit: 2 w a^2 dt^2 / s^3 = limit^2
    s_min = (2.0 * weight * (rho_m - R_m) ** 2 * dt_s**2 / OMEGA_DT_LIMIT**2) ** (1.0 / 3.0)
    agent, i_f, dk = int(np.flatnonzero(layer3)[k]), int(ids[m]), float(d3[k, m])
    n_bad = int(np.sum(omega_dt >= OMEGA_DT_LIMIT))
    return [f"Layer-3 UAV {agent} starts {dk:.4f} m from malicious agent {i_f}, "
            f"{dk - R_m:.3g} m outside its sensing disc (R = {R_m:g} m), where the barrier of "
            f"[layer3].guard is too stiff for the step: omega*dt = {omega_dt[k, m]:.3g} >= "
            f"{OMEGA_DT_LIMIT:g} at {1.0 / dt_s:g} Hz ({n_bad} such UAV(s)); start Layer 3 "
            f"beyond {R_m + s_min:.4f} m from it"]


def _start_cage_at_rest(sc: Scenario, pos: np.ndarray, agents) -> list[str]:
    """[layer2].shape = "start" holds each cage at its start, which contains a malicious
    agent only if it is at rest there (a balance point among its neighbours)."""
    if sc["layer2"] is None or sc["layer2"]["shape"] != "start":
        return []
    out = []
    for a in agents:
        d = np.linalg.norm(pos - pos[a.id], axis=1)
        nbrs = [j for j in range(sc.n) if j != a.id and d[j] < sc.R_m]
        why = not_at_rest(pos[a.id], pos[nbrs], sc.R_m, sc["swarm"]["potential_E"], a.gains)
        if why is not None:
            out.append(f"[layer2].shape = \"start\": malicious agent {a.id} is not at rest at "
                       f"its start ({why}); start it at its balance point "
                       "([initial].malicious_position = \"balance\")")
    return out


def initial_state(sc: Scenario, seed: int, allow_violations: bool = False) -> InitialState:
    """Build the initial state and check Assumptions 2-4.

    Speeds and headings are drawn uniformly from the scenario's ranges with
    ``numpy.random.default_rng(seed)`` (speeds first, then headings), flight-path
    angle 0, so the same seed gives the same state.

    Raises
    ------
    ScenarioError naming the assumption and agents, unless ``allow_violations``.
    """
    ini, sw = sc["initial"], sc["swarm"]
    pos = sc.positions_m()
    agents = sc.malicious_agents()
    ids = [a.id for a in agents]
    R = sc.R_m
    pos = _irregular_cages(sc, pos, ids, seed)
    unbalanced = []
    if ini["malicious_position"] == "balance":
        for a in agents:
            d = np.linalg.norm(pos - pos[a.id], axis=1)
            nbrs = [j for j in range(sc.n) if j != a.id and d[j] < R]
            if len(nbrs) >= 2:   # fewer: Assumption 3's violation says so below
                try:
                    pos[a.id] = balance_point(pos, a.id, nbrs, R, sw["potential_E"],
                                              a.gains).x_m
                except NoBalancePoint as exc:   # stays at its given position
                    unbalanced.append(f"[initial].malicious_position = \"balance\": {exc}")
    rng = np.random.default_rng(seed)
    lo, hi = ini["speed_range_mps"]
    speed = rng.uniform(lo, hi, sc.n)
    lo, hi = ini["heading_range_rad"]
    heading = rng.uniform(lo, hi, sc.n)
    vel = np.zeros_like(pos)
    vel[:, 0] = speed * np.cos(heading)
    vel[:, 1] = speed * np.sin(heading)
    if len(ids) > 1:
        conflicts = layer_conflicts(pos, ids, R)
        if conflicts:   # not an assumption to waive: the layers are undefined
            raise ScenarioError(f"{sc.path}: [swarm].malicious: " + "; ".join(conflicts))
    unbalanced += _start_cage_at_rest(sc, pos, agents)
    violations = unbalanced + check_assumptions(pos, ids[0] if len(ids) == 1 else ids, R)
    expected = sw["layer2"]
    if expected is not None:
        actual = set()
        for i_f in ids:
            d = np.linalg.norm(pos - pos[i_f], axis=1)
            actual |= {j for j in range(sc.n) if j not in ids and d[j] < R}
        actual = sorted(actual)
        if sorted(expected) != actual:
            who = f"agent {ids[0]}" if len(ids) == 1 else f"agents {ids}"
            violations.append(f"[swarm].layer2 lists {sorted(expected)} but the neighbours of "
                              f"{who} at t = 0 are {actual}")
    if violations and not allow_violations:
        raise ScenarioError(f"{sc.path}: " + "; ".join(violations)
                            + " (pass --allow-assumption-violations to run it anyway)")
    return InitialState(pos, vel, speed, heading, violations)

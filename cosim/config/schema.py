"""The scenario schema: every section's keys with their types, defaults and ranges.

:data:`SCHEMA` holds one :class:`Key` per ``[section].key`` (the sections of the network
and of its impairment take their defaults from :mod:`cosim.net`, where they act);
:func:`check_value` checks one value against its key, and :func:`validate` a whole file's
tables, filling in the defaults. :mod:`cosim.config.scenario` builds the :class:`Scenario`
on it; :mod:`cosim.config.reference` documents it (``cosim keys``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from controllers.detect import DetectConfig
from controllers.registry import law_names

from cosim.errors import ScenarioError
from cosim.net.impair import LINK_CLASSES, impair_default
from cosim.net.options import CLOCK_NAMES, net_default
from cosim.plants.registry import plant_names

__all__ = [
    "IMPAIR_SCHEMA",
    "NUM",
    "OPTIONAL_SECTIONS",
    "REQ",
    "SCHEMA",
    "Key",
    "RegistryNames",
    "check_impair_table",
    "check_value",
    "defaults",
    "validate",
    "validate_table",
]

NUM = (int, float)
REQ = object()  # marks a required key


@dataclass(frozen=True)
class Key:
    """One scenario key: its type, default, allowed values and range.

    ``types``: the Python type(s) of the TOML value (``NUM`` = int or float, never bool).
    ``default``: the value when the key is absent (``REQ``: required; None: unset).
    ``allowed``: the only values accepted (strings of a choice), or None.
    ``lo``/``hi``: bounds of a number, or of every number inside a list; ``lo_open`` /
    ``hi_open`` make them strict (``lo < x``). ``finite``: NaN and +-inf are refused
    (for a number and for every number inside a list).
    ``shape``: for a list of numbers, its shape: a tuple of ints, or of ``"n"`` (the
    scenario's n_agents) and ``"dim"``; None for a list checked elsewhere.
    ``item``: the type of a list's items (``NUM``, int or str).

    Iterating a Key gives ``(types, default, allowed)``, the triple older readers unpack.
    """

    types: Any
    default: Any = REQ
    allowed: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    finite: bool = True
    shape: tuple | None = None
    item: Any = None

    def __iter__(self):
        return iter((self.types, self.default, self.allowed))

    def range_text(self) -> str:
        """The range as a reader writes it, e.g. ``> 0`` or ``in [0, 65535]``."""
        lo_op = ">" if self.lo_open else ">="
        hi_op = "<" if self.hi_open else "<="
        if self.lo is not None and self.hi is not None:
            return (f"in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}"
                    f"{')' if self.hi_open else ']'}")
        if self.lo is not None:
            return f"{lo_op} {self.lo:g}"
        if self.hi is not None:
            return f"{hi_op} {self.hi:g}"
        return ""


def _pos(default=REQ, **kw) -> Key:
    """A finite number > 0."""
    return Key(NUM, default, lo=0.0, lo_open=True, **kw)


def _vec(shape, default=REQ, **kw) -> Key:
    """A list of finite numbers of the given shape."""
    return Key(list, default, shape=shape, item=NUM, **kw)



class RegistryNames:
    """The names a registry holds, read each time a value is checked, so that a law or a
    plant registered after this module was imported is accepted too."""

    def __init__(self, names):
        self._names = names

    def __iter__(self):
        return iter(self._names())

    def __contains__(self, value) -> bool:
        return value in self._names()

    def __len__(self) -> int:
        return len(self._names())

    def __repr__(self) -> str:
        return repr(tuple(self._names()))


# section -> key -> Key. Ranges that depend on other keys are checked in _cross_checks
# (malicious < n_agents, edge_add_radius_m <= R, cage_radius_m < R, alpha_max >= alpha0,
# output_rate_hz divides control_rate_hz, duration at least one control period, [net]).
SCHEMA: dict[str, dict[str, Key]] = {
    "scenario": {
        "name": Key(str, REQ),
        "description": Key(str, ""),
        "dim": Key(int, 2, (2, 3)),
        # one control period .. ~28 h of simulated time (the telemetry is kept in memory)
        "duration_s": _pos(hi=1.0e5),
        "seed": Key(int, 0, lo=0),
    },
    "swarm": {
        "n_agents": Key(int, REQ, lo=2, hi=10000),
        # one id, or a list of distinct ids (each its own Layer 2, [malicious.<id>] gains)
        "malicious": Key((int, list), REQ, item=int, lo=0),
        "layer2": Key(list, None, item=int, lo=0),
        "sensing_radius_m": _pos(),
        "edge_add_radius_m": _pos(None),
        "potential_E": _pos(),
        # 3-D only: each normal agent's u_z -= k v_z, 1/s (controllers.vertical); unset: off
        "climb_damping_per_s": _pos(None),
    },
    "initial": {
        "positions_m": _vec(("n", "dim")),
        "malicious_position": Key(str, "given", ("given", "balance")),
        "speed_range_mps": _vec((2,), lo=0.0),
        "heading_range_rad": _vec((2,)),
        "altitude_m": Key(NUM, 100.0, lo=0.0, hi=20000.0),
        # the geodetic origin of the local ENU frame (WGS-84): the JSBSim plant's reference
        # point (cosim.flight.frames) and the MAVLink viewer output's (cosim.net.viewer)
        "origin_lat_deg": Key(NUM, 45.5, lo=-85.0, hi=85.0),
        "origin_lon_deg": Key(NUM, 0.0, lo=-180.0, hi=180.0),
        "origin_alt_m": Key(NUM, 0.0, lo=-500.0, hi=9000.0),
        # an irregular cage for studies (cosim.config.initial.perturb_layer2, seeded by the run's
        # seed): each malicious agent's initial neighbours moved by this fraction of their
        # distance to it, in a random direction; layer2_rotate turns them about it at random
        "layer2_perturb": Key(NUM, 0.0, lo=0.0, hi=1.0, hi_open=True),
        "layer2_rotate": Key(bool, False),
    },
    # Assumption 1 bounds |k| only: any finite gain
    "malicious": {
        "k_v": Key(NUM, REQ),
        "k_a": Key(NUM, REQ),
        "k_r": Key(NUM, REQ),
        # steps of the gains: [{t_s = 20.0, k_v = .., k_a = .., k_r = ..}, ...], t_s
        # increasing; k_v/k_a/k_r above until the first (Scenario.gains_schedule); an entry
        # with agent = ID moves the role to that agent (Scenario.role_schedule)
        "schedule": Key(list, None),
        # [malicious.<id>] tables: the same keys for one of several malicious agents, each
        # falling back to the values above (Scenario.malicious_agents)
    },
    "layer2": {
        "kappa_v": _pos(),
        "kappa_x": _pos(),
        "cage_radius_m": _pos(),
        "H_bar": Key((str, int, float), "auto", lo=0.0, lo_open=True),   # "auto" or > 0
        "imath": _pos(1.0),
        "sum_over": Key(str, "V_g", ("V_g", "V_l")),
        # the desired cage: "regular" (Lemma 1, the paper's) or "start" (the members'
        # offsets at t = 0, the malicious agent at rest there: docs/generality.md)
        "shape": Key(str, "regular", ("regular", "start")),
    },
    "estimator": {
        "filter_gain_a": _pos(),
        "gamma_diag": _vec((3,), None, lo=0.0, lo_open=True),
        "gamma_matrix": _vec((3, 3), None),
        "k_hat0": _vec((3,)),
        "k_bound": _vec((3,), lo=0.0, lo_open=True),
        "sign": Key(str, "proof", ("proof", "printed")),
        # sigma-modification of (estimate): - sigma Gamma (k_hat - k_hat0), 1/s; 0: none
        "leakage_per_s": Key(NUM, 0.0, lo=0.0),
    },
    "layer3": {
        "gamma_kp": Key(NUM, REQ, lo=0.0),
        "alpha0": Key(NUM, 0.0, lo=0.0),
        "switch": Key(str, "sat", ("sat", "sign", "sat-sampled")),
        "switch_width_mps": _pos(0.05),
        # projection of the adaptive gains of (u3): alpha_kp <= alpha_max_mps2; unset: unbounded
        "alpha_max_mps2": Key(NUM, None),                 # >= alpha0 (_cross_checks)
        "guard": Key(str, "none", ("none", "barrier")),
        "guard_width_m": _pos(4.0),
        "guard_weight": Key(NUM, 1.0, lo=0.0),
        # (u3)'s pair terms weighted by 2 ref / (|N_k(0)| + |N_p(0)|); unset: unweighted
        "degree_normalised_ref": _pos(None),
    },
    # the W-MSR baseline (--controller wmsr, controllers/wmsr.py): each normal agent trims
    # the F largest and F smallest neighbour velocities per component
    "wmsr": {
        "F": Key(int, 1, lo=0),
    },
    # the residual detector of --controller paper-detect (controllers/detect.py): an agent is
    # flagged when |its measured acceleration - the law's prediction| stays above
    # threshold_mps2 for hold_s; the defaults are measured (docs/results.md, "Detection...")
    "detect": {
        "threshold_mps2": _pos(DetectConfig.threshold_mps2),
        "hold_s": _pos(DetectConfig.hold_s, hi=1.0e5),
        # the flight computers' command limit the prediction applies, m/s^2; unset: on an
        # aircraft plant [flight].accel_limit_mps2, on the ideal plant none (cosim.run)
        "command_limit_mps2": _pos(None),
    },
    "sim": {
        "control_rate_hz": Key(int, REQ, lo=1, hi=100000),
        "output_rate_hz": Key(int, 50, lo=1, hi=100000),
        "controller": Key(str, "paper", RegistryNames(law_names)),
        "plant": Key(str, "ideal", RegistryNames(plant_names)),
        # control delay, in control periods: the set-point computed from the state sampled
        # at step n is applied from step n + delay_steps (in process only; cosim.loop.delay)
        "delay_steps": Key(int, 0, lo=0, hi=1000),
        # set-point loss, in process (cosim.loop.loss): each UAV's set-point of a period lost with
        # probability setpoint_loss; Gilbert-Elliott bursts of this mean length (periods;
        # unset: Bernoulli); the last one held while at most setpoint_hold_ms old (as the UDP
        # plant's [net].hold_ms), then zero acceleration
        "setpoint_loss": Key(NUM, 0.0, lo=0.0, hi=1.0, hi_open=True),   # 0 <= p < 1
        "setpoint_loss_burst_periods": Key(NUM, None, lo=1.0),
        "setpoint_hold_ms": _pos(net_default("hold_ms")),
    },
    "outcome": {
        "containment_tol_m": _pos(0.1),
        "velocity_spread_tol_mps": _pos(0.05),
        "collision_distance_m": Key(NUM, 1.0, lo=0.0),
        # finite and below 1e6 m/s: a higher one would leave only the non-finite check
        "divergence_speed_mps": _pos(1.0e4, hi=1.0e6),
        # aircraft plants: largest |altitude - initial altitude| allowed over the run, m;
        # None: not checked (the ideal plant has no altitude)
        "altitude_tol_m": _pos(None),
        # runaway: the normal agents' group speed at the end above this many times their
        # mean initial speed, or below its inverse (Theorem 1 fixes no common velocity;
        # cosim.measure.metrics)
        "runaway_speed_ratio": Key(NUM, 1.5, lo=1.0, lo_open=True),
    },
    "flight": {
        "aircraft": Key(str, "aerosonde_uav"),
        # point-mass / FBL parameter TOML, relative to the scenario file; default
        # aircraft/<aircraft>/params.toml (cosim.plants.flight.params_path)
        "params": Key(str, None),
        # flight computer's limit on |commanded acceleration|, m/s^2 (CommandLimiter)
        "accel_limit_mps2": _pos(None),
        "physics_rate_hz": Key(int, 120, lo=1, hi=100000),
        "wind_ne_mps": _vec((2,), None),
        "turbulence": Key(str, "none", ("none", "light", "moderate", "severe")),
    },
    # --transport udp (cosim.net): where the processes are; the command line overrides each
    # key. Ports: router on base_port B, plant i on B+1+i, controller i on B+1+N+i.
    # Ranges that depend on n_agents (the port block, the host lists) are _check_net's.
    "net": {
        # the orchestrator's router: the address it binds and the others send to
        "host": Key(str, net_default("host")),
        "base_port": Key(int, net_default("base_port")),  # B .. B + 2N within 1024..65535
        # where plant i / controller i binds and is reached: one host for all or a list of N
        "plant_hosts": Key((str, list), None),           # default: host
        "controller_hosts": Key((str, list), None),      # default: host
        "clock": Key(str, net_default("clock"), CLOCK_NAMES),
        "hold_ms": _pos(net_default("hold_ms")),         # realtime: hold a late set-point
        "telemetry_out": Key(str, None),                 # "HOST:PORT" for a MAVLink viewer
        # lock step: UAVs per plant process and per controller process (cosim.net.host)
        "uavs_per_process": Key(int, net_default("uavs_per_process"), lo=1, hi=10000),
        # [net.impair]: the seeded network impairment (IMPAIR_SCHEMA, check_impair_table)
        "impair": Key(dict, None),
    },
}
OPTIONAL_SECTIONS = {"layer2", "estimator", "layer3", "wmsr", "outcome", "flight", "net",
                     "detect"}


def _prob(default=0.0, **kw) -> Key:
    """A probability per datagram in [0, 1) (1 would lose or corrupt every datagram)."""
    return Key(NUM, default, lo=0.0, hi=1.0, hi_open=True, **kw)


# [net.impair] (and each link class's [net.impair.states|setpoints|relay], which overrides
# the keys it sets): the network impairment of a UDP run, cosim.net.impair. Delays in ms.
IMPAIR_SCHEMA: dict[str, Key] = {
    "loss": _prob(impair_default("loss")),                # Bernoulli loss
    "dup": _prob(impair_default("dup")),                  # a second copy delivered
    "reorder": _prob(impair_default("reorder")),          # held reorder_ms longer
    "reorder_ms": Key(NUM, impair_default("reorder_ms"), lo=0.0),
    "delay_ms": Key(NUM, impair_default("delay_ms"), lo=0.0),
    "jitter_ms": Key(NUM, impair_default("jitter_ms"), lo=0.0),   # uniform +-jitter_ms
    "corrupt": _prob(impair_default("corrupt")),          # one bit flipped
    # Gilbert-Elliott loss: transitions good -> bad, bad -> good per datagram, the loss
    # probability in each state (both ge_p_gb and ge_p_bg, or neither)
    "ge_p_gb": _prob(impair_default("ge_p_gb")),
    "ge_p_bg": Key(NUM, impair_default("ge_p_bg"), lo=0.0, lo_open=True, hi=1.0),
    "ge_loss_good": _prob(impair_default("ge_loss_good")),
    "ge_loss_bad": Key(NUM, impair_default("ge_loss_bad"), lo=0.0, hi=1.0),
}


def _impair_keys(where: str, table: dict, classes: bool) -> None:
    """Refuse an unknown key of ``[net.impair]`` (``where``), naming the known ones."""
    known = list(IMPAIR_SCHEMA) + (list(LINK_CLASSES) if classes else [])
    for key in table:
        if key not in known:
            raise ScenarioError(f"{where}.{key}: unknown key (known: {', '.join(known)})")


def check_impair_table(src: str, table: Any) -> dict[str, Any]:
    """``[net.impair]`` checked against :data:`IMPAIR_SCHEMA`: every key with its default
    filled in, and each link class's subtable (:data:`cosim.net.impair.LINK_CLASSES`)
    with the keys it sets. ``src`` starts each error (``"paper.toml: "``, ``"--impair: "``),
    which then names ``[net.impair].key`` or ``[net.impair.<class>].key``."""
    where = f"{src}[net.impair]"
    if not isinstance(table, dict):
        raise ScenarioError(f"{where}: expected a table, got {type(table).__name__} {table!r}")
    _impair_keys(where, table, classes=True)
    out: dict[str, Any] = {}
    for key, k in IMPAIR_SCHEMA.items():
        v = table.get(key)  # None (from Python): unset
        out[key] = k.default if v is None else check_value(f"{where}.{key}", v, k)
    for cls in LINK_CLASSES:
        sub, w = table.get(cls), f"{src}[net.impair.{cls}]"
        sub = {} if sub is None else sub
        if not isinstance(sub, dict):
            raise ScenarioError(f"{where}.{cls}: expected a table, got "
                                f"{type(sub).__name__} {sub!r}")
        _impair_keys(w, sub, classes=False)
        out[cls] = {key: check_value(f"{w}.{key}", v, IMPAIR_SCHEMA[key])
                    for key, v in sub.items() if v is not None}
        merged = {**out, **out[cls]}
        if (merged["ge_p_gb"] is None) != (merged["ge_p_bg"] is None):
            raise ScenarioError(f"{w if sub else where}: ge_p_gb and ge_p_bg go together "
                                f"(the Gilbert-Elliott channel): give both or neither")
    return out


def defaults(section: str) -> dict[str, Any]:
    """Every key of ``section`` with its default (REQ keys as None)."""
    return {k: (None if spec.default is REQ else spec.default)
            for k, spec in SCHEMA[section].items()}


def _type_name(t) -> str:
    if t is NUM:
        return "a number"
    if isinstance(t, tuple):
        return " or ".join(_type_name(x) for x in t)
    return {str: "a string", int: "an integer", list: "a list", float: "a number",
            dict: "a table", bool: "true or false"}[t]


def _is(value, types) -> bool:
    """isinstance, except that a bool is never a number."""
    if isinstance(value, bool):
        return bool in (types if isinstance(types, tuple) else (types,))
    return isinstance(value, types)


def _check_number(where: str, x, spec: Key) -> None:
    """Finiteness and range of one number (``where`` names it)."""
    if spec.finite and not math.isfinite(x):
        raise ScenarioError(f"{where} must be finite, got {x!r}")
    lo_bad = spec.lo is not None and (x <= spec.lo if spec.lo_open else x < spec.lo)
    hi_bad = spec.hi is not None and (x >= spec.hi if spec.hi_open else x > spec.hi)
    if lo_bad or hi_bad:
        raise ScenarioError(f"{where} must be {spec.range_text()}, got {x!r}")


def _check_list(where: str, value: list, spec: Key) -> list:
    """Items of a list: their type, finiteness and range; the shape when fixed."""
    if spec.item is None:
        return value
    flat: list[tuple[str, Any]] = []
    rows = value if spec.shape is not None and len(spec.shape) == 2 else None
    if rows is not None:
        for r, row in enumerate(rows):
            if not isinstance(row, list):
                raise ScenarioError(f"{where}[{r}]: expected a list of numbers, got "
                                    f"{type(row).__name__} {row!r}")
            flat += [(f"{where}[{r}][{c}]", x) for c, x in enumerate(row)]
    else:
        flat = [(f"{where}[{i}]", x) for i, x in enumerate(value)]
    for w, x in flat:
        if not _is(x, spec.item):
            raise ScenarioError(f"{w}: expected {_type_name(spec.item)}, got "
                                f"{type(x).__name__} {x!r}")
        if spec.item is NUM or spec.item is int:
            _check_number(w, x, spec)
    if spec.item is NUM:
        if rows is not None:
            return [[float(x) for x in row] for row in rows]
        return [float(x) for x in value]
    return value


def check_value(where: str, value: Any, spec: Key) -> Any:
    """``value`` checked against ``spec`` (type, allowed values, range, finiteness).

    Returns the value (numbers as float where the key is a number). Raises
    ScenarioError with ``where`` (e.g. ``"paper.toml: [swarm].potential_E"``) first.
    """
    types, allowed = spec.types, spec.allowed
    if not _is(value, types):
        raise ScenarioError(f"{where}: expected {_type_name(types)}, got "
                            f"{type(value).__name__} {value!r}")
    if allowed is not None and value not in allowed:
        raise ScenarioError(f"{where}: must be one of {', '.join(map(repr, allowed))}, "
                            f"got {value!r}")
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return _check_list(where, value, spec)
    if isinstance(value, (int, float)):
        _check_number(where, value, spec)
        return float(value) if types is NUM or float in (
            types if isinstance(types, tuple) else (types,)) else value
    return value


def validate(raw: dict, src: str) -> dict[str, dict[str, Any]]:
    """Every section of SCHEMA, checked and with defaults filled in (None for an
    absent optional section)."""
    _check_sections(raw, src)
    out: dict[str, dict[str, Any]] = {}
    for section, spec in SCHEMA.items():
        table = raw.get(section)
        if table is None:
            if section not in OPTIONAL_SECTIONS:
                raise ScenarioError(f"{src}: missing section [{section}]")
            out[section] = None
            continue
        if section == "malicious":   # [malicious.<id>] tables: Scenario.malicious_agents
            table = {k: v for k, v in table.items() if not isinstance(v, dict)}
        out[section] = validate_table(src, section, spec, table)
    return out


def _check_sections(raw: dict, src: str) -> None:
    """Refuse an unknown section or one that is not a table."""
    for section in raw:
        if section not in SCHEMA:
            raise ScenarioError(f"{src}: unknown section [{section}] "
                                f"(known: {', '.join(SCHEMA)})")
        if not isinstance(raw[section], dict):
            raise ScenarioError(f"{src}: [{section}] must be a table")


def validate_table(src: str, section: str, spec: dict[str, Key], table: dict) -> dict[str, Any]:
    """One section's keys checked against ``spec``, defaults filled in."""
    for key in table:
        if key not in spec:
            raise ScenarioError(f"{src}: unknown key [{section}].{key} "
                                f"(known: {', '.join(spec)})")
    vals = {}
    for key, k in spec.items():
        where = f"{src}: [{section}].{key}"
        if key in table:
            vals[key] = check_value(where, table[key], k)
        elif k.default is REQ:
            raise ScenarioError(f"{where}: missing required key")
        else:
            vals[key] = k.default
    return vals

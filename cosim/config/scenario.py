"""Scenario files: TOML, validated on load against a typed schema.

Every error names the file, the ``[section].key`` and what was expected, so a
typo or a wrong type never runs silently. ``load_scenario(path)`` returns a
:class:`Scenario`; its ``flocking_config()`` builds the controllers' constants.
"""
from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.detect import DetectConfig
from controllers.estimator import EstimatorConfig
from controllers.malicious import MaliciousAgent, MaliciousGains
from controllers.registry import law_names
from controllers.swarm import FlockingConfig

from cosim.config.toml import scenario_toml, toml_value
from cosim.errors import ScenarioError
from cosim.net.impair import LINK_CLASSES, impair_default
from cosim.net.options import CLOCK_NAMES, net_default
from cosim.plants.registry import plant_names

__all__ = [
    "SCHEMA",
    "Key",
    "Scenario",
    "apply_overrides",
    "IMPAIR_SCHEMA",
    "check_duration",
    "check_impair_table",
    "check_run_values",
    "check_value",
    "defaults",
    "load_scenario",
    "parse_override",
    "parse_scenario",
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


def _validate(raw: dict, src: str) -> dict[str, dict[str, Any]]:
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
        out[section] = _validate_table(src, section, spec, table)
    return out


def _check_sections(raw: dict, src: str) -> None:
    """Refuse an unknown section or one that is not a table."""
    for section in raw:
        if section not in SCHEMA:
            raise ScenarioError(f"{src}: unknown section [{section}] "
                                f"(known: {', '.join(SCHEMA)})")
        if not isinstance(raw[section], dict):
            raise ScenarioError(f"{src}: [{section}] must be a table")


def _validate_table(src: str, section: str, spec: dict[str, Key], table: dict) -> dict[str, Any]:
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

def _check_shapes(sc: Scenario) -> None:
    """Lists of numbers with a fixed shape ("n" = n_agents, "dim")."""
    for section, spec in SCHEMA.items():
        table = sc.sections.get(section)
        if table is None:
            continue
        for key, k in spec.items():
            if k.shape is None or table.get(key) is None:
                continue
            shape = tuple(sc.n if s == "n" else sc.dim if s == "dim" else s for s in k.shape)
            _vector(sc.path, section, key, table[key],
                    length=shape[0] if len(shape) == 1 else None,
                    rows=shape if len(shape) == 2 else None)


def _vector(src, section, key, value, length=None, rows=None) -> np.ndarray:
    where = f"{src}: [{section}].{key}"
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{where}: expected numbers, got {value!r}") from None
    if length is not None and arr.shape != (length,):
        raise ScenarioError(f"{where}: expected {length} numbers, got shape {arr.shape}")
    if rows is not None and (arr.ndim != 2 or arr.shape[0] != rows[0]
                             or arr.shape[1] != rows[1]):
        raise ScenarioError(f"{where}: expected {rows[0]} rows of {rows[1]} numbers, "
                            f"got shape {arr.shape}")
    return arr


@dataclass
class Scenario:
    """A validated scenario. ``sections`` holds every key with defaults filled in."""

    path: str
    sections: dict[str, dict[str, Any]]
    #: the TOML tables as read (before defaults), what :func:`apply_overrides` edits
    raw: dict = field(default_factory=dict, repr=False)
    #: the ``--set`` overrides applied, as ``section.key=VALUE`` (VALUE in TOML syntax)
    overrides: list[str] = field(default_factory=list)

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    def section(self, name: str) -> dict[str, Any]:
        """``[name]`` with its defaults, also where the file has no such section."""
        table = self.sections[name]
        return defaults(name) if table is None else table

    @property
    def name(self) -> str:
        return self["scenario"]["name"]

    def resolved_toml(self) -> str:
        """The scenario as it runs, as TOML: every section with its defaults filled in
        (the overrides applied), then the ``[malicious.<id>]`` tables, each key resolved.
        :func:`parse_scenario` of it gives the same sections and malicious agents (what
        summary.json keeps as ``scenario_text``, and ``cosim rerun`` runs)."""
        subs = {f"malicious.{i}": t for i, t in sorted(self.malicious_tables().items())}
        return scenario_toml({**self.sections, **subs})

    @property
    def dim(self) -> int:
        return self["scenario"]["dim"]

    @property
    def n(self) -> int:
        return self["swarm"]["n_agents"]

    @property
    def R_m(self) -> float:
        return self["swarm"]["sensing_radius_m"]

    def positions_m(self) -> np.ndarray:
        """(N, dim) initial positions as written in the file, m (ENU)."""
        return _vector(self.path, "initial", "positions_m", self["initial"]["positions_m"],
                       rows=(self.n, self.dim))

    def malicious_ids(self) -> tuple[int, ...]:
        """``[swarm].malicious`` as a tuple of ids (one or several, in the file's order)."""
        ids = self["swarm"]["malicious"]
        return (ids,) if isinstance(ids, int) else tuple(ids)

    def malicious_tables(self) -> dict[int, dict[str, Any]]:
        """The ``[malicious.<id>]`` tables, checked, each key falling back to ``[malicious]``."""
        base = self["malicious"]
        sub = {k: v for k, v in (self.raw.get("malicious") or {}).items() if isinstance(v, dict)}
        ids = self.malicious_ids()
        out = {}
        for key, table in sub.items():
            where = f"{self.path}: [malicious.{key}]"
            if not key.isdigit() or int(key) not in ids:
                raise ScenarioError(f"{where}: {key!r} is not a malicious agent's id "
                                    f"([swarm].malicious = {list(ids)})")
            spec = {k: replace(v, default=base[k]) for k, v in SCHEMA["malicious"].items()}
            out[int(key)] = _validate_table(self.path, f"malicious.{key}", spec, table)
        return out

    def malicious_agents(self) -> tuple[MaliciousAgent, ...]:
        """One :class:`controllers.malicious.MaliciousAgent` per id of ``[swarm].malicious``:
        its ``[malicious.<id>]`` gains and schedule, else ``[malicious]``'s."""
        tables = self.malicious_tables()
        out = []
        for i in self.malicious_ids():
            t = tables.get(i)
            if t is None:
                out.append(MaliciousAgent(i, self._gains(self["malicious"]),
                                          self.gains_schedule(), self.role_schedule()))
            else:
                out.append(MaliciousAgent(i, self._gains(t), self._schedule(
                    t["schedule"], f"malicious.{i}")))
        return tuple(out)

    @staticmethod
    def _gains(table: dict) -> MaliciousGains:
        return MaliciousGains(table["k_v"], table["k_a"], table["k_r"])

    def gains_schedule(self) -> tuple:
        """``[malicious].schedule`` as ``((t0_s, MaliciousGains), ...)``; () when unset."""
        return self._schedule(self["malicious"]["schedule"], "malicious")

    def _schedule(self, items, section: str) -> tuple:
        return self._schedule_steps(items, section)[0]

    def role_schedule(self) -> tuple:
        """``[malicious].schedule``'s role moves as ``((t0_s, agent), ...)``: from t0_s on,
        ``agent`` is the malicious one (the one before it normal again); () when none."""
        return self._schedule_steps(self["malicious"]["schedule"], "malicious")[1]

    def _schedule_steps(self, items, section: str) -> tuple[tuple, tuple]:
        """A schedule's gain steps ``((t0_s, MaliciousGains), ...)`` and role moves
        ``((t0_s, agent), ...)``. An entry is ``{t_s, k_v, k_a, k_r}``, ``{t_s, agent}`` or
        both: the role moves to ``agent`` at t_s with the gains in force then (or those
        given)."""
        items = items or []
        gains, roles, last_t = [], [], 0.0
        full = {"t_s", "k_v", "k_a", "k_r"}
        for i, item in enumerate(items):
            w = f"{self.path}: [{section}].schedule[{i}]"
            if not isinstance(item, dict) or set(item) not in (full, full | {"agent"},
                                                                 {"t_s", "agent"}):
                raise ScenarioError(f"{w}: expected a table {{t_s = .., k_v = .., k_a = .., "
                                    f"k_r = ..}} or {{t_s = .., agent = ID}} (the gains "
                                    f"optional with agent), got {item!r}")
            t_s = float(check_value(f"{w}.t_s", item["t_s"], Key(NUM)))
            if not t_s > last_t:
                raise ScenarioError(f"{w}.t_s must be > {last_t:g} (after the start and the "
                                    f"change before it), got {t_s:g}")
            last_t = t_s
            if "agent" in item:
                roles.append((t_s, self._role_agent(w, item["agent"], section)))
            if "k_v" in item:
                k = {key: float(check_value(f"{w}.{key}", item[key], Key(NUM)))
                     for key in ("k_v", "k_a", "k_r")}
                gains.append((t_s, MaliciousGains(k["k_v"], k["k_a"], k["k_r"])))
        return tuple(gains), tuple(roles)

    def _role_agent(self, w: str, agent, section: str) -> int:
        """The id of a role move, checked: one malicious agent, an id of the swarm."""
        if section != "malicious" or len(self.malicious_ids()) != 1:
            raise ScenarioError(f"{w}.agent: a role move needs one malicious agent "
                                f"([swarm].malicious = one id) and [malicious].schedule")
        return int(check_value(f"{w}.agent", agent, Key(int, lo=0, hi=self.n - 1)))

    def flocking_config(self) -> FlockingConfig:
        """The controllers' constants; the law follows ``[sim].controller``."""
        sw = self["swarm"]
        l2, est, l3 = self["layer2"], self["estimator"], self["layer3"]
        if l2 is None or est is None or l3 is None:
            raise ScenarioError(f"{self.path}: sections [layer2], [estimator] and [layer3] "
                                "are required")
        if (est["gamma_diag"] is None) == (est["gamma_matrix"] is None):
            raise ScenarioError(f"{self.path}: [estimator]: give exactly one of gamma_diag "
                                "(3 numbers) or gamma_matrix (3 rows of 3)")
        if est["gamma_matrix"] is not None:
            gamma = _vector(self.path, "estimator", "gamma_matrix", est["gamma_matrix"],
                            rows=(3, 3))
        else:
            gamma = np.diag(_vector(self.path, "estimator", "gamma_diag", est["gamma_diag"], 3))
        h_bar = l2["H_bar"]
        if isinstance(h_bar, str):
            if h_bar != "auto":
                raise ScenarioError(f"{self.path}: [layer2].H_bar: a number or 'auto', "
                                    f"got {h_bar!r}")
            h_bar = None
        try:
            est_cfg = EstimatorConfig(
                a=est["filter_gain_a"], gamma=gamma,
                k_hat0=_vector(self.path, "estimator", "k_hat0", est["k_hat0"], 3),
                sign=est["sign"], leakage_per_s=float(est["leakage_per_s"]))
        except ValueError as exc:
            raise ScenarioError(f"{self.path}: [estimator]: {exc}") from None
        # forward Euler of the leak alone, k_hat -= dt sigma Gamma (k_hat - k_hat0), overshoots
        # k_hat0 once dt sigma lambda_max(Gamma) >= 1 (and diverges from 2): refused
        dt_s = 1.0 / self["sim"]["control_rate_hz"]
        leak = dt_s * est_cfg.leakage_per_s * float(np.max(np.linalg.eigvalsh(est_cfg.gamma)))
        if leak >= 1.0:
            raise ScenarioError(
                f"{self.path}: [estimator].leakage_per_s: {est_cfg.leakage_per_s:g} 1/s is too "
                f"large for this Gamma and step: dt sigma max eig(Gamma) = {leak:.3g} must be < 1 "
                f"(dt = {dt_s:g} s)")
        R = self.R_m
        guard = None
        if l3["guard"] == "barrier":
            guard = R + l3["guard_width_m"]
        agents = self.malicious_agents()
        return FlockingConfig(
            R_m=R, E=sw["potential_E"], malicious=agents[0].id,
            gains=agents[0].gains, gains_schedule=agents[0].gains_schedule,
            role_schedule=agents[0].role_schedule,
            others=agents[1:],
            law="conventional" if self["sim"]["controller"] == "conventional" else "paper",
            R_add_m=sw["edge_add_radius_m"], climb_damping_per_s=_climb_damping(self),
            kappa_v=l2["kappa_v"], kappa_x=l2["kappa_x"], cage_radius_m=l2["cage_radius_m"],
            cage_shape=l2["shape"], H_bar=h_bar, imath=l2["imath"],
            layer2_include_malicious=l2["sum_over"] == "V_g",
            estimator=est_cfg,
            k_bound=tuple(_vector(self.path, "estimator", "k_bound", est["k_bound"], 3)),
            gamma_kp=l3["gamma_kp"], alpha0=l3["alpha0"], switch=l3["switch"],
            switch_width_mps=l3["switch_width_mps"], alpha_max_mps2=l3["alpha_max_mps2"],
            guard_rho_m=guard,
            guard_weight=l3["guard_weight"],
            degree_normalised_ref=l3["degree_normalised_ref"],
            wmsr_F=(self["wmsr"] or defaults("wmsr"))["F"],
            delay_steps=self["sim"]["delay_steps"],
            control_period_s=1.0 / self["sim"]["control_rate_hz"],
            detect=DetectConfig(**(self["detect"] or defaults("detect"))))


def _climb_damping(sc: Scenario) -> float | None:
    """[swarm].climb_damping_per_s, refused outside 3-D (there is no climb rate to damp)."""
    k = sc["swarm"]["climb_damping_per_s"]
    if k is not None and sc.dim != 3:
        raise ScenarioError(f"{sc.path}: [swarm].climb_damping_per_s: damps the climb rate of "
                            f"a 3-D flock; this scenario has dim = {sc.dim} (remove the key)")
    return k


def _check_swarm(sc: Scenario) -> None:
    """[scenario].name, [swarm]: ids within the swarm, radii, the Layer-2 list."""
    src, sw = sc.path, sc["swarm"]
    if sc.n < 2:
        raise ScenarioError(f"{src}: [swarm].n_agents: need at least 2 agents")
    ids = sc.malicious_ids()
    for i in ids:
        if not 0 <= i < sc.n:
            raise ScenarioError(f"{src}: [swarm].malicious: id {i} is not in 0..{sc.n - 1}")
    if not ids:
        raise ScenarioError(f"{src}: [swarm].malicious: expected an id or a list of ids, got []")
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise ScenarioError(f"{src}: [swarm].malicious: id(s) {twice} listed more than once")
    name = sc["scenario"]["name"]
    if not name or name in (".", "..") or any(c in name for c in "/\\\0") or \
            name != name.strip() or not name.isprintable():
        raise ScenarioError(f"{src}: [scenario].name: expected a plain name (it names the run "
                            f"directory: no '/', no spaces around it), got {name!r}")
    l2_ids = sw["layer2"]
    if l2_ids is not None:
        bad = [j for j in l2_ids if not 0 <= j < sc.n or j in ids]
        if bad or len(set(l2_ids)) != len(l2_ids) or not l2_ids:
            mal = ids[0] if len(ids) == 1 else list(ids)
            raise ScenarioError(f"{src}: [swarm].layer2: expected distinct UAV ids in "
                                f"0..{sc.n - 1} other than the malicious "
                                f"{mal}, got {l2_ids!r}")
    if sw["edge_add_radius_m"] is not None and not 0 < sw["edge_add_radius_m"] <= sc.R_m:
        raise ScenarioError(f"{src}: [swarm].edge_add_radius_m must be in (0, R]")


def _check_ranges(sc: Scenario) -> None:
    """Lower below upper bounds, rates that divide, a duration of at least one period."""
    src = sc.path
    for key in ("speed_range_mps", "heading_range_rad"):
        lo, hi = _vector(src, "initial", key, sc["initial"][key], 2)
        if hi < lo:
            raise ScenarioError(f"{src}: [initial].{key}: upper bound below lower bound")
    sim = sc["sim"]
    if sim["control_rate_hz"] % sim["output_rate_hz"]:
        raise ScenarioError(f"{src}: [sim].output_rate_hz ({sim['output_rate_hz']}) must "
                            f"divide control_rate_hz ({sim['control_rate_hz']})")
    check_duration(sc, sc["scenario"]["duration_s"], f"{src}: [scenario].duration_s")


def _check_laws(sc: Scenario) -> None:
    """[layer2] and [layer3] keys that depend on each other or on R."""
    src, l2, l3 = sc.path, sc["layer2"], sc["layer3"]
    h_bar = l2["H_bar"] if l2 is not None else "auto"
    if isinstance(h_bar, str) and h_bar != "auto":
        raise ScenarioError(f"{src}: [layer2].H_bar: a number or 'auto', got {h_bar!r}")
    if l2 is not None and not 0 < l2["cage_radius_m"] < sc.R_m:
        raise ScenarioError(f"{src}: [layer2].cage_radius_m must be in (0, R)")
    if l3 is not None and l3["alpha_max_mps2"] is not None and \
            not l3["alpha_max_mps2"] >= l3["alpha0"]:
        raise ScenarioError(f"{src}: [layer3].alpha_max_mps2 must be >= alpha0 "
                            f"({l3['alpha0']}), got {l3['alpha_max_mps2']}")


def _cross_checks(sc: Scenario) -> None:
    """The checks that involve more than one key (the schema checked each key alone)."""
    _check_swarm(sc)
    _check_shapes(sc)
    _check_ranges(sc)
    _check_laws(sc)
    sc.flocking_config()  # the controllers' own checks (Gamma_k positive definite...)
    if sc["net"] is not None:
        _check_net(sc)
        impair = sc["net"].pop("impair", None)  # [net].impair only when [net.impair] is given
        if impair is not None:
            sc["net"]["impair"] = check_impair_table(f"{sc.path}: ", impair)


def _check_net(sc: Scenario) -> None:
    """[net]: ports within range, host lists of N strings, HOST:PORT, positive hold time."""
    src, net, n = sc.path, sc["net"], sc.n
    b = net["base_port"]
    if not (1024 <= b and b + 2 * n <= 65535):
        raise ScenarioError(f"{src}: [net].base_port: the run needs ports {b}..{b + 2 * n} "
                            f"within 1024..65535")
    if not net["host"]:
        raise ScenarioError(f"{src}: [net].host: expected a host name or address, got ''")
    for key in ("plant_hosts", "controller_hosts"):
        hosts = net[key]
        if hosts is None:
            continue
        if isinstance(hosts, list):
            if len(hosts) != n or not all(isinstance(h, str) and h for h in hosts):
                raise ScenarioError(f"{src}: [net].{key}: expected one host string or a list "
                                    f"of {n} (one per UAV), got {hosts!r}")
        elif not hosts:
            raise ScenarioError(f"{src}: [net].{key}: expected a host name or address, got ''")
    out = net["telemetry_out"]
    if out is not None:
        host, _, port = out.rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) <= 65535:
            raise ScenarioError(f"{src}: [net].telemetry_out: expected \"HOST:PORT\", "
                                f"got {out!r}")
    if not net["hold_ms"] > 0:
        raise ScenarioError(f"{src}: [net].hold_ms must be > 0")


def check_duration(sc: Scenario, duration_s, where: str) -> float:
    """A run's duration: the schema's range and at least one control period."""
    d = check_value(where, duration_s, SCHEMA["scenario"]["duration_s"])
    dt = 1.0 / sc["sim"]["control_rate_hz"]
    if round(d / dt) < 1:
        raise ScenarioError(f"{where} must be at least one control period ({dt:g} s at "
                            f"[sim].control_rate_hz = {sc['sim']['control_rate_hz']}), got {d!r}")
    return d


def check_run_values(sc: Scenario, *, duration_s=None, seed=None) -> None:
    """The command line's values of one run (``--duration``, ``--seed``), by the schema.

    Raises ScenarioError ``--duration: [scenario].duration_s must be ...`` and the like.
    """
    if duration_s is not None:
        check_duration(sc, duration_s, "--duration: [scenario].duration_s")
    if seed is not None:
        check_value("--seed: [scenario].seed", seed, SCHEMA["scenario"]["seed"])


def _build(raw: dict, src: str, overrides: list[str]) -> Scenario:
    sc = Scenario(src, _validate(raw, src), raw, list(overrides))
    if sc["outcome"] is None:
        sc.sections["outcome"] = defaults("outcome")
    _cross_checks(sc)
    return sc


def parse_scenario(text: str, src: str = "<scenario>") -> Scenario:
    """Parse and validate TOML text (``src`` names it in error messages)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from None
    return _build(raw, src, [])


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (UTF-8 TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{p}: not a UTF-8 text file (byte {exc.start}: "
                            f"{exc.object[exc.start:exc.start + 1]!r}); a scenario is TOML "
                            "in UTF-8") from None
    return parse_scenario(text, str(p))


def parse_override(item: str) -> tuple[str, str, Any]:
    """``"section.key=VALUE"`` -> (section, key, value); VALUE in TOML value syntax.

    A VALUE that is not TOML (``--set scenario.name=demo``) is taken as a string.
    """
    name, eq, text = item.partition("=")
    section, dot, key = name.strip().partition(".")
    if not eq or not dot or not section or not key or "." in key:
        raise ScenarioError(f"--set {item}: expected section.key=VALUE, e.g. "
                            "malicious.k_r=100 or flight.wind_ne_mps=[3,-2]")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    return section, key, value


def apply_overrides(sc_or_text: Scenario | str, overrides: Iterable[str] | Mapping[str, Any],
                    src: str | None = None) -> Scenario:
    """A scenario with some keys changed, validated like a file.

    Parameters
    ----------
    sc_or_text : a :class:`Scenario` (unchanged: a new one is returned) or TOML text.
    overrides : ``["malicious.k_r=100", "flight.wind_ne_mps=[3,-2]"]`` (VALUE in TOML
        value syntax, as ``cosim run --set``), or a mapping ``{"malicious.k_r": 100.0}``
        of Python values. Later entries win.
    src : names the scenario in error messages (default: the scenario's path).

    Returns
    -------
    Scenario whose ``overrides`` lists every override as ``section.key=VALUE``.

    Raises
    ------
    ScenarioError: one line naming ``[section].key`` (an unknown key, a wrong type, a
    value out of range, a cross-check that the change breaks) and the override.
    """
    if isinstance(sc_or_text, Scenario):
        raw, src = copy.deepcopy(sc_or_text.raw), src or sc_or_text.path
        done = list(sc_or_text.overrides)
    else:
        src = src or "<scenario>"
        try:
            raw = tomllib.loads(sc_or_text)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{src}: not valid TOML: {exc}") from None
        done = []
    if isinstance(overrides, Mapping):
        items = []
        for name, value in overrides.items():
            section, _, key = str(name).partition(".")
            items.append((f"{name}={toml_value(value)}", section, key, value))
    else:
        items = [(o, *parse_override(o)) for o in overrides]
    for text, section, key, value in items:
        if section not in SCHEMA:
            raise ScenarioError(f"--set {text}: unknown section [{section}] "
                                f"(known: {', '.join(SCHEMA)})")
        if key not in SCHEMA[section]:
            raise ScenarioError(f"--set {text}: unknown key [{section}].{key} "
                                f"(known: {', '.join(SCHEMA[section])})")
        table = raw.setdefault(section, {})
        if not isinstance(table, dict):
            raise ScenarioError(f"{src}: [{section}] must be a table")
        table[key] = value
        done.append(f"{section}.{key}={toml_value(value)}")
    names = ", ".join(d.partition("=")[0] for d in done[len(done) - len(items):])
    try:
        return _build(raw, src, done)
    except ScenarioError as exc:
        raise ScenarioError(f"{exc} (with --set {names})") from None

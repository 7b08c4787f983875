"""Scenario files: TOML, validated on load against a typed schema.

Every error names the file, the ``[section].key`` and what was expected, so a
typo or a wrong type never runs silently. ``load_scenario(path)`` returns a
:class:`Scenario`; its ``flocking_config()`` builds the controllers' constants.
"""
from __future__ import annotations

import copy
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from controllers.detect import DetectConfig
from controllers.estimator import EstimatorConfig
from controllers.malicious import MaliciousAgent, MaliciousGains
from controllers.swarm import FlockingConfig

from cosim.config.schema import (IMPAIR_SCHEMA, NUM, SCHEMA, Key, check_impair_table,
                                 check_value, defaults, validate, validate_table)
from cosim.config.toml import scenario_toml, toml_value
from cosim.errors import ScenarioError

__all__ = [
    "SCHEMA",
    "Key",
    "Scenario",
    "SectionView",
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


class SectionView(Mapping):
    """One ``[section]`` of a :class:`Scenario` with its defaults filled in, read by key as
    an attribute (``sc.sim.delay_steps``) or as a mapping (``sc.sim["delay_steps"]``,
    ``dict(sc.outcome)``). Read only; a key the section does not have is an error naming
    the section's keys."""

    __slots__ = ("_name", "_table")

    def __init__(self, name: str, table: Mapping[str, Any]) -> None:
        object.__setattr__(self, "_name", name)
        object.__setattr__(self, "_table", table)

    def __getattr__(self, key: str) -> Any:
        if key.startswith("_"):   # not set yet (a copy or an unpickling): no recursion
            raise AttributeError(key)
        try:
            return self._table[key]
        except KeyError:
            raise AttributeError(f"[{self._name}] has no key {key!r} (its keys: "
                                 f"{', '.join(sorted(self._table))})") from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError(f"[{self._name}] is read only (use --set {self._name}.{key}=...)")

    def __getitem__(self, key: str) -> Any:
        return self._table[key]

    def __iter__(self):
        return iter(self._table)

    def __len__(self) -> int:
        return len(self._table)

    def __dir__(self):
        return sorted(self._table)

    def __repr__(self) -> str:
        return f"SectionView([{self._name}], {dict(self._table)!r})"

    def __reduce__(self):
        return (SectionView, (self._name, dict(self._table)))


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
            out[int(key)] = validate_table(self.path, f"malicious.{key}", spec, table)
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
            wmsr_F=self.wmsr.F,
            delay_steps=self["sim"]["delay_steps"],
            control_period_s=1.0 / self["sim"]["control_rate_hz"],
            detect=DetectConfig(**self.detect))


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
    sc = Scenario(src, validate(raw, src), raw, list(overrides))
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


def _section_property(name: str) -> property:
    def get(self: Scenario) -> SectionView:
        return SectionView(name, self.section(name))

    get.__doc__ = f"``[{name}]`` with its defaults (:class:`SectionView`)."
    return property(get)


for _name in SCHEMA:   # sc.scenario, sc.swarm, sc.sim, ...: one typed view per section
    if hasattr(Scenario, _name):
        raise RuntimeError(f"section [{_name}] would hide Scenario.{_name}")
    setattr(Scenario, _name, _section_property(_name))
del _name

"""Scenario files: TOML, validated on load against a typed schema.

Every error names the file, the ``[section].key`` and what was expected, so a
typo or a wrong type never runs silently. ``load_scenario(path)`` returns a
:class:`Scenario`; its ``flocking_config()`` builds the controllers' constants.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.estimator import EstimatorConfig
from controllers.malicious import MaliciousGains
from controllers.swarm import FlockingConfig

from .errors import ScenarioError

__all__ = ["Scenario", "load_scenario", "parse_scenario", "SCHEMA"]

NUM = (int, float)
REQ = object()  # marks a required key

# section -> key -> (python types, default or REQ, allowed values or None)
SCHEMA: dict[str, dict[str, tuple]] = {
    "scenario": {
        "name": (str, REQ, None),
        "description": (str, "", None),
        "dim": (int, 2, (2, 3)),
        "duration_s": (NUM, REQ, None),
        "seed": (int, 0, None),
    },
    "swarm": {
        "n_agents": (int, REQ, None),
        "malicious": (int, REQ, None),
        "layer2": (list, None, None),
        "sensing_radius_m": (NUM, REQ, None),
        "edge_add_radius_m": (NUM, None, None),
        "potential_E": (NUM, REQ, None),
    },
    "initial": {
        "positions_m": (list, REQ, None),
        "malicious_position": (str, "given", ("given", "balance")),
        "speed_range_mps": (list, REQ, None),
        "heading_range_rad": (list, REQ, None),
        "altitude_m": (NUM, 100.0, None),
    },
    "malicious": {
        "k_v": (NUM, REQ, None),
        "k_a": (NUM, REQ, None),
        "k_r": (NUM, REQ, None),
    },
    "layer2": {
        "kappa_v": (NUM, REQ, None),
        "kappa_x": (NUM, REQ, None),
        "cage_radius_m": (NUM, REQ, None),
        "H_bar": ((str, int, float), "auto", None),
        "imath": (NUM, 1.0, None),
        "sum_over": (str, "V_g", ("V_g", "V_l")),
    },
    "estimator": {
        "filter_gain_a": (NUM, REQ, None),
        "gamma_diag": (list, None, None),
        "gamma_matrix": (list, None, None),
        "k_hat0": (list, REQ, None),
        "k_bound": (list, REQ, None),
        "sign": (str, "proof", ("proof", "printed")),
    },
    "layer3": {
        "gamma_kp": (NUM, REQ, None),
        "alpha0": (NUM, 0.0, None),
        "switch": (str, "sat", ("sat", "sign")),
        "switch_width_mps": (NUM, 0.05, None),
        # projection of the adaptive gains of (u3): alpha_kp <= alpha_max_mps2; unset: unbounded
        "alpha_max_mps2": (NUM, None, None),
        "guard": (str, "none", ("none", "barrier")),
        "guard_width_m": (NUM, 4.0, None),
        "guard_weight": (NUM, 1.0, None),
    },
    "sim": {
        "control_rate_hz": (int, REQ, None),
        "output_rate_hz": (int, 50, None),
        "controller": (str, "paper", ("paper", "paper-literal", "conventional")),
        "plant": (str, "ideal", ("ideal", "pointmass", "jsbsim")),
    },
    "outcome": {
        "containment_tol_m": (NUM, 0.1, None),
        "velocity_spread_tol_mps": (NUM, 0.05, None),
        "collision_distance_m": (NUM, 1.0, None),
        "divergence_speed_mps": (NUM, 1.0e4, None),
        # aircraft plants: largest |altitude - initial altitude| allowed over the run, m;
        # None: not checked (the ideal plant has no altitude)
        "altitude_tol_m": (NUM, None, None),
    },
    "flight": {
        "aircraft": (str, "aerosonde_uav", None),
        # point-mass / FBL parameter TOML, relative to the scenario file; default
        # aircraft/<aircraft>/params.toml (cosim.plants.flight.params_path)
        "params": (str, None, None),
        # flight computer's limit on |commanded acceleration|, m/s^2 (CommandLimiter)
        "accel_limit_mps2": (NUM, None, None),
        "physics_rate_hz": (int, 120, None),
        "wind_ne_mps": (list, None, None),
        "turbulence": (str, "none", ("none", "light", "moderate", "severe")),
    },
    # --transport udp (cosim.net): where the processes are; the command line overrides each
    # key. Ports: router on base_port B, plant i on B+1+i, controller i on B+1+N+i.
    "net": {
        # the orchestrator's router: the address it binds and the others send to
        "host": (str, "127.0.0.1", None),
        "base_port": (int, 14600, None),
        # where plant i / controller i binds and is reached: one host for all or a list of N
        "plant_hosts": ((str, list), None, None),        # default: host
        "controller_hosts": ((str, list), None, None),   # default: host
        "clock": (str, "lockstep", ("lockstep", "realtime")),
        "hold_ms": (NUM, 100.0, None),                   # realtime: hold a late set-point
        "telemetry_out": (str, None, None),              # "HOST:PORT" for a MAVLink viewer
    },
}
OPTIONAL_SECTIONS = {"layer2", "estimator", "layer3", "outcome", "flight", "net"}


def _type_name(t) -> str:
    if t is NUM:
        return "a number"
    if isinstance(t, tuple):
        return " or ".join(_type_name(x) for x in t)
    return {str: "a string", int: "an integer", list: "a list", float: "a number"}[t]


def _check_value(where: str, value: Any, types, allowed) -> Any:
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in
                                           (types if isinstance(types, tuple) else (types,)))
    if not ok:
        raise ScenarioError(f"{where}: expected {_type_name(types)}, got "
                            f"{type(value).__name__} {value!r}")
    if allowed is not None and value not in allowed:
        raise ScenarioError(f"{where}: must be one of {', '.join(map(repr, allowed))}, "
                            f"got {value!r}")
    return float(value) if types is NUM else value


def _validate(raw: dict, src: str) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for section in raw:
        if section not in SCHEMA:
            raise ScenarioError(f"{src}: unknown section [{section}] "
                                f"(known: {', '.join(SCHEMA)})")
        if not isinstance(raw[section], dict):
            raise ScenarioError(f"{src}: [{section}] must be a table")
    for section, spec in SCHEMA.items():
        table = raw.get(section)
        if table is None:
            if section not in OPTIONAL_SECTIONS:
                raise ScenarioError(f"{src}: missing section [{section}]")
            out[section] = None
            continue
        for key in table:
            if key not in spec:
                raise ScenarioError(f"{src}: unknown key [{section}].{key} "
                                    f"(known: {', '.join(spec)})")
        vals = {}
        for key, (types, default, allowed) in spec.items():
            where = f"{src}: [{section}].{key}"
            if key in table:
                vals[key] = _check_value(where, table[key], types, allowed)
            elif default is REQ:
                raise ScenarioError(f"{where}: missing required key")
            else:
                vals[key] = default
        out[section] = vals
    return out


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

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    @property
    def name(self) -> str:
        return self["scenario"]["name"]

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

    def flocking_config(self) -> FlockingConfig:
        """The controllers' constants; the law follows ``[sim].controller``."""
        sw, mal = self["swarm"], self["malicious"]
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
                sign=est["sign"])
        except ValueError as exc:
            raise ScenarioError(f"{self.path}: [estimator]: {exc}") from None
        R = self.R_m
        guard = None
        if l3["guard"] == "barrier":
            guard = R + l3["guard_width_m"]
        return FlockingConfig(
            R_m=R, E=sw["potential_E"], malicious=sw["malicious"],
            gains=MaliciousGains(mal["k_v"], mal["k_a"], mal["k_r"]),
            law="conventional" if self["sim"]["controller"] == "conventional" else "paper",
            R_add_m=sw["edge_add_radius_m"],
            kappa_v=l2["kappa_v"], kappa_x=l2["kappa_x"], cage_radius_m=l2["cage_radius_m"],
            H_bar=h_bar, imath=l2["imath"], layer2_include_malicious=l2["sum_over"] == "V_g",
            estimator=est_cfg,
            k_bound=tuple(_vector(self.path, "estimator", "k_bound", est["k_bound"], 3)),
            gamma_kp=l3["gamma_kp"], alpha0=l3["alpha0"], switch=l3["switch"],
            switch_width_mps=l3["switch_width_mps"], alpha_max_mps2=l3["alpha_max_mps2"],
            guard_rho_m=guard,
            guard_weight=l3["guard_weight"])


def _cross_checks(sc: Scenario) -> None:
    src, sw = sc.path, sc["swarm"]
    if sc.n < 2:
        raise ScenarioError(f"{src}: [swarm].n_agents: need at least 2 agents")
    if not 0 <= sw["malicious"] < sc.n:
        raise ScenarioError(f"{src}: [swarm].malicious: id {sw['malicious']} is not in "
                            f"0..{sc.n - 1}")
    if sw["sensing_radius_m"] <= 0 or sw["potential_E"] <= 0:
        raise ScenarioError(f"{src}: [swarm].sensing_radius_m and potential_E must be > 0")
    if sw["edge_add_radius_m"] is not None and not 0 < sw["edge_add_radius_m"] <= sc.R_m:
        raise ScenarioError(f"{src}: [swarm].edge_add_radius_m must be in (0, R]")
    sc.positions_m()
    ini = sc["initial"]
    for key in ("speed_range_mps", "heading_range_rad"):
        lo, hi = _vector(src, "initial", key, ini[key], 2)
        if hi < lo:
            raise ScenarioError(f"{src}: [initial].{key}: upper bound below lower bound")
    sim = sc["sim"]
    if sim["control_rate_hz"] <= 0 or sim["output_rate_hz"] <= 0:
        raise ScenarioError(f"{src}: [sim] rates must be positive")
    if sim["control_rate_hz"] % sim["output_rate_hz"]:
        raise ScenarioError(f"{src}: [sim].output_rate_hz ({sim['output_rate_hz']}) must "
                            f"divide control_rate_hz ({sim['control_rate_hz']})")
    if sc["scenario"]["duration_s"] <= 0:
        raise ScenarioError(f"{src}: [scenario].duration_s must be > 0")
    l2 = sc["layer2"]
    if l2 is not None and not 0 < l2["cage_radius_m"] < sc.R_m:
        raise ScenarioError(f"{src}: [layer2].cage_radius_m must be in (0, R)")
    l3 = sc["layer3"]
    if l3 is not None and l3["alpha_max_mps2"] is not None and \
            not l3["alpha_max_mps2"] >= l3["alpha0"]:
        raise ScenarioError(f"{src}: [layer3].alpha_max_mps2 must be >= alpha0 "
                            f"({l3['alpha0']}), got {l3['alpha_max_mps2']}")
    alt_tol = sc["outcome"]["altitude_tol_m"]
    if alt_tol is not None and not alt_tol > 0:
        raise ScenarioError(f"{src}: [outcome].altitude_tol_m must be > 0, got {alt_tol}")
    sc.flocking_config()  # the controllers' own checks (Gamma_k positive definite...)
    if sc["net"] is not None:
        _check_net(sc)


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


def parse_scenario(text: str, src: str = "<scenario>") -> Scenario:
    """Parse and validate TOML text (``src`` names it in error messages)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{src}: not valid TOML: {exc}") from None
    sc = Scenario(src, _validate(raw, src))
    if sc["outcome"] is None:
        sc.sections["outcome"] = {k: d for k, (_, d, _) in SCHEMA["outcome"].items()}
    _cross_checks(sc)
    return sc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {p}: {exc.strerror}") from None
    return parse_scenario(text, str(p))

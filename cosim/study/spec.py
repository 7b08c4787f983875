"""Study files: what a sweep runs, validated before anything starts.

A study file (TOML) names a base scenario and what varies::

    [study]
    name = "smoke"                           # required; names the outputs
    base = "../scenarios/paper_13uav.toml"   # required; relative to the study file
    description = "..."
    duration_s = 10.0                        # optional: every run's simulated time, s
    success = "contained"                    # outcome(s) that count as success
    record = false                           # write each run's recording.rrd

    [vary]                                   # each optional; default: the base's own
    controllers = ["paper", "conventional"]
    plants = ["ideal", "pointmass"]
    transports = ["inproc"]                  # "udp": its own block of ports per run
    seeds = [1, 2]          # or a count (seeds 1..count) or {first = 1, count = 100}

    [set]                                    # the same overrides in every run
    "outcome.containment_tol_m" = 0.1

    [grid]                                   # cartesian product of the lists
    "malicious.k_r" = [10.0, 100.0]          # "section.key" (or [grid.malicious] k_r = ...)

    [random]                                 # count joint draws, seeded
    count = 20
    seed = 7
    [random.keys."layer2.kappa_v"]
    distribution = "loguniform"              # uniform/loguniform (low, high),
    low = 1.0                                # normal (mean, std), choice (values)
    high = 10.0

The runs are the product (grid points x random draws) x plants x controllers
x transports x seeds, numbered in that order. :func:`load_study` refuses an
unknown key, a wrong type, an empty list, a missing base scenario, or an
override the scenario's schema refuses, with one line naming the key.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ScenarioError
from cosim.config.scenario import Scenario, apply_overrides, load_scenario
from cosim.config.schema import SCHEMA, RegistryNames
from cosim.config.toml import toml_value
from cosim.run.transports import transport_names

__all__ = ["Study", "StudyError", "Task", "load_study", "parse_study"]

PLANTS = SCHEMA["sim"]["plant"].allowed
CONTROLLERS = SCHEMA["sim"]["controller"].allowed
TRANSPORTS = RegistryNames(transport_names)
OUTCOMES = ("contained", "not_converged", "runaway", "fragmented", "escaped", "collision",
            "altitude_lost", "diverged", "interrupted")
DISTRIBUTIONS = {"uniform": ("low", "high"), "loguniform": ("low", "high"),
                 "normal": ("mean", "std"), "choice": ("values",)}

# section -> key -> (types, required)
STUDY_KEYS = {
    "study": {"name": (str, True), "base": (str, True), "description": (str, False),
              "duration_s": ((int, float), False), "success": ((str, list), False),
              "record": (bool, False)},
    "vary": {"controllers": (list, False), "plants": (list, False),
             "transports": (list, False), "seeds": ((list, int, dict), False)},
    "set": None, "grid": None,    # free "section.key" tables
    "random": {"count": (int, True), "seed": (int, True), "keys": (dict, True)},
}


class StudyError(ScenarioError):
    """A study file that cannot be run as given (the message names the key)."""


@dataclass(frozen=True)
class Task:
    """One run of a study: its overrides and its run options.

    ``overrides``: ("section.key", value) pairs applied to the base scenario
    ([set], then the grid point, then the random draw); ``variant`` indexes
    :attr:`Study.scenarios` (the base with those overrides applied).
    """

    index: int
    run_id: str
    variant: int
    overrides: tuple[tuple[str, Any], ...]
    controller: str
    plant: str
    transport: str
    seed: int
    duration_s: float | None

    def key(self) -> str:
        """A fingerprint of what the run computes (to recognise it on --resume)."""
        d = {"overrides": [[k, v] for k, v in self.overrides], "controller": self.controller,
             "plant": self.plant, "transport": self.transport, "seed": self.seed,
             "duration_s": self.duration_s}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Study:
    """A validated study: the tasks and the scenarios they run."""

    path: str
    name: str
    description: str
    base_path: str
    success: tuple[str, ...]
    record: bool
    grid_keys: tuple[str, ...]      # the keys that vary over the grid
    random_keys: tuple[str, ...]    # the keys drawn at random
    scenarios: list[Scenario] = field(default_factory=list)
    tasks: list[Task] = field(default_factory=list)

    @property
    def varied_keys(self) -> tuple[str, ...]:
        return self.grid_keys + self.random_keys


def _err(src: str, where: str, msg: str) -> StudyError:
    return StudyError(f"{src}: {where}: {msg}")


def _check_type(src, where, value, types):
    if isinstance(value, bool) and bool not in (types if isinstance(types, tuple) else (types,)):
        ok = False
    else:
        ok = isinstance(value, types)
    if not ok:
        names = {str: "a string", int: "an integer", float: "a number", list: "a list",
                 dict: "a table", bool: "true or false"}
        want = " or ".join(dict.fromkeys(
            names[t] for t in (types if isinstance(types, tuple) else (types,))))
        if set(want.split(" or ")) == {"an integer", "a number"}:
            want = "a number"
        raise _err(src, where, f"expected {want}, got {type(value).__name__} {value!r}")
    return value


def _check_sections(raw: dict, src: str) -> None:
    for section, table in raw.items():
        if section not in STUDY_KEYS:
            raise _err(src, f"[{section}]", f"unknown section (known: {', '.join(STUDY_KEYS)})")
        if not isinstance(table, dict):
            raise _err(src, f"[{section}]", "must be a table")
        spec = STUDY_KEYS[section]
        if spec is None:
            continue
        for key, value in table.items():
            if key not in spec:
                raise _err(src, f"[{section}].{key}", f"unknown key (known: {', '.join(spec)})")
            _check_type(src, f"[{section}].{key}", value, spec[key][0])
        for key, (_, required) in spec.items():
            if required and key not in table:
                raise _err(src, f"[{section}].{key}", "missing required key")
    if "study" not in raw:
        raise _err(src, "[study]", "missing section")


def _flatten(table: dict, src: str, section: str, leaf=None, prefix: str = "") -> dict:
    """{"malicious": {"k_r": v}} and {"malicious.k_r": v} both -> {"malicious.k_r": v}."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and not (leaf and leaf(value)):
            out.update(_flatten(value, src, section, leaf, name + "."))
        else:
            if name.count(".") != 1:
                raise _err(src, f"[{section}].{name}", "expected a scenario key "
                           "\"section.key\" (e.g. \"malicious.k_r\")")
            out[name] = value
    return out


def _names(src, where, value, allowed) -> list[str]:
    if not value:
        raise _err(src, where, "empty list: give at least one")
    for v in value:
        if v not in allowed:
            raise _err(src, where, f"must be among {', '.join(map(repr, allowed))}, got {v!r}")
    return list(value)


def _seeds(src: str, value) -> list[int]:
    where = "[vary].seeds"
    if isinstance(value, int):
        if value < 1:
            raise _err(src, where, f"a count must be >= 1, got {value}")
        return list(range(1, value + 1))
    if isinstance(value, dict):
        for k in value:
            if k not in ("first", "count"):
                raise _err(src, f"{where}.{k}", "unknown key (known: first, count)")
        first = _check_type(src, f"{where}.first", value.get("first", 1), int)
        if "count" not in value:
            raise _err(src, f"{where}.count", "missing required key")
        count = _check_type(src, f"{where}.count", value["count"], int)
        if count < 1:
            raise _err(src, f"{where}.count", f"must be >= 1, got {count}")
        return list(range(first, first + count))
    if not value:
        raise _err(src, where, "empty list: give at least one seed")
    for s in value:
        _check_type(src, where, s, int)
    return list(value)


def _random_draws(src: str, table: dict) -> tuple[tuple[str, ...], list[tuple]]:
    """The random section's keys and ``count`` draws, each a tuple of (key, value)."""
    count, seed = table["count"], table["seed"]
    if count < 1:
        raise _err(src, "[random].count", f"must be >= 1, got {count}")
    keys = _flatten(table["keys"], src, "random.keys", leaf=lambda d: "distribution" in d)
    if not keys:
        raise _err(src, "[random].keys", "empty: give at least one key to draw")
    specs = {}
    for key, spec in sorted(keys.items()):
        _check_distribution(src, f"[random.keys].{key}", spec)
        specs[key] = spec
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(count):
        draws.append(tuple((key, _draw(rng, spec)) for key, spec in specs.items()))
    return tuple(specs), draws


def _check_distribution(src: str, where: str, spec) -> None:
    """One ``[random.keys]`` table: a known distribution with its parameters, valid."""
    if not isinstance(spec, dict):
        raise _err(src, where, "expected a table with distribution = ...")
    dist = spec.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise _err(src, f"{where}.distribution",
                   f"must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    params = DISTRIBUTIONS[dist]
    for k in spec:
        if k != "distribution" and k not in params:
            raise _err(src, f"{where}.{k}", f"unknown key for {dist} "
                       f"(known: {', '.join(params)})")
    for k in params:
        if k not in spec:
            raise _err(src, f"{where}.{k}", "missing required key")
    if dist == "choice":
        if not isinstance(spec["values"], list) or not spec["values"]:
            raise _err(src, f"{where}.values", "expected a non-empty list")
        return
    for k in params:
        _check_type(src, f"{where}.{k}", spec[k], (int, float))
    _check_bounds(src, where, dist, float(spec[params[0]]), float(spec[params[1]]))


def _check_bounds(src: str, where: str, dist: str, a: float, b: float) -> None:
    """The two numeric parameters ``a``, ``b`` of ``dist`` (low/high, or mean/std)."""
    if dist == "normal" and not b >= 0:
        raise _err(src, f"{where}.std", f"must be >= 0, got {b}")
    if dist != "normal" and not a <= b:
        raise _err(src, f"{where}.high", f"must be >= low ({a}), got {b}")
    if dist == "loguniform" and not a > 0:
        raise _err(src, f"{where}.low", f"must be > 0 for loguniform, got {a}")


def _draw(rng: np.random.Generator, spec: dict):
    """One value from a checked ``[random.keys]`` table, drawn from ``rng``."""
    dist = spec["distribution"]
    if dist == "uniform":
        return float(rng.uniform(spec["low"], spec["high"]))
    if dist == "loguniform":
        return float(math.exp(rng.uniform(math.log(spec["low"]), math.log(spec["high"]))))
    if dist == "normal":
        return float(rng.normal(spec["mean"], spec["std"]))
    return spec["values"][int(rng.integers(len(spec["values"])))]

def _variants(src: str, raw: dict) -> tuple[tuple[str, ...], tuple[str, ...], list[tuple]]:
    """(grid keys, random keys, the override tuples of every grid point x draw)."""
    fixed = tuple(_flatten(raw.get("set", {}), src, "set").items())
    grid = _flatten(raw.get("grid", {}), src, "grid")
    for key, values in grid.items():
        if not isinstance(values, list):
            raise _err(src, f"[grid].{key}", f"expected a list of values, got "
                       f"{type(values).__name__} {values!r}")
        if not values:
            raise _err(src, f"[grid].{key}", "empty list: give at least one value")
    if "grid" in raw and not grid:
        raise _err(src, "[grid]", "empty grid: give at least one \"section.key\" = [values]")
    random_keys, draws = ((), [()])
    if "random" in raw:
        random_keys, draws = _random_draws(src, raw["random"])
    clash = set(grid) & set(random_keys)
    if clash:
        raise _err(src, f"[grid].{min(clash)}", "varied both in [grid] and [random]")
    points = [tuple(zip(grid, combo)) for combo in itertools.product(*grid.values())]
    return tuple(grid), random_keys, [fixed + p + d for p in points for d in draws]


def parse_study(text: str, src: str = "<study>", base_dir: Path | None = None) -> Study:
    """Validate study TOML ``text``; the base scenario is resolved against ``base_dir``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{src}: not valid TOML: {exc}") from None
    _check_sections(raw, src)
    st, vary = raw["study"], raw.get("vary", {})
    base_path = Path(st["base"])
    if not base_path.is_absolute():
        base_path = (base_dir or Path.cwd()) / base_path
    if not base_path.is_file():
        raise _err(src, "[study].base", f"base scenario {st['base']!r} not found "
                   f"(looked for {base_path})")
    try:
        base = load_scenario(base_path)
    except ScenarioError as exc:
        raise _err(src, "[study].base", str(exc)) from None
    duration = st.get("duration_s")
    if duration is not None and not duration > 0:
        raise _err(src, "[study].duration_s", f"must be > 0, got {duration}")
    success = st.get("success", "contained")
    success = (success,) if isinstance(success, str) else tuple(success)
    _names(src, "[study].success", list(success), OUTCOMES)
    controllers = _names(src, "[vary].controllers",
                         vary.get("controllers", [base.sim.controller]), CONTROLLERS)
    plants = _names(src, "[vary].plants", vary.get("plants", [base.sim.plant]), PLANTS)
    transports = _names(src, "[vary].transports", vary.get("transports", ["inproc"]),
                        TRANSPORTS)
    seeds = _seeds(src, vary.get("seeds", [base.scenario.seed]))
    grid_keys, random_keys, variants = _variants(src, raw)
    base_text = base_path.read_text()
    study = Study(path=src, name=_check_type(src, "[study].name", st["name"], str),
                  description=st.get("description", ""), base_path=str(base_path),
                  success=success, record=st.get("record", False), grid_keys=grid_keys,
                  random_keys=random_keys)
    for overrides in variants:
        study.scenarios.append(_scenario(src, base_text, str(base_path), overrides,
                                         grid_keys, random_keys))
    combos = itertools.product(range(len(variants)), plants, controllers, transports, seeds)
    for i, (v, plant, ctrl, transport, seed) in enumerate(combos):
        study.tasks.append(Task(index=i, run_id=f"{i:04d}-{ctrl}-{plant}-v{v}-seed{seed}",
                                variant=v, overrides=variants[v], controller=ctrl, plant=plant,
                                transport=transport, seed=seed,
                                duration_s=None if duration is None else float(duration)))
    return study


def _scenario(src, base_text, base_path, overrides, grid_keys, random_keys) -> Scenario:
    items = [f"{k}={toml_value(v)}" for k, v in overrides]
    try:
        return apply_overrides(base_text, items, src=base_path)
    except ScenarioError as exc:
        # name the study's key that carried the bad override
        msg = str(exc)
        for key, value in reversed(overrides):
            section, _, field_ = key.partition(".")
            if f"[{section}].{field_}" in msg:
                table = "grid" if key in grid_keys else "random" if key in random_keys \
                    else "set"
                raise _err(src, f"[{table}].{key} = {toml_value(value)}",
                           msg.split(": ", 1)[-1] if msg.startswith(base_path) else msg) \
                    from None
        raise _err(src, "[set]", msg) from None


def load_study(path: str | Path) -> Study:
    """Read and validate a study file (the base scenario is relative to it)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise StudyError(f"cannot read study {p}: {exc.strerror}") from None
    return parse_study(text, str(p), p.resolve().parent)

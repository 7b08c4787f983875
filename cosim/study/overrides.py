"""Scenario overrides ``section.key=VALUE`` (stand-in) and a scenario's TOML text.

:func:`apply_overrides` is the one function the sweep uses to change a
scenario; it has the signature of ``cosim.scenario.apply_overrides`` (the
``cosim run --set`` option) and is a stand-in for it until that exists: each
VALUE is TOML value syntax (``100``, ``[3, -2]``, ``"barrier"``), set into the
scenario's TOML text and the text validated again by
:func:`cosim.scenario.parse_scenario`, so a wrong key or type gets the same
``[section].key`` error as in a scenario file.

:func:`scenario_toml` writes a validated scenario back as TOML text (for runs
whose processes load the scenario from a file: ``--transport udp``).
"""
from __future__ import annotations

import json
import math
import tomllib
from typing import Any

from ..errors import ScenarioError
from ..scenario import SCHEMA, Scenario, parse_scenario

__all__ = ["apply_overrides", "parse_override", "scenario_toml", "toml_value"]


def toml_value(value: Any) -> str:
    """``value`` (bool, int, float, str, or lists of them) as a TOML value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value) if abs(value) != float("inf") else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise ScenarioError(f"cannot write {type(value).__name__} {value!r} as a TOML value")


def parse_override(text: str) -> tuple[str, Any]:
    """``"section.key=VALUE"`` -> ``("section.key", value)`` (VALUE in TOML syntax)."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or "." not in key:
        raise ScenarioError(f"override {text!r}: expected section.key=VALUE")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"override {key}: {raw.strip()!r} is not a TOML value ({exc})") \
            from None
    return key, value


def scenario_toml(sc: Scenario) -> str:
    """The validated scenario ``sc`` as TOML text (keys whose value is None left out)."""
    lines = []
    for section, values in sc.sections.items():
        if values is None:
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in values.items() if v is not None]
        lines.append("")
    return "\n".join(lines)


def apply_overrides(scenario_or_text: Scenario | str, overrides: list[str],
                    src: str | None = None) -> Scenario:
    """The scenario with each ``"section.key=VALUE"`` of ``overrides`` set, validated.

    ``scenario_or_text``: a :class:`Scenario` or a scenario's TOML text.
    Raises :class:`ScenarioError` naming ``[section].key`` for an unknown
    section or key, a value of the wrong type or one the scenario's checks
    refuse.
    """
    if isinstance(scenario_or_text, Scenario):
        text, name = scenario_toml(scenario_or_text), scenario_or_text.path
    else:
        text, name = scenario_or_text, "<scenario>"
    raw = tomllib.loads(text)
    for item in overrides:
        key, value = parse_override(item)
        section, _, field = key.partition(".")
        if section not in SCHEMA:
            raise ScenarioError(f"[{section}].{field}: unknown section [{section}] "
                                f"(known: {', '.join(SCHEMA)})")
        if field not in SCHEMA[section]:
            raise ScenarioError(f"[{section}].{field}: unknown key "
                                f"(known: {', '.join(SCHEMA[section])})")
        raw.setdefault(section, {})[field] = value
    return parse_scenario(_dump(raw), src or name)


def _dump(raw: dict) -> str:
    out = []
    for section, values in raw.items():
        out.append(f"[{section}]")
        out += [f"{k} = {toml_value(v)}" for k, v in values.items()]
        out.append("")
    return "\n".join(out)

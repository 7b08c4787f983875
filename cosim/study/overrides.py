"""Scenario overrides ``section.key=VALUE`` and a scenario's TOML text.

:func:`apply_overrides` is the one function the sweep uses to change a
scenario: ``cosim.config.scenario.apply_overrides``, the same as ``cosim run --set``
(each VALUE in TOML value syntax, validated by the schema with the same
``[section].key`` errors as a scenario file).

:func:`scenario_toml` writes a validated scenario back as TOML text (for runs
whose processes load the scenario from a file: ``--transport udp``).
"""
from __future__ import annotations

import json
import math
import tomllib
from typing import Any

from cosim.errors import ScenarioError
from cosim.config.scenario import Scenario, apply_overrides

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



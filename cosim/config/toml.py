"""The one TOML writer of the project: a value (``--set`` items, the overrides a run
records) and a validated scenario's whole text (the file a UDP run's processes load).

A string is written as a JSON string, which is a TOML basic string; a dict as an inline
table (its keys the schema's bare names, a None value left out, as TOML has no null).
"""
from __future__ import annotations

import json
import math
from typing import Any

__all__ = ["scenario_toml", "toml_value"]


def toml_value(v: Any) -> str:
    """A Python value read from TOML (bool, int, float, str, lists and tables of them),
    written back in TOML value syntax."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else
                                             "-inf" if v == -math.inf else repr(v))
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()
                               if x is not None) + "}"
    if isinstance(v, int):
        return str(v)
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as a TOML value")


def scenario_toml(sections: dict[str, dict[str, Any] | None]) -> str:
    """A scenario's checked sections (``Scenario.sections``) as TOML text: one table per
    section given, keys whose value is None left out."""
    lines = []
    for section, values in sections.items():
        if values is None:
            continue
        lines.append(f"[{section}]")
        lines += [f"{k} = {toml_value(v)}" for k, v in values.items() if v is not None]
        lines.append("")
    return "\n".join(lines)

"""README.md's fenced code blocks, for the tests that run them (docs/testing.md, "README").

``blocks(lang)`` lists the blocks of one language in document order; ``run_block(needle)``
executes the one Python block containing ``needle`` in a fresh namespace and returns that
namespace, so a test uses what README defines (its classes, its registered entries) and
nothing of its own.
"""
from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```(\w*)\n(.*?)^```$", re.S | re.M)


def blocks(lang: str | None = None, text: str | None = None) -> list[tuple[int, str, str]]:
    """``(line, lang, code)`` of every fenced block (of ``lang`` if given), in order."""
    text = README.read_text() if text is None else text
    out = []
    for m in FENCE.finditer(text):
        if lang is None or m.group(1) == lang:
            out.append((text.count("\n", 0, m.start()) + 1, m.group(1), m.group(2)))
    return out


def run_block(needle: str) -> dict:
    """Execute README's one Python block containing ``needle``; its namespace."""
    found = [(line, code) for line, _, code in blocks("python") if needle in code]
    assert len(found) == 1, f"{len(found)} Python blocks of README.md contain {needle!r}"
    line, code = found[0]
    ns: dict = {"__name__": f"README_line{line}"}
    exec(compile(code, f"README.md:{line}", "exec"), ns)   # noqa: S102 - README's own example
    return ns

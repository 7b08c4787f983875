"""README.md's examples run as written (docs/testing.md, "README").

* Every ``cosim ...`` command of a ``sh`` block (each ``&&``-separated part that starts with
  ``cosim``) and every ``python`` block runs, in document order, in a scratch directory that
  holds copies of ``scenarios/`` and ``studies/`` with ``duration_s`` cut to
  :data:`SHORT_S` (so the commands are README's own, their run directories too). Each must
  exit 0 / raise nothing.
* The output README shows for the quick start has the lines, and the labels, that the run
  prints.
* Every option an inline ```cosim ...``` of README names is an option of that command.
"""
from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil
from pathlib import Path

import pytest

from controllers.registry import LAWS
from cosim.plants.registry import PLANTS
from cosim.run.transports import TRANSPORTS

from .readme import README, blocks

ROOT = Path(__file__).resolve().parents[1]
SHORT_S = 1.0   # every scenario's and study's duration_s in the scratch copies


def _scratch(tmp: Path) -> Path:
    for sub in ("scenarios", "studies"):
        shutil.copytree(ROOT / sub, tmp / sub)
        for f in (tmp / sub).glob("*.toml"):
            f.write_text(re.sub(r"(?m)^duration_s = .*$", f"duration_s = {SHORT_S}",
                                f.read_text()))
    return tmp


def _cosim_commands(code: str) -> list[str]:
    cmds = []
    for line in code.splitlines():
        for part in re.split(r"&&|;", line):
            part = part.strip()
            if part.startswith("cosim "):
                cmds.append(part)
    return cmds


def _labels(text: str) -> list[str]:
    """The label of each line of a run's printed summary (the numbers left out)."""
    out = []
    for line in text.strip().splitlines():
        label = line.split("  ")[1] if line.startswith("  ") else line.split(":")[0]
        out.append(re.sub(r"[-+\d.e]+", "#", label))
    return out


@pytest.fixture
def clean_registries():
    before = {r: set(r.names()) for r in (LAWS, PLANTS, TRANSPORTS)}
    yield
    for reg, names in before.items():
        for name in set(reg.names()) - names:
            reg.unregister(name)


def test_readme_examples_run_as_written(tmp_path, monkeypatch, clean_registries):
    from cosim.cli import main

    monkeypatch.chdir(_scratch(tmp_path))
    printed = {}
    steps = 0
    for line, lang, code in blocks():
        if lang == "sh":
            for cmd in _cosim_commands(code):
                out = io.StringIO()
                with contextlib.redirect_stdout(out):
                    code_ = main(shlex.split(cmd)[1:])
                assert code_ == 0, f"README.md:{line}: `{cmd}` exited {code_}"
                printed[cmd] = out.getvalue()
                steps += 1
        elif lang == "python":
            ns = {"__name__": f"README_line{line}"}
            with contextlib.redirect_stdout(io.StringIO()):
                exec(compile(code, f"README.md:{line}", "exec"), ns)   # noqa: S102
            steps += 1
    assert steps >= 7   # 3 cosim commands, 4 Python blocks (when this test was written)
    shown = [code for _, lang, code in blocks("") if code.startswith("paper_13uav: ")]
    assert len(shown) == 1, "README's quick-start output block"
    assert _labels(printed["cosim run scenarios/paper_13uav.toml"]) == _labels(shown[0])


def _options(parser) -> dict[str, set[str]]:
    import argparse

    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    # a renamed option's old spelling (help suppressed) is not for README
    opts = {name: {o for a in p._actions if a.help != argparse.SUPPRESS
                   for o in a.option_strings}
            for name, p in sub.choices.items()}
    opts[""] = {o for a in parser._actions for o in a.option_strings}
    return opts


def test_every_option_readme_names_exists():
    from cosim.cli import _parser

    opts = _options(_parser()[0])
    text = FENCED.sub("", README.read_text())
    spans = re.findall(r"`(cosim [^`]+)`", text)
    assert len(spans) > 20
    for span in spans:
        words = span.replace("\\|", " ").split()
        cmd = words[1] if not words[1].startswith("-") else ""
        # `cosim COMMAND --help`: a placeholder stands for every command
        names = [n for n in opts if n] if cmd.isupper() else [cmd]
        assert all(n in opts for n in names), f"README: `{span}`: no command {cmd!r}"
        for w in words[1:]:
            flag = w.strip("[](),|").split("=")[0]
            for n in names if flag.startswith("--") else ():
                assert flag in opts[n], f"README: `{span}`: cosim {n} has no {flag}"


FENCED = re.compile(r"^```.*?^```$", re.S | re.M)

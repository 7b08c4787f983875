"""Every command follows the one exit-code table (cosim.cli.common, README "Exit codes").

Each command is run (in this process, through ``cosim.cli.main``) into each code the table
gives it: 0 done, 1 failed while working, 2 bad input, 3 a program missing, 130 SIGTERM.
A SIGTERM is raised inside the command (a function it calls is replaced by one that
signals this process), so it arrives while the command works, on any machine. The plant
and controller processes are in tests/test_net_config.py (they bind UDP ports).
"""
from __future__ import annotations

import functools
import re
import signal
import stat
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.cli.common import COMMAND_EXIT_CODES, EXIT_CODES
from cosim.run import RunOptions, execute
from cosim.config.scenario import load_scenario

from .conftest import with_first_gamma
from .readme import README

ROOT = Path(__file__).resolve().parents[1]
PAPER = str(ROOT / "scenarios" / "paper_13uav.toml")
QUICK = ["--duration", "0.2", "--no-record", "--no-report", "-q"]


def _sigterm(*args, **kwargs):
    signal.raise_signal(signal.SIGTERM)
    raise AssertionError("SIGTERM did not interrupt the command")


def _raise(exc):
    def f(*args, **kwargs):
        raise exc
    return f


def fail_task(task, sc, run_dir, record=False):
    """A sweep task that fails (importable by the Dask workers)."""
    raise RuntimeError("made to fail")


class _Killed(BaseException):
    pass


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    """A finished run, a diverged run (exit 1), a killed run's journal, a fake viewer."""
    tmp = tmp_path_factory.mktemp("cli")
    assert main(["run", PAPER, *QUICK, "--out", str(tmp / "ok")]) == 0
    blowup = tmp / "blowup.toml"
    blowup.write_text(with_first_gamma(Path(PAPER).read_text())
                      .replace('sign = "proof"', 'sign = "printed"')
                      .replace("divergence_speed_mps = 10000.0", "divergence_speed_mps = 200.0"))
    calls = []

    def kill_at_second_sample(t_s, wall_s, swarm):
        calls.append(t_s)
        if len(calls) == 2:
            raise _Killed
    with pytest.raises(_Killed):
        execute(load_scenario(PAPER), RunOptions(out_dir=tmp / "killed", duration_s=1.0,
                                                 record=False, report=False, flush_s=0.0,
                                                 progress=kill_at_second_sample))
    assert (tmp / "killed" / "run.partial.json").is_file()
    for name, body in (("viewer_ok", "exit 0"), ("viewer_fails", "exit 5"),
                       ("viewer_term", "kill -TERM $PPID; exec sleep 60")):
        f = tmp / name
        f.write_text(f"#!/bin/sh\n{body}\n")
        f.chmod(f.stat().st_mode | stat.S_IXUSR)
    (tmp / "rrd").mkdir()
    (tmp / "rrd" / "recording.rrd").write_bytes(b"")
    return {"tmp": tmp, "ok": tmp / "ok", "blowup": blowup, "killed": tmp / "killed"}


def _study(tmp: Path, name: str) -> str:
    f = tmp / f"{name}.toml"
    f.write_text(f'[study]\nname = "{name}"\nbase = "{PAPER}"\nduration_s = 0.2\n'
                 '[vary]\nseeds = [1]\n')
    return str(f)


def _case(code, d, tmp, mp, command):   # noqa: C901 - one table of cases
    """Set up ``command`` to end with ``code``; its argv."""
    import cosim.cli.report as cli_report

    ok, nowhere = str(d["ok"]), str(tmp / "nowhere")
    out = ["--out", str(tmp / "out")]
    if command == "run":
        return {0: ["run", PAPER, *QUICK, *out],
                1: ["run", str(d["blowup"]), "--duration", "5", "-q", *out],
                2: ["run", PAPER, "--set", "nope.x=1"],
                130: ["run", PAPER, *QUICK, *out]}[code]
    if command == "rerun":
        if code == 1:
            assert main(["run", str(d["blowup"]), "--duration", "5", "-q",
                         "--out", str(tmp / "b")]) == 1
        return {0: ["rerun", ok, "--no-record", "--no-report", "-q", *out],
                1: ["rerun", str(tmp / "b"), "-q", *out], 2: ["rerun", nowhere],
                130: ["rerun", ok, "-q", *out]}[code]
    if command == "report":
        if code == 1:
            import cosim.output.report as report
            mp.setattr(report, "fig_estimate", _raise(ValueError("Axis limits")))
        return ["report", ok if code != 2 else nowhere, "-q"]
    if command == "record":
        if code == 3:
            import cosim.output.recording as recording
            mp.setattr(recording, "record_run_dir", _raise(ImportError("no rerun")))
        return ["record", ok if code != 2 else nowhere, "-q"]
    if command == "replay":
        viewer = {0: "viewer_ok", 1: "viewer_fails", 130: "viewer_term"}.get(code)
        mp.setattr(cli_report, "find_viewer",
                   lambda: None if viewer is None else str(d["tmp"] / viewer))
        return ["replay", str(d["tmp"] / "rrd") if code != 2 else nowhere]
    if command == "recover":
        if code == 0:
            import shutil
            shutil.copytree(d["killed"], tmp / "killed")
        return ["recover", str(tmp / "killed") if code == 0 else
                (nowhere if code == 2 else ok), "-q"]
    if command == "sweep":
        if code == 1:
            import cosim.study.engine as engine
            mp.setattr(engine, "run_study", functools.partial(engine.run_study,
                                                              task_fn=fail_task))
        study = _study(tmp, "s") if code != 2 else nowhere
        return ["sweep", study, "--workers", "1", *out]
    if command == "generate":
        return ["generate", "--n", "8", "--write", str(tmp / "g.toml")] if code != 2 else \
            ["generate", "--n", "8"]
    if command == "keys":
        stale = tmp / "stale.md"
        stale.write_text("old\n")
        return {0: ["keys", "--write", str(tmp / "k.md")], 1: ["keys", "--check", str(stale)],
                2: ["keys", "--check", nowhere], 130: ["keys", "--write", str(tmp / "k.md")]}[code]
    raise AssertionError(command)


#: for code 130: the function each command calls (module, name), replaced by _sigterm
INTERRUPT_IN = {
    "run": ("cosim.run", "execute"), "rerun": ("cosim.run", "execute"),
    "report": ("cosim.output.report", "write_report"),
    "record": ("cosim.output.recording", "record_run_dir"),
    "replay": None,   # the fake viewer signals its parent
    "recover": ("cosim.run.recover", "recover"), "sweep": ("cosim.study.engine", "run_study"),
    "generate": ("cosim.cli.generate", "generate"),
    "keys": ("cosim.config.reference", "reference_text"),
}

CASES = [(cmd, code) for cmd, codes in COMMAND_EXIT_CODES.items() for code in codes
         if cmd not in ("plant", "controller")]


@pytest.mark.parametrize("command, code", CASES)
def test_each_command_into_each_of_its_exit_codes(command, code, dirs, tmp_path, monkeypatch,
                                                  capsys):
    import importlib

    argv = _case(code, dirs, tmp_path, monkeypatch, command)
    if code == 130 and INTERRUPT_IN[command] is not None:
        module, name = INTERRUPT_IN[command]
        monkeypatch.setattr(importlib.import_module(module), name, _sigterm)
    got = main(argv)
    err = capsys.readouterr().err
    assert got == code, err
    if code in (1, 2, 3):
        assert err.strip(), "a failure says why on stderr"
    if command == "sweep" and code == 0:   # the local cluster's dashboard, or why none
        assert re.search(r"Dask dashboard at http://\S+:\d+/status|the Dask dashboard needs "
                         r"bokeh", err), err
    if code == 130:
        assert "interrupted" in err or "stopped" in err, err


def test_readme_exit_code_table_is_the_code_table():
    """README's table: the codes of EXIT_CODES, each with the commands that can end with it."""
    text = README.read_text()
    rows = re.findall(r"(?m)^\| (\d+) \| ([^|]+) \| ([^|]+) \|$", text)
    table = {int(c): cmds.strip() for c, _, cmds in rows}
    assert sorted(table) == sorted(EXIT_CODES)
    for code, cmds in table.items():
        have = {c for c, codes in COMMAND_EXIT_CODES.items() if code in codes}
        if cmds == "all":
            want = set(COMMAND_EXIT_CODES)
        elif cmds.startswith("all but "):
            want = set(COMMAND_EXIT_CODES) - set(cmds[8:].split(", "))
        else:
            want = set(cmds.split(", "))
        assert have == want, (code, cmds)


def test_a_renamed_option_still_works_with_one_line_of_warning(tmp_path, capsys):
    assert main(["keys", "--out", str(tmp_path / "k.md")]) == 0
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "cosim keys: warning: --out is deprecated, use --write (the old name goes in the next "
        "release)"]
    assert (tmp_path / "k.md").read_text().startswith("# ")

"""cosim report: the figures of a finished run, and a clear error on a non-run dir."""
from __future__ import annotations

import io
import json

import pytest

from cosim.cli import main
from cosim.output.report import FIGURES
from cosim.config.scenario import load_scenario

from .conftest import SCENARIOS, run_scenario

pytest.importorskip("matplotlib")

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    out = {}
    for name in ("paper_13uav.toml", "paper_13uav_conventional.toml"):
        d = tmp_path_factory.mktemp(name.split(".")[0])
        s = run_scenario(load_scenario(SCENARIOS / name), d, duration_s=1.0, record=False)
        assert s["exit_code"] == 0
        out[s["controller"]] = d
    return out


def _is_png(path) -> bool:
    return path.is_file() and path.stat().st_size > 10_000 and path.read_bytes()[:8] == PNG


def test_report_writes_the_figures(two_runs, capsys):
    d = two_runs["paper"]
    assert main(["report", str(d), "--compare", str(two_runs["conventional"])]) == 0
    for name in FIGURES:
        assert _is_png(d / name), name
    assert _is_png(d / f"comparison_{two_runs['conventional'].name}.png")
    for name in FIGURES:  # --compare reports the second run too
        assert _is_png(two_runs["conventional"] / name), name
    printed = capsys.readouterr().out.split()
    assert len(printed) == len(FIGURES) + 1


@pytest.mark.parametrize("make", ["empty", "missing", "not_summary"])
def test_report_fails_clearly_on_a_non_run_dir(tmp_path, capsys, make):
    d = tmp_path / "x"
    if make != "missing":
        d.mkdir()
    if make == "not_summary":
        for f in ("summary.json", "telemetry.parquet", "swarm.parquet"):
            (d / f).write_text(json.dumps({"hello": 1}))
    code = main(["report", str(d)])
    err = capsys.readouterr().err
    assert code != 0
    assert err.startswith("cosim report: ") and err.count("\n") == 1
    assert str(d) in err
    assert "Traceback" not in err


def test_report_on_an_older_run_summary_says_so_in_one_line(two_runs, tmp_path, capsys):
    """A run directory whose summary.json predates a key the figures need (older cosim)."""
    import shutil

    d = tmp_path / "old"
    shutil.copytree(two_runs["paper"], d)
    s = json.loads((d / "summary.json").read_text())
    del s["sensing_radius_m"]
    (d / "summary.json").write_text(json.dumps(s))
    code = main(["report", str(d)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "'sensing_radius_m'" in err and "older cosim" in err


def test_run_writes_the_report_unless_no_report(tmp_path):
    args = ["run", str(SCENARIOS / "paper_13uav.toml"), "--duration", "0.2", "--quiet",
            "--no-record"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert all(_is_png(tmp_path / "a" / name) for name in FIGURES)
    assert main([*args, "--no-report", "--out", str(tmp_path / "b")]) == 0
    assert not list((tmp_path / "b").glob("*.png"))


# --- progress bar (cosim.output.progress): on a terminal only, silent otherwise

class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_only_on_a_terminal_and_not_quiet():
    from cosim.output.progress import ProgressBar, make_progress

    assert make_progress(75.0, "x", {}, stream=io.StringIO()) is None
    assert make_progress(75.0, "x", {}, quiet=True, stream=_Tty()) is None
    assert isinstance(make_progress(75.0, "x", {}, stream=_Tty()), ProgressBar)


def test_progress_line_shows_time_rtf_and_outcome(monkeypatch):
    from cosim.output.progress import make_progress

    monkeypatch.setenv("COLUMNS", "200")       # the line is cut to the terminal's width

    out = _Tty()
    bar = make_progress(75.0, "paper_13uav", {"containment_tol_m": 0.1,
                                              "velocity_spread_tol_mps": 0.05,
                                              "collision_distance_m": 1.0}, stream=out)
    swarm = {"velocity_spread_mps": 0.01, "containment_error_m": 0.02,
             "min_separation_m": 10.0, "malicious_n_neighbours": 4}
    bar(1.0, 0.5, swarm)                       # short runs stay silent
    assert out.getvalue() == ""
    bar(30.0, 3.0, swarm)
    line = out.getvalue()
    assert line.startswith("\r") and "30.0/75 s" in line and "10.00x real time" in line
    assert "now: contained" in line
    bar(31.0, 4.0, {**swarm, "malicious_n_neighbours": 0})
    assert "now: escaped" in out.getvalue()
    bar.close()
    assert out.getvalue().endswith("\r") and "\n" not in out.getvalue()


def test_run_prints_no_progress_when_not_a_terminal(tmp_path, capsys):
    args = ["run", str(SCENARIOS / "paper_13uav.toml"), "--duration", "0.2", "--no-record",
            "--no-report", "--out", str(tmp_path)]
    assert main(args) == 0
    assert "\r" not in capsys.readouterr().out


# --- robustness: non-finite runs, all figures or none, --compare checked first, versions

def _copy_run(src, dst):
    import shutil

    shutil.copytree(src, dst)
    for png in dst.glob("*.png"):   # figures an earlier test wrote
        png.unlink()
    return dst


def _poison(d, values=(float("nan"), float("inf"))):
    """Make the run's later samples non-finite, as a run that blew up writes them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    for name in ("telemetry.parquet", "swarm.parquet"):
        t = pq.read_table(d / name)
        cols = {}
        for c in t.column_names:
            v = t.column(c).to_numpy().copy()
            if v.dtype.kind == "f" and c != "t_s":
                v[len(v) // 2:] = values[0]
                v[-3:] = values[1]
            cols[c] = v
        pq.write_table(pa.table(cols), d / name)
    s = json.loads((d / "summary.json").read_text())
    s["final"]["velocity_spread_mps"] = values[0]
    s["final"]["positions_m"] = [[values[0]] * 2] * s["n_agents"]
    (d / "summary.json").write_text(json.dumps(s))


# a diverged run is drawn without numpy's "invalid value" warnings in the user's terminal
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_report_draws_a_run_that_went_non_finite(two_runs, tmp_path, capsys):
    d = _copy_run(two_runs["paper"], tmp_path / "nan")
    _poison(d)
    assert main(["report", str(d)]) == 0, capsys.readouterr().err
    assert all(_is_png(d / f) for f in FIGURES)


def test_report_writes_all_figures_or_none(two_runs, tmp_path, capsys, monkeypatch):
    from cosim.output import report

    d = _copy_run(two_runs["paper"], tmp_path / "r")

    def broken(*a, **kw):
        raise ValueError("Axis limits cannot be NaN or Inf")

    monkeypatch.setattr(report, "fig_estimate", broken)
    assert main(["report", str(d)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "figures not written" in err
    assert not list(d.glob("*.png"))


def test_compare_checks_the_second_run_before_writing(two_runs, tmp_path, capsys):
    d = _copy_run(two_runs["paper"], tmp_path / "r")
    code = main(["report", str(d), "--compare", str(tmp_path / "missing")])
    assert code == 2 and "missing" in capsys.readouterr().err
    assert not list(d.glob("*.png"))


@pytest.mark.parametrize("version, says", [(None, "no schema_version"),
                                           (99, "schema_version 99")])
def test_report_names_an_unknown_summary_version(two_runs, tmp_path, capsys, version, says):
    d = _copy_run(two_runs["paper"], tmp_path / "v")
    s = json.loads((d / "summary.json").read_text())
    if version is None:
        del s["schema_version"]
    else:
        s["schema_version"] = version
    (d / "summary.json").write_text(json.dumps(s))
    assert main(["report", str(d)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "reads version 1" in err


def test_figure_titles_carry_the_run_id(two_runs, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    titles = []
    real = Figure.savefig

    def savefig(self, *a, **kw):
        titles.append(self._suptitle.get_text())
        return real(self, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    d = _copy_run(two_runs["paper"], tmp_path / "t")
    run_id = json.loads((d / "summary.json").read_text())["run_id"]
    assert run_id.startswith("paper_13uav-")
    assert main(["report", str(d), "--compare", str(two_runs["conventional"])]) == 0
    other = json.loads((two_runs["conventional"] / "summary.json").read_text())["run_id"]
    n = len(FIGURES)
    assert len(titles) == 2 * n + 1
    assert all(run_id in t and other not in t for t in titles[:n])
    assert all(other in t and run_id not in t for t in titles[n:2 * n])
    assert run_id in titles[-1] and other in titles[-1]


def test_a_failed_report_leaves_the_previous_figures_as_they_were(two_runs, tmp_path, capsys,
                                                                   monkeypatch):
    """Nothing lost on failure: figures are drawn beside the old ones, then swapped in."""
    from cosim.output import report

    d = _copy_run(two_runs["paper"], tmp_path / "r")
    before = {f: f"the previous {f}".encode() for f in FIGURES}
    for f, data in before.items():
        (d / f).write_bytes(data)

    def broken(*a, **kw):
        raise ValueError("Axis limits cannot be NaN or Inf")

    monkeypatch.setattr(report, "fig_estimate", broken)
    assert main(["report", str(d)]) == 1
    capsys.readouterr()
    assert {f: (d / f).read_bytes() for f in FIGURES} == before
    assert sorted(p.name for p in d.glob("*.png")) == sorted(FIGURES)


# a diverged run is drawn without numpy's "invalid value" warnings in the user's terminal
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_report_draws_a_run_non_finite_from_its_second_sample(two_runs, tmp_path, capsys):
    """Every window of every figure non-finite but the first sample (NaN, +inf and -inf in
    turn by column): no axis limit may come from them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = _copy_run(two_runs["paper"], tmp_path / "blown")
    values = (float("nan"), float("inf"), float("-inf"))
    for name in ("telemetry.parquet", "swarm.parquet"):
        t = pq.read_table(d / name)
        cols = {}
        for k, c in enumerate(t.column_names):
            v = t.column(c).to_numpy().copy()
            if v.dtype.kind == "f" and c != "t_s":
                v[1:] = values[k % 3]
            cols[c] = v
        pq.write_table(pa.table(cols), d / name)
    assert main(["report", str(d)]) == 0, capsys.readouterr().err
    assert all(_is_png(d / f) for f in FIGURES)
    from cosim.output.report import write_comparison

    assert _is_png(write_comparison(d, two_runs["paper"]))


def test_axis_limits_are_none_unless_both_ends_are_finite():
    from cosim.output.report import _finite_lim

    for lo, hi in [(float("nan"), 1.0), (0.0, float("inf")), (float("-inf"), float("nan"))]:
        assert _finite_lim(lo, hi, 0.1) is None
    assert _finite_lim(0.0, 10.0, 0.1) == (-1.0, 11.0)
    lo, hi = _finite_lim(5.0, 5.0)   # a flat line gets a visible range around it
    assert lo < 5.0 < hi


def test_the_cage_legend_asks_the_law_registry():
    """The legend says the cage is not used by a law that does not fly it (conventional,
    wmsr), and claims nothing about a law this process does not know."""
    from controllers.registry import law_names

    from cosim.output.report import _law_flag

    flies = {name: _law_flag({"controller": name}, "cage") for name in law_names()}
    # paper-detect builds its cages online around the UAVs it flags, so the desired cage of
    # the scenario's Layer 2 at t = 0, which the figures draw, is not one it flies
    assert flies == {"paper": True, "paper-literal": True, "conventional": False,
                     "wmsr": False, "paper-predict": True, "paper-detect": False}
    assert _law_flag({"controller": "someone-elses-law"}, "cage")

"""Study files: expansion into runs, overrides, and refusal of bad input."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest

from cosim.cli import sweep as cli_sweep
from cosim.errors import ScenarioError
from cosim.config.scenario import load_scenario
from cosim.study import StudyError, load_study, parse_study
from cosim.config.scenario import apply_overrides
from cosim.config.toml import scenario_toml
from cosim.study.results import wilson_interval

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "paper_13uav.toml"


def study(body: str, base: str = str(BASE)):
    return parse_study(f'[study]\nname = "t"\nbase = "{base}"\n' + body, "t.toml")


def sweep_args(*argv):
    parser = argparse.ArgumentParser()
    cli_sweep.add_parser(parser.add_subparsers())
    return parser.parse_args(["sweep", *map(str, argv)])


def test_grid_seeds_controllers_plants_expand_in_order():
    st = study('[vary]\ncontrollers = ["paper", "conventional"]\nplants = ["ideal"]\n'
               'seeds = {first = 3, count = 2}\n'
               '[grid]\n"malicious.k_r" = [10.0, 100.0]\nlayer2.kappa_v = [2, 6]\n')
    assert len(st.tasks) == 2 * 2 * 2 * 2 and len(st.scenarios) == 4
    assert st.grid_keys == ("malicious.k_r", "layer2.kappa_v")
    first = st.tasks[0]
    assert (first.controller, first.plant, first.seed) == ("paper", "ideal", 3)
    assert dict(first.overrides) == {"malicious.k_r": 10.0, "layer2.kappa_v": 2}
    assert [t.seed for t in st.tasks[:4]] == [3, 4, 3, 4]
    # each variant is the base scenario with the overrides set, validated
    last = st.scenarios[st.tasks[-1].variant]
    assert last["malicious"]["k_r"] == 100.0 and last["layer2"]["kappa_v"] == 6.0
    assert last["swarm"] == load_scenario(BASE)["swarm"]
    assert len({t.run_id for t in st.tasks}) == len(st.tasks)
    assert len({t.key() for t in st.tasks}) == len(st.tasks)


def test_seed_count_and_defaults_from_the_base():
    st = study("[vary]\nseeds = 3\n")
    assert [t.seed for t in st.tasks] == [1, 2, 3]
    assert {t.controller for t in st.tasks} == {"paper"} and {t.plant for t in st.tasks} == \
        {"ideal"}
    st = study("")
    assert len(st.tasks) == 1 and st.tasks[0].seed == 1


def test_random_draws_are_seeded():
    body = ('[random]\ncount = 5\nseed = {s}\n[random.keys."malicious.k_r"]\n'
            'distribution = "loguniform"\nlow = 1.0\nhigh = 1000.0\n'
            '[random.keys.layer2.kappa_v]\ndistribution = "choice"\nvalues = [2.0, 6.0]\n')
    a, b, c = (study(body.format(s=s)) for s in (7, 7, 8))
    draws = [dict(t.overrides) for t in a.tasks]
    assert draws == [dict(t.overrides) for t in b.tasks]
    assert draws != [dict(t.overrides) for t in c.tasks]
    assert all(1.0 <= d["malicious.k_r"] <= 1000.0 for d in draws)
    assert {d["layer2.kappa_v"] for d in draws} <= {2.0, 6.0}
    assert a.random_keys == ("layer2.kappa_v", "malicious.k_r")
    assert a.scenarios[2]["malicious"]["k_r"] == draws[2]["malicious.k_r"]


def test_set_applies_to_every_run():
    st = study('[set]\n"outcome.containment_tol_m" = 0.2\n[vary]\nseeds = 2\n')
    assert all(sc["outcome"]["containment_tol_m"] == 0.2 for sc in st.scenarios)


def test_shipped_studies_validate():
    sizes = {"smoke": 4, "seeds_100": 400, "gains": 80}
    for name, n in sizes.items():
        st = load_study(ROOT / "studies" / f"{name}.toml")
        assert len(st.tasks) == n, name
        assert {t.transport for t in st.tasks} == {"inproc"}
    smoke = load_study(ROOT / "studies" / "smoke.toml")
    assert {(t.controller, t.seed) for t in smoke.tasks} == \
        {("paper", 1), ("paper", 2), ("conventional", 1), ("conventional", 2)}
    assert {t.duration_s for t in smoke.tasks} == {10.0}


@pytest.mark.parametrize("path", sorted((ROOT / "studies").glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_study_loads_with_distinct_runs(path):
    st = load_study(path)
    assert st.tasks and len({t.run_id for t in st.tasks}) == len(st.tasks)


@pytest.mark.parametrize("body, names", [
    ("[vary]\nseed = [1]\n", "[vary].seed: unknown key"),
    ("[vary]\nseeds = [1, 2.5]\n", "[vary].seeds: expected an integer"),
    ("[vary]\nseeds = []\n", "[vary].seeds: empty"),
    ("[vary]\ncontrollers = []\n", "[vary].controllers: empty"),
    ('[vary]\nplants = ["ideal", "glider"]\n', "[vary].plants: must be among"),
    ("[grid]\n", "[grid]: empty grid"),
    ('[grid]\n"malicious.k_r" = []\n', "[grid].malicious.k_r: empty list"),
    ('[grid]\n"malicious.k_r" = 10.0\n', "[grid].malicious.k_r: expected a list"),
    ('[grid]\n"malicious.k_rr" = [1.0]\n', "unknown key [malicious].k_rr"),
    ('[grid]\n"malicious.k_r" = ["big"]\n', "[malicious].k_r: expected a number"),
    ('[grid]\n"layer2.cage_radius_m" = [30.0]\n', "[layer2].cage_radius_m must be in"),
    ('[grid]\nk_r = [1.0]\n', "[grid].k_r: expected a scenario key"),
    ("[studdy]\n", "[studdy]: unknown section"),
    (('[random]\ncount = 2\nseed = 1\n[random.keys."malicious.k_r"]\n'
      'distribution = "gauss"\n'), "[random.keys].malicious.k_r.distribution: must be one of"),
    (('[random]\ncount = 2\nseed = 1\n[random.keys."malicious.k_r"]\n'
      'distribution = "uniform"\nlow = 1.0\n'), "[random.keys].malicious.k_r.high: missing"),
])
def test_bad_study_is_refused_naming_the_key(body, names):
    with pytest.raises(StudyError) as err:
        study(body)
    msg = str(err.value)
    assert names in msg and "\n" not in msg, msg


def test_wrong_type_in_study_section():
    with pytest.raises(StudyError, match=r"\[study\]\.duration_s: expected a number"):
        parse_study(f'[study]\nname = "t"\nbase = "{BASE}"\nduration_s = "long"\n')
    with pytest.raises(StudyError, match=r"\[study\]\.base: missing required key"):
        parse_study('[study]\nname = "t"\n')


def test_missing_base_scenario(tmp_path):
    with pytest.raises(StudyError, match=r"\[study\]\.base: base scenario 'nowhere.toml' "
                                         "not found"):
        parse_study('[study]\nname = "t"\nbase = "nowhere.toml"\n', "t.toml", tmp_path)


def test_cli_bad_input_exits_2_with_one_line_and_starts_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'[study]\nname = "t"\nbase = "{BASE}"\n[grid]\n"malicious.k_r" = []\n')
    out = tmp_path / "out"
    assert cli_sweep.main(sweep_args(bad, "--out", out)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "[grid].malicious.k_r" in err, err
    assert not out.exists()
    missing = tmp_path / "missing.toml"
    missing.write_text('[study]\nname = "t"\nbase = "no/such.toml"\n')
    assert cli_sweep.main(sweep_args(missing, "--out", out)) == 2
    assert "[study].base" in capsys.readouterr().err and not out.exists()
    assert cli_sweep.main(sweep_args(ROOT / "studies" / "smoke.toml", "--workers", 0,
                                     "--out", out)) == 2
    assert "--workers" in capsys.readouterr().err and not out.exists()


def test_overrides_validate_like_a_scenario_file():
    base = load_scenario(BASE)
    sc = apply_overrides(base, ["malicious.k_r=100", "layer3.guard=\"none\""])
    assert sc["malicious"]["k_r"] == 100.0 and sc["layer3"]["guard"] == "none"
    assert sc["layer2"] == base["layer2"]
    for item, names in (("malicious.k_r=[1, 2]", "[malicious].k_r: expected a number"),
                        ("malicious.kr=1", "unknown key [malicious].kr"),
                        ("magic.k=1", "unknown section [magic]"),
                        ("malicious.k_r", "expected section.key=VALUE")):
        with pytest.raises(ScenarioError, match=r".*" + names.replace("[", r"\[")
                           .replace("]", r"\]").replace(".", r"\.")):
            apply_overrides(base, [item])
    # the TOML text of a validated scenario reads back to the same scenario
    path_text = scenario_toml(base.sections)
    again = apply_overrides(path_text, [])
    assert again.sections == base.sections


def test_a_udp_run_of_a_sweep_writes_a_scenario_with_net_impair(tmp_path):
    """A UDP run's processes load the scenario from the file a sweep writes
    (cosim.study.task): with [net.impair] (a table, and a link class's subtable) it must
    be written and read back whole; the writer used to refuse a table."""
    from cosim.study import Task
    from cosim.study.task import scenario_for

    base = load_scenario(ROOT / "scenarios" / "paper_13uav.toml")
    sc = apply_overrides(base, {"net.impair": {"loss": 0.2, "states": {"dup": 0.05}}})
    task = Task(index=0, run_id="0000-paper-ideal-v0-seed1", variant=0, overrides=(),
                controller="paper", plant="ideal", transport="udp", seed=1, duration_s=None)
    again = scenario_for(task, sc, tmp_path)
    assert again.path == str(tmp_path / "scenario.toml")
    assert again["net"]["impair"]["loss"] == 0.2
    assert again["net"]["impair"]["states"] == {"dup": 0.05}
    assert again.sections == sc.sections


def test_the_scenario_file_of_a_udp_run_keeps_each_malicious_agents_table(tmp_path):
    """[malicious.<id>] tables are not among Scenario.sections: the file a sweep writes for
    a UDP run used to leave them out (every malicious agent then had [malicious]'s gains)."""
    from cosim.study import Task
    from cosim.study.task import scenario_for

    sc = load_scenario(ROOT / "scenarios" / "two_malicious_28uav.toml")
    assert sc.malicious_tables()
    task = Task(index=0, run_id="0000-paper-ideal-v0-seed1", variant=0, overrides=(),
                controller="paper", plant="ideal", transport="udp", seed=1, duration_s=None)
    again = scenario_for(task, sc, tmp_path)
    assert again.malicious_agents() == sc.malicious_agents()
    assert again.sections == sc.sections


def test_wilson_interval_matches_published_values():
    # Wilson (1927) 95 % intervals, as tabulated e.g. by Newcombe, Stat. Med. 17 (1998)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == (pytest.approx(0.2366, abs=1e-4), pytest.approx(0.7634, abs=1e-4))
    lo, hi = wilson_interval(81, 263)
    assert (lo, hi) == (pytest.approx(0.2553, abs=1e-4), pytest.approx(0.3662, abs=1e-4))
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def test_udp_runs_get_disjoint_port_blocks():
    from cosim.study.task import UDP_PORT_BLOCKS, udp_base_port

    n = 13
    blocks = [range(udp_base_port(i, n), udp_base_port(i, n) + 2 * n + 1)
              for i in range(UDP_PORT_BLOCKS)]
    ports = [p for b in blocks for p in b]
    assert len(ports) == len(set(ports)) and max(ports) <= 65535 and min(ports) >= 1024
    st = study('[vary]\ntransports = ["inproc", "udp"]\n')
    assert [t.transport for t in st.tasks] == ["inproc", "udp"]


def test_resume_does_not_take_a_row_of_another_task(tmp_path):
    import json

    from cosim.study.task import read_finished_row

    st = study('[vary]\nseeds = 2\n')
    a, b = st.tasks
    (tmp_path / "row.json").write_text(json.dumps({"task_key": a.key(), "status": "ok"}))
    (tmp_path / "summary.json").write_text(json.dumps({"outcome": "contained", "seed": 1}))
    assert read_finished_row(a, tmp_path)["status"] == "ok"
    assert read_finished_row(b, tmp_path) is None
    (tmp_path / "summary.json").write_text("{")          # a summary cut short
    assert read_finished_row(a, tmp_path) is None

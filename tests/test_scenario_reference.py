"""docs/scenario.md is what the schema gives (`cosim keys --write docs/scenario.md`)."""
from pathlib import Path

from cosim.cli import main
from cosim.config.reference import missing_meanings, reference_text

DOC = Path(__file__).resolve().parents[1] / "docs" / "scenario.md"


def test_every_scenario_key_has_a_meaning():
    assert missing_meanings() == []


def test_docs_scenario_md_is_not_stale():
    assert DOC.read_text() == reference_text(), \
        "docs/scenario.md is stale: run `cosim keys --write docs/scenario.md`"


def test_cosim_keys_check_exits_1_on_a_stale_file(tmp_path, capsys):
    stale = tmp_path / "scenario.md"
    stale.write_text(reference_text().replace("sensing radius R", "the radius"))
    assert main(["keys", "--check", str(stale)]) == 1
    assert "stale" in capsys.readouterr().err
    assert main(["keys", "--check", str(DOC)]) == 0

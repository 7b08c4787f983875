"""Every key of every shipped scenario, against values a user may type by mistake.

Property: ``cosim run SCENARIO --set section.key=VALUE`` (in process, ideal
plant, two control periods, no recording, no figures) either exits 2 with one
line naming a ``[section].key`` (or the assumption it breaks), or completes: exit
0 or 1, an outcome from the list, and a non-finite state only ever as
``diverged``. Never a traceback.

``test_every_key_against_fixed_bad_values`` covers every key exhaustively with a
fixed list (parsing only); the hypothesis test draws further values and runs
what the schema accepts.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import re

import pytest

from cosim.cli import main
from cosim.errors import ScenarioError
from cosim.config.scenario import SCHEMA, apply_overrides, load_scenario
from cosim.config.toml import toml_value
from cosim.output.summary import OUTCOMES

from .conftest import SCENARIOS

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402 - after importorskip
from hypothesis import strategies as st  # noqa: E402 - after importorskip

SHIPPED = sorted(SCENARIOS.glob("*.toml"))
KEYS = [(s, k) for s, keys in SCHEMA.items() for k in keys]
FIXED = [math.nan, math.inf, -math.inf, -1, 0, 1e300, -1e300, True, "x", "", [], [math.nan],
         [1.0, "a"], [[1.0]]]
NAMES_A_KEY = re.compile(r"\[\w+\]\.\w+|Assumption \d|--(duration|seed)")


def _message_names_a_key(msg: str, section: str, key: str) -> None:
    assert "\n" not in msg.strip(), msg
    own = msg.split(" (with --set")[0]
    assert f"[{section}].{key}" in own or NAMES_A_KEY.search(own), msg


def test_every_key_against_fixed_bad_values():
    for path in SHIPPED:
        sc = load_scenario(path)
        for section, key in KEYS:
            for value in FIXED:
                try:
                    apply_overrides(sc, {f"{section}.{key}": value})
                except ScenarioError as exc:
                    _message_names_a_key(str(exc), section, key)
                    continue
                # accepted: must be a value of the key's type that is finite where required
                spec = SCHEMA[section][key]
                if isinstance(value, float) and spec.finite:
                    assert math.isfinite(value), (path.name, section, key, value)


VALUES = st.one_of(
    st.sampled_from(FIXED),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**6, max_value=10**6),
    st.text(max_size=4),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=4),
    st.lists(st.integers(min_value=-3, max_value=15), max_size=5),
)


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(argv)
    return code, err.getvalue()


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(path=st.sampled_from(SHIPPED), key=st.sampled_from(KEYS), value=VALUES)
def test_set_any_value_is_one_line_or_a_run_that_completes(tmp_path, path, key, value):
    section, name = key
    sc = load_scenario(path)
    rate = sc["sim"]["control_rate_hz"]
    if (section, name) == ("sim", "control_rate_hz") and isinstance(value, int) \
            and not isinstance(value, bool) and value > 0:
        rate = value
    out = tmp_path / "run"
    argv = ["run", str(path), "--plant", "ideal", "--quiet", "--no-record", "--no-report",
            "--overwrite", "--out", str(out), "--duration", repr(2.0 / rate),
            "--set", f"{section}.{name}={toml_value(value)}"]
    code, err = _run(argv)
    assert "Traceback" not in err
    if code == 2:
        _message_names_a_key(err.removeprefix("cosim: "), section, name)
        return
    assert code in (0, 1), err
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] in OUTCOMES and s["outcome"] != "interrupted"
    assert len(s["overrides"]) == 1
    if code == 1:
        assert err.count("\n") == 1 and s["outcome"] == "diverged", err
    finite = all(math.isfinite(x) for row in s["final"]["positions_m"] for x in row) and \
        all(math.isfinite(x) for row in s["final"]["velocities_mps"] for x in row)
    if not finite:
        assert s["outcome"] == "diverged"

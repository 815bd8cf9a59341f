"""Property, at the command line: a mutated shipped scenario is either valid, or refused by
``wmr-cosim run`` before anything runs, with exit status 2, one line on stderr that names the
file, no traceback, and no results folder.

Hypothesis picks any shipped scenario and mutates it: keys removed, values replaced by other
types, NaN, infinity, negative or zero numbers, unknown keys, and corruptions of the TOML text
itself (truncation, a stray character). Valid mutations are not run (that takes seconds each);
``tests/test_scenario_fuzz.py`` covers the loader alone with more examples.
"""

from __future__ import annotations

import contextlib
import io
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from cosim.cli import main
from cosim.scenario.format import ScenarioError, load_scenario
from tests.conftest import SCENARIOS
from tests.test_scenario_fuzz import REPLACEMENTS, mutate, paths, to_toml

SHIPPED = {path.name: tomllib.loads(path.read_text()) for path in sorted(SCENARIOS.glob("*.toml"))}


@st.composite
def mutated_text(draw: st.DrawFn) -> str:
    data: Any = SHIPPED[draw(st.sampled_from(sorted(SHIPPED)))]
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(paths(data)))
        try:
            action = draw(st.sampled_from(["delete", "replace", "add"]))
            data = mutate(data, where, action, draw(REPLACEMENTS))
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed the path
            continue
    text = to_toml(data)
    corruption = draw(st.sampled_from(["none", "none", "truncate", "insert"]))
    if corruption == "truncate":
        text = text[: draw(st.integers(0, len(text) - 1))]
    elif corruption == "insert":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(["=", "[", '"', "}", "\x00", "é", "\n[x"])) + text[at:]
    return text


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated_text())
def test_refused_scenario_exits_2_in_one_line_and_writes_nothing(tmp_path: Path, text: str) -> None:
    file = tmp_path / "mutated.toml"
    file.write_text(text)
    try:
        load_scenario(file)
    except ScenarioError:
        event("refused")  # the command line must say so, below
    else:
        event("valid")  # not run here
        return
    out = tmp_path / "results"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["run", str(file), "--out", str(out), "--quiet", "--no-figures"])
    lines = err.getvalue().strip().splitlines()
    assert code == 2, err.getvalue()
    assert len(lines) == 1 and str(file) in lines[0], lines
    assert "Traceback" not in err.getvalue()
    assert not out.exists()

"""Property: any mutation of a shipped scenario either loads, or is refused with one line.

Hypothesis mutates the paper's scenario (a key removed, a value replaced by another type, NaN,
infinity, a negative or zero number, an unknown key added) and writes it back as TOML. The
loader must then return a Scenario or raise ScenarioError with a one-line message that names
the file; any other exception is a bug.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.scenario.format import ScenarioError, load_scenario
from tests.conftest import SCENARIOS

BASE = tomllib.loads((SCENARIOS / "paper_fig4.toml").read_text())


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f'"{k}" = {toml_value(v)}' for k, v in value.items()) + "}"
    raise TypeError(type(value))


def to_toml(data: dict[str, Any]) -> str:
    """A TOML text of ``data``: top-level tables and arrays of tables, inline tables below."""
    lines: list[str] = []
    for key, value in data.items():
        if isinstance(value, dict):
            lines.append(f'["{key}"]')
            lines += [f'"{k}" = {toml_value(v)}' for k, v in value.items()]
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for item in value:
                lines.append(f'[["{key}"]]')
                lines += [f'"{k}" = {toml_value(v)}' for k, v in item.items()]
        else:
            lines.insert(0, f'"{key}" = {toml_value(value)}')
    return "\n".join(lines) + "\n"


def paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a value in ``data`` (dict keys and list indices)."""
    out = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else []
    for key, value in items:
        out.append((*prefix, key))
        out += paths(value, (*prefix, key))
    return out


PATHS = paths(BASE)
REPLACEMENTS = st.one_of(
    st.just(float("nan")), st.just(float("inf")), st.just(-1.0), st.just(0), st.just(0.0), st.just(True),
    st.just("text"), st.just([]), st.just([1.0, 2.0]), st.just({}), st.floats(allow_nan=False, width=32),
    st.integers(-5, 5),
)


def mutate(data: Any, path: tuple, action: str, value: Any) -> Any:
    import copy

    out = copy.deepcopy(data)
    parent = out
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if action == "delete":
        del parent[last]
    elif action == "add" and isinstance(parent, dict):
        parent["no_such_key"] = value
    else:
        parent[last] = value
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(st.tuples(st.sampled_from(PATHS), st.sampled_from(["delete", "replace", "add"]), REPLACEMENTS),
             min_size=1, max_size=3)
)
def test_mutated_scenario_loads_or_is_refused_in_one_line(tmp_path: Path, mutations: list) -> None:
    data: Any = BASE
    for path, action, value in mutations:
        try:
            data = mutate(data, path, action, value)
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed the path
            continue
    file = tmp_path / "mutated.toml"
    file.write_text(to_toml(data))
    try:
        load_scenario(file)
    except ScenarioError as err:
        message = str(err)
        assert "\n" not in message and message.startswith(f"{file}: "), message

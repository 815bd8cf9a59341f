"""Overrides of a scenario's parsed TOML: ``"controller.r_c" = 2.0`` before validation.

A path is dot-separated keys, each optionally indexed: ``controller.r_c``,
``disturbance[0].amplitude``, ``plant.initial_state.value[1]``. An index picks an element
of an existing array (an array of tables or of numbers); a key may name a table or a
value the scenario does not have yet (``controller.model.m``), which is then created.
The scenario validator checks the result, so an override is held to the same rules as
the file: :func:`apply_overrides` only refuses paths that cannot be followed.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from typing import Any

_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_INDEX = re.compile(r"\[(\d+)\]")


class OverrideError(ValueError):
    """A path that cannot be followed in the scenario; ``str`` says where and why."""


Step = str | int


def parse_path(path: str) -> tuple[Step, ...]:
    """The steps of ``path``: keys (str) and indexes (int), e.g. ("disturbance", 0, "amplitude").

    Raises:
        OverrideError: not of the form ``key[.key…]`` with optional ``[i]`` indexes.
    """
    steps: list[Step] = []
    for segment in path.split("."):
        match = _SEGMENT.match(segment)
        if match is None:
            raise OverrideError(
                f"expected a path like controller.r_c or disturbance[0].amplitude, got {path!r}"
            )
        steps.append(match.group(1))
        steps.extend(int(i) for i in _INDEX.findall(match.group(2)))
    return tuple(steps)


def _label(steps: tuple[Step, ...]) -> str:
    text = ""
    for step in steps:
        text += f"[{step}]" if isinstance(step, int) else (f".{step}" if text else step)
    return text


def get_value(data: Mapping[str, Any], path: str) -> Any:
    """The value at ``path`` in ``data``; KeyError (naming the path) if there is none."""
    value: Any = data
    for step in parse_path(path):
        if isinstance(step, int):
            if not isinstance(value, list) or step >= len(value):
                raise KeyError(path)
        elif not isinstance(value, Mapping) or step not in value:
            raise KeyError(path)
        value = value[step]
    return value


def set_value(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` in ``data`` (in place) to ``value``, creating missing tables on the way.

    Raises:
        OverrideError: an index past the end of an array, an index into a non-array,
            or a key below a value that is not a table.
    """
    steps = parse_path(path)
    node: Any = data
    for depth, step in enumerate(steps):
        last = depth == len(steps) - 1
        where = _label(steps[:depth]) or "the scenario"
        if isinstance(step, int):
            if not isinstance(node, list):
                raise OverrideError(f"{path}: {where} is not an array")
            if step >= len(node):
                raise OverrideError(f"{path}: {where} has {len(node)} element(s), no index {step}")
        elif not isinstance(node, dict):
            raise OverrideError(f"{path}: {where} is not a table")
        if last:
            node[step] = value
        else:
            if isinstance(step, str) and step not in node:
                node[step] = {} if isinstance(steps[depth + 1], str) else []
            node = node[step]


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of ``data`` with every ``path: value`` of ``overrides`` set, in order."""
    out = copy.deepcopy(dict(data))
    for path, value in overrides.items():
        set_value(out, path, value)
    return out

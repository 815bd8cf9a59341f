"""A TOML table reader that validates as it reads: every error names the file and the key.

:class:`Table` wraps one TOML table with typed getters (number, integer, string, arrays,
sub-tables …) that raise :class:`ScenarioError` with one line
``"<path>: <key>: expected <what>, got <what was found>"``, and refuses unknown keys.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path
from typing import Any

#: Relative tolerance of "is an integer multiple of" [-].
MULTIPLE_TOL = 1e-9


class ScenarioError(Exception):
    """A scenario file that cannot be used; ``str`` is one line naming the file and the key."""


class Required:
    """Marker of a key without a default."""


REQUIRED = Required()
#: "Cls.field must be <what>, got <value>": how the parameter dataclasses phrase a refusal.
_REFUSAL = re.compile(r"^\w+\.(\w+) must be (.+?), got (.+)$")


def describe(value: object) -> str:
    """A short one-line description of a TOML value for an error message."""
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, list):
        text = repr(value)
        return f"the array {text}" if len(text) <= 60 else f"an array of {len(value)} items"
    if isinstance(value, dict):
        return "a table"
    return f"the {type(value).__name__} {value}"


def is_multiple(value: float, base: float) -> bool:
    """Whether ``value`` is k·``base`` for an integer k ≥ 1, to a relative MULTIPLE_TOL."""
    ratio = value / base
    k = round(ratio)
    return k >= 1 and abs(ratio - k) <= MULTIPLE_TOL * ratio


class Table:
    """Reads one TOML table: typed getters that know the file and the dotted key prefix.

    Every key asked for (present or not) is allowed; :meth:`finish` refuses the others.
    """

    def __init__(self, path: Path, prefix: str, data: dict[str, Any]) -> None:
        self.path = path
        self.prefix = prefix
        self.data = data
        self._allowed: list[str] = []

    def key(self, name: str | None) -> str:
        """The dotted key of ``name`` in this table (the table's own key for None)."""
        if name is None:
            return self.prefix
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str | None, expected: str, got: str) -> ScenarioError:
        """A ScenarioError for key ``name``: "<path>: <key>: expected <expected>, got <got>"."""
        message = f"{self.path}: {self.key(name)}: expected {expected}, got {got}"
        return ScenarioError(" ".join(message.split()))

    def has(self, name: str) -> bool:
        """Whether the table has key ``name`` (which becomes an allowed key)."""
        self._allow(name)
        return name in self.data

    def _allow(self, name: str) -> None:
        if name not in self._allowed:
            self._allowed.append(name)

    def _take(self, name: str, default: object, expected: str) -> object:
        self._allow(name)
        if name in self.data:
            return self.data[name]
        if isinstance(default, Required):
            raise self.error(name, expected, "nothing (the key is required)")
        return default

    def _check_number(
        self, name: str, value: object, expected: str, positive: bool, nonnegative: bool
    ) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, expected, describe(value))
        if not math.isfinite(value):
            raise self.error(name, f"{expected} (finite)", describe(value))
        if (positive and value <= 0) or (nonnegative and value < 0):
            raise self.error(name, expected, describe(value))
        return float(value)

    def number(
        self, name: str, default: float | Required = REQUIRED, *, positive: bool = False,
        nonnegative: bool = False,
    ) -> float:
        """A finite real number (an integer is accepted, a boolean is not)."""
        expected = "a positive number" if positive else "a non-negative number" if nonnegative else "a number"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        return self._check_number(name, value, expected, positive, nonnegative)

    def numbers(
        self, name: str, n: int, default: tuple[float, ...] | Required = REQUIRED, *,
        nonnegative: bool = False,
    ) -> tuple[float, ...]:
        """An array of exactly ``n`` finite numbers; an element's key is ``name[i]``."""
        kind = "non-negative numbers" if nonnegative else "numbers"
        value = self._take(name, default, f"an array of {n} {kind}")
        if value is default:
            return value  # type: ignore[return-value]
        if not isinstance(value, list) or len(value) != n:
            raise self.error(name, f"an array of {n} {kind}", describe(value))
        expected = "a non-negative number" if nonnegative else "a number"
        return tuple(
            self._check_number(f"{name}[{i}]", item, expected, False, nonnegative)
            for i, item in enumerate(value)
        )

    def positives(self, names: tuple[str, ...], defaults: object) -> dict[str, float]:
        """Positive numbers ``names``, each defaulting to the attribute of that name of ``defaults``."""
        return {name: self.number(name, getattr(defaults, name), positive=True) for name in names}

    def integer(self, name: str, default: int | Required = REQUIRED, *, minimum: int | None = None) -> int:
        """An integer, ≥ ``minimum`` when one is given."""
        expected = "an integer" if minimum is None else f"an integer ≥ {minimum}"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        if isinstance(value, bool) or not isinstance(value, int) or (minimum is not None and value < minimum):
            raise self.error(name, expected, describe(value))
        return value

    def boolean(self, name: str, default: bool | Required = REQUIRED) -> bool:
        """A TOML boolean (true or false)."""
        value = self._take(name, default, "true or false")
        if not isinstance(value, bool):
            raise self.error(name, "true or false", describe(value))
        return value

    def string(
        self, name: str, default: str | Required = REQUIRED, *, choices: tuple[str, ...] | None = None,
        allow_empty: bool = False,
    ) -> str:
        """A string (non-empty unless ``allow_empty``), one of ``choices`` when they are given."""
        if choices is not None:
            expected = "one of " + ", ".join(repr(c) for c in choices)
        else:
            expected = "a string" if allow_empty else "a non-empty string"
        value = self._take(name, default, expected)
        if value is default:
            return value  # type: ignore[return-value]
        if not isinstance(value, str) or not (value or allow_empty) or (choices and value not in choices):
            raise self.error(name, expected, describe(value))
        return value

    def subtable(self, name: str, *, required: bool = False) -> Table:
        """The sub-table ``name``; an empty one when it is missing and not required."""
        value = self._take(name, REQUIRED if required else {}, f"a table [{self.key(name)}]")
        if not isinstance(value, dict):
            raise self.error(name, f"a table [{self.key(name)}]", describe(value))
        return Table(self.path, self.key(name), value)

    def tables(self, name: str) -> list[Table]:
        """The array of tables ``name`` (``[[name]]``); empty when it is missing."""
        expected = f"an array of tables [[{self.key(name)}]]"
        value = self._take(name, [], expected)
        if not isinstance(value, list):
            raise self.error(name, expected, describe(value))
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise self.error(f"{name}[{i}]", "a table", describe(item))
            out.append(Table(self.path, self.key(f"{name}[{i}]"), item))
        return out

    def finish(self) -> None:
        """Refuse any key that was not asked for."""
        for name in self.data:
            if name not in self._allowed:
                known = ", ".join(self._allowed) if self._allowed else "none"
                raise self.error(name, f"one of the known keys [{known}]", f"the unknown key {name!r}")

    def rejected(self, err: ValueError) -> ScenarioError:
        """A ValueError of a parameter dataclass as a ScenarioError naming the key it is about."""
        match = _REFUSAL.match(str(err))
        if match is None:
            return self.error(None, "valid parameters", str(err))
        return self.error(match.group(1), match.group(2), match.group(3))

    def build(self, cls: type, **kwargs: Any) -> Any:
        """``cls(**kwargs)``, with a refusal of ``cls`` reported as :meth:`rejected`."""
        try:
            return cls(**kwargs)
        except ValueError as err:
            raise self.rejected(err) from err


def read_toml(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{path}: file not found") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read the file ({err.strerror})") from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: TOML syntax error: the file is not valid UTF-8") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(" ".join(f"{path}: TOML syntax error: {err}".split())) from None

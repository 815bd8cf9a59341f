"""Campaign files: a base scenario and what varies, expanded into validated cases.

    [campaign]
    name = "robustness"                       # default: the file's stem
    base = "../scenarios/paper_fig4.toml"     # relative to this file
    seed = 2024                               # required with [random]
    samples = 200                             # random draws per grid point (default 1)

    [set]                                     # the same override in every case
    "controller.model.m" = 80.0

    [grid]                                    # every combination of these values
    "controller.r_c" = [0.5, 1.0, 2.0]

    [random]                                  # drawn for each sample
    "disturbance[0].amplitude" = { uniform = [0.0, 48.0] }
    "disturbance[0].stop" = { uniform = [1.0, 5.0], plus = "disturbance[0].start" }

    [expect]                                  # checked in every case, as a scenario's [expect]
    limit_held = true

    [report]
    error_metric = "windows.settled.rms_position_error"   # default: the last window's
    gamma_metric = "gamma.max"

A key of [set], [grid] and [random] is a path into the base scenario (cosim.scenario.overrides).
Cases are the grid's combinations (last key fastest) times ``samples``: case i is grid point
i // samples and sample i % samples. The draws of sample k for key p come from
``SeedSequence([seed, k, crc32(p)])``: they depend on neither the case's position in a run
nor the other keys, and every grid point sees the same draws (a paired comparison).
Distributions: ``uniform = [lo, hi]``, ``loguniform = [lo, hi]`` (0 < lo), ``normal =
[mean, std]``, ``integers = [lo, hi]`` (both included) and ``choice = [v, …]``; ``plus``
adds the case's value at another path (after [set], [grid] and the draws without ``plus``).

Every case is validated by the scenario loader before anything runs; an error names the
campaign file, the key whose value made the case invalid, and the loader's message.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cosim.scenario.expect import Expectation, check_window_path, read_expectations
from cosim.scenario.format import Scenario, parse_scenario
from cosim.scenario.overrides import OverrideError, apply_overrides, get_value, parse_path
from cosim.scenario.toml_table import ScenarioError, Table, describe, read_toml

DISTRIBUTIONS: tuple[str, ...] = ("uniform", "loguniform", "normal", "integers", "choice")
#: Campaign sections that hold override paths.
OVERRIDE_SECTIONS: tuple[str, ...] = ("set", "grid", "random")


@dataclass(frozen=True)
class Draw:
    """A random override: ``kind`` over ``args``, plus the case's value at ``plus`` if given.

    Attributes:
        path: the overridden path.
        kind: one of :data:`DISTRIBUTIONS`.
        args: [lo, hi] / [mean, std] / the choices.
        plus: a path whose value (in the same case) is added, or None.
    """

    path: str
    kind: str
    args: tuple[Any, ...]
    plus: str | None = None

    def sample(self, seed: int, sample: int) -> Any:
        """The draw of sample number ``sample`` (before ``plus``): a float, or an int for integers."""
        rng = np.random.default_rng(np.random.SeedSequence([seed, sample, zlib.crc32(self.path.encode())]))
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.args[0]), math.log(self.args[1]))))
        if self.kind == "normal":
            return float(rng.normal(self.args[0], self.args[1]))
        if self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1], endpoint=True))
        return self.args[int(rng.integers(len(self.args)))]


@dataclass(frozen=True)
class Case:
    """One run of a campaign: the base scenario with ``overrides``.

    Attributes:
        index: position in the campaign, from 0.
        case_id: its name, e.g. "case-00012": the file cases/<case_id>.json.
        grid_point: index of its grid combination.  sample: its sample number.
        inputs: the varied values, {path: value} ([grid] and [random]).
        overrides: every override, {path: value} ([set], then inputs).
        scenario_data: the base scenario's TOML with the overrides applied.
        scenario: the validated scenario.
    """

    index: int
    case_id: str
    grid_point: int
    sample: int
    inputs: dict[str, Any]
    overrides: dict[str, Any]
    scenario_data: dict[str, Any] = field(repr=False)
    scenario: Scenario = field(repr=False)


@dataclass(frozen=True)
class Campaign:
    """A validated campaign file.

    Attributes:
        path: the campaign file.  name: its name.  description: free text.
        base: the base scenario file.  base_data: its parsed TOML, without [expect].
        base_digest: sha256 of the base file's bytes (a stored case of another base is stale).
        seed: the campaign seed, or None without [random].  samples: draws per grid point.
        fixed: the [set] overrides.  grid: {path: values}.  draws: the [random] overrides.
        expectations: checked in every case.
        error_metric / gamma_metric: the metric paths the figures and summary rank by.
    """

    path: Path
    name: str
    description: str
    base: Path
    base_data: dict[str, Any] = field(repr=False)
    base_digest: str
    seed: int | None
    samples: int
    fixed: dict[str, Any]
    grid: dict[str, tuple[Any, ...]]
    draws: tuple[Draw, ...]
    expectations: tuple[Expectation, ...]
    error_metric: str
    gamma_metric: str

    @property
    def varied(self) -> list[str]:
        """The paths that vary between cases, grid first."""
        return [*self.grid, *(d.path for d in self.draws)]

    @property
    def size(self) -> int:
        """The number of cases."""
        return math.prod(len(v) for v in self.grid.values()) * self.samples


def _check_path(tab: Table, key: str) -> None:
    try:
        parse_path(key)
    except OverrideError:
        raise tab.error(
            key, "a path into the base scenario such as controller.r_c or disturbance[0].amplitude",
            repr(key),
        ) from None


def _read_value(tab: Table, key: str, value: Any) -> Any:
    """Any TOML value: the scenario validator judges it where it lands."""
    tab.has(key)
    return value


def _read_grid(tab: Table) -> dict[str, tuple[Any, ...]]:
    grid = {}
    for key, values in tab.data.items():
        _check_path(tab, key)
        if not isinstance(values, list) or not values:
            raise tab.error(key, "a non-empty array of the values to try", describe(values))
        grid[key] = tuple(_read_value(tab, f"{key}[{i}]", v) for i, v in enumerate(values))
        tab.has(key)
    tab.finish()
    return grid


def _read_draw(tab: Table, key: str) -> Draw:
    spec = tab.subtable(key)
    kinds = [k for k in DISTRIBUTIONS if k in spec.data]
    if len(kinds) != 1:
        expected = "a table with one of " + ", ".join(DISTRIBUTIONS)
        raise tab.error(key, expected, describe(spec.data) if not kinds else f"{', '.join(kinds)}")
    kind = kinds[0]
    for name in DISTRIBUTIONS:
        spec.has(name)
    if kind == "choice":
        raw = spec.data["choice"]
        if not isinstance(raw, list) or not raw:
            raise spec.error("choice", "a non-empty array of values", describe(raw))
        args = tuple(_read_value(spec, f"choice[{i}]", v) for i, v in enumerate(raw))
    elif kind == "integers":
        raw = spec.data["integers"]
        if not (isinstance(raw, list) and len(raw) == 2 and all(type(v) is int for v in raw)):
            raise spec.error("integers", "an array of 2 integers [lo, hi]", describe(raw))
        if raw[0] > raw[1]:
            raise spec.error("integers", "lo ≤ hi", describe(raw))
        args = tuple(raw)
    else:
        lo, hi = spec.numbers(kind, 2)
        if kind == "normal" and hi < 0:
            raise spec.error(kind, "[mean, std] with std ≥ 0", describe(spec.data[kind]))
        if kind != "normal" and lo > hi:
            raise spec.error(kind, "[lo, hi] with lo ≤ hi", describe(spec.data[kind]))
        if kind == "loguniform" and lo <= 0:
            raise spec.error(kind, "[lo, hi] with 0 < lo ≤ hi", describe(spec.data[kind]))
        args = (lo, hi)
    plus = spec.string("plus") if spec.has("plus") else None
    if plus is not None:
        try:
            parse_path(plus)
        except OverrideError:
            raise spec.error("plus", "a path into the base scenario", repr(plus)) from None
        numeric = all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
        if kind == "choice" and not numeric:
            raise spec.error("plus", "numeric choices to add to", describe(list(args)))
    spec.finish()
    return Draw(key, kind, args, plus)


def _read_draws(tab: Table) -> tuple[Draw, ...]:
    draws = []
    for key in list(tab.data):
        _check_path(tab, key)
        draws.append(_read_draw(tab, key))
    tab.finish()
    paths = {d.path for d in draws}
    for d in draws:
        if d.plus is not None and d.plus in paths and next(x for x in draws if x.path == d.plus).plus:
            raise tab.error(f"{d.path}.plus", "a path whose own draw has no plus", repr(d.plus))
    return tuple(draws)


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (the base scenario included, not yet the cases).

    Raises:
        ScenarioError: one line naming the campaign file and the key.
    """
    path = Path(path)
    root = Table(path, "", read_toml(path))
    head = root.subtable("campaign", required=True)
    name = head.string("name", path.stem)
    if "/" in name or "\\" in name:
        raise head.error("name", "a name without path separators", describe(name))
    description = head.string("description", "", allow_empty=True)
    base_name = head.string("base")
    base = (path.parent / base_name).resolve()
    if not base.is_file():
        raise head.error("base", "an existing scenario file", f"{base_name!r} (no file {base})")
    samples = head.integer("samples", 1, minimum=1)
    seed = head.integer("seed", minimum=0) if head.has("seed") else None
    head.finish()
    fixed_tab = root.subtable("set")
    fixed = {}
    for key, value in fixed_tab.data.items():
        _check_path(fixed_tab, key)
        fixed[key] = _read_value(fixed_tab, key, value)
    fixed_tab.finish()
    grid = _read_grid(root.subtable("grid"))
    draws = _read_draws(root.subtable("random"))
    if draws and seed is None:
        raise head.error("seed", "an integer ≥ 0 (the campaign has [random] draws)", "nothing")
    if not draws and samples > 1:
        raise head.error("samples", "1 without [random] draws (every sample would be the same case)",
                         describe(samples))
    for section, keys in (("grid", grid), ("random", [d.path for d in draws])):
        for key in keys:
            if key in fixed:
                raise root.error(f"{section}.{key}", "a path not also in [set]", repr(key))
    for key in grid:
        if key in {d.path for d in draws}:
            raise root.error(f"random.{key}", "a path not also in [grid]", repr(key))
    base_bytes = base.read_bytes()
    base_data = read_toml(base)
    base_data.pop("expect", None)  # the base's own bounds are for the base run; [expect] here applies
    try:
        windows = _window_names(apply_overrides(base_data, fixed))
    except OverrideError as err:
        bad = str(err).split(":", 1)[0]
        raise ScenarioError(f"{path}: set.{bad}: expected a path the base scenario has, got {err}") from None
    expectations = read_expectations(root.subtable("expect"), windows)
    report = root.subtable("report")
    error_metric = report.string("error_metric", f"windows.{windows[-1]}.rms_position_error")
    gamma_metric = report.string("gamma_metric", "gamma.max")
    for key, metric in (("error_metric", error_metric), ("gamma_metric", gamma_metric)):
        check_window_path(report, key, metric, windows)
    report.finish()
    root.finish()
    return Campaign(
        path, name, description, base, base_data, hashlib.sha256(base_bytes).hexdigest(), seed, samples,
        fixed, grid, draws, expectations, error_metric, gamma_metric,
    )


def _window_names(data: Mapping[str, Any]) -> list[str]:
    """The metric windows' names in a scenario's TOML (before validation: the cases check them)."""
    metrics = data.get("metrics")
    tables = metrics.get("window") if isinstance(metrics, Mapping) else None
    names = [w.get("name") for w in tables if isinstance(w, Mapping)] if isinstance(tables, list) else []
    return [str(n) for n in names] or ["all"]


def _validate(
    campaign: Path, culprits: Mapping[str, tuple[str, Any]], base_data: Mapping[str, Any], base: Path,
    overrides: Mapping[str, Any], case: str | None = None, check: bool = True,
) -> tuple[dict[str, Any], Scenario | None]:
    """The TOML ``base_data`` + ``overrides`` and its scenario, or a ScenarioError naming the
    campaign and the key.

    ``culprits``: {path: (section, value)} of the overrides an error may be blamed on.
    ``check``: False to apply the overrides only (the scenario returned is then None).
    """
    where = f" in {case}" if case else ""
    try:
        data = apply_overrides(base_data, overrides)
        return data, parse_scenario(data, base) if check else None
    except OverrideError as err:
        bad = str(err).split(":", 1)[0]
        section = culprits[bad][0] if bad in culprits else "set"
        raise ScenarioError(f"{campaign}: {section}.{bad}: expected a path the base scenario has, "
                            f"got {err}") from None
    except ScenarioError as err:
        message = str(err).removeprefix(f"{base}: ")
        key = message.split(":", 1)[0]
        culprit = next((p for p in culprits if key == p or key.startswith((f"{p}.", f"{p}["))), None)
        culprit = culprit or next((p for p in culprits if p.startswith(key)), None)
        if culprit is None:
            label, got = "campaign.base", "the base scenario with the overrides"
        else:
            label, got = f"{culprits[culprit][0]}.{culprit}", f"{culprit} = {culprits[culprit][1]!r}"
        raise ScenarioError(
            f"{campaign}: {label}: expected a value that makes a valid scenario{where}, got {got} "
            f"(base {base.name}: {message})"
        ) from None


def _resolve_plus(draws: tuple[Draw, ...], values: dict[str, Any], data: Mapping[str, Any]) -> None:
    for d in draws:
        if d.plus is None:
            continue
        if d.plus in values:
            offset = values[d.plus]
        else:
            try:
                offset = get_value(data, d.plus)
            except KeyError:
                offset = None
        if isinstance(offset, bool) or not isinstance(offset, (int, float)):
            raise ScenarioError(f"{d.path}.plus: expected a path to a number, got {describe(offset)}")
        values[d.path] = values[d.path] + offset


def expand(campaign: Campaign) -> list[Case]:
    """Every case of ``campaign``, validated; the same list for the same file, always.

    Raises:
        ScenarioError: a case that is not a valid scenario (the campaign file, the key, the values).
    """
    cases = []
    combos = list(itertools.product(*campaign.grid.values())) if campaign.grid else [()]
    for g, combo in enumerate(combos):
        for k in range(campaign.samples):
            index = g * campaign.samples + k
            case_id = f"case-{index:05d}"
            inputs: dict[str, Any] = dict(zip(campaign.grid, combo, strict=True))
            assert campaign.seed is not None or not campaign.draws
            inputs.update({d.path: d.sample(campaign.seed or 0, k) for d in campaign.draws})
            culprits = {p: ("grid" if p in campaign.grid else "random", inputs[p]) for p in campaign.varied}
            culprits.update({p: ("set", v) for p, v in campaign.fixed.items()})  # matched after the varied
            if any(d.plus for d in campaign.draws):
                drawn, _scenario = _validate(
                    campaign.path, culprits, campaign.base_data, campaign.base, {**campaign.fixed, **inputs},
                    case_id, check=False,
                )
                try:
                    _resolve_plus(campaign.draws, inputs, drawn)
                except ScenarioError as err:
                    raise ScenarioError(f"{campaign.path}: random.{err}") from None
            overrides = {**campaign.fixed, **inputs}
            data, scenario = _validate(
                campaign.path, culprits, campaign.base_data, campaign.base, overrides, case_id
            )
            assert scenario is not None
            cases.append(Case(index, case_id, g, k, inputs, overrides, data, scenario))
    return cases

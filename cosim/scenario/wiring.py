"""The co-simulation wiring of a scenario: extra FMUs, connections, disturbance targets, events.

Every scenario has the two built-in instances ``plant`` (WMRPlant) and ``controller``
(MHHinfController or DFLController), connected as the paper's loop:
``plant.{x,y,phi,v,omega} → controller.{…}`` and ``controller.tau1, tau2 → plant.tau1, tau2``.
A scenario may add FMUs of its own (``[[fmu]]``) and connections (``[[connection]]``); a
connection into an input replaces the default one into that input. Disturbances and events
act on any input of any instance. Every name is checked against the FMUs' variables on load.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from cosim.master.manipulators import ACTIONS, Event
from cosim.scenario.toml_table import ScenarioError, Table, describe, is_multiple
from plant_models.robot import STATE_NAMES

BUILTIN = ("plant", "controller")


@dataclass(frozen=True)
class FMUSpec:
    """An FMU the scenario adds: instance name, file, communication step [s], parameters."""

    name: str
    path: Path
    step: float
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Link:
    """``source.output → target.input`` between two instances."""

    source: str
    output: str
    target: str
    input: str


@dataclass(frozen=True)
class EventSpec:
    """An event on the input ``instance.variable``."""

    instance: str
    variable: str
    event: Event


def builtin_variables(controller_kind: str) -> dict[str, dict[str, str]]:
    """{instance: {variable: causality}} of the built-in plant and controller FMU classes.

    Only the controller kind's own FMU class is imported; it imports its solver only when it
    makes its controller (fmus/mhhinf.py), which a probe does not.
    """
    from fmus.plant import WMRPlant

    controller: type
    if controller_kind == "mh_hinf":
        from fmus.mhhinf import MHHinfController

        controller = MHHinfController
    else:
        from fmus.dfl import DFLController

        controller = DFLController
    out = {}
    for name, cls in (("plant", WMRPlant), ("controller", controller)):
        probe = cls(instance_name="probe")
        out[name] = {v.name: _kind(v.causality.name, v.variability.name) for v in probe.vars.values()}
    return out


def _kind(causality: str, variability: str | None) -> str:
    """A variable's causality, with a tunable parameter told apart: "tunable"."""
    return "tunable" if causality == "parameter" and variability == "tunable" else causality


def fmu_variables_of(path: Path) -> dict[str, str]:
    """{variable: causality} of an FMI 2.0 co-simulation FMU file, in file order."""
    from fmpy import read_model_description

    md = read_model_description(str(path))
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise ValueError("not an FMI 2.0 co-simulation FMU")
    return {v.name: _kind(v.causality, v.variability) for v in md.modelVariables}


def fmu_variables(tab: Table, key: str, path: Path) -> dict[str, str]:
    """:func:`fmu_variables_of`, or a ScenarioError naming ``key``."""
    if not path.is_file():
        raise tab.error(key, "an existing .fmu file", f"{str(path)!r} (not found)")
    try:
        return fmu_variables_of(path)
    except Exception as exc:  # fmpy raises many kinds for a broken file
        raise tab.error(key, "an FMI 2.0 co-simulation FMU", f"{str(path)!r} ({exc})") from None


#: What a robot FMU given as ``[plant] fmu`` must have: WMRPlant's inputs, outputs and ξ(0).
PLANT_INTERFACE: dict[str, tuple[str, ...]] = {
    "input": ("tau1", "tau2", "w1", "w2"),
    "output": (*STATE_NAMES, "tau1_applied", "tau2_applied"),
    "parameter": tuple(f"{name}0" for name in STATE_NAMES),
}


def missing_plant_variables(variables: dict[str, str]) -> list[str]:
    """The variables of :data:`PLANT_INTERFACE` that ``variables`` ({name: causality}) lacks,
    as "name (causality)"; a tunable parameter counts as a parameter."""
    missing = []
    for causality, names in PLANT_INTERFACE.items():
        accepted = ("parameter", "tunable") if causality == "parameter" else (causality,)
        missing += [f"{n} ({causality})" for n in names if variables.get(n) not in accepted]
    return missing


def default_links() -> list[Link]:
    """The paper's loop between the built-in instances."""
    links = [Link("plant", s, "controller", s) for s in STATE_NAMES]
    return links + [Link("controller", f"tau{j}", "plant", f"tau{j}") for j in (1, 2)]


class Wiring:
    """Reads ``[[fmu]]``, ``[[connection]]`` and ``[[event]]`` and checks names against variables."""

    def __init__(
        self,
        root: Table,
        base_step: float,
        stop_time: float,
        controller_kind: str,
        plant_variables: Mapping[str, str] | None = None,
    ) -> None:
        self.variables = builtin_variables(controller_kind)
        if plant_variables is not None:  # the user's robot FMU instead of WMRPlant, as read and
            self.variables["plant"] = dict(plant_variables)  # checked by the caller
        self.fmus: list[FMUSpec] = []
        for tab in root.tables("fmu"):
            self.fmus.append(self._read_fmu(tab, base_step))
        links: list[Link] = []
        for tab in root.tables("connection"):
            link = self._read_link(tab)
            if any((lk.target, lk.input) == (link.target, link.input) for lk in links):
                raise tab.error(
                    "to", "an input no other [[connection]] feeds", f"'{link.target}.{link.input}' again"
                )
            links.append(link)
        fed = {(lk.target, lk.input) for lk in links}
        self.links = tuple(lk for lk in default_links() if (lk.target, lk.input) not in fed) + tuple(links)
        self.events = tuple(self._read_event(tab, stop_time) for tab in root.tables("event"))

    def _read_fmu(self, tab: Table, base_step: float) -> FMUSpec:
        name = tab.string("name")
        if name in self.variables or not name.isidentifier():
            raise tab.error(
                "name", "a new instance name (an identifier, not plant or controller)", describe(name)
            )
        path = (tab.path.parent / tab.string("path")).resolve()
        self.variables[name] = fmu_variables(tab, "path", path)
        step = tab.number("step", base_step, positive=True)
        if not is_multiple(step, base_step):
            raise tab.error("step", f"an integer multiple of scenario.step ({base_step!r})", describe(step))
        params_tab = tab.subtable("parameters")
        params = {}
        for key in list(params_tab.data):
            if self.variables[name].get(key) not in ("parameter", "tunable"):
                raise params_tab.error(key, f"a parameter of {path.name}", f"{key!r}")
            params[key] = params_tab.number(key)
        params_tab.finish()
        tab.finish()
        return FMUSpec(name, path, step, params)

    def variable(self, tab: Table, key: str, causality: str, tunable: bool = False) -> tuple[str, str]:
        """``instance.variable`` from key ``key``, checked to exist with that causality
        (or, with ``tunable``, to be an input or a tunable parameter)."""
        text = tab.string(key)
        instance, _, var = text.partition(".")
        known = self.variables.get(instance)
        if known is None:
            raise tab.error(
                key,
                f"'<instance>.<{causality}>' with an instance of {sorted(self.variables)}",
                describe(text),
            )
        accepted = (causality, "tunable") if tunable else (causality,)
        if known.get(var) not in accepted:
            names = [v for v, c in known.items() if c in accepted]
            what = f"an {causality} or tunable parameter" if tunable else f"an {causality}"
            raise tab.error(key, f"{what} of {instance} ({', '.join(names)})", describe(text))
        return instance, var

    def _read_link(self, tab: Table) -> Link:
        source, output = self.variable(tab, "from", "output")
        target, input_ = self.variable(tab, "to", "input")
        tab.finish()
        return Link(source, output, target, input_)

    def _read_event(self, tab: Table, stop_time: float) -> EventSpec:
        instance, var = self.variable(tab, "target", "input", tunable=True)
        t = tab.number("time", nonnegative=True)
        if t >= stop_time:
            raise tab.error("time", f"a time before scenario.stop_time ({stop_time!r})", describe(t))
        action = tab.string("action", choices=ACTIONS)
        value = tab.number("value") if action in ("override", "bias", "scale") else 0.0
        until = tab.number("until", math.inf) if action != "reset" else math.inf  # a reset is for good
        if until <= t:
            raise tab.error("until", f"a time after event time ({t!r})", describe(until))
        tab.finish()
        return EventSpec(instance, var, Event(t, action, value, until))


__all__ = ["BUILTIN", "EventSpec", "FMUSpec", "Link", "ScenarioError", "Wiring", "default_links"]

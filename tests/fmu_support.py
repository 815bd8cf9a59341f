"""Helpers for the FMU tests: the FMUs built once per session, and the master's slave with the
conveniences of a test.

``built_fmus`` builds MHHinfController, DFLController and WMRPlant into a temporary folder
with ``build_fmu.build`` and returns ``{name: path}``. :class:`Slave` is
:class:`cosim.master.slave.Slave` (the one FMI 2.0 wrapper of the project: the callbacks, the
log, fmpy's ``FMU2Slave``, batched gets and sets) instantiated at once, with what tests want
on top: every message logged as ``(status, message)``, values got and set by name (Integer
values as ints), ``fmi2DoStep``'s status instead of an exception, fmi2Reset, and a context
manager that always terminates and frees its instance (a pythonfmu instance left alive when
the interpreter exits can crash it). ``fmu`` is the fmpy ``FMU2Slave`` for the raw calls the
tests make in the wrong order on purpose.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2OK
from fmpy.model_description import ModelDescription

import build_fmu
from cosim.master import slave as master_slave

#: fmi2Status values, for readable assertions.
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

STATE = ("x", "y", "phi", "v", "omega")


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The three FMUs, built once per session into a temporary folder: {name: path}."""
    out = tmp_path_factory.mktemp("fmus")
    paths = build_fmu.build(list(build_fmu.FMUS), out, clean=True, log=lambda _msg: None)
    return {path.stem: path for path in paths}


def extracted(path: Path | str) -> Path:
    """The folder the master extracts ``path`` into (cosim.master.slave.extracted), once per build
    and kept while this process lives, so that the instances of one FMU share one extracted copy
    and one loaded library, as most masters do."""
    return Path(master_slave.extracted(Path(path)))


class Slave(master_slave.Slave):
    """One instance of a co-simulation FMU, instantiated here and freed by :meth:`close` (or ``with``).

    Args:
        path: the .fmu file.
        name: the instance name.
        unzip_dir: the folder the FMU is extracted into; by default :func:`extracted`,
            one folder per build for the whole process (shared by its instances).
        logging_on: the loggingOn argument of fmi2Instantiate.
    """

    def __init__(
        self, path: Path | str, name: str = "instance", unzip_dir: Path | str | None = None,
        logging_on: bool = True,
    ) -> None:
        super().__init__(Path(path), name, None if unzip_dir is None else str(unzip_dir))
        try:
            self.instantiate(logging_on)
        except BaseException:
            self._fmu.freeLibrary()
            raise
        self.time = 0.0

    @property
    def md(self) -> ModelDescription:
        """The model description (``description``)."""
        return self.description

    @property
    def fmu(self) -> FMU2Slave | None:
        """fmpy's FMU2Slave of the instance, None once it is freed."""
        return self._fmu if self._live else None

    # -- logging -------------------------------------------------------------------
    @property
    def messages(self) -> list[tuple[int, str]]:
        """Every message logged so far, as (status, message)."""
        return [(e.status, e.message) for e in self.log]

    def logged(self, status: int | None = None) -> list[str]:
        """The messages logged so far (only those of ``status`` if given)."""
        return [e.message for e in self.log if status is None or e.status == status]

    # -- life cycle ------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, values: Mapping[str, float] | None = None) -> None:
        """setupExperiment, enterInitializationMode, set ``values``, exitInitializationMode."""
        self.setup_experiment(start_time)
        self.enter_initialization_mode()
        if values:
            self.set(values)
        self.exit_initialization_mode()
        self.time = start_time

    def reset(self) -> int:
        """fmi2Reset; returns its status."""
        return self._status(self._fmu.reset)

    def close(self) -> None:
        """Terminate (errors ignored) and free the instance; safe to call twice."""
        self.free()

    def __enter__(self) -> Slave:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- variables ---------------------------------------------------------------------
    def get(self, name: str) -> float | int:  # type: ignore[override]  # one name, as tests read
        """The value of one variable (Real or Integer) by name."""
        return self.get_many([name])[0]

    def get_many(self, names: Iterable[str]) -> list[float | int]:
        """The values of several variables, in the order given (one call per type)."""
        names = list(names)
        values = self.reader(names)()
        integer = [self.variables[n].type == "Integer" for n in names]
        return [int(v) if i else v for v, i in zip(values, integer, strict=True)]

    def outputs(self) -> dict[str, float | int]:
        """Every output by name."""
        names = self.names("output")
        return dict(zip(names, self.get_many(names), strict=True))

    def set(self, values: Mapping[str, float] | None = None, **kwargs: float) -> None:  # type: ignore[override]
        """Set Real or Integer variables by name: ``set({"x": 1.0})`` or ``set(x=1.0)``."""
        items = {**(values or {}), **kwargs}
        if any(self.variables[n].type not in ("Real", "Integer") for n in items):
            raise TypeError(f"only Real and Integer variables can be set: {sorted(items)}")
        if items:
            super().set(list(items), list(items.values()))

    # -- stepping ----------------------------------------------------------------------
    @staticmethod
    def _status(call: Any, *args: Any) -> int:
        try:
            call(*args)
        except FMICallException as exc:
            return int(exc.status)
        return fmi2OK

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep(t, h); returns its status (the time advances on OK)."""
        status = super().do_step(t, h)
        if status == fmi2OK:
            self.time = t + h
        return status

    def step(self, h: float) -> int:
        """One doStep of ``h`` from this wrapper's current time."""
        return self.do_step(self.time, h)

"""Helpers for the FMU tests: the FMUs built once per session, and a small fmpy slave wrapper.

``built_fmus`` builds MHHinfController, DFLController and WMRPlant into a temporary folder
with ``build_fmu.build`` and returns ``{name: path}``. :class:`Slave` wraps fmpy's
``FMU2Slave``: it collects every message the FMU logs as ``(status, message)``, gets and
sets variables by name, returns the status of ``fmi2DoStep`` instead of raising, and is a
context manager that always terminates and frees its instance (a pythonfmu instance left
alive when the interpreter exits can crash it).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pytest
from fmpy import calloc as _calloc
from fmpy import extract, read_model_description
from fmpy import free as _free
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2OK,
)

import build_fmu

#: fmi2Status values, for readable assertions.
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4

STATE = ("x", "y", "phi", "v", "omega")


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The three FMUs, built once per session into a temporary folder: {name: path}."""
    out = tmp_path_factory.mktemp("fmus")
    paths = build_fmu.build(list(build_fmu.FMUS), out, clean=True, log=lambda _msg: None)
    return {path.stem: path for path in paths}


_EXTRACTED: dict[Path, Path] = {}


def extracted(path: Path | str) -> Path:
    """The folder ``path`` is extracted into: ``<path without .fmu>.unzipped`` beside it, once per process.

    The folders are kept for the whole process, so that the instances of one FMU share one
    extracted copy and one loaded library, as most masters do. (Keeping them also made the tests
    independent of a bug fixed since: an FMU of a build could not be instantiated once the folder
    of the first FMU of that build was removed; test_fmus_do_not_depend_on_each_others_resources.)
    """
    path = Path(path).resolve()
    if path not in _EXTRACTED:
        target = path.with_suffix(".unzipped")
        shutil.rmtree(target, ignore_errors=True)
        _EXTRACTED[path] = Path(extract(str(path), target))
    return _EXTRACTED[path]


class Slave:
    """One instance of a co-simulation FMU through fmpy, freed by :meth:`close` (or ``with``).

    Args:
        path: the .fmu file.
        name: the instance name.
        unzip_dir: the folder the FMU is extracted into; by default :func:`extracted`,
            one folder per .fmu file for the whole process (shared by its instances).
        logging_on: the loggingOn argument of fmi2Instantiate.
    """

    def __init__(
        self, path: Path | str, name: str = "instance", unzip_dir: Path | str | None = None,
        logging_on: bool = True,
    ) -> None:
        self.md = read_model_description(str(path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.unzip_dir = str(extracted(path) if unzip_dir is None else unzip_dir)
        self.messages: list[tuple[int, str]] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
        # No fmpy.logging.addLoggerProxy: its printf formatting keeps the Python logger in one
        # global slot, so with two instances alive every message would reach the newest one.
        # pythonfmu passes each message as the format string, so it arrives whole without it.
        self.fmu: FMU2Slave | None = FMU2Slave(
            guid=self.md.guid, unzipDirectory=self.unzip_dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name,
        )
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        except BaseException:
            self.fmu.freeLibrary()
            self.fmu = None
            raise
        self.time = 0.0

    # -- logging -------------------------------------------------------------------
    def _log(self, _env: Any, _instance: bytes, status: int, _category: bytes, message: bytes) -> None:
        self.messages.append((int(status), message.decode("utf-8", "replace") if message else ""))

    def logged(self, status: int | None = None) -> list[str]:
        """The messages logged so far (only those of ``status`` if given)."""
        return [m for s, m in self.messages if status is None or s == status]

    # -- life cycle ------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, values: Mapping[str, float] | None = None) -> None:
        """setupExperiment, enterInitializationMode, set ``values``, exitInitializationMode."""
        assert self.fmu is not None
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        if values:
            self.set(values)
        self.fmu.exitInitializationMode()
        self.time = start_time

    def reset(self) -> int:
        """fmi2Reset; returns its status."""
        assert self.fmu is not None
        return self._status(self.fmu.reset)

    def close(self) -> None:
        """Terminate (errors ignored) and free the instance; safe to call twice."""
        fmu, self.fmu = self.fmu, None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:
                pass
            finally:
                fmu.freeInstance()

    def __enter__(self) -> Slave:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- variables ---------------------------------------------------------------------
    def _vr(self, name: str) -> tuple[int, str]:
        var = self.variables[name]
        return var.valueReference, var.type

    def get(self, name: str) -> float | int:
        """The value of one variable (Real or Integer) by name."""
        assert self.fmu is not None
        vr, kind = self._vr(name)
        if kind == "Integer":
            return self.fmu.getInteger([vr])[0]
        return self.fmu.getReal([vr])[0]

    def get_many(self, names: Iterable[str]) -> list[float | int]:
        """The values of several variables, in the order given (one call per type)."""
        assert self.fmu is not None
        names = list(names)
        reals = [n for n in names if self.variables[n].type == "Real"]
        ints = [n for n in names if self.variables[n].type == "Integer"]
        got: dict[str, float | int] = {}
        if reals:
            got.update(zip(reals, self.fmu.getReal([self.variables[n].valueReference for n in reals]),
                           strict=True))
        if ints:
            got.update(zip(ints, self.fmu.getInteger([self.variables[n].valueReference for n in ints]),
                           strict=True))
        return [got[n] for n in names]

    def outputs(self) -> dict[str, float | int]:
        """Every output by name."""
        names = [v.name for v in self.md.modelVariables if v.causality == "output"]
        return dict(zip(names, self.get_many(names), strict=True))

    def set(self, values: Mapping[str, float] | None = None, **kwargs: float) -> None:
        """Set Real or Integer variables by name: ``set({"x": 1.0})`` or ``set(x=1.0)``."""
        assert self.fmu is not None
        items = {**(values or {}), **kwargs}
        reals = {n: float(v) for n, v in items.items() if self.variables[n].type == "Real"}
        ints = {n: int(v) for n, v in items.items() if self.variables[n].type == "Integer"}
        if len(reals) + len(ints) != len(items):
            raise TypeError(f"only Real and Integer variables can be set: {sorted(items)}")
        if reals:
            self.fmu.setReal([self.variables[n].valueReference for n in reals], list(reals.values()))
        if ints:
            self.fmu.setInteger([self.variables[n].valueReference for n in ints], list(ints.values()))

    # -- stepping ----------------------------------------------------------------------
    @staticmethod
    def _status(call: Any, *args: Any) -> int:
        try:
            call(*args)
        except FMICallException as exc:
            return int(exc.status)
        return fmi2OK

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep(t, h); returns its status instead of raising (the time advances on OK)."""
        assert self.fmu is not None
        status = self._status(self.fmu.doStep, t, h)
        if status == fmi2OK:
            self.time = t + h
        return status

    def step(self, h: float) -> int:
        """One doStep of ``h`` from this wrapper's current time."""
        return self.do_step(self.time, h)


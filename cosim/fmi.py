"""A co-simulation slave on fmpy's FMI 2.0 API: one object per FMU instance.

:class:`Slave` mirrors the standard's calls (instantiate, setupExperiment, enter/exit
initialisation, set/get, doStep, terminate, freeInstance) by variable name, batched per
call, and keeps what the FMU logged, so that the master can report it.
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.model_description import ModelDescription, ScalarVariable

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


def extracted(path: Path) -> str:
    """The FMU extracted once into ``<its folder>/.extracted/<name>-<content hash>/``.

    Kept, not deleted after use: pythonfmu FMUs of one build share their vendored package
    in the interpreter's module table, imported from the folder of the first one loaded,
    so those folders must outlive every instance of the process. Keyed by content, a
    rebuilt FMU gets a new folder.
    """
    path = path.resolve()
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    cache = path.parent / ".extracted"
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only folder: extract below the temporary folder instead
        cache = Path(tempfile.gettempdir()) / "wmr-cosim-extracted"
        cache.mkdir(parents=True, exist_ok=True)
    target = cache / f"{path.stem}-{digest}"
    if not target.is_dir():
        partial = Path(tempfile.mkdtemp(prefix=f".{path.stem}-", dir=target.parent))
        extract(str(path), str(partial))
        try:
            partial.rename(target)
        except OSError:  # another process got there first
            shutil.rmtree(partial, ignore_errors=True)
    return str(target)


@dataclass(frozen=True)
class LogEntry:
    """One message an FMU logged: its FMI status (0 OK … 4 Fatal), category and text."""

    status: int
    category: str
    message: str


class FMIError(Exception):
    """An FMI call returned an error status; says which instance, which call and the log."""

    def __init__(self, instance: str, call: str, status: int, log: Sequence[LogEntry]) -> None:
        self.instance, self.call, self.status = instance, call, status
        tail = "; ".join(e.message for e in log[-3:] if e.status >= 2) or "no message logged"
        super().__init__(f"{instance}: {call} returned {STATUS_NAMES[status]}: {tail}")


class Slave:
    """One FMU instance.

    Args:
        path: the .fmu file.
        name: the instance name.
        unzip_dir: an extracted copy of the same FMU to reuse, or None to extract it.
    """

    def __init__(self, path: Path, name: str, unzip_dir: str | None = None) -> None:
        self.path = Path(path)
        self.name = name
        self.description: ModelDescription = read_model_description(str(self.path))
        if self.description.fmiVersion != "2.0" or self.description.coSimulation is None:
            raise ValueError(f"{self.path}: not an FMI 2.0 co-simulation FMU")
        self.variables: dict[str, ScalarVariable] = {v.name: v for v in self.description.modelVariables}
        self.unzip_dir = unzip_dir or extracted(self.path)
        self.log: list[LogEntry] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._fmu = FMU2Slave(
            guid=self.description.guid, unzipDirectory=self.unzip_dir,
            modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=name,
        )
        self._live = False
        self._vr_cache: dict[tuple[str, ...], list[int]] = {}

    def _on_log(self, env, instance, status, category, message) -> None:
        self.log.append(LogEntry(int(status), (category or b"").decode(), (message or b"").decode()))

    # -- names -------------------------------------------------------------------
    def names(self, causality: str) -> list[str]:
        """Variable names of one causality ("input", "output", "parameter"), in file order."""
        return [v.name for v in self.description.modelVariables if v.causality == causality]

    def _vrs(self, names: tuple[str, ...]) -> list[int]:
        vrs = self._vr_cache.get(names)
        if vrs is None:
            missing = [n for n in names if n not in self.variables]
            if missing:
                raise KeyError(f"{self.name}: no variable {', '.join(missing)} in {self.path.name}")
            vrs = self._vr_cache[names] = [self.variables[n].valueReference for n in names]
        return vrs

    # -- the standard's calls ------------------------------------------------------
    def _call(self, call: str, fn, *args):
        try:
            return fn(*args)
        except FMICallException as exc:
            raise FMIError(self.name, call, int(exc.status), self.log) from None

    def instantiate(self, logging_on: bool = True) -> None:
        try:
            self._fmu.instantiate(callbacks=self._callbacks, loggingOn=logging_on)
        except Exception as exc:  # fmpy raises a plain Exception when fmi2Instantiate returns NULL
            raise FMIError(self.name, "fmi2Instantiate", 3, self.log) from exc
        self._live = True

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, start_time, stop_time)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def set(self, names: Sequence[str], values: Sequence[float | str]) -> None:
        """fmi2SetReal / fmi2SetInteger / fmi2SetString on the named variables (grouped by type)."""
        typed = [(n, v, self.variables[n].type) for n, v in zip(names, values, strict=True)]
        reals = [(n, v) for n, v, kind in typed if kind == "Real"]
        texts = [(n, v) for n, v, kind in typed if kind == "String"]
        ints = [(n, v) for n, v, kind in typed if kind not in ("Real", "String")]
        if texts:
            ns, vs = zip(*texts, strict=True)
            self._call("fmi2SetString", self._fmu.setString, self._vrs(ns), [str(v) for v in vs])
        if reals:
            ns, vs = zip(*reals, strict=True)
            self._call("fmi2SetReal", self._fmu.setReal, self._vrs(ns), [float(v) for v in vs])
        if ints:
            ns, vs = zip(*ints, strict=True)
            self._call("fmi2SetInteger", self._fmu.setInteger, self._vrs(ns), [int(v) for v in vs])

    def get(self, names: Sequence[str]) -> list[float]:
        """fmi2GetReal (and fmi2GetInteger for Integer variables), as floats in ``names`` order."""
        key = tuple(names)
        reals = tuple(n for n in key if self.variables[n].type == "Real")
        ints = tuple(n for n in key if self.variables[n].type != "Real")
        values: dict[str, float] = {}
        if reals:
            got = self._call("fmi2GetReal", self._fmu.getReal, self._vrs(reals))
            values.update(zip(reals, got, strict=True))
        if ints:
            got = self._call("fmi2GetInteger", self._fmu.getInteger, self._vrs(ints))
            values.update(zip(ints, map(float, got), strict=True))
        return [values[n] for n in key]

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep from t by h [s]; returns the status (0 OK, 1 Warning, 2 Discard, …)."""
        try:
            self._fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        except FMICallException as exc:
            return int(exc.status)
        return 0

    def free(self) -> None:
        """fmi2Terminate (if possible) and fmi2FreeInstance; safe to call twice."""
        if not self._live:
            return
        self._live = False
        with contextlib.suppress(FMICallException):
            self._fmu.terminate()
        self._fmu.freeInstance()

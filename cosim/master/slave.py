"""A co-simulation slave on fmpy's FMI 2.0 API: one object per FMU instance.

:class:`Slave` mirrors the standard's calls (instantiate, setupExperiment, enter/exit
initialisation, set/get, doStep, terminate, freeInstance) by variable name, batched per
call, and keeps what the FMU logged, so that the master can report it.

A master that reads or writes the same variables at every step asks once for a
:meth:`Slave.reader` or :meth:`Slave.writer`: the value references and the C arrays are
made then, and each call is one fmi2GetReal / fmi2SetReal (plus one fmi2GetInteger /
fmi2SetInteger if Integer variables are among them) on the FMU's library, without the
per-call argument conversion and logging of fmpy's wrappers.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import os
import re
import secrets
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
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

try:
    import fcntl
except ImportError:  # not a POSIX system: extracted folders are kept by age only
    fcntl = None  # type: ignore[assignment]

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


#: Extracted folders without a lock file (made by an earlier version, or an extraction that
#: died before it made one) that nothing has used for this long are removed when a build is
#: extracted [s].
STALE_AFTER = 24 * 3600.0

#: The file in each extracted folder that the processes using the folder hold a shared lock on.
IN_USE = ".in-use"

#: The lock files this process holds open, by folder: a lock lasts as long as its descriptor.
_held: dict[str, int] = {}

_BUILD = re.compile(r"[^.].*-[0-9a-f]{12}")  # <FMU name>-<content hash>
_STAGING = re.compile(r"\..+-[a-z0-9_]{8}")  # .<FMU name>-<random part> (as tempfile.mkdtemp's too)


def _new_folder(parent: Path, prefix: str) -> Path:
    """A new empty folder ``<parent>/<prefix><8 random hex digits>`` with the mode any folder the
    user makes gets (0o777 less the umask; tempfile.mkdtemp's are 0o700), so that the other
    users of a shared FMU folder can load the build extracted there."""
    for _ in range(100):
        folder = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            folder.mkdir()
        except FileExistsError:
            continue
        return folder
    raise FileExistsError(f"no free name {prefix}… in {parent}")


def extracted(path: Path) -> str:
    """The FMU extracted once into ``<its folder>/.extracted/<name>-<content hash>/``.

    Kept while any process uses it: pythonfmu FMUs of one build share their vendored package
    in the interpreter's module table, imported from the folder of the first one loaded, so
    those folders must outlive every instance of the process. Each process that uses a folder
    holds a shared lock on its :data:`IN_USE` file until it exits (the system drops the locks
    of a process that ends, however it ends). Keyed by content, a rebuilt FMU gets a new
    folder; when one is extracted, every other folder in ``.extracted`` that no process holds
    is removed (builds of any FMU, and the staging folders of extractions that died), so the
    folder holds the builds in use and no more.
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
    for _ in range(10):  # a folder removed by another process between the test and the lock: again
        if not target.is_dir():
            partial = _new_folder(target.parent, f".{path.stem}-")
            if not _hold(partial):  # no other process removes it while it is being extracted
                continue  # (one did, at once)
            try:
                extract(str(path), str(partial))
            except BaseException:
                _release(partial)
                shutil.rmtree(partial, ignore_errors=True)
                raise
            try:
                partial.rename(target)
                fd = _held.pop(str(partial), None)
                if fd is not None:  # the same lock file, in the folder's new place
                    _held[str(target)] = fd
            except OSError:  # another process got there first
                shutil.rmtree(partial, ignore_errors=True)
            finally:
                _release(partial)
            _prune(cache, target)  # a new build: the folders no process uses may go
        if _hold(target):
            break
    else:
        raise OSError(f"{target}: removed by other processes as often as it was extracted")
    with contextlib.suppress(OSError):
        os.utime(target)  # used now
    return str(target)


def _hold(folder: Path) -> bool:
    """Hold a shared lock on ``folder``'s :data:`IN_USE` file for the rest of the process;
    False if the folder was removed meanwhile. Where files cannot be locked: True, unlocked."""
    key = str(folder)
    if key in _held:
        return True
    if fcntl is None:  # no locks (not a POSIX system): kept as before, by age
        return folder.is_dir()
    try:
        fd = os.open(folder / IN_USE, os.O_RDONLY | os.O_CREAT, 0o666)  # others may lock it too
    except FileNotFoundError:  # the folder is gone
        return False
    except OSError:  # a folder this process may read but not write
        return folder.is_dir()
    try:
        fcntl.flock(fd, fcntl.LOCK_SH)  # waits while a _prune holds it to remove the folder
        here = os.stat(folder / IN_USE)
        there = os.fstat(fd)
    except FileNotFoundError:  # removed while this waited
        os.close(fd)
        return False
    except OSError:  # no locks on this file system: kept as before, by age
        os.close(fd)
        return True
    if (here.st_dev, here.st_ino) != (there.st_dev, there.st_ino):
        os.close(fd)
        return False
    _held[key] = fd
    return True


def _release(folder: Path) -> None:
    fd = _held.pop(str(folder), None)
    if fd is not None:
        os.close(fd)


def _prune(cache: Path, keep: Path) -> None:
    """Remove the folders of ``cache`` other than ``keep`` that no process holds: builds, and
    staging folders of extractions that died; those without a lock file only when unused for
    :data:`STALE_AFTER`."""
    now = time.time()
    for folder in cache.iterdir():
        if folder == keep or str(folder) in _held or not (
            _BUILD.fullmatch(folder.name) or _STAGING.fullmatch(folder.name)
        ):
            continue
        with contextlib.suppress(OSError):
            if not folder.is_dir() or folder.is_symlink():
                continue
            try:
                if fcntl is None:
                    raise FileNotFoundError
                fd = os.open(folder / IN_USE, os.O_RDONLY)
            except FileNotFoundError:
                if now - folder.stat().st_mtime > STALE_AFTER:
                    shutil.rmtree(folder, ignore_errors=True)
                continue
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # BlockingIOError: in use
                shutil.rmtree(folder, ignore_errors=True)
            finally:
                os.close(fd)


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
        self._readers: dict[tuple[str, ...], Callable[[], list[float]]] = {}
        self._writers: dict[tuple[str, ...], Callable[[Sequence[float]], None]] = {}

    def _on_log(self, env, instance, status, category, message) -> None:
        # what is not UTF-8 gets replacement characters: an exception here would lose the message
        text = (message or b"").decode("utf-8", "replace")
        self.log.append(LogEntry(int(status), (category or b"").decode("utf-8", "replace"), text))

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
        self._component()  # never a call into a freed (or never instantiated) instance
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
        self._do_step = self._fmu.dll.fmi2DoStep  # argument and result types set by fmpy

    def setup_experiment(self, start_time: float, stop_time: float | None = None) -> None:
        self._call("fmi2SetupExperiment", self._fmu.setupExperiment, None, start_time, stop_time)

    def enter_initialization_mode(self) -> None:
        self._call("fmi2EnterInitializationMode", self._fmu.enterInitializationMode)

    def exit_initialization_mode(self) -> None:
        self._call("fmi2ExitInitializationMode", self._fmu.exitInitializationMode)

    def _calls(self, names: tuple[str, ...], real: str, integer: str) -> list[tuple]:
        """Per variable type among ``names``: (positions in names, call name, C function,
        value references as a C array, C type of the values, Python type of the values)."""
        self._vrs(names)  # a name the FMU lacks: KeyError naming it
        strings = [n for n in names if self.variables[n].type == "String"]
        if strings:  # they go through set(), one fmi2SetString
            raise TypeError(f"{self.name}: {', '.join(strings)}: String variables, not read or written here")
        calls = []
        for call, is_real, ctype, pytype in (
            (real, True, ctypes.c_double, float), (integer, False, ctypes.c_int, int)
        ):
            positions = [i for i, n in enumerate(names) if (self.variables[n].type == "Real") == is_real]
            if positions:
                vrs = [self.variables[names[i]].valueReference for i in positions]
                fn = getattr(self._fmu.dll, call)  # argument and result types set by fmpy
                calls.append((positions, call, fn, (ctypes.c_uint * len(vrs))(*vrs), ctype, pytype))
        return calls

    def _component(self) -> object:
        """The instance's fmi2Component, refused before fmi2Instantiate and after fmi2FreeInstance."""
        component = self._fmu.component
        if component is None or not self._live:
            raise RuntimeError(f"{self.name}: an FMI call on an instance that is not instantiated")
        return component

    def reader(self, names: Sequence[str]) -> Callable[[], list[float]]:
        """A function returning the values of ``names`` (in that order, as floats) at each call.

        One fmi2GetReal for the Real variables, one fmi2GetInteger for the Integer ones.

        Raises:
            KeyError: a name the FMU lacks (when the reader is made).
            FMIError: from the returned function, when the FMU returns Error or Fatal.
        """
        key = tuple(names)
        made = self._readers.get(key)
        if made is not None:
            return made
        calls = [
            (positions, call, fn, vrs, len(positions), (ctype * len(positions))(), pytype)
            for positions, call, fn, vrs, ctype, pytype in self._calls(key, "fmi2GetReal", "fmi2GetInteger")
        ]
        if len(calls) == 1 and calls[0][-1] is float:  # Real variables only: one call
            _, call, fn, vrs, n, buffer, _ = calls[0]

            def read() -> list[float]:
                status = fn(self._component(), vrs, n, buffer)
                if status > 1:
                    raise FMIError(self.name, call, status, self.log)
                return buffer[:]
        else:

            def read() -> list[float]:
                component = self._component()
                values = [0.0] * len(key)
                for positions, call, fn, vrs, n, buffer, _ in calls:
                    status = fn(component, vrs, n, buffer)
                    if status > 1:
                        raise FMIError(self.name, call, status, self.log)
                    for i, v in zip(positions, buffer, strict=True):
                        values[i] = float(v)
                return values

        self._readers[key] = read
        return read

    def writer(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """A function setting ``names`` to the values it is given (in that order) at each call.

        One fmi2SetReal for the Real variables, one fmi2SetInteger for the Integer ones
        (their values converted with ``int``, as before).

        Raises:
            KeyError: a name the FMU lacks (when the writer is made).
            FMIError: from the returned function, when the FMU returns Error or Fatal.
        """
        key = tuple(names)
        made = self._writers.get(key)
        if made is not None:
            return made
        calls = [
            (positions, call, fn, vrs, len(positions), ctype * len(positions), pytype)
            for positions, call, fn, vrs, ctype, pytype in self._calls(key, "fmi2SetReal", "fmi2SetInteger")
        ]

        def write(values: Sequence[float]) -> None:
            if len(values) != len(key):
                raise ValueError(f"{self.name}: {len(values)} values for {len(key)} variables")
            component = self._component()
            for positions, call, fn, vrs, n, array_type, pytype in calls:
                status = fn(component, vrs, n, array_type(*[pytype(values[i]) for i in positions]))
                if status > 1:
                    raise FMIError(self.name, call, status, self.log)

        self._writers[key] = write
        return write

    def set(self, names: Sequence[str], values: Sequence[float | str]) -> None:
        """fmi2SetReal / fmi2SetInteger / fmi2SetString on the named variables (grouped by type)."""
        pairs = list(zip(names, values, strict=True))
        texts = [(n, v) for n, v in pairs if self.variables[n].type == "String"]
        if texts:
            ns, vs = zip(*texts, strict=True)
            self._call("fmi2SetString", self._fmu.setString, self._vrs(ns), [str(v) for v in vs])
        numbers = [(n, v) for n, v in pairs if self.variables[n].type != "String"]
        if numbers:
            ns, vs = zip(*numbers, strict=True)
            self.writer(ns)(vs)

    def get(self, names: Sequence[str]) -> list[float]:
        """fmi2GetReal (and fmi2GetInteger for Integer variables), as floats in ``names`` order."""
        return self.reader(names)()

    def do_step(self, t: float, h: float) -> int:
        """fmi2DoStep from t by h [s]; returns the status (0 OK, 1 Warning, 2 Discard, …)."""
        component = self._component()  # before fmi2Instantiate there is no _do_step yet
        status = self._do_step(component, t, h, 1)  # noSetFMUStatePriorToCurrentPoint: fmi2True
        return int(status)

    def free(self) -> None:
        """fmi2Terminate (if possible) and fmi2FreeInstance; safe to call twice."""
        if not self._live:
            return
        self._live = False
        with contextlib.suppress(FMICallException):
            self._fmu.terminate()
        self._fmu.freeInstance()

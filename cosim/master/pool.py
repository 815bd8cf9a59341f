"""FMU instances kept loaded across runs: one per (FMU, instance name), reset between runs.

A campaign worker runs many cases on the same FMUs. Creating a :class:`~cosim.master.slave.Slave`
reads the model description from the archive, hashes the archive to find its extracted
copy and loads the shared library; instantiating a pythonfmu FMU imports the model. A
:class:`SlavePool` does all that once per worker: its :class:`PooledSlave` s are
instantiated at their first run, and at every later run ``fmi2Reset`` takes them back to
the state of a fresh instance (the FMUs' own tests check that a reset instance runs as a
fresh one does). The master's life cycle is unchanged: its ``free`` at the end of a run
becomes ``fmi2Terminate``, and its next ``instantiate`` becomes ``fmi2Reset``.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from fmpy.fmi1 import FMICallException

from cosim.master.slave import Slave, extracted


class PooledSlave(Slave):
    """A :class:`Slave` whose instance outlives a run: ``instantiate`` after the first is
    ``fmi2Reset``, ``free`` is ``fmi2Terminate`` only; :meth:`close` frees it for good.

    A reset that fails (an instance left in fmi2Fatal) frees the instance and makes a new
    one from the same extracted folder, so the next run still starts from a fresh state.
    """

    def __init__(self, path: Path, name: str, unzip_dir: str | None = None) -> None:
        super().__init__(path, name, unzip_dir)
        self._instantiated = False
        self.instantiations = 0
        self.resets = 0

    def instantiate(self, logging_on: bool = True) -> None:
        self.log.clear()  # what the previous run logged is not this run's
        if self._instantiated:
            try:
                self._fmu.reset()
                self._live = True
                self.resets += 1
                return
            except FMICallException:
                self.close()
                counts = (self.instantiations, self.resets)
                type(self).__init__(self, self.path, self.name, self.unzip_dir)  # new, nothing cached
                self.instantiations, self.resets = counts
        super().instantiate(logging_on)
        self._instantiated = True
        self.instantiations += 1

    def free(self) -> None:
        """fmi2Terminate (errors ignored); the instance stays for the next run."""
        if self._live:
            self._live = False
            with contextlib.suppress(FMICallException):
                self._fmu.terminate()

    def close(self) -> None:
        """fmi2FreeInstance (and the library handle); the slave cannot run again."""
        if self._instantiated:
            self._instantiated = False
            self._live = False
            self._fmu.freeInstance()


class SlavePool:
    """The :class:`PooledSlave` s of one process, made on first use: a ``make_slave`` for
    :func:`cosim.system.build_execution`. Not shared between threads."""

    def __init__(self) -> None:
        self._slaves: dict[tuple[Path, str], PooledSlave] = {}

    def __call__(self, path: Path, name: str) -> Slave:
        key = (Path(path).resolve(), name)
        slave = self._slaves.get(key)
        if slave is None:
            slave = self._slaves[key] = PooledSlave(key[0], name, extracted(key[0]))
        return slave

    def slaves(self) -> list[PooledSlave]:
        """The slaves made so far."""
        return list(self._slaves.values())

    def close(self) -> None:
        """Free every instance."""
        for slave in self._slaves.values():
            slave.close()
        self._slaves.clear()

"""Clarabel's LAPACK and BLAS, loaded without the rest of ``scipy.linalg``.

Clarabel calls LAPACK and BLAS through the function tables of two extension modules,
``scipy.linalg.cython_lapack`` and ``scipy.linalg.cython_blas``, which it imports at its
first PSD solve. Imported the usual way, they import the package ``scipy.linalg`` whole
first: about 0.13 s on this project's machines (its array-API layer pulls in ``numpy.f2py``
and ``numpy.testing``), against about 0.03 s for the two modules alone, and a controller
FMU pays it at every start of its host.

:func:`load` loads the two modules alone and registers them in ``sys.modules`` under their
own names, which is where Clarabel's import finds them. Should the process import
``scipy.linalg`` later, a one-shot import hook binds them to it as attributes, as a usual
import would have, so that other code sees no difference. If anything is unusual
(``scipy.linalg`` already imported, a file not where scipy keeps it), the usual import is
done instead.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType

NAMES = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")


def load() -> None:
    """Make the modules of :data:`NAMES` importable, without importing ``scipy.linalg``."""
    if "scipy.linalg" in sys.modules or all(name in sys.modules for name in NAMES):
        return
    loaded: list[str] = []
    try:
        spec = importlib.util.find_spec("scipy")
        if spec is None or not spec.submodule_search_locations:
            raise ImportError("scipy is not a package on the path")
        folder = Path(next(iter(spec.submodule_search_locations))) / "linalg"
        for name in NAMES:
            if name in sys.modules:
                continue
            path = _extension(folder, name.rsplit(".", 1)[1])
            module_spec = importlib.util.spec_from_file_location(name, path)
            if module_spec is None or module_spec.loader is None:
                raise ImportError(f"no loader for {path}")
            module = importlib.util.module_from_spec(module_spec)
            sys.modules[name] = module
            loaded.append(name)
            module_spec.loader.exec_module(module)
    except Exception:
        for name in loaded:  # only what this function added
            sys.modules.pop(name, None)
        for name in NAMES:
            importlib.import_module(name)
        return
    if loaded:
        sys.meta_path.insert(0, _BindOnImport())


def _extension(folder: Path, leaf: str) -> Path:
    """The extension module file ``leaf`` in ``folder``, for this interpreter."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / (leaf + suffix)
        if path.is_file():
            return path
    raise ImportError(f"no extension module {leaf} in {folder}")


class _BindOnImport(importlib.abc.MetaPathFinder):
    """At the import of ``scipy.linalg``, once: bind the modules of :data:`NAMES` to it."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "scipy.linalg":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None  # found elsewhere: the usual finders go on
        execute = spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            execute(module)
            for name in NAMES:
                if name in sys.modules:
                    setattr(module, name.rsplit(".", 1)[1], sys.modules[name])

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec

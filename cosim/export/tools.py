"""Where a third-party tool's binary is: named by an environment variable, else on the PATH.

OMSimulator and fmusim have no Python package here; they are built from source outside the
project (docs/import_guide.md) and found this way by their runner and their tests.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def find_binary(variable: str, name: str) -> Path | None:
    """The file ``$variable`` names (None if it names no file), else ``name`` on the PATH, else None."""
    named = os.environ.get(variable)
    if named:
        return Path(named) if Path(named).is_file() else None
    found = shutil.which(name)
    return Path(found) if found else None

"""Build the project's FMUs into build/fmus/: ``python build_fmu.py [--clean] [NAME ...]``.

The logic lives in :mod:`cosim.fmu_build`; ``wmr-cosim run`` calls it too, to build missing
or stale FMUs before a co-simulation.
"""

import sys

from cosim.fmu_build import FMUS, build, main  # noqa: F401 - importable from here too

if __name__ == "__main__":
    sys.exit(main())

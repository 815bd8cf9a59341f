"""The co-simulation product: the ``wmr-cosim`` CLI, one run, the scenario as a system of FMUs, the
Python engine and the FMU build (this level), over role packages:

- ``cosim.master``: the FMI slave, the execution (master loop), manipulators, signals, the
  slave pool. Imports nothing else of ``cosim``.
- ``cosim.results``: results files, metrics, figures, comparison. Imports nothing else of
  ``cosim``.
- ``cosim.scenario``: the TOML format, its tables, wiring, overrides, expectations. May import
  ``cosim.master`` and ``cosim.results``.
- ``cosim.export``: SSP, cross-check, Ecos, the signal-source FMU. May import the packages
  above and this level.
- ``cosim.campaign``: campaign files, their sweep and report. May import the packages above
  and this level, not ``cosim.export``.

Imports run one way (``tests/test_layout.py`` checks it); every package may import
``plant_models``, ``references``, ``fmu_controller`` and ``fmus``.
"""

"""The native FMUs: C99 sources (the shared FMI 2.0 layer in ``fmi2/``, the robot in ``plant/``,
the controller core in ``controller/`` and its FMI adapter ``controller_fmu.c``) and the
Python that builds them (``build``) and generates the core's tables (``generate``).

May import: ``plant_models``, ``references``, ``fmu_controller``, ``fmus`` (the pythonfmu twins,
whose variables the native FMUs take over). Nothing from ``cosim``.
"""

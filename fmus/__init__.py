"""The FMUs: thin pythonfmu adapters over the robot and the controllers (``guard`` is the base
that never lets an exception reach the host), and, under ``native/``, the C sources of the
native FMUs.

May import: pythonfmu, ``plant_models``, ``references``, ``fmu_controller``. No control law
lives here. Nothing from ``cosim``.
"""

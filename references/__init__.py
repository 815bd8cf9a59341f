"""Reference trajectories by differential flatness (33): the paper's eight, circles, polylines,
waypoint splines, tables, time scaling, and the feasibility check against the torque limits.

May import: numpy, ``plant_models``. Nothing from ``fmu_controller``, ``fmus`` or ``cosim``.
"""

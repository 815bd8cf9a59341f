"""The controllers: linearisation (8), the LMI problem (31) and its solvers, Algorithm 1
(MH-H∞), and the comparison controller (34)–(35), as plain objects without FMI.

May import: numpy, clarabel, ``plant_models``, ``references``. Nothing from ``fmus`` or
``cosim``.
"""

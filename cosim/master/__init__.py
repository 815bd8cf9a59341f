"""The co-simulation master, after libcosim's vocabulary: a slave per FMU instance
(``slave``), the execution that steps them (``execution``: the master loop), manipulators and
the signals they apply (``manipulators``, ``signals``), and a pool of loaded slaves (``pool``).

May import: fmpy, numpy, ``plant_models``, ``fmu_controller.base``. Nothing else of ``cosim``.
"""

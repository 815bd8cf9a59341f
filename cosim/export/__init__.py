"""The scenario for other tools: an SSP archive (``ssp``), an OSP system structure (``osp``),
the FMI cross-check layout (``crosscheck``), runners of the Ecos simulator (``ecos``) and of
libcosim (``libcosim``), and the signal-source FMU that carries a scenario's disturbances
(``signal_source``).

May import: ``cosim.master``, ``cosim.scenario``, ``cosim.results`` and the top level of
``cosim`` (engine, system, run, fmu_build).
"""

"""The scenario for other tools: an SSP archive (``ssp``), the FMI cross-check layout
(``crosscheck``), a runner of the Ecos simulator (``ecos``), and the signal-source FMU that
carries a scenario's disturbances (``signal_source``).

May import: ``cosim.master``, ``cosim.scenario``, ``cosim.results`` and the top level of
``cosim`` (engine, system, run, fmu_build).
"""

"""The scenario for other tools: an SSP archive (``ssp``), an OSP system structure (``osp``),
the FMI cross-check layout (``crosscheck``), runners of the Ecos simulator (``ecos``), of
libcosim (``libcosim``) and of OMSimulator (``omsimulator``), and the signal-source FMUs that
carry a scenario's disturbances: by JSON (``signal_source``) or as a table for the native
exports (``sampled_signal``), both on one clock of communication points (``clock``), configured
copies of an FMU for hosts that set no String (``fmu_copy``), and where a tool's binary is
(``tools``).

May import: ``cosim.master``, ``cosim.scenario``, ``cosim.results`` and the top level of
``cosim`` (engine, system, run, fmu_build).
"""

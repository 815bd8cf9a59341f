"""The scenario files: the TOML format validated on load (``format``), its table reader
(``toml_table``), the wiring of extra FMUs and events, overrides, the reference table, and the
``[expect]`` expectations.

May import: ``cosim.master``, ``cosim.results`` and the packages outside ``cosim``.
"""

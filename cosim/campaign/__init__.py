"""Campaigns: a base scenario and what varies (``spec``), its cases run on a pool of processes
or a Dask cluster (``sweep``), its report (``report``), and the ``wmr-cosim sweep`` command
(``cli``).

May import: ``cosim.master``, ``cosim.scenario``, ``cosim.results`` and the top level of
``cosim``. Nothing from ``cosim.export``.
"""

"""What a run leaves: ``results.csv`` and ``metrics.json`` written atomically (``writer``),
the figures of merit (``metrics``), the figures (``plots``), several runs side by side
(``compare``).

May import: numpy, matplotlib, ``plant_models``, ``references``, ``fmu_controller``. Nothing
else of ``cosim``.
"""

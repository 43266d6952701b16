"""Sweeps: many points of one scenario, run in batches, results kept row by row.

- ``hil.sweep.points``     grids, seeded random draws, ``--vary`` perturbations of the true
                           plant; every point checked by ``hil.build.load_config`` first
- ``hil.sweep.executors``  how chunks of points run: the batch or scalar engine, on a local
                           process pool or a Dask scheduler
- ``hil.sweep.store``      the results file (CSV or Parquet): one row a point, resumable
- ``hil.sweep.plot``       a heatmap of a 2-D grid, a histogram of a robustness study
- ``hil.sweep.plants``     robustness sets: seeded files of true plants (``--plants FILE``)
- ``hil.sweep.feasibility`` whether a point's true plant can be held at all: the scenario's
                           static thrust within the rotors' input range

``hil sweep`` (``hil/commands/sweep.py``) puts them together; ``docs/sweeps.md`` shows a study.
"""

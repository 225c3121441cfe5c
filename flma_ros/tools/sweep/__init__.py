"""
``sweep``: run a robustness study, thousands to millions of closed-loop runs, on Dask.

A study file declares the axes (a grid, or random draws with a seed) over the
controller, the loop (rate, delay, jitter, sensor noise, quantisation, torque budget),
the plant (mass, inertia and centre-of-mass factors, damping, friction, engine, arm)
and the disturbance, the initial states, the metrics to keep and what "converged"
means. The runs go in batches to a Dask cluster (a LocalCluster on this machine's
cores by default); each finished batch is written at once to a Parquet dataset, so an
interrupted study resumes where it stopped; a report (Markdown and figures) maps the
metric over two axes with the divergence and the theoretical boundaries.

The package, module by module:

- ``study``: the study file's schema and validation, and the runs it declares.
- ``runs``: the runs' groups and one batch through the batch simulator
  (``flma_ros.sim.batch``); one run again with its time series (``--rerun``).
- ``cluster``: Dask (LocalCluster or ``--scheduler``), the batch sizes, the progress line.
- ``dataset``: the Parquet dataset, its provenance, resuming.
- ``report``: report.md and its figures.
- ``cli``: the command line (``python -m flma_ros sweep``).
"""

from flma_ros.tools.sweep.cli import main
from flma_ros.tools.sweep.study import Study, StudyError

__all__ = ['main', 'Study', 'StudyError']

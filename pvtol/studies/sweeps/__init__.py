"""Sweeps on Dask: grid points of gains and parameters, many wind seeds each, into a Parquet dataset.

``spec``   the TOML spec: checked whole, expanded into points
``tasks``  a task is a block of runs of one point: its name, its evaluation on a worker
``store``  the output directory: atomic Parquet files per task, resume, summaries, read_sweep
``run``    the driver on Dask's distributed scheduler (a LocalCluster, or a cluster's address)
``plot``   heatmaps and distributions from a sweep's dataset
"""

from .run import SweepError, SweepResult, sweep
from .spec import Spec, SpecError, load_spec
from .store import SweepDirectoryError, read_sweep

__all__ = ["Spec", "SpecError", "SweepDirectoryError", "SweepError", "SweepResult", "load_spec", "read_sweep", "sweep"]

"""Tasks of a sweep: blocks of runs of one grid point, named, and evaluated on a Dask worker.

A task is runs [first, first + count) of one point. It is evaluated by
``pvtol.montecarlo(..., first_run=first, runs=count, threads=1)`` with the
point's plant and model parameters, gains and scenario: run i of a point
draws its wind from ``run_seed(seed, i)`` whatever the block split, so a
block's rows are those of the point's runs in one batch. The worker uses
its own generated/ (the installed wheel's, or ``$PVTOL_GENERATED``) and its
own compile cache; the kernels are compiled once per worker process (the
backend is kept per process) and the task refuses to run if that
generated/ is not the driver's.
"""

from __future__ import annotations

import os
import socket
import warnings
from dataclasses import dataclass


@dataclass(frozen=True)
class Task:
    """Runs ``first`` .. ``first + count - 1`` of point ``point``."""

    point: int
    first: int
    count: int

    @property
    def name(self) -> str:
        """The task's file stem in the sweep directory (sortable: point, then first run)."""
        return f"p{self.point:07d}-r{self.first:09d}-{self.first + self.count:09d}"

    @property
    def runs(self) -> str:
        """The block in words: 'point 3, runs 1000..1999'."""
        return f"point {self.point}, runs {self.first}..{self.first + self.count - 1}"


def split(spec) -> list:
    """Every task of a spec, in point order: each point's seeds in blocks of ``spec.block`` runs."""
    return blocks(spec.n_points, spec.seeds, spec.block)


def blocks(n_points: int, seeds: int, block: int) -> list:
    """Every task of ``n_points`` points of ``seeds`` runs each, in blocks of ``block`` runs (``split``)."""
    return [Task(p, a, min(block, seeds - a)) for p in range(n_points) for a in range(0, seeds, block)]


class WorkerMismatch(RuntimeError):
    """A worker's generated/ is not the driver's: its runs would be of another model."""


def _worker_generated(fingerprint: str):
    from ...core.generated import default_generated

    gen = default_generated()
    if gen.fingerprint != fingerprint:
        worker = f"{socket.gethostname()}:{os.getpid()}"
        raise WorkerMismatch(
            f"worker {worker}: its generated/ ({gen.directory}, manifest {gen.fingerprint[:12]}...) "
            f"is not the driver's (manifest {fingerprint[:12]}...): install the same pvtol wheel on "
            "every worker"
        )
    return gen


def prepare(controllers, math: str, fingerprint: str, sampled: bool = False) -> str:
    """Load pvtol and compile (or load from the worker's cache) the kernels of ``controllers`` on this worker.

    Parameters
    ----------
    controllers : list of str
    math : {'fast', 'exact'}
    fingerprint : str
        The driver's generated/ fingerprint; the worker's must be the same.
    sampled : bool
        Also the sampled-data loops (``Spec.sampled``: runs under an implementation model).

    Returns
    -------
    str
        The evaluation path this worker will use: 'compiled' or 'casadi-vm'.
    """
    from ...core.controllers import SAMPLED
    from ...engines.select import default_backend
    from ...engines.toolchain import CompilerUnavailable

    gen = _worker_generated(fingerprint)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        be = default_backend(gen)
        if not hasattr(be, "batch"):
            return "casadi-vm"
        try:
            for c in controllers:
                be.batch(c, math)
                if sampled:
                    be.library(c, SAMPLED)
        except CompilerUnavailable:
            return "casadi-vm"
    return "compiled"


def evaluate(arguments: dict, first: int, count: int, fingerprint: str) -> dict:
    """Evaluate one block on this process (a Dask worker): what a task runs.

    Parameters
    ----------
    arguments : dict
        The point's ``pvtol.montecarlo`` keyword arguments (``Spec.arguments``).
    first, count : int
        The block: runs ``first`` .. ``first + count - 1``.
    fingerprint : str
        The driver's generated/ fingerprint; the worker's must be the same.

    Returns
    -------
    dict
        ``runs`` ({index: ndarray (count,)}), ``math`` (the path used: 'libmvec',
        'libm' or 'casadi-vm'), ``elapsed`` (s), ``worker`` (host:pid) and
        ``warnings`` (texts of the warnings raised, e.g. the fallback to the VM).

    Raises
    ------
    WorkerMismatch
        If this process's generated/ is not the driver's.
    """
    from ..monte_carlo import montecarlo

    _worker_generated(fingerprint)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = montecarlo(runs=count, first_run=first, threads=1, progress=False, **arguments)
    return {
        "runs": res.runs,
        "math": res.math,
        "elapsed": res.elapsed,
        "worker": worker,
        "warnings": sorted({str(w.message) for w in caught}),
    }

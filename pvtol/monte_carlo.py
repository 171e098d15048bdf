"""Monte Carlo over crosswind realisations: indices only, streamed, on every core.

Run ``i`` of a batch with seed ``S`` draws its wind from
``numpy.random.SeedSequence(S, spawn_key=(i,))`` (what ``SeedSequence(S).spawn``
would give as child ``i``), so each run's result depends on (S, i) alone,
whatever the chunking or the number of threads. Runs are done in chunks;
only one chunk of uniform numbers per thread exists at a time, and only the
indices of each run are kept, so memory stays bounded whatever the number
of runs.

On the compiled path a chunk is one call of the controller's Monte Carlo
kernel (pvtol.batch: 8 runs in SIMD lanes, the wind drawn in the kernel from
the chunk's uniform numbers); the call releases the GIL, so threads use every
core. ``math="exact"`` makes run i bit for bit ``pvtol.simulate`` with
``wind_seed=SeedSequence(S, spawn_key=(i,))``; the default ``"fast"`` uses
vector sin, cos, atan, exp (see pvtol.batch for what that changes). Without
a compiler the runs go through the CasADi virtual machine one by one (exact,
whatever ``math`` says; ``MonteCarloResult.math`` tells what was used).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .derive import rk4

from . import gains
from .backend import default_backend, initial_accumulator
from .batch import MATH
from .simulation import METRIC_KEYS, initial_state
from .validation import resolve_parameters, step_count
from .wind import uniforms

INDEX_KEYS = METRIC_KEYS  # the keys of metrics.json, one value per run
PERCENTILES = (5, 50, 95)


@dataclass
class MonteCarloResult:
    """Per-run indices and their summary.

    Attributes
    ----------
    controller : str
    seed : int
    runs : dict of str to ndarray (N,)
        Every index of every run (``diverged`` as 0/1).
    summary : dict of str to dict
        Per index: mean, std, p5, p50, p95, worst; and ``diverged`` (count).
    elapsed : float
        Wall time in seconds.
    threads : int
        Worker threads used.
    math : str
        Elementary functions used: 'libmvec' (fast kernel), 'libm' (exact
        kernel) or 'casadi-vm' (no compiler).
    """

    controller: str
    seed: int
    runs: dict
    summary: dict
    elapsed: float
    threads: int
    math: str

    def table(self) -> str:
        head = ["index", "mean", "std"] + [f"p{q}" for q in PERCENTILES] + ["worst"]
        lines = [head]
        for key in INDEX_KEYS:
            if key in ("diverged", "t_end"):
                continue
            s = self.summary[key]
            lines.append([key] + [f"{s[h]:.6g}" for h in head[1:]])
        w = [max(len(r[i]) for r in lines) for i in range(len(head))]
        out = "\n".join("  ".join(c.rjust(w[i]) for i, c in enumerate(r)) for r in lines)
        n = len(self.runs["diverged"])
        return out + (f"\n\nruns: {n}, diverged: {self.summary['diverged']}, {n / self.elapsed:.0f} runs/s "
                      f"on {self.threads} thread(s), math: {self.math}")


def run_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The wind seed of run ``index`` of a batch with ``seed`` (for ``pvtol.simulate(wind_seed=...)``)."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


def summarize(runs: dict) -> dict:
    out = {}
    for key, v in runs.items():
        if key == "diverged":
            continue
        ok = v[np.isfinite(v)]
        pct = np.percentile(ok, PERCENTILES) if ok.size else [np.nan] * len(PERCENTILES)
        out[key] = {"mean": float(np.mean(ok)) if ok.size else np.nan,
                    "std": float(np.std(ok)) if ok.size else np.nan,
                    **{f"p{q}": float(x) for q, x in zip(PERCENTILES, pct)},
                    "worst": float(np.min(ok) if key == "t_end" else np.max(ok)) if ok.size else np.nan}
    out["diverged"] = int(runs["diverged"].sum())
    return out


class _Progress:
    def __init__(self, total, enabled):
        self.total, self.done, self.enabled = total, 0, enabled
        self.t0 = time.perf_counter()
        self.lock = threading.Lock()

    def add(self, n):
        with self.lock:
            self.done += n
            if self.enabled:
                frac = self.done / self.total
                bar = "#" * int(30 * frac)
                rate = self.done / max(time.perf_counter() - self.t0, 1e-9)
                sys.stderr.write(f"\r[{bar:<30}] {self.done}/{self.total} runs, {rate:.0f} runs/s")
                if self.done == self.total:
                    sys.stderr.write("\n")
                sys.stderr.flush()


def montecarlo(controller="adrc", runs=1000, seed=0, threads=None, chunk=16, progress=None,
               dt=None, horizon=None, theta0=None, parameters=None, gains_override=None, generated=None,
               backend=None, math="fast") -> MonteCarloResult:
    """Indices of ``runs`` independent crosswind realisations and their summary.

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed', 'smc'}
    runs : int
        Number of runs (>= 1).
    seed : int
        Seed of the batch; run i uses SeedSequence(seed, spawn_key=(i,)).
    threads : int, optional
        Worker threads, default: every core.
    chunk : int
        Runs per work item, one kernel call (memory: chunk x steps x 3 doubles per thread).
    progress : bool, optional
        Progress bar on stderr; default when stderr is a terminal.
    dt, horizon, theta0, parameters, gains_override
        As for ``pvtol.simulate``.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    backend : pvtol.backend.Backend, optional
        Evaluation path; default: compiled C if a compiler works, else the CasADi VM.
    math : {'fast', 'exact'}
        Elementary functions of the compiled kernel: vector (libmvec) or, per
        lane, scalar libm as in ``pvtol.simulate`` (see pvtol.batch).

    Returns
    -------
    MonteCarloResult
    """
    from . import default_generated

    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ValueError(f"runs = {runs!r} must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk = {chunk!r} must be an integer >= 1")
    if math not in MATH:
        raise ValueError(f"math = {math!r}; allowed: {', '.join(MATH)}")
    gen = generated or default_generated()
    info = gen.controller(controller)
    sim = gen.design["simulation"]
    dt = float(sim["dt"] if dt is None else dt)
    horizon = sim["horizon"] if horizon is None else horizon
    steps = step_count(dt, horizon)
    p = resolve_parameters(gen, parameters)
    k = gains.gain_vector(gen, controller, p, gains_override)
    xa0 = initial_state(gen, controller, sim["theta0"] if theta0 is None else theta0)
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    t = dt * np.arange(steps)
    be = backend or default_backend(gen)
    threads = threads or os.cpu_count() or 1
    n_x = len(info["state_names"])
    names = info["index_names"]
    out = {key: np.empty(runs) for key in INDEX_KEYS}
    bar = _Progress(runs, sys.stderr.isatty() if progress is None else progress)

    kernel = be.batch(controller, math) if hasattr(be, "batch") else None
    acc0 = initial_accumulator(xa0)
    n_idx = len(names)

    def accumulators(start, stop):
        if kernel is not None:
            u = np.empty((stop - start, steps, 3))
            for j, i in enumerate(range(start, stop)):
                uniforms(run_seed(seed, i), steps, out=u[j])
            return kernel.run(acc0, t, u, p, k, dt, scale)
        return np.stack([be.indices(controller, steps, xa0, t, be.wind(uniforms(run_seed(seed, i), steps), scale),
                                    p, k, dt) for i in range(start, stop)])

    def work(start):
        stop = min(start + chunk, runs)
        acc = accumulators(start, stop)
        for j, key in enumerate(names):
            out[key][start:stop] = acc[:, n_x + j]
        mon = {m: acc[:, n_x + n_idx + j] for j, m in enumerate(rk4.MONITOR)}
        out["max_abs_x"][start:stop] = mon["max_abs_x"]
        out["max_abs_theta"][start:stop] = mon["max_abs_theta"]
        out["diverged"][start:stop] = np.where(mon["alive"] > 0, 0.0, 1.0)
        out["t_end"][start:stop] = np.round(mon["t_end"] / dt) * dt  # on the sample grid, as simulate reports it
        bar.add(stop - start)

    t0 = time.perf_counter()
    starts = range(0, runs, chunk)
    if threads == 1:
        for s in starts:
            work(s)
    else:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            for f in [pool.submit(work, s) for s in starts]:
                f.result()
    elapsed = time.perf_counter() - t0
    used = kernel.math if kernel is not None else "casadi-vm"
    return MonteCarloResult(controller, int(seed), out, summarize(out), elapsed, threads, used)

"""Monte Carlo over crosswind realisations: indices only, streamed, on every core.

Run ``i`` of a batch with seed ``S`` draws its wind from
``numpy.random.SeedSequence(S, spawn_key=(i,))`` (what ``SeedSequence(S).spawn``
would give as child ``i``), so each run's result depends on (S, i) alone,
whatever the chunking or the number of threads. Runs are done in chunks;
only one chunk of uniform numbers per thread exists at a time, and only the
indices of each run are kept, so memory stays bounded whatever the number
of runs.

On the compiled path a chunk is one call of the controller's Monte Carlo
kernel (pvtol.batch: 8 runs in SIMD lanes); the kernel draws each run's
uniform numbers itself (``BatchKernel.run_seeded``: numpy's SeedSequence,
PCG64 and ``Generator.random`` in C, the same bits), so nothing per run is
done in Python. The call releases the GIL, so threads use every core. ``math="exact"`` makes run i bit for bit ``pvtol.simulate`` with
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
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .derive import rk4

from . import gains
from .backend import default_backend, initial_accumulator
from .batch import MATH
from .compiled import CompilerUnavailable
from .simulation import initial_state, metric_keys
from .validation import (check_backend, check_generated, check_memory, integer, resolve_model_parameters,
                         resolve_parameters, step_count)
from .wind import held, hold, samples, uniforms

PERCENTILES = (5, 50, 95)
#: run keys that are flags or times, not indices: counted or reported apart, not summarized
FLAGS = ("below_ground", "diverged", "t_end")
#: indices whose worst value is the smallest
LOWER_IS_WORSE = ("min_y",)


@dataclass
class MonteCarloResult:
    """Per-run indices and their summary over the runs that completed the horizon.

    Attributes
    ----------
    controller : str
    seed : int
    runs : dict of str to ndarray (N,)
        Every key of ``metric_keys`` for every run (``diverged`` and ``below_ground`` as 0/1).
    summary : dict
        Per index: ``mean``, ``std``, ``p5``, ``p50``, ``p95``, ``worst`` over the
        completed runs only (a diverged run's integrals stop when it diverges, so
        they would make an unstable loop look good); ``completed``, ``diverged``
        and ``below_ground`` (counts); ``divergence_times`` ({min, p50, max} of
        the diverged runs' t_end, or None).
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

    @property
    def diverged_runs(self) -> dict:
        """The diverged runs apart: ``{"run": indices, "t_end": times}``."""
        idx = np.flatnonzero(self.runs["diverged"] > 0)
        return {"run": idx, "t_end": self.runs["t_end"][idx]}

    def table(self) -> str:
        """The summary as text: one row per index, then the counts and the diverged runs."""
        head = ["index", "mean", "std"] + [f"p{q}" for q in PERCENTILES] + ["worst"]
        lines = [head]
        for key, s in self.summary["indices"].items():
            lines.append([key] + [f"{s[h]:.6g}" for h in head[1:]])
        w = [max(len(r[i]) for r in lines) for i in range(len(head))]
        out = "\n".join("  ".join(c.rjust(w[i]) for i, c in enumerate(r)) for r in lines)
        n, sm = len(self.runs["diverged"]), self.summary
        text = (f"\n\nruns: {n}, completed: {sm['completed']} (the statistics above are over these), "
                f"diverged: {sm['diverged']}")
        if sm["divergence_times"]:
            dt = sm["divergence_times"]
            text += f" (excluded; diverged at t = {dt['min']:.2f} .. {dt['max']:.2f} s, median {dt['p50']:.2f} s)"
        text += (f"\nbelow the ground (min y < 0; the model has no ground contact): {sm['below_ground']}"
                 f"\n{n / self.elapsed:.0f} runs/s on {self.threads} thread(s), math: {self.math}")
        return out + text


def run_seed(seed: int, index: int) -> np.random.SeedSequence:
    """The wind seed of run ``index`` of a batch with ``seed`` (for ``pvtol.simulate(wind_seed=...)``)."""
    return np.random.SeedSequence(seed, spawn_key=(index,))


def summarize(runs: dict) -> dict:
    """Statistics of every index over the runs that completed the horizon; diverged runs apart.

    Parameters
    ----------
    runs : dict of str to ndarray
        Per-run values, with ``diverged``, ``below_ground`` and ``t_end`` among them.

    Returns
    -------
    dict
        See ``MonteCarloResult.summary``.
    """
    diverged = runs["diverged"] > 0
    ok = ~diverged
    stats = {}
    for key, v in runs.items():
        if key in FLAGS:
            continue
        x = v[ok]
        if not x.size:
            stats[key] = {h: float("nan") for h in ("mean", "std", *[f"p{q}" for q in PERCENTILES], "worst")}
            continue
        pct = np.percentile(x, PERCENTILES)
        stats[key] = {"mean": float(np.mean(x)), "std": float(np.std(x)),
                      **{f"p{q}": float(y) for q, y in zip(PERCENTILES, pct)},
                      "worst": float(np.min(x) if key in LOWER_IS_WORSE else np.max(x))}
    times = runs["t_end"][diverged]
    return {
        "indices": stats,
        "completed": int(ok.sum()),
        "diverged": int(diverged.sum()),
        "below_ground": int((runs["below_ground"] > 0).sum()),
        "divergence_times": ({"min": float(times.min()), "p50": float(np.median(times)), "max": float(times.max())}
                             if times.size else None),
    }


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
               backend=None, math="fast", model_parameters=None) -> MonteCarloResult:
    """Indices of ``runs`` independent crosswind realisations and their summary.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    runs : int
        Number of runs (>= 1).
    seed : int
        Seed of the batch; run i uses SeedSequence(seed, spawn_key=(i,)).
    threads : int, optional
        Worker threads (an integer >= 1), default: every core.
    chunk : int
        Runs per work item, one kernel call (memory: chunk x steps x 3 doubles per thread where the uniform
        numbers are drawn in Python, without a kernel that draws them).
    progress : bool, optional
        Progress bar on stderr; default when stderr is a terminal.
    dt, horizon, theta0, parameters, gains_override, model_parameters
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

    Raises
    ------
    ValueError
        For bad input (the message names the argument), more than
        ``pvtol.validation.MAX_STEPS`` steps a run, or uniform numbers of all
        threads' chunks beyond ``MAX_RUN_BYTES``; checked before any run starts.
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
    threads = integer("threads", threads, 1, allow_none=True)
    if progress is not None and not isinstance(progress, bool):
        raise ValueError(f"progress = {progress!r}; allowed: True, False or None")
    gen = check_generated(generated) or default_generated()
    info = gen.controller(controller)
    check_backend(backend, gen)
    sim = gen.design["simulation"]
    dt = sim["dt"] if dt is None else dt
    horizon = sim["horizon"] if horizon is None else horizon
    steps = step_count(dt, horizon)
    dt = float(dt)
    p = resolve_parameters(gen, parameters)
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, gains_override)
    xa0 = initial_state(gen, controller, sim["theta0"] if theta0 is None else theta0)
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    n_hold = hold(gen, dt)
    n_w = samples(steps, n_hold)
    t = dt * np.arange(steps)
    be = backend or default_backend(gen)
    threads = threads or os.cpu_count() or 1
    check_memory(f"montecarlo: {threads} thread(s) x chunk = {min(chunk, runs)} runs x {steps} steps of uniform "
                 "numbers", 24 * threads * min(chunk, runs) * steps, "lower chunk or threads, or the steps")
    n_x = len(info["state_names"])
    names = info["index_names"]
    out = {key: np.empty(runs) for key in metric_keys(gen, controller)}
    bar = _Progress(runs, sys.stderr.isatty() if progress is None else progress)

    kernel = None
    if hasattr(be, "batch"):
        try:
            kernel = be.batch(controller, math)
        except CompilerUnavailable as exc:
            warnings.warn(f"pvtol: Monte Carlo kernel unavailable ({exc}); running the compiled fold one run at a time",
                          RuntimeWarning, stacklevel=2)
    acc0 = initial_accumulator(xa0, info["state_names"])
    n_idx = len(names)

    def accumulators(start, stop):
        if kernel is not None and kernel.seeded:
            return kernel.run_seeded(seed, start, stop - start, acc0, t, p, pm, k, dt, scale, n_hold)
        if kernel is not None:
            u = np.empty((stop - start, n_w, 3))
            for j, i in enumerate(range(start, stop)):
                uniforms(run_seed(seed, i), n_w, out=u[j])
            return kernel.run(acc0, t, u, p, pm, k, dt, scale, n_hold)
        return np.stack([be.indices(controller, steps, xa0, t,
                                    held(be.wind(uniforms(run_seed(seed, i), n_w), scale), steps, n_hold), p, pm, k,
                                    dt)
                         for i in range(start, stop)])

    def work(start):
        stop = min(start + chunk, runs)
        acc = accumulators(start, stop)
        for j, key in enumerate(names):
            out[key][start:stop] = acc[:, n_x + j]
        mon = {m: acc[:, n_x + n_idx + j] for j, m in enumerate(rk4.MONITOR)}
        out["max_abs_x"][start:stop] = mon["max_abs_x"]
        out["max_abs_theta"][start:stop] = mon["max_abs_theta"]
        out["min_y"][start:stop] = mon["min_y"]
        out["below_ground"][start:stop] = np.where(mon["min_y"] < 0, 1.0, 0.0)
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
    used = kernel.math if kernel is not None else ("libm (compiled fold)" if hasattr(be, "batch") else "casadi-vm")
    return MonteCarloResult(controller, int(seed), out, summarize(out), elapsed, threads, used)

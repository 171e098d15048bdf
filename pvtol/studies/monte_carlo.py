"""Monte Carlo over crosswind realisations: indices only, streamed, on every core.

Run ``i`` of a batch with seed ``S`` draws its wind from
``numpy.random.SeedSequence(S, spawn_key=(i,))`` (what ``SeedSequence(S).spawn``
would give as child ``i``), so each run's result depends on (S, i) alone,
whatever the chunking or the number of threads. Runs are done in chunks;
only one chunk of uniform numbers per thread exists at a time, and only the
indices of each run are kept, so memory stays bounded whatever the number
of runs.

On the compiled path a chunk is one call of the controller's Monte Carlo
kernel (pvtol.engines.batch: 8 runs in SIMD lanes); the kernel draws each run's
uniform numbers itself (``BatchKernel.run_seeded``: numpy's SeedSequence,
PCG64 and ``Generator.random`` in C, the same bits), so nothing per run is
done in Python. The call releases the GIL, so threads use every core. ``math="exact"`` makes run i bit for bit
``pvtol.simulate`` with
``wind_seed=SeedSequence(S, spawn_key=(i,))``; the default ``"fast"`` uses
vector sin, cos, atan, exp (see pvtol.engines.batch for what that changes). Without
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
from dataclasses import dataclass, field

import numpy as np

from ..contract import rk4
from ..contract.assumptions import physical_error, rule_error
from ..contract.errors import InputError
from ..core import gains
from ..core import implementation as impl_model
from ..core.implementation import Implementation
from ..core.options import SHORTHAND, options
from ..core.scenario import Scenario, reference_gains
from ..core.validation import check_generated, check_memory, integer, resolve_model_parameters, resolve_parameters
from ..engines.backend import check_backend, initial_accumulator, sampled_state_names
from ..engines.batch import MATH
from ..engines.seeds import uniforms
from ..engines.select import default_backend
from ..engines.toolchain import CompilerUnavailable
from ..engines.wind import held, samples
from .distributions import draw_parameters, split
from .simulation import SETTLE_INDICES, initial_state, metric_keys, sampled_initial_state, settled_verdict

PERCENTILES = (5, 50, 95)
#: run keys that are flags or times, not indices: counted or reported apart, not summarized
FLAGS = ("below_ground", "diverged", "settled", "t_end")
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
        Every key of ``metric_keys`` for every run (``diverged``, ``below_ground`` and ``settled`` as
        0/1; ``settled`` NaN where the horizon ends before the hover window).
    summary : dict
        Per index: ``mean``, ``std``, ``p5``, ``p50``, ``p95``, ``worst`` over the
        completed runs only (a diverged run's integrals stop when it diverges, so
        they would make an unstable loop look good); ``completed``, ``diverged``,
        ``unsettled`` (completed runs that did not settle: pvtol.studies.simulation.SETTLED),
        ``settle_undefined`` (completed runs whose horizon ends before the hover window) and
        ``below_ground`` (counts); ``divergence_times`` ({min, p50, max} of the diverged
        runs' t_end, or None).
    elapsed : float
        Wall time in seconds.
    threads : int
        Worker threads used.
    math : str
        Elementary functions used: 'libmvec' (fast kernel), 'libm' (exact
        kernel) or 'casadi-vm' (no compiler).
    first_run : int
        Index of the first run: ``runs[key][j]`` is run ``first_run + j``.
    parameters : dict of str to ndarray (N,)
        Robust Monte Carlo: each drawn plant parameter of every run (empty if
        none is drawn; the others are the same in every run).
    implementation : pvtol.Implementation
        How the controller ran in every run (``implementation.ideal``: the continuous loop).
    scenario : pvtol.Scenario
        What every run flew through (resolved).
    """

    controller: str
    seed: int
    runs: dict
    summary: dict
    elapsed: float
    threads: int
    math: str
    first_run: int = 0
    parameters: dict = field(default_factory=dict)
    implementation: Implementation = field(default_factory=Implementation)
    scenario: Scenario = field(default=None)

    def __repr__(self) -> str:
        sm = self.summary
        impl = "" if self.implementation.ideal else f"; {self.implementation.describe()}"
        unsettled = f", unsettled {sm['unsettled']}" if "unsettled" in sm else ""
        return (
            f"MonteCarloResult({self.controller}, {len(self.runs['diverged'])} runs of seed {self.seed}: completed "
            f"{sm['completed']}, diverged {sm['diverged']}{unsettled}; math {self.math}{impl})"
        )

    def to_dataframe(self):
        """The runs as a pandas DataFrame: a row per run (indexed by its number in the batch), a column per metric
        (``metric_keys``) and per drawn parameter; the units in ``DataFrame.attrs["units"]`` ({column: unit})."""
        import pandas as pd

        from ..core.units import unit

        n = len(self.runs["diverged"])
        cols = {**{k: np.asarray(v) for k, v in self.parameters.items()}, **self.runs}
        df = pd.DataFrame(cols, index=pd.Index(self.first_run + np.arange(n), name="run"))
        for key in ("diverged", "below_ground", "settled"):
            if key in df:
                df[key] = df[key] > 0
        df.attrs["units"] = {c: u for c in df.columns if (u := unit(c))}
        df.attrs["controller"] = self.controller
        return df

    @property
    def diverged_runs(self) -> dict:
        """The diverged runs apart: ``{"run": indices, "t_end": times}``."""
        idx = np.flatnonzero(self.runs["diverged"] > 0)
        return {"run": idx + self.first_run, "t_end": self.runs["t_end"][idx]}

    def table(self) -> str:
        """The summary as text: one row per index, then the counts and the diverged runs."""
        head = ["index", "mean", "std"] + [f"p{q}" for q in PERCENTILES] + ["worst"]
        lines = [head]
        for key, s in self.summary["indices"].items():
            lines.append([key] + [f"{s[h]:.6g}" for h in head[1:]])
        w = [max(len(r[i]) for r in lines) for i in range(len(head))]
        out = "\n".join("  ".join(c.rjust(w[i]) for i, c in enumerate(r)) for r in lines)
        n, sm = len(self.runs["diverged"]), self.summary
        text = (
            f"\n\nruns: {n}, completed: {sm['completed']} (the statistics above are over these), "
            f"diverged: {sm['diverged']}, completed but not settled: {sm['unsettled']}"
            + (
                f" (and {sm['settle_undefined']} whose horizon ends before the hover window)"
                if sm["settle_undefined"]
                else ""
            )
        )
        if sm["divergence_times"]:
            dt = sm["divergence_times"]
            text += f" (excluded; diverged at t = {dt['min']:.2f} .. {dt['max']:.2f} s, median {dt['p50']:.2f} s)"
        text += (
            f"\nbelow the ground (min y < 0; the model has no ground contact): {sm['below_ground']}"
            f"\n{n / self.elapsed:.0f} runs/s on {self.threads} thread(s), math: {self.math}"
        )
        if not self.implementation.ideal:
            text += f"\nimplementation: {self.implementation.describe()}"
        return out + text


#: default runs per work item (one kernel call): few enough for the threads to share the work
#: evenly, enough that the Python around a call is a small part of each run
CHUNK = 64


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
    settled = np.asarray(runs.get("settled", np.full(diverged.shape, np.nan)), dtype=float)
    stats = {}
    for key, v in runs.items():
        if key in FLAGS:
            continue
        x = v[ok]
        if not x.size:
            stats[key] = {h: float("nan") for h in ("mean", "std", *[f"p{q}" for q in PERCENTILES], "worst")}
            continue
        pct = np.percentile(x, PERCENTILES)
        stats[key] = {
            "mean": float(np.mean(x)),
            "std": float(np.std(x)),
            **{f"p{q}": float(y) for q, y in zip(PERCENTILES, pct)},
            "worst": float(np.min(x) if key in LOWER_IS_WORSE else np.max(x)),
        }
    times = runs["t_end"][diverged]
    return {
        "indices": stats,
        "completed": int(ok.sum()),
        "diverged": int(diverged.sum()),
        "unsettled": int((ok & (settled == 0)).sum()),
        "settle_undefined": int((ok & np.isnan(settled)).sum()),
        "below_ground": int((runs["below_ground"] > 0).sum()),
        "divergence_times": (
            {"min": float(times.min()), "p50": float(np.median(times)), "max": float(times.max())}
            if times.size
            else None
        ),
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


def montecarlo(
    controller="adrc",
    runs=1000,
    seed=0,
    *,
    scenario=None,
    implementation=None,
    threads=None,
    chunk=None,
    progress=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    backend=None,
    math="fast",
    first_run=0,
    **shorthand,
) -> MonteCarloResult:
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
    chunk : int, optional
        Runs per work item, one kernel call (memory: chunk x steps x 3 doubles per thread where the uniform
        numbers are drawn in Python, without a kernel that draws them); default ``CHUNK`` (64): the
        Python work per call (about 80 us) is then about 1 us a run.
    progress : bool, optional
        Progress bar on stderr; default when stderr is a terminal.
    scenario, implementation, gains_override
        As for ``pvtol.simulate``. With a sample period every run is the sampled-data loop
        (pvtol/contract/sampled.py), in the sampled Monte Carlo kernel: run i is
        ``pvtol.simulate`` with ``wind_seed=run_seed(seed, i)`` and the same options, bit for bit
        with ``math="exact"``, its measurement noise drawn from its own stream
        (``implementation.noise_stream(run_seed(seed, i))``, apart from its wind), so it too
        depends on (seed, i) alone.
    parameters : dict or sequence, optional
        As for ``pvtol.simulate``; in a dict a value may also be a distribution,
        ``("uniform", lo, hi)`` or ``("normal", mean, std)`` (or the text
        ``"uniform:lo:hi"``): a robust Monte Carlo, each run drawing that
        parameter of its plant from its own stream (pvtol.studies.distributions:
        SeedSequence(seed, spawn_key=(i, 1)), apart from its wind, so a run's
        plant and wind depend on (seed, i) alone).
    model_parameters : dict or sequence, optional
        The controller's model, as for ``pvtol.simulate``; default: the
        plant's values, and for a drawn parameter its nominal value
        (assumptions.toml), not the draws.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    backend : pvtol.engines.backend.Backend, optional
        Evaluation path; default: compiled C if a compiler works, else the CasADi VM.
    math : {'fast', 'exact'}
        Elementary functions of the compiled kernel: vector (libmvec) or, per
        lane, scalar libm as in ``pvtol.simulate`` (see pvtol.engines.batch).
    first_run : int
        Index of the first run (>= 0): the runs are ``first_run`` ..
        ``first_run + runs - 1`` of the batch with ``seed`` (``runs[key][j]``
        is run ``first_run + j``), so a batch split into blocks gives the
        same runs as in one piece (pvtol.sweep evaluates blocks so).
    **shorthand
        The scenario's and the implementation's fields loose, as for ``pvtol.simulate``.

    Returns
    -------
    MonteCarloResult
        With the drawn parameters of every run in ``parameters``, the implementation and the
        scenario of the runs.

    Raises
    ------
    ValueError
        For bad input (the message names the argument), more than
        ``pvtol.core.validation.MAX_STEPS`` steps a run, or uniform numbers of all
        threads' chunks beyond ``MAX_RUN_BYTES``; checked before any run starts.
    """
    from ..core.generated import default_generated

    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise InputError(f"runs = {runs!r} must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed = {seed!r} must be an integer >= 0")
    chunk = CHUNK if chunk is None else chunk
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise InputError(f"chunk = {chunk!r} must be an integer >= 1")
    if math not in MATH:
        raise InputError(f"math = {math!r}; allowed: {', '.join(MATH)}")
    threads = integer("threads", threads, 1, allow_none=True)
    first_run = integer("first_run", first_run, 0)
    if progress is not None and not isinstance(progress, bool):
        raise InputError(f"progress = {progress!r}; allowed: True, False or None")
    gen = check_generated(generated) or default_generated()
    info = gen.controller(controller)
    check_backend(backend, gen)
    scn, impl = options(gen, scenario, implementation, shorthand, "montecarlo")
    names = gen.parameter_names()
    fixed, dists = split(parameters, names)
    p = resolve_parameters(gen, fixed)  # a drawn parameter's entry stays nominal: the model's default
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, reference_gains(scenario, gains_override))
    xa0 = initial_state(gen, controller, scn.theta0)
    be = backend or default_backend(gen)
    threads = threads or os.cpu_count() or 1
    acc0 = initial_accumulator(xa0, info["state_names"])
    every = np.empty((runs if dists else 0, len(names)))

    def drawn_rows(start, stop):  # each chunk draws its runs' plants (in the worker thread, timed with the runs)
        n = stop - start
        every[start:stop] = draw_parameters(names, p, dists, seed, range(first_run + start, first_run + stop), be)
        return np.tile(acc0, (n, 1)), every[start:stop], np.tile(pm, (n, 1)), np.tile(k, (n, 1))

    out, elapsed, used = _evaluate(
        gen,
        controller,
        be,
        math,
        runs,
        seed,
        first_run,
        scn,
        threads,
        chunk,
        progress,
        (acc0, p, pm, k),
        drawn_rows if dists else None,
        "montecarlo",
        impl,
    )
    drawn = {key: every[:, names.index(key)].copy() for key in names if key in dists}
    return MonteCarloResult(
        controller, int(seed), out, summarize(out), elapsed, threads, used, first_run, drawn, impl, scn
    )


def _evaluate(
    gen, controller, be, math, runs, seed, first_run, scn, threads, chunk, progress, shared, rows, caller, impl
):
    """Per-run metrics of runs first_run .. first_run + runs - 1, in chunks on ``threads`` threads.

    ``shared`` = (acc0, p, p_model, k) of every run; ``rows(start, stop)``, if
    given, returns each run's (acc0, p, p_model, k) rows of the chunk instead
    (local run numbers). A chunk whose rows are all equal goes through the
    per-batch kernel, another through the per-run kernel: the two give the same
    bits (derive/emit/batch_kernels.py), so the choice never changes a result.
    With a sampled ``impl`` (pvtol.core.implementation.Implementation) every run
    is the sampled-data loop: in the compiled sampled kernel (``Compiled.sampled_batch``:
    wind, noise and schedule drawn in C), else one run at a time (``_sampled_runs``).
    ``scn`` is the runs' resolved scenario. Returns (metrics, elapsed, math used).
    """
    sampled = not impl.ideal
    info = gen.controller(controller)
    steps, dt = scn.steps, scn.dt
    scale = scn.wind_scale()
    n_hold = scn.wind_hold()
    n_w = samples(steps, n_hold)
    t = dt * np.arange(steps)
    check_memory(
        f"{caller}: {threads} thread(s) x chunk = {min(chunk, runs)} runs x {steps} steps of uniform numbers",
        24 * threads * min(chunk, runs) * steps,
        "lower chunk or threads, or the steps",
    )
    n_x = len(info["state_names"])
    n_xa = n_x + len(info["index_names"])
    names = info["index_names"]
    out = {key: np.empty(runs) for key in metric_keys(gen, controller)}
    bar = _Progress(runs, sys.stderr.isatty() if progress is None else progress)

    kernel = sampled_kernel = None
    if sampled:
        n_x = len(sampled_state_names(info))  # the accumulator of the sampled loop: its own states first
        one_run = _sampled_runs(gen, controller, be, impl, seed, first_run, steps, dt, t, scale, n_hold, n_w, n_xa)
        if hasattr(be, "sampled_batch"):
            try:
                sampled_kernel = be.sampled_batch(controller, math)
            except CompilerUnavailable as exc:
                warnings.warn(
                    f"pvtol: the sampled loop's Monte Carlo kernel is unavailable ({exc}); running the "
                    "compiled fold one run at a time",
                    RuntimeWarning,
                    stacklevel=3,
                )
    elif hasattr(be, "batch"):
        try:
            kernel = be.batch(controller, math)
        except CompilerUnavailable as exc:
            warnings.warn(
                f"pvtol: Monte Carlo kernel unavailable ({exc}); running the compiled fold one run at a time",
                RuntimeWarning,
                stacklevel=3,
            )
    n_idx = len(names)
    q_cache = {}

    def accumulators(start, stop):
        """(final accumulators, gains k of the runs: one row, or a row a run) of the chunk's runs."""
        if rows is None:
            return _accumulators(start, stop), shared[3]
        got = rows(start, stop)
        return _accumulators(start, stop, got), got[3]

    def _accumulators(start, stop, got=None):
        if rows is None:
            acc0, p, pm, k = shared
            same = True
        else:
            acc0, p, pm, k = got
            same = all((a == a[0]).all() for a in (acc0, p, pm, k))
        if sampled:
            each = (lambda j: (acc0, p, pm, k)) if rows is None else (lambda j: (acc0[j], p[j], pm[j], k[j]))
            if sampled_kernel is not None:  # wind, noise and schedule drawn in C, each run in its lane
                a0s, ps, pms, kqs = _sampled_rows(gen, controller, impl, n_xa, each, stop - start, q_cache)
                return sampled_kernel.run(
                    seed,
                    first_run + start + np.arange(stop - start, dtype=np.uint64),
                    a0s,
                    t,
                    ps,
                    pms,
                    kqs,
                    dt,
                    impl,
                    scale,
                    n_hold,
                )
            return np.stack([one_run(start + j, *each(j)) for j in range(stop - start)])
        if kernel is not None and kernel.seeded and (rows is None or same):
            # the kernel draws each run's wind itself (numpy's generator in C, the same numbers):
            # no SeedSequence is made in Python
            args = (acc0, t, p, pm, k) if rows is None else (acc0[0], t, p[0], pm[0], k[0])
            return kernel.run_seeded(seed, first_run + start, stop - start, *args, dt, scale, n_hold)
        if kernel is not None and kernel.seeded_lanes and not same:  # each run's rows, the wind drawn there too
            index = np.uint64(first_run + start) + np.arange(stop - start, dtype=np.uint64)
            return kernel.run_lanes_seeded(seed, index, acc0, t, p, pm, k, dt, scale, n_hold)
        seeds = [run_seed(seed, first_run + i) for i in range(start, stop)]
        if kernel is not None:
            u = np.empty((stop - start, n_w, 3))
            for j, s in enumerate(seeds):
                uniforms(s, n_w, out=u[j])
            if rows is None or same:
                return kernel.run(
                    *((acc0, t, u, p, pm, k) if rows is None else (acc0[0], t, u, p[0], pm[0], k[0])), dt, scale, n_hold
                )
            return kernel.run_lanes(acc0, t, u, p, pm, k, dt, scale, n_hold)
        one = (lambda j: (acc0, p, pm, k)) if rows is None else (lambda j: (acc0[j], p[j], pm[j], k[j]))
        res = []
        for j, s in enumerate(seeds):
            a0, pj, pmj, kj = one(j)
            d = held(be.wind(uniforms(s, n_w), scale), steps, n_hold)
            res.append(be.indices(controller, steps, a0[:n_xa], t, d, pj, pmj, kj, dt))
        return np.stack(res)

    def work(start):
        stop = min(start + chunk, runs)
        acc, k_runs = accumulators(start, stop)
        for j, key in enumerate(names):
            out[key][start:stop] = acc[:, n_x + j]
        mon = {m: acc[:, n_x + n_idx + j] for j, m in enumerate(rk4.MONITOR)}
        out["max_abs_x"][start:stop] = mon["max_abs_x"]
        out["max_abs_theta"][start:stop] = mon["max_abs_theta"]
        out["min_y"][start:stop] = mon["min_y"]
        out["below_ground"][start:stop] = np.where(mon["min_y"] < 0, 1.0, 0.0)
        out["diverged"][start:stop] = np.where(mon["alive"] > 0, 0.0, 1.0)
        out["t_end"][start:stop] = np.round(mon["t_end"] / dt) * dt  # on the sample grid, as simulate reports it
        out["settled"][start:stop] = settled_verdict(
            gen,
            controller,
            {key: out[key][start:stop] for key in SETTLE_INDICES},
            np.atleast_2d(k_runs),
            out["t_end"][start:stop],
            out["diverged"][start:stop] > 0,
        )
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
    used = (
        (kernel or sampled_kernel).math
        if (kernel or sampled_kernel) is not None
        else ("libm (compiled fold)" if hasattr(be, "batch") else "casadi-vm")
    )
    return out, elapsed, used


def _kq(gen, controller, impl, pm, k, cache) -> np.ndarray:
    """The gains ``k`` followed by their q (``implementation.q_vector`` at ``pm``), made once per (p_model, k) in
    ``cache`` (a race between threads computes the same q twice: the same numbers)."""
    key = (pm.tobytes(), k.tobytes())
    kq = cache.get(key)
    if kq is None:
        kq = cache[key] = np.concatenate([k, impl_model.q_vector(gen, controller, pm, k, impl)])
    return kq


def _sampled_rows(gen, controller, impl, n_xa, each, n, q_cache) -> tuple:
    """(acc0, p, p_model, kq) rows of ``n`` runs for the sampled kernel: each run's sampled initial accumulator and
    its gains followed by q (``implementation.q_vector``, made once per distinct (p_model, k) in ``q_cache``)."""
    names = sampled_state_names(gen.controller(controller))
    acc0, p, pm, kq = [], [], [], []
    for j in range(n):
        a0, pj, pmj, kj = each(j)
        q = _kq(gen, controller, impl, pmj, kj, q_cache)
        acc0.append(initial_accumulator(sampled_initial_state(gen, controller, a0[:n_xa]), names))
        p.append(pj)
        pm.append(pmj)
        kq.append(q)
    return tuple(np.ascontiguousarray(np.stack(a), dtype=float) for a in (acc0, p, pm, kq))


def _sampled_runs(gen, controller, be, impl, seed, first_run, steps, dt, t, scale, n_hold, n_w, n_xa):
    """``one(i, acc0, p, p_model, k)``: the final accumulator of run ``i`` (local number) of the sampled loop.

    Run i is ``pvtol.simulate(..., wind_seed=run_seed(seed, first_run + i))`` with the implementation
    ``impl``: the same wind, the noise of ``implementation.noise_stream`` of that seed, the step inputs of
    ``implementation.step_inputs`` and ``kq = (k, q)`` with q of the run's model and gains
    (``implementation.q_vector``, made once per distinct (p_model, k)). ``acc0`` is the run's continuous
    accumulator, whose first ``n_xa`` entries give the plant's initial state.
    """
    q_of = {}

    def one(i, acc0, p, pm, k):
        s = run_seed(seed, first_run + i)
        q = _kq(gen, controller, impl, pm, k, q_of)
        d = held(be.wind(uniforms(s, n_w), scale), steps, n_hold)
        ds = impl_model.step_inputs(impl, d, steps, dt, s, gen)
        xa0 = sampled_initial_state(gen, controller, acc0[:n_xa])
        return be.indices(controller, steps, xa0, t, ds, p, pm, q, dt, sampled=True)

    return one


def _rows(name, value, width, runs):
    """``value`` as a float array (width,) or (runs, width), finite; a ValueError naming ``name``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} = {value!r}; allowed: {width} numbers, or one row of {width} per run") from None
    if a.ndim not in (1, 2) or a.shape[-1] != width or (a.ndim == 2 and runs is not None and a.shape[0] != runs):
        want = f"({width},) or (runs, {width})" if runs is None else f"({width},) or ({runs}, {width})"
        raise InputError(f"{name} has shape {a.shape}; allowed: {want}")
    if not np.isfinite(a).all():
        bad = np.argwhere(~np.isfinite(a))[0].tolist()
        raise InputError(f"{name}{bad} = {float(a[tuple(bad)])!r} is not finite")
    return a


def evaluate_runs(
    controller,
    p,
    p_model,
    k,
    theta0,
    seed,
    first_run=0,
    runs=None,
    *,
    scenario=None,
    implementation=None,
    threads=None,
    chunk=None,
    math="fast",
    generated=None,
    backend=None,
    **shorthand,
) -> dict:
    """Per-run metrics of runs that each have their own plant, model, gains and initial angle.

    Run ``j`` (0 <= j < R) is run ``first_run + j`` of the batch ``seed``: its
    wind is ``run_seed(seed, first_run + j)``, so run j is ``pvtol.simulate``
    of that wind seed with ``parameters=p[j]``, ``model_parameters=p_model[j]``,
    the gains ``k[j]`` and ``theta0[j]`` (bit for bit with ``math="exact"``).
    Chunks of equal rows go through the per-batch Monte Carlo kernel, others
    through the per-run kernel (pvtol.engines.batch.BatchKernel.run_lanes); both give
    the same bits, so the results depend on the inputs alone, not on chunk or
    threads. Without a compiler each run is the VM's (or compiled) fold.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers.
    p, p_model : array_like (n_p,) or (R, n_p)
        Each run's plant parameters and the controller's model of them
        (``parameter_names`` order); one row is every run's.
    k : array_like (n_k,) or (R, n_k)
        Each run's gains (``gain_names`` order, e.g. ``pvtol.core.gains.gain_vector``);
        every row must satisfy the gain rules.
    theta0 : float or array_like (R,)
        Each run's initial pendulum angle (rad).
    seed : int
        Seed of the batch (wind of run i: ``run_seed(seed, i)``).
    first_run : int
        Batch index of the first run (a block of a larger batch).
    runs : int, optional
        R, needed only if no argument has a row per run.
    scenario, implementation : optional
        As for ``montecarlo`` (one for every run; the scenario's theta0 is not used: ``theta0`` is
        each run's, and its reference is not used: ``k`` holds each run's): with a sample period
        run j is ``pvtol.simulate`` of the sampled loop with those options and
        ``wind_seed=run_seed(seed, first_run + j)``, its q (``implementation.q_vector``) from its own
        model and gains.
    threads : int, optional
        Worker threads, default every core.
    chunk : int, optional
        Runs per kernel call; default ``CHUNK``.
    math : {'fast', 'exact'}
        As for ``montecarlo``.
    generated : pvtol.Generated, optional
    backend : pvtol.engines.backend.Backend, optional
    **shorthand
        ``dt``, ``horizon`` and the implementation's fields loose, as for ``pvtol.simulate``.

    Returns
    -------
    dict of str to ndarray (R,)
        Every key of ``metric_keys``, as ``MonteCarloResult.runs``.

    Raises
    ------
    ValueError
        For bad input, naming the argument (and the row): a shape, a value
        that is not finite, a non-physical parameter, a gain breaking its rule.
    """
    from ..core.generated import default_generated

    seed = integer("seed", seed, 0)
    first_run = integer("first_run", first_run, 0)
    runs = integer("runs", runs, 1, allow_none=True)
    chunk = integer("chunk", CHUNK if chunk is None else chunk, 1)
    threads = integer("threads", threads, 1, allow_none=True)
    if math not in MATH:
        raise InputError(f"math = {math!r}; allowed: {', '.join(MATH)}")
    gen = check_generated(generated) or default_generated()
    info = gen.controller(controller)
    check_backend(backend, gen)
    names, gain_names = gen.parameter_names(), info["gain_names"]
    p = _rows("p", p, len(names), runs)
    p_model = _rows("p_model", p_model, len(names), runs)
    k = _rows("k", k, len(gain_names), runs)
    try:
        th = np.asarray(theta0, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"theta0 = {theta0!r}; allowed: a number or one per run") from None
    if th.ndim > 1 or (th.ndim == 1 and runs is not None and th.size != runs):
        raise InputError(f"theta0 has shape {th.shape}; allowed: a number or ({runs or 'runs'},)")
    sizes = {a.shape[0] for a in (p, p_model, k) if a.ndim == 2} | ({th.size} if th.ndim == 1 else set())
    if len(sizes) > 1:
        raise InputError(f"p, p_model, k, theta0 have rows for different numbers of runs: {sorted(sizes)}")
    if runs is None:
        if not sizes:
            raise InputError("runs = None, and no argument has a row per run: give runs")
        runs = sizes.pop()
    for label, a in (("p", p), ("p_model", p_model)):
        for j, key in enumerate(names):
            low = float(np.min(a[..., j]))
            why = physical_error(key, low)
            if why:
                raise InputError(f"{label}: parameter {why}")
    for row in np.unique(np.atleast_2d(k), axis=0):
        values = dict(zip(gain_names, row.tolist()))
        for key, rule in zip(gain_names, info["gain_rules"]):
            why = rule_error(f"k: gain {key} of {controller}", values[key], rule, values)
            if why:
                raise InputError(why)
    scn, impl = options(
        gen, scenario, implementation, shorthand, "evaluate_runs", allowed=tuple(a for a in SHORTHAND if a != "theta0")
    )
    be = backend or default_backend(gen)
    threads = threads or os.cpu_count() or 1
    starts = {
        float(v): initial_accumulator(initial_state(gen, controller, float(v)), info["state_names"])
        for v in np.unique(th)
    }
    acc0 = np.stack([starts[float(v)] for v in np.broadcast_to(th, (runs,))])

    def rows(start, stop):
        return tuple(
            np.ascontiguousarray(np.broadcast_to(a, (runs, a.shape[-1]))[start:stop]) for a in (acc0, p, p_model, k)
        )

    out, _, _ = _evaluate(
        gen, controller, be, math, runs, seed, first_run, scn, threads, chunk, False, None, rows, "evaluate_runs", impl
    )
    return out

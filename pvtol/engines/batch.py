"""The Monte Carlo kernels: many runs of the monitored RK4 step at once, in SIMD lanes.

``make derive`` writes generated/batch_<controller>.c (derive/emit/batch_kernels.py):
the monitored RK4 step and the wind map, translated from their CasADi
instruction lists into C on lane vectors, 8 runs advancing together, and a
driver that takes every run's uniform numbers and returns every run's final
accumulator (the integrals of the indices and the monitor). Its arithmetic is
that of ``pvtol.simulate`` operation for operation; the elementary functions
come in two builds:

``math="fast"``
    glibc's vector math library (libmvec: sin, cos, atan, exp within 4 ulp)
    for the lane values, on x86-64 with AVX2 and FMA (functions of the time
    alone stay scalar libm). Results differ from ``pvtol.simulate`` in
    the last bits for the ADRC loops (1e-13 relative in the indices); the
    sliding-mode loop switches sign on such differences, so its per-run
    indices can differ by several percent (its statistics do not).
``math="exact"``
    every lane calls the scalar libm function: run i is bit for bit the run
    of ``pvtol.simulate`` with the same wind seed.

Where libmvec or AVX2 is missing, the fast build is the exact one
(``BatchKernel.math`` says which it is).

``SampledBatchKernel`` is the kernel of the sampled-data loop (generated/batch_<controller>_sampled.c):
per-run p, p_model and k = (gains, q), the wind and the measurement noise drawn in C, the sampling
schedule made there.

``BatchKernel.run`` takes every run's uniform numbers; ``BatchKernel.run_seeded``
takes the batch's seed and the index of its first run and draws each run's
numbers inside the kernel, bit for bit those of
``numpy.random.default_rng(SeedSequence(seed, spawn_key=(run,)))`` (see
derive/emit/batch_kernels.py), so that nothing per run is done in Python.
"""

from __future__ import annotations

import ctypes
import threading
import warnings

import numpy as np

from ..contract import kernel_symbols as symbols
from ..contract.errors import InputError
from ..core import validation
from ..core.controllers import SAMPLED, check, compiled_entry, designed_on_plant
from ..core.implementation import CHANNELS, NOISE_STREAM, Implementation
from .backend import _f64
from .seeds import seed_pool, seed_words
from .toolchain import CompilerUnavailable, address, load_library

MATH = ("fast", "exact")

_FAST = (("-DPVTOL_FAST_MATH",), ("-lmvec", "-lm"), "-fast")
_EXACT = ((), ("-lm",), "-exact")

_LOCK = threading.Lock()
_VARIANT_LOCK = threading.Lock()  # loading the kernel designed on the plant (its __init__ may take _LOCK)
_WARNED = set()


def _load_kernel(src, math: str):
    """(path, ctypes library) of the kernel source ``src`` built for ``math``; the exact build, with one warning
    a source, where the fast one (libmvec) does not build."""
    extra, libs, variant = _FAST if math == "fast" else _EXACT
    try:
        return load_library(src, extra, libs, variant)
    except CompilerUnavailable as exc:
        if math != "fast":
            raise
        with _LOCK:
            if src.name not in _WARNED:
                warnings.warn(
                    f"pvtol: fast Monte Carlo kernel unavailable ({exc}); using the exact one",
                    RuntimeWarning,
                    stacklevel=3,
                )
                _WARNED.add(src.name)
        return load_library(src, *_EXACT)


class BatchKernel:
    """The compiled Monte Carlo kernel of one controller.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    math : {'fast', 'exact'}
        Elementary functions from libmvec (fast) or per lane from libm (exact).
    matched : bool
        The kernel of the loop designed on the plant (``closed_loop_<tag>_matched``)
        instead of the split one. The split kernel hands every batch whose p_model
        equals p to that one (``run``, ``run_seeded``; compiled on first use), and
        in ``run_lanes`` every run whose p_model equals its p, so matched runs are
        bit for bit those of ``pvtol.simulate``.
    """

    def __init__(self, gen, controller: str, math: str = "fast", matched: bool = False):
        check(gen, controller)
        if math not in MATH:
            raise InputError(f"math = {math!r}; allowed: {', '.join(MATH)}")
        self._gen, self._math, self.matched, self._on_plant = gen, math, bool(matched), None
        info = compiled_entry(gen, controller, matched).get("batch")
        if info is None:
            raise CompilerUnavailable("generated/ has no Monte Carlo kernels: run `make derive`")
        path, lib = _load_kernel(gen.path(info["source"]), math)
        self._load(controller, info, path, lib, info["tag"])

    @classmethod
    def from_library(cls, gen, controller: str, path, matched: bool = False) -> BatchKernel:
        """The kernel of ``controller`` from a library compiled elsewhere (other flags, say).

        It runs every batch itself (no hand-over to the loop designed on the plant).
        """
        kernel = cls.__new__(cls)
        kernel._gen, kernel.matched, kernel._on_plant = None, bool(matched), None
        info = compiled_entry(gen, controller, matched)["batch"]
        kernel._load(check(gen, controller), info, path, ctypes.CDLL(str(path)), info["tag"])
        return kernel

    def kernel_for(self, p, p_model) -> BatchKernel:
        """The kernel that runs a batch at p, p_model: this one, or that of the loop designed on the plant."""
        return self._designed_on_plant() if designed_on_plant(p, p_model) else self

    def _designed_on_plant(self) -> BatchKernel:
        """The kernel of the loop designed on the plant (loaded on first use); this one if it is that, or if
        it was loaded ``from_library`` (it runs every batch itself)."""
        if self.matched or self._gen is None:
            return self
        with _VARIANT_LOCK:
            if self._on_plant is None:
                self._on_plant = BatchKernel(self._gen, self.controller, self._math, matched=True)
        return self._on_plant

    def _load(self, controller, info, path, lib, code=None):
        self.controller, self.lanes, self.path = controller, int(info["lanes"]), path
        self.sizes = dict(info["sizes"])  # of acc, d (the wind), p, k
        name = getattr(lib, info["math"])
        name.restype = ctypes.c_char_p
        #: the elementary functions of this build: 'libmvec' or 'libm'
        self.math = name().decode()
        self._f = getattr(lib, info["kernel"])
        self._f.argtypes = (
            [ctypes.c_long, ctypes.c_long, ctypes.c_long]
            + [ctypes.c_void_p] * 6
            + [ctypes.c_double]
            + [ctypes.c_void_p] * 2
        )
        self._f.restype = ctypes.c_int
        self._f_lanes = getattr(lib, info["lanes_kernel"])
        self._f_lanes.argtypes = self._f.argtypes
        self._f_lanes.restype = ctypes.c_int
        # the driver that draws the wind itself, and its generator alone (None in a library without them)
        self._seeded = self._uniforms = None
        if code is not None and hasattr(lib, symbols.SEEDED.format(tag=code)):
            self._seeded = getattr(lib, symbols.SEEDED.format(tag=code))
            self._seeded.argtypes = (
                [ctypes.c_long, ctypes.c_uint64, ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_long]
                + [ctypes.c_void_p] * 5
                + [ctypes.c_double]
                + [ctypes.c_void_p] * 2
            )
            self._seeded.restype = ctypes.c_int
            self._uniforms = _uniforms_function(lib, symbols.UNIFORMS.format(tag=code))
        self._lanes_seeded = None
        if code is not None and hasattr(lib, symbols.LANES_SEEDED.format(tag=code)):
            self._lanes_seeded = getattr(lib, symbols.LANES_SEEDED.format(tag=code))
            self._lanes_seeded.argtypes = (
                [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_long]
                + [ctypes.c_void_p] * 5
                + [ctypes.c_double]
                + [ctypes.c_void_p] * 2
            )
            self._lanes_seeded.restype = ctypes.c_int
        self._lib = lib

    @property
    def seeded(self) -> bool:
        """Whether this kernel draws the wind itself (``run_seeded``)."""
        return self._seeded is not None

    @property
    def seeded_lanes(self) -> bool:
        """Whether its per-run kernel draws the wind itself (``run_lanes_seeded``)."""
        return self._lanes_seeded is not None

    def run(self, acc0, t, u, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of ``u.shape[0]`` runs.

        Parameters
        ----------
        acc0 : ndarray (n_acc,)
            Initial accumulator (state, integrals, monitor), the same for every run.
        t : ndarray (steps,)
            Step times.
        u : ndarray (runs, samples, 3)
            Each run's uniform numbers (``pvtol.engines.seeds.uniforms``), one row per wind
            sample, samples = ceil(steps / hold).
        p, p_model, k : ndarray
            Plant parameters, the controller's model of them, and gains.
        dt : float
        scale : ndarray (3,)
            Wind scale.
        hold : int
            Steps per wind sample (zero-order hold, ``pvtol.engines.wind.hold``).
        out : ndarray (runs, n_acc), optional
            Where to write (C-contiguous float64).

        Returns
        -------
        ndarray (runs, n_acc)
        """
        kernel = self.kernel_for(p, p_model)
        return kernel._call(kernel._f, (), acc0, t, u, p, p_model, k, dt, scale, hold, out)

    def run_lanes(self, acc0, t, u, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of ``u.shape[0]`` runs, each with its own start, parameters and gains.

        The per-run kernel (``pvtol_batch_lanes_<controller>``): p, p_model and
        k are lane inputs, so what depends on them alone is computed once per
        run instead of once per call. With equal rows it gives the bits of
        ``run`` (in either build); slower than ``run`` (bench/bench.py). The
        runs whose p_model equals their p run on the per-run kernel of the loop
        designed on the plant, the others on the split loop's.

        Parameters
        ----------
        acc0 : ndarray (runs, n_acc)
            Each run's initial accumulator (``pvtol.engines.backend.initial_accumulator``).
        t : ndarray (steps,)
            Step times.
        u : ndarray (runs, samples, 3)
            Each run's uniform numbers, as for ``run``.
        p, p_model : ndarray (runs, n_p)
            Each run's plant parameters and the controller's model of them.
        k : ndarray (runs, n_k)
            Each run's gains.
        dt : float
        scale : ndarray (3,)
            Wind scale.
        hold : int
            Steps per wind sample.
        out : ndarray (runs, n_acc), optional
            Where to write (C-contiguous float64).

        Returns
        -------
        ndarray (runs, n_acc)
        """
        acc0, t, u, p, p_model, k, scale, out = self._prepared(
            (_f64(u).shape[0],), acc0, t, u, p, p_model, k, scale, hold, out
        )
        return self._per_plant(
            lambda kernel, acc0, u, p, p_model, k, out: kernel._invoke(
                kernel._f_lanes, acc0, t, u, p, p_model, k, dt, scale, hold, out
            ),
            (acc0, u, p, p_model, k),
            out,
        )

    def _per_plant(self, call, rows, out):
        """``call(kernel, *rows, out)`` for the rows whose p_model (rows[3]) is not their p (rows[2]) on this
        kernel, for the others on the per-run kernel of the loop designed on the plant; the results in ``out``."""
        p, p_model = rows[2], rows[3]
        same = (p == p_model).all(axis=1)
        on_plant = self._designed_on_plant() if same.any() else self
        if on_plant is self or same.all():
            return call(on_plant, *rows, out)
        for kernel, mask in ((self, ~same), (on_plant, same)):
            out[mask] = call(
                kernel, *(np.ascontiguousarray(a[mask]) for a in rows), np.empty((int(mask.sum()), out.shape[1]))
            )
        return out

    def run_lanes_seeded(self, seed, run_index, acc0, t, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """``run_lanes`` with each run's wind drawn in the kernel: row r is run ``run_index[r]`` of a batch of ``seed``.

        Row r's uniform numbers are those ``run_seeded`` draws for run ``run_index[r]`` (bit for bit
        ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(run_index[r],))).random((samples, 3))``), so the
        result is that of ``run_lanes`` with those numbers (``pvtol_batch_lanes_seeded_<controller>``).

        Parameters
        ----------
        seed : int
            Seed of the batch (an integer >= 0, of any size).
        run_index : sequence of int
            Each row's run index (0 <= index < 2**64).
        acc0, p, p_model, k : ndarray (runs, ...)
            One row per run, as for ``run_lanes``.
        t, dt, scale, hold, out
            As for ``run_lanes``.

        Returns
        -------
        ndarray (runs, n_acc)
        """
        if self._lanes_seeded is None:
            raise RuntimeError(
                f"{self.path} has no {symbols.LANES_SEEDED.format(tag='<controller>')}: run `make derive`"
            )
        words = _seed_words(seed)
        index = _run_index(run_index)
        acc0, t, _, p, p_model, k, scale, out = self._prepared(
            index.shape, acc0, t, None, p, p_model, k, scale, hold, out
        )
        return self._per_plant(
            lambda kernel, acc0, index, p, p_model, k, out: kernel._invoke_seeded(
                words, index, acc0, t, p, p_model, k, dt, scale, hold, out
            ),
            (acc0, index, p, p_model, k),
            out,
        )

    def _invoke_seeded(self, words, index, acc0, t, p, p_model, k, dt, scale, hold, out):
        """Call the seeded per-run kernel on inputs checked by ``run_lanes_seeded``."""
        if index.size:
            _c_call(
                self._lanes_seeded,
                index.size,
                index,
                words,
                words.size,
                t.size,
                int(hold),
                acc0,
                t,
                p,
                p_model,
                k,
                float(dt),
                scale,
                out,
            )
        return out

    def _call(self, fn, rows, acc0, t, u, p, p_model, k, dt, scale, hold, out):
        """Check the sizes (``rows`` = (runs,) for per-run inputs, () for shared ones) and call ``fn``."""
        acc0, t, u, p, p_model, k, scale, out = self._prepared(rows, acc0, t, u, p, p_model, k, scale, hold, out)
        return self._invoke(fn, acc0, t, u, p, p_model, k, dt, scale, hold, out)

    def _prepared(self, rows, acc0, t, u, p, p_model, k, scale, hold, out):
        """The inputs as C-contiguous float64, their sizes checked, and ``out`` (made if None)."""
        acc0, t, p, p_model, k, scale = (_f64(a) for a in (acc0, t, p, p_model, k, scale))
        u = None if u is None else _f64(u)  # None: the kernel draws the wind, one row per run of ``rows``
        for name, a, n, shape in (
            ("acc0", acc0, "acc", rows),
            ("p", p, "p", rows),
            ("p_model", p_model, "p_model", rows),
            ("k", k, "k", rows),
            ("scale", scale, "d", ()),
        ):
            if a.shape != (*shape, self.sizes[n]):
                want = f"({', '.join(str(s) for s in (*shape, self.sizes[n]))}{',' if not shape else ''})"
                what = " (one row per run)" if shape else ""
                raise InputError(f"{name} has shape {a.shape}; the kernel of {self.controller} takes {want}{what}")
        if t.ndim != 1:
            raise InputError(f"t has shape {t.shape}; expected (steps,)")
        runs, steps = rows[0] if u is None else u.shape[0], t.size
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
            raise InputError(f"hold = {hold!r} must be an integer >= 1 (steps per wind sample)")
        n_w = -(-steps // int(hold))
        if u is not None and (u.ndim != 3 or u.shape[1:] != (n_w, self.sizes["d"])):
            raise InputError(
                f"u has shape {u.shape}; expected (runs, {n_w}, {self.sizes['d']}) for {steps} steps "
                f"and a wind sample every {hold} steps"
            )
        n_acc = self.sizes["acc"]
        if out is None:
            out = np.empty((runs, n_acc))
        elif out.shape != (runs, n_acc) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise InputError(f"out must be a C-contiguous float64 array of shape {(runs, n_acc)}")
        return acc0, t, u, p, p_model, k, scale, out

    @staticmethod
    def _invoke(fn, acc0, t, u, p, p_model, k, dt, scale, hold, out):
        """Call kernel ``fn`` on inputs checked by ``_prepared``."""
        runs, steps = u.shape[0], t.size
        if runs:
            _c_call(fn, runs, steps, int(hold), acc0, t, u, p, p_model, k, float(dt), scale, out)
        return out

    def _checked(self, acc0, t, p, p_model, k, scale, hold):
        acc0, t, p, p_model, k, scale = (_f64(a) for a in (acc0, t, p, p_model, k, scale))
        for name, a, n in (
            ("acc0", acc0, "acc"),
            ("p", p, "p"),
            ("p_model", p_model, "p_model"),
            ("k", k, "k"),
            ("scale", scale, "d"),
        ):
            if a.shape != (self.sizes[n],):
                raise InputError(
                    f"{name} has shape {a.shape}; the kernel of {self.controller} takes ({self.sizes[n]},)"
                )
        if t.ndim != 1:
            raise InputError(f"t has shape {t.shape}; expected (steps,)")
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
            raise InputError(f"hold = {hold!r} must be an integer >= 1 (steps per wind sample)")
        return acc0, t, p, p_model, k, scale

    def run_seeded(self, seed, first_run, runs, acc0, t, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of runs ``first_run .. first_run + runs - 1`` of a batch with ``seed``.

        Run i's uniform numbers are drawn in the kernel: bit for bit
        ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(i,))).random((samples, 3))``,
        so the result is that of ``run`` with those numbers.

        Parameters
        ----------
        seed : int
            Seed of the batch (an integer >= 0, of any size).
        first_run : int
            Index of the first run (>= 0; the last index must stay below 2**64).
        runs : int
            Number of runs (>= 0).
        acc0, t, p, p_model, k, dt, scale, hold, out
            As for ``run``.

        Returns
        -------
        ndarray (runs, n_acc)
        """
        kernel = self.kernel_for(p, p_model)
        if kernel is not self:
            return kernel.run_seeded(seed, first_run, runs, acc0, t, p, p_model, k, dt, scale, hold, out)
        if self._seeded is None:
            raise RuntimeError(f"{self.path} has no {symbols.SEEDED.format(tag='<controller>')}: run `make derive`")
        if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 0:
            raise InputError(f"runs = {runs!r} must be an integer >= 0")
        if (
            isinstance(first_run, bool)
            or not isinstance(first_run, (int, np.integer))
            or first_run < 0
            or int(first_run) + max(int(runs), 1) > 2**64
        ):
            raise InputError(f"first_run = {first_run!r} must be an integer >= 0 with first_run + runs <= 2**64")
        words = _seed_words(seed)
        acc0, t, p, p_model, k, scale = self._checked(acc0, t, p, p_model, k, scale, hold)
        runs = int(runs)
        if out is None:
            out = np.empty((runs, acc0.size))
        elif out.shape != (runs, acc0.size) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise InputError(f"out must be a C-contiguous float64 array of shape {(runs, acc0.size)}")
        if runs:
            _c_call(
                self._seeded,
                runs,
                int(first_run),
                words,
                words.size,
                t.size,
                int(hold),
                acc0,
                t,
                p,
                p_model,
                k,
                float(dt),
                scale,
                out,
            )
        return out

    def uniforms(self, seed, run, count) -> np.ndarray:
        """The first ``count`` uniform numbers the kernel draws for run ``run`` of a batch with ``seed``.

        Parameters
        ----------
        seed : int
            Seed of the batch (an integer >= 0).
        run : int
            Run index (0 <= run < 2**64).
        count : int
            How many numbers (>= 0).

        Returns
        -------
        ndarray (count,)
            Those of ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(run,))).random(count)``.
        """
        if self._uniforms is None:
            raise RuntimeError(f"{self.path} has no {symbols.UNIFORMS.format(tag='<controller>')}: run `make derive`")
        return _call_uniforms(self._uniforms, seed, run, count)


def _run_index(run_index) -> np.ndarray:
    """Run indices as a 1-D C-contiguous uint64 array, each checked to be an integer in [0, 2**64)."""
    if isinstance(run_index, np.ndarray) and run_index.dtype == np.uint64 and run_index.ndim == 1:
        return np.ascontiguousarray(run_index)
    try:
        values = list(run_index)
    except TypeError:
        raise InputError(f"run_index = {run_index!r}: expected a 1-D sequence of integers in [0, 2**64)") from None
    for x in values:
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or not 0 <= x < 2**64:
            raise InputError(f"run_index holds {x!r}: each must be an integer in [0, 2**64)")
    return np.array([int(x) for x in values], dtype=np.uint64)


def _uniforms_function(lib, name):
    f = getattr(lib, name)
    f.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_uint64, ctypes.c_long, ctypes.c_void_p]
    f.restype = ctypes.c_int
    return f


def _c_call(fn, *args) -> None:
    """``fn(*args)`` with every ndarray of ``args`` passed as its address: ``args`` keeps the arrays alive during
    the call, which ctypes makes without the GIL. A nonzero status is a RuntimeError naming ``fn``."""
    status = fn(*[address(a) if isinstance(a, np.ndarray) else a for a in args])
    if status != 0:
        raise RuntimeError(f"{fn.__name__} returned {status}")


def _seed_words(seed) -> np.ndarray:
    """The uint32 words of a batch's seed (pvtol.engines.seeds.seed_words), checked to be an integer >= 0."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed = {seed!r} must be an integer >= 0")
    return seed_words(seed)


def _call_uniforms(f, seed, run, count) -> np.ndarray:
    words = _seed_words(seed)
    if isinstance(run, bool) or not isinstance(run, (int, np.integer)) or not 0 <= run < 2**64:
        raise InputError(f"run = {run!r} must be an integer in [0, 2**64)")
    count = validation.integer("count", count, 0)
    out = np.empty(int(count))
    _c_call(f, words, words.size, int(run), out.size, out)
    return out


class SampledBatchKernel:
    """The compiled Monte Carlo kernel of one controller's sampled-data loop (generated/batch_<c>_sampled.c).

    The monitored step of the sampled loop (pvtol/contract/sampled.py) translated into lane code as the
    continuous loop's per-run kernel (derive/emit/batch_kernels.py ``render_sampled``): 8 runs advance
    together, each with its own start, plant p, model p_model and k = (gains, q), q the implementation's
    numbers (``pvtol.core.implementation.q_vector``, which depend on p_model and the gains). The kernel
    draws each run's wind and measurement noise itself (numpy's SeedSequence, PCG64 and
    ``Generator.random`` translated to C, bit for bit) and makes the schedule rows of d (sample,
    switch_before, switch_after, first) from the step index, N = T_s/dt and the delay in steps D, so
    that the rows of d are those of ``pvtol.core.implementation.step_inputs``:

    * wind of run i of a batch with seed S: ``SeedSequence(S, spawn_key=(i,))``, as ``BatchKernel.run_lanes_seeded``;
    * noise: ``PCG64(implementation.noise_stream(SeedSequence(S, spawn_key=(i,))))``, i.e. of
      ``SeedSequence(S, spawn_key=(i, NOISE_STREAM))``, 4 normals a sample of the ziggurat
      (``implementation.noise_normals``, generated/pvtol_ziggurat.h) times the std of each channel; none
      when no std is > 0.

    So run i is ``pvtol.simulate(..., wind_seed=SeedSequence(S, spawn_key=(i,)))`` of the sampled loop (its
    noise seed defaulting to its wind seed). ``math="exact"``: bit for bit the per-run evaluation in the
    CasADi VM (``VirtualMachine.indices(..., sampled=True)``). ``math="fast"``: the sin, cos, atan and exp of
    the step's lane values from libmvec (within 4 ulp, as ``BatchKernel``), so that a run's indices differ
    from the VM's in the last bits (the sliding mode's more, as in ``BatchKernel``); its noise is the same
    in both builds (integer and IEEE arithmetic, libm's exp and log on the ziggurat's slow path).

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    math : {'fast', 'exact'}
        Elementary functions from libmvec (fast) or per lane from libm (exact); where libmvec or AVX2
        is missing the fast build is the exact one (``math`` of the instance says which).
    """

    def __init__(self, gen, controller: str, math: str = "fast"):
        controller = check(gen, controller)
        if math not in MATH:
            raise InputError(f"math = {math!r}; allowed: {', '.join(MATH)}")
        info = compiled_entry(gen, controller, SAMPLED).get("batch")
        if info is None:
            raise CompilerUnavailable("generated/ has no Monte Carlo kernel of the sampled loops: run `make derive`")
        path, lib = _load_kernel(gen.path(info["source"]), math)
        self.controller, self.path, self.lanes = controller, path, int(info["lanes"])
        #: sizes of acc, d (the sampled step's rows), p, p_model, k (gains and q), wind, noise
        self.sizes = dict(info["sizes"])
        self._stream_max = int(info["stream_max"])
        name = getattr(lib, info["math"])
        name.restype = ctypes.c_char_p
        #: the elementary functions of this build: 'libmvec' or 'libm'
        self.math = name().decode()
        self._f = getattr(lib, info["kernel"])
        self._f.argtypes = (
            [ctypes.c_long]
            + [ctypes.c_void_p] * 2
            + [ctypes.c_long, ctypes.c_void_p]
            + [ctypes.c_long] * 5
            + [ctypes.c_int]
            + [ctypes.c_void_p] * 5
            + [ctypes.c_double]
            + [ctypes.c_void_p] * 3
        )
        self._f.restype = ctypes.c_int
        self._lib = lib

    def run(self, seed, run_index, acc0, t, p, p_model, kq, dt, impl, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of the sampled loop's runs ``run_index`` of a batch with ``seed``.

        Parameters
        ----------
        seed : int
            Seed of the batch (an integer >= 0, of any size).
        run_index : sequence of int
            Each row's run index (0 <= index < 2**64): its wind and noise streams (class docstring).
        acc0 : ndarray (runs, n_acc)
            Each run's initial accumulator: ``initial_accumulator`` of the sampled loop's initial state
            (``pvtol.studies.simulation.sampled_initial_state``) with its state names.
        t : ndarray (steps,)
            Step times (step j from t[j]).
        p, p_model : ndarray (runs, n_p)
            Each run's plant parameters and the controller's model of them.
        kq : ndarray (runs, n_k + n_q)
            Each run's gains followed by its ``implementation.q_vector(gen, controller, p_model, k, impl)``.
        dt : float
            The RK4 step (T_s and the delay are multiples of it: ``implementation.resolve``).
        impl : pvtol.core.implementation.Implementation
            The implementation model (not the ideal loop): its sample period, delay and noise std.
        scale : ndarray (3,)
            Wind scale.
        hold : int
            Steps per wind sample.
        out : ndarray (runs, n_acc), optional
            Where to write (C-contiguous float64).

        Returns
        -------
        ndarray (runs, n_acc)
        """
        if not isinstance(impl, Implementation) or impl.ideal:
            raise InputError(
                f"impl = {impl!r}: expected a sampled Implementation (implementation.resolve with a sample_period)"
            )
        words, index = _seed_words(seed), _run_index(run_index)
        runs = index.size
        acc0, t, p, p_model, kq, scale = (_f64(a) for a in (acc0, t, p, p_model, kq, scale))
        for name, a, n, shape in (
            ("acc0", acc0, "acc", (runs,)),
            ("p", p, "p", (runs,)),
            ("p_model", p_model, "p_model", (runs,)),
            ("kq", kq, "k", (runs,)),
            ("scale", scale, "wind", ()),
        ):
            if a.shape != (*shape, self.sizes[n]):
                want = f"({', '.join(str(s) for s in (*shape, self.sizes[n]))}{',' if not shape else ''})"
                raise InputError(f"{name} has shape {a.shape}; the sampled kernel of {self.controller} takes {want}")
        if t.ndim != 1:
            raise InputError(f"t has shape {t.shape}; expected (steps,)")
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
            raise InputError(f"hold = {hold!r} must be an integer >= 1 (steps per wind sample)")
        dt = float(dt)
        n_sample, n_delay = round(impl.sample_period / dt), round(impl.delay / dt)
        if (
            n_sample < 1
            or abs(n_sample * dt - impl.sample_period) > 1e-9 * impl.sample_period
            or abs(n_delay * dt - impl.delay) > 1e-9 * max(impl.sample_period, dt)
        ):
            raise InputError(
                f"dt = {dt!r}: sample_period = {impl.sample_period!r} and delay = {impl.delay!r} must be "
                "multiples of it (implementation.resolve at this dt)"
            )
        std = np.array([impl.noise.get(c, 0.0) for c in CHANNELS], dtype=float)
        if std.size != self.sizes["noise"]:
            raise AssertionError(f"{len(CHANNELS)} noise channels, the kernel maps {self.sizes['noise']}")
        stream = seed_words(NOISE_STREAM)
        if not 1 <= stream.size <= self._stream_max:
            raise AssertionError(f"NOISE_STREAM has {stream.size} words; the kernel takes 1 .. {self._stream_max}")
        if out is None:
            out = np.empty((runs, self.sizes["acc"]))
        elif out.shape != (runs, self.sizes["acc"]) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise InputError(f"out must be a C-contiguous float64 array of shape {(runs, self.sizes['acc'])}")
        if runs:
            _c_call(
                self._f,
                runs,
                index,
                words,
                words.size,
                stream,
                stream.size,
                t.size,
                int(hold),
                n_sample,
                n_delay,
                int(impl.noisy),
                acc0,
                t,
                p,
                p_model,
                kq,
                dt,
                scale,
                std,
                out,
            )
        return out


class WindMap:
    """generated/wind.c: the wind map of the kernels over any number of samples."""

    def __init__(self, gen):
        info = gen.manifest["compiled"]["wind"]
        _, lib = load_library(gen.path(info["source"]))
        self._f = getattr(lib, info["function"])
        self._f.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._f.restype = ctypes.c_int
        self._pool = getattr(lib, symbols.WIND_POOL)
        self._pool.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
        self._pool.restype = ctypes.c_int
        self._seed = getattr(lib, symbols.WIND_SEED)
        self._seed.argtypes = self._pool.argtypes
        self._seed.restype = ctypes.c_int
        self._uniforms_pool = getattr(lib, symbols.UNIFORMS_POOL)
        self._uniforms_pool.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_void_p]
        self._uniforms_pool.restype = ctypes.c_int
        self._uniforms_run = _uniforms_function(lib, symbols.UNIFORMS_RUN)
        self._normals_pool = getattr(lib, symbols.NORMALS_POOL)
        self._normals_pool.argtypes = self._uniforms_pool.argtypes
        self._normals_pool.restype = ctypes.c_int
        self._stream = getattr(lib, symbols.STREAM_UNIFORMS)
        self._stream.argtypes = [
            ctypes.c_void_p,
            ctypes.c_long,
            ctypes.c_uint64,
            ctypes.c_long,
            ctypes.c_uint32,
            ctypes.c_long,
            ctypes.c_void_p,
        ]
        self._stream.restype = ctypes.c_int
        self._lib = lib

    def uniforms(self, pool, count) -> np.ndarray:
        """The first ``count`` uniform numbers of ``numpy.random.default_rng(seq)``, seq a SeedSequence of ``pool``."""
        pool = _pool(pool)
        count = validation.integer("count", count, 0)
        out = np.empty(int(count))
        self._uniforms_pool(address(pool), pool.size, out.size, address(out))
        return out

    def normals(self, pool, count) -> np.ndarray:
        """The first ``count`` normals of the measurement noise's ziggurat on the stream of PCG64(seq), seq a
        SeedSequence of ``pool``, drawn in C (generated/pvtol_ziggurat.h, as the sampled kernels draw them)."""
        pool = _pool(pool)
        count = validation.integer("count", count, 0)
        out = np.empty(int(count))
        self._normals_pool(address(pool), pool.size, out.size, address(out))
        return out

    def run_uniforms(self, seed, run, count) -> np.ndarray:
        """As ``BatchKernel.uniforms`` (the same C): run ``run`` of a batch with ``seed``."""
        return _call_uniforms(self._uniforms_run, seed, run, count)

    def stream_uniforms(self, seed, first_run, runs, stream, n_words) -> np.ndarray:
        """(runs, n_words): row r the uniform numbers (w >> 11) 2^-53 of the uint64 words w of
        ``SeedSequence(seed, spawn_key=(first_run + r, stream)).generate_state(n_words, numpy.uint64)``, drawn in C
        (``pvtol_stream_uniforms``): the parameter streams of pvtol.studies.distributions.draw_parameters."""
        for name, value, lo, hi in (
            ("first_run", first_run, 0, 2**64),
            ("runs", runs, 0, 2**63),
            ("stream", stream, 0, 2**32),
            ("n_words", n_words, 0, 2**31),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value < hi:
                raise InputError(f"{name} = {value!r} must be an integer in [{lo}, {hi})")
        if first_run + max(runs - 1, 0) >= 2**64:
            raise InputError(f"runs {first_run} .. {first_run + runs - 1} go past 2**64 - 1")
        words, out = _seed_words(seed), np.empty((int(runs), int(n_words)))
        if out.size:
            _c_call(self._stream, words, words.size, int(first_run), out.shape[0], int(stream), out.shape[1], out)
        return out

    def seeded(self, seed, n, scale) -> np.ndarray:
        """The wind (n, 3) of the first n x 3 uniform numbers of ``numpy.random.default_rng(seed)``, drawn in C.

        ``seed`` is an integer >= 0 (its SeedSequence is made in C too: ``pvtol_wind_seed``) or a
        numpy SeedSequence (drawn from its pool: ``pvtol_wind_pool``).
        """
        scale = _f64(scale).reshape(-1)
        if scale.size != 3:
            raise InputError(f"scale has {scale.size} values; expected 3")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise InputError(f"n = {n!r} must be an integer >= 0 (wind samples)")
        if isinstance(seed, np.random.SeedSequence):
            f, words = self._pool, seed_pool(seed)
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            f, words = self._seed, seed_words(seed)
        else:
            raise InputError(f"seed = {seed!r}; allowed: an integer >= 0 or a numpy.random.SeedSequence")
        d = np.empty((int(n), 3))
        if n:
            _c_call(f, words, words.size, d.shape[0], scale, d)
        return d

    def __call__(self, u, scale) -> np.ndarray:
        u, scale = _f64(u), _f64(scale).reshape(-1)
        if u.ndim != 2 or u.shape[1] != scale.size:
            raise InputError(f"u has shape {u.shape}; expected (n, {scale.size})")
        d = np.empty_like(u)
        if u.shape[0]:
            self._f(u.shape[0], address(u), address(scale), address(d))
        return d


def _pool(pool) -> np.ndarray:
    """A SeedSequence's entropy pool as a C-contiguous uint32 array (at least one word)."""
    a = np.asarray(pool)
    if a.ndim != 1 or a.size < 1 or a.dtype != np.uint32:
        raise InputError(f"pool must be a 1-D uint32 array of >= 1 word (SeedSequence.pool), not {a.dtype} {a.shape}")
    return np.ascontiguousarray(a)

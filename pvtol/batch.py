"""The Monte Carlo kernels: many runs of the monitored RK4 step at once, in SIMD lanes.

``make derive`` writes generated/batch_<controller>.c (derive/emit_batch.py):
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
"""

from __future__ import annotations

import ctypes
import threading
import warnings

import numpy as np

from .backend import _f64
from .compiled import CompilerUnavailable, load_library
from .controllers import check

MATH = ("fast", "exact")

_FAST = (("-DPVTOL_FAST_MATH",), ("-lmvec", "-lm"), "-fast")
_EXACT = ((), ("-lm",), "-exact")

_LOCK = threading.Lock()
_WARNED = set()


class BatchKernel:
    """The compiled Monte Carlo kernel of one controller.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    math : {'fast', 'exact'}
        Elementary functions from libmvec (fast) or per lane from libm (exact).
    """

    def __init__(self, gen, controller: str, math: str = "fast"):
        check(gen, controller)
        if math not in MATH:
            raise ValueError(f"math = {math!r}; allowed: {', '.join(MATH)}")
        info = gen.manifest["compiled"]["controllers"][controller].get("batch")
        if info is None:
            raise CompilerUnavailable("generated/ has no Monte Carlo kernels: run `make derive`")
        src = gen.path(info["source"])
        extra, libs, variant = _FAST if math == "fast" else _EXACT
        try:
            path, lib = load_library(src, extra, libs, variant)
        except CompilerUnavailable as exc:
            if math != "fast":
                raise
            with _LOCK:
                if src.name not in _WARNED:
                    warnings.warn(f"pvtol: fast Monte Carlo kernel unavailable ({exc}); using the exact one",
                                  RuntimeWarning, stacklevel=2)
                    _WARNED.add(src.name)
            path, lib = load_library(src, *_EXACT)
        self._load(controller, info, path, lib)

    @classmethod
    def from_library(cls, gen, controller: str, path) -> "BatchKernel":
        """The kernel of ``controller`` from a library compiled elsewhere (other flags, say)."""
        kernel = cls.__new__(cls)
        kernel._load(check(gen, controller), gen.manifest["compiled"]["controllers"][controller]["batch"], path,
                     ctypes.CDLL(str(path)))
        return kernel

    def _load(self, controller, info, path, lib):
        self.controller, self.lanes, self.path = controller, int(info["lanes"]), path
        self.sizes = dict(info["sizes"])  # of acc, d (the wind), p, k
        name = getattr(lib, info["math"])
        name.restype = ctypes.c_char_p
        #: the elementary functions of this build: 'libmvec' or 'libm'
        self.math = name().decode()
        self._f = getattr(lib, info["kernel"])
        self._f.argtypes = [ctypes.c_long, ctypes.c_long, ctypes.c_long] + [ctypes.c_void_p] * 6 + \
            [ctypes.c_double] + [ctypes.c_void_p] * 2
        self._f.restype = ctypes.c_int
        self._f_lanes = getattr(lib, info["lanes_kernel"])
        self._f_lanes.argtypes = self._f.argtypes
        self._f_lanes.restype = ctypes.c_int
        self._lib = lib

    def run(self, acc0, t, u, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of ``u.shape[0]`` runs.

        Parameters
        ----------
        acc0 : ndarray (n_acc,)
            Initial accumulator (state, integrals, monitor), the same for every run.
        t : ndarray (steps,)
            Step times.
        u : ndarray (runs, samples, 3)
            Each run's uniform numbers (``pvtol.wind.uniforms``), one row per wind
            sample, samples = ceil(steps / hold).
        p, p_model, k : ndarray
            Plant parameters, the controller's model of them, and gains.
        dt : float
        scale : ndarray (3,)
            Wind scale.
        hold : int
            Steps per wind sample (zero-order hold, ``pvtol.wind.hold``).
        out : ndarray (runs, n_acc), optional
            Where to write (C-contiguous float64).

        Returns
        -------
        ndarray (runs, n_acc)
        """
        return self._call(self._f, (), acc0, t, u, p, p_model, k, dt, scale, hold, out)

    def run_lanes(self, acc0, t, u, p, p_model, k, dt, scale, hold=1, out=None) -> np.ndarray:
        """Final accumulators of ``u.shape[0]`` runs, each with its own start, parameters and gains.

        The per-run kernel (``pvtol_batch_lanes_<controller>``): p, p_model and
        k are lane inputs, so what depends on them alone is computed once per
        run instead of once per call. With equal rows it gives the bits of
        ``run`` (in either build); slower than ``run`` (bench/bench.py).

        Parameters
        ----------
        acc0 : ndarray (runs, n_acc)
            Each run's initial accumulator (``pvtol.backend.initial_accumulator``).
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
        return self._call(self._f_lanes, (_f64(u).shape[0],), acc0, t, u, p, p_model, k, dt, scale, hold, out)

    def _call(self, fn, rows, acc0, t, u, p, p_model, k, dt, scale, hold, out):
        """Check the sizes (``rows`` = (runs,) for per-run inputs, () for shared ones) and call ``fn``."""
        acc0, t, u, p, p_model, k, scale = (_f64(a) for a in (acc0, t, u, p, p_model, k, scale))
        for name, a, n, shape in (("acc0", acc0, "acc", rows), ("p", p, "p", rows), ("p_model", p_model, "p_model", rows),
                                  ("k", k, "k", rows), ("scale", scale, "d", ())):
            if a.shape != (*shape, self.sizes[n]):
                want = f"({', '.join(str(s) for s in (*shape, self.sizes[n]))}{',' if not shape else ''})"
                what = " (one row per run)" if shape else ""
                raise ValueError(f"{name} has shape {a.shape}; the kernel of {self.controller} takes {want}{what}")
        if t.ndim != 1:
            raise ValueError(f"t has shape {t.shape}; expected (steps,)")
        runs, steps = u.shape[0], t.size
        if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
            raise ValueError(f"hold = {hold!r} must be an integer >= 1 (steps per wind sample)")
        n_w = -(-steps // int(hold))
        if u.ndim != 3 or u.shape[1:] != (n_w, self.sizes["d"]):
            raise ValueError(f"u has shape {u.shape}; expected (runs, {n_w}, {self.sizes['d']}) for {steps} steps "
                             f"and a wind sample every {hold} steps")
        n_acc = self.sizes["acc"]
        if out is None:
            out = np.empty((runs, n_acc))
        elif out.shape != (runs, n_acc) or out.dtype != np.float64 or not out.flags.c_contiguous:
            raise ValueError(f"out must be a C-contiguous float64 array of shape {(runs, n_acc)}")
        if runs:
            keep = (acc0, t, u, p, p_model, k, scale, out)  # alive during the call (ctypes releases the GIL)
            ptr = [a.ctypes.data for a in keep]
            status = fn(runs, steps, int(hold), ptr[0], ptr[1], ptr[2], ptr[3], ptr[4], ptr[5], float(dt),
                        ptr[6], ptr[7])
            if status != 0:
                raise RuntimeError(f"{fn.__name__} returned {status}")
            del keep
        return out


class WindMap:
    """generated/wind.c: the wind map of the kernels over any number of samples."""

    def __init__(self, gen):
        info = gen.manifest["compiled"]["wind"]
        _, lib = load_library(gen.path(info["source"]))
        self._f = getattr(lib, info["function"])
        self._f.argtypes = [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._f.restype = ctypes.c_int
        self._lib = lib

    def __call__(self, u, scale) -> np.ndarray:
        u, scale = _f64(u), _f64(scale).reshape(-1)
        if u.ndim != 2 or u.shape[1] != scale.size:
            raise ValueError(f"u has shape {u.shape}; expected (n, {scale.size})")
        d = np.empty_like(u)
        if u.shape[0]:
            self._f(u.shape[0], u.ctypes.data, scale.ctypes.data, d.ctypes.data)
        return d

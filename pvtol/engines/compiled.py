"""The compiled path: generated C compiled on first use, called with preallocated buffers.

``make derive`` writes the C source of every closed loop's RK4 functions
into generated/ (CasADi's code generator). On first use the runtime compiles
it with the system C compiler into a cache outside the repository
(``$PVTOL_CACHE_DIR``, else ``$XDG_CACHE_HOME/pvtol``, else ``~/.cache/pvtol``),
keyed by the source hash, the compiler and the flags, and loads it:
``casadi.external`` for ordinary calls (``external``) and ctypes for the hot
path, where each function is called with argument and work buffers that are
allocated once and kept alive with the evaluator.
"""

from __future__ import annotations

import ctypes
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from ..contract.errors import InputError
from ..core.controllers import SAMPLED, check, compiled_entry
from .backend import Backend, check_buffers, check_rows, check_whole
from .toolchain import CompilerUnavailable, address, load_library


def _dense_shape(sp, what) -> tuple:
    """(nrow, ncol) of a CasADi compressed sparsity pattern that must be dense."""
    nrow, ncol = int(sp[0]), int(sp[1])
    if int(sp[2]) == 1 or int(sp[2 + ncol]) == nrow * ncol:  # [nrow, ncol, 1] is CasADi's compressed dense form
        return nrow, ncol
    raise RuntimeError(f"{what} is sparse; the compiled path binds dense arguments only")


_LOCK_KERNELS = threading.RLock()


class CFunction:
    """One generated C function called through ctypes with buffers kept alive.

    Each instance owns its pointer arrays and work vectors: use one per thread.
    ``bind`` takes the argument buffers once (and keeps them alive while
    bound), checked against the function's own argument shapes (its
    ``_sparsity_in``/``_sparsity_out``), and works out the last row each
    argument may start at; ``run`` checks each start row against it (one
    comparison), writes the pointer offsets and calls: no conversion and no
    allocation per call.
    """

    def __init__(self, lib: ctypes.CDLL, name: str):
        self.name = name
        self._f = getattr(lib, name)
        self._f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        self._f.restype = ctypes.c_int
        work = getattr(lib, f"{name}_work")
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work(*[ctypes.byref(s) for s in sizes])
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sizes)
        shapes, names = [], []
        for io in ("in", "out"):
            count = getattr(lib, f"{name}_n_{io}")
            count.restype = ctypes.c_longlong
            sparsity = getattr(lib, f"{name}_sparsity_{io}")
            sparsity.argtypes, sparsity.restype = [ctypes.c_longlong], ctypes.POINTER(ctypes.c_longlong)
            label = getattr(lib, f"{name}_name_{io}")
            label.argtypes, label.restype = [ctypes.c_longlong], ctypes.c_char_p
            n = int(count()) if io == "in" else 1  # the drivers use the first output only
            for i in range(n):
                names.append(label(i).decode())
                shapes.append(_dense_shape(sparsity(i), f"{name} {io}put {names[-1]}"))
        self._shapes, self._names = shapes, names
        self._n_in = len(shapes) - 1
        self._arg = (ctypes.c_void_p * max(n_arg, self._n_in))()
        self._res = (ctypes.c_void_p * max(n_res, 1))()
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1), dtype=float)
        self._iw_addr = self._iw.ctypes.data
        self._w_addr = self._w.ctypes.data
        self._bound = ()

    def bind(self, inputs, out):
        arrays = list(inputs) + [out]
        if len(inputs) != self._n_in:
            raise InputError(f"{self.name}: {len(inputs)} inputs, expected {self._n_in}")
        self._rows = check_buffers(self.name, self._names, self._shapes, arrays)
        self._bound = arrays  # alive as long as they are bound
        self._base = [address(a) for a in arrays]
        self._row = [8 * (a.shape[1] if a.ndim == 2 else 1) for a in arrays]
        # the last row each argument may start at (the rows it reads or writes stay inside its buffer)
        self._last = [n_rows - ncol for (_, ncol), n_rows in zip(self._shapes, self._rows)]
        self._plan = tuple(zip(range(self._n_in), self._base, self._row, self._last))

    def bind_as(self, other):
        """Bind to the buffers ``other`` (a CFunction) is bound to, without checking them again: for a function
        whose arguments have the rows of ``other``'s (``other`` a map or mapaccum of it, which reads more
        of them at a time). ``run`` checks each start row against these buffers, as after ``bind``.
        """
        if [r for r, _ in self._shapes] != [r for r, _ in other._shapes]:
            raise InputError(
                f"{self.name}: its arguments have rows of {[r for r, _ in self._shapes]} values; "
                f"{other.name}'s, of {[r for r, _ in other._shapes]}"
            )
        self._rows, self._bound, self._base, self._row = other._rows, other._bound, other._base, other._row
        self._last = [n_rows - ncol for (_, ncol), n_rows in zip(self._shapes, self._rows)]
        self._plan = tuple(zip(range(self._n_in), self._base, self._row, self._last))

    def call(self, inputs, out):
        """One evaluation on whole arrays, none of them kept bound: input i holds exactly the values of the
        function's input i (in CasADi's column-major order), ``out`` those of its output.

        For a single evaluation this replaces ``bind`` then ``run`` at a
        fraction of their cost: each array is checked (float64, C-contiguous, its size) and no row
        bookkeeping is set up. Raises ValueError naming the argument that does not fit.
        """
        check_whole(self.name, self._names, self._shapes, [*inputs, out])
        arg = self._arg
        for i, a in enumerate(inputs):
            arg[i] = address(a)
        self._res[0] = address(out)
        status = self._f(arg, self._res, self._iw_addr, self._w_addr, 0)
        if status != 0:
            raise RuntimeError(f"{self.name} returned {status}")

    def run(self, rows, out_row):
        """Call on the rows ``rows[i]`` of input i on, writing from row ``out_row`` of the output on.

        Each start row is checked against its buffer (``check_rows`` says which
        argument and rows if one is outside), so no call reads or writes past a
        bound buffer.
        """
        arg = self._arg
        for (i, base, row, last), r in zip(self._plan, rows):
            if not 0 <= r <= last:
                break
            arg[i] = base + r * row
        else:
            if len(rows) == self._n_in and 0 <= out_row <= self._last[-1]:
                self._res[0] = self._base[-1] + out_row * self._row[-1]
                status = self._f(arg, self._res, self._iw_addr, self._w_addr, 0)
                if status != 0:
                    raise RuntimeError(f"{self.name} returned {status}")
                return
        if len(rows) != self._n_in:
            raise InputError(f"{self.name}: {len(rows)} start rows, expected {self._n_in}")
        check_rows(self.name, self._names, self._shapes, self._rows, [*rows, out_row])  # names the argument
        raise InputError(f"{self.name}: start rows {list(rows)}, {out_row} outside the bound buffers")


class Compiled(Backend):
    """The compiled C path; evaluators are per thread."""

    name = "compiled-c"

    def __init__(self, gen):
        self.gen = gen
        info = gen.manifest.get("compiled")
        if not info:
            raise CompilerUnavailable("generated/ has no C source: run `make derive`")
        self._libs = {}
        self._kernels = {}
        self._wind = None
        self._local = threading.local()
        # compile everything up front (failures show here), one compiler process per core
        jobs = [(c, matched) for c in info["controllers"] for matched in (False, True)]
        # (the sampled loops, rk4_<tag>_sampled.c, are compiled on first use)
        with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
            for job in [pool.submit(self.library, c, matched) for c, matched in jobs]:
                job.result()

    def library(self, controller, matched: bool = False) -> Path:
        """The compiled rk4_<tag>.c of the controller's split loop (or of its loop designed on the plant)."""
        key = (controller, matched if matched == SAMPLED else bool(matched))
        if key not in self._libs:
            self._libs[key] = load_library(self.gen.path(compiled_entry(self.gen, controller, matched)["source"]))
        return self._libs[key][0]

    def evaluator(self, controller, role, matched=False):
        check(self.gen, controller)
        cache = getattr(self._local, "evaluators", None)
        if cache is None:
            cache = self._local.evaluators = {}
        key = (controller, role, matched if matched == SAMPLED else bool(matched))
        if key not in cache:
            self.library(controller, matched)
            name = compiled_entry(self.gen, controller, matched)["functions"][role]
            cache[key] = CFunction(self._libs[key[0], key[2]][1], name)
        return cache[key]

    def batch(self, controller, math="fast"):
        """The Monte Carlo kernel of ``controller`` (pvtol.engines.batch.BatchKernel), compiled on first use."""
        from .batch import BatchKernel

        key = (check(self.gen, controller), math)
        with _LOCK_KERNELS:
            if key not in self._kernels:
                self._kernels[key] = BatchKernel(self.gen, controller, math)
            return self._kernels[key]

    def sampled_batch(self, controller, math="fast"):
        """The Monte Carlo kernel of ``controller``'s sampled-data loop (pvtol.engines.batch.SampledBatchKernel),
        compiled on first use."""
        from .batch import SampledBatchKernel

        key = (check(self.gen, controller), math, SAMPLED)
        with _LOCK_KERNELS:
            if key not in self._kernels:
                self._kernels[key] = SampledBatchKernel(self.gen, controller, math)
            return self._kernels[key]

    def wind(self, u, scale) -> np.ndarray:
        """The wind of uniform numbers u (n x 3) by generated/wind.c (the same bits as the VM's)."""
        return self._wind_map()(u, scale)

    def seeded_wind(self, seed, n, scale) -> np.ndarray:
        """The wind of n samples of ``seed`` (an integer >= 0 or a SeedSequence), drawn and mapped in C.

        The same bits as ``wind(numpy.random.default_rng(seed).random((n, 3)), scale)`` (generated/wind.c).
        """
        return self._wind_map().seeded(seed, n, scale)

    def stream_uniforms(self, seed, first_run, runs, stream, n_words) -> np.ndarray:
        """The uniform numbers of runs' parameter streams, drawn in C (pvtol.engines.batch.WindMap.stream_uniforms)."""
        return self._wind_map().stream_uniforms(seed, first_run, runs, stream, n_words)

    def _wind_map(self):
        if self._wind is not None:  # made once; without the lock and the import after that (every simulate)
            return self._wind
        from .batch import WindMap

        with _LOCK_KERNELS:
            if self._wind is None:
                self._wind = WindMap(self.gen)
        return self._wind

    def external(self, controller, role, matched=False) -> ca.Function:
        """The compiled function as a casadi.Function (``casadi.external``)."""
        lib = self.library(check(self.gen, controller), matched)
        return ca.external(compiled_entry(self.gen, controller, matched)["functions"][role], str(lib))


_BACKENDS: dict = {}


def compiled_backend(gen) -> Compiled:
    key = (str(gen.directory), gen.fingerprint)
    if key not in _BACKENDS:
        _BACKENDS[key] = Compiled(gen)
    return _BACKENDS[key]

"""The compiled path: generated C compiled on first use, called with preallocated buffers.

``make derive`` writes the C source of every closed loop's RK4 functions
into generated/ (CasADi's code generator). On first use the runtime compiles
it with the system C compiler into a cache outside the repository
(``$PVTOL_CACHE_DIR``, else ``$XDG_CACHE_HOME/pvtol``, else ``~/.cache/pvtol``),
keyed by the source hash, the compiler and the flags, and loads it:
``casadi.external`` for ordinary calls (``external``) and ctypes for the hot
path, where each function is called with argument and work buffers that are
allocated once and kept alive with the evaluator.

The target instruction set is ``-march=native`` unless ``$PVTOL_MARCH`` names
another (``native``, ``x86-64``, ``x86-64-v2``, ``x86-64-v3``, ``x86-64-v4``;
see ``MARCHES``): ``PVTOL_MARCH=x86-64`` builds for any x86-64 CPU (SSE2 only:
the Monte Carlo kernels' fast build is then the exact one), ``x86-64-v3`` for
AVX2 and FMA. The value is part of every library's cache key, so builds for
different targets never mix; an unknown value, or a level this CPU cannot run,
is refused by name (ValueError). docs/portability.md says what is bit for bit
under each.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import casadi as ca
import numpy as np

from .backend import Backend, check_buffers, check_rows, check_whole
from .controllers import check, compiled_entry

#: Compiler flags. No -ffast-math and no FMA contraction (-ffp-contract=off), so that
#: every operation rounds as in the CasADi VM and results are equal; -march=native
#: (the cache key names the machine) and -O3 are measurably faster (make bench);
#: hidden visibility (the API keeps CasADi's export attribute) lets helpers inline.
#: ``cflags()`` is what is compiled with: these, with -march from $PVTOL_MARCH.
CFLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-fno-math-errno", "-fPIC", "-shared",
          "-fvisibility=hidden", "-DGCC_HASCLASSVISIBILITY")

#: The environment variable that sets -march, and the values it takes (default: native)
MARCH_ENV = "PVTOL_MARCH"
MARCHES = ("native", "x86-64", "x86-64-v2", "x86-64-v3", "x86-64-v4")

#: /proc/cpuinfo flags each x86-64 level needs (the psABI's levels; a CPU without them stops with SIGILL)
_LEVEL_FLAGS = {
    "x86-64-v2": ("cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3"),
    "x86-64-v3": ("cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3",
                  "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave"),
    "x86-64-v4": ("cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3",
                  "avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave",
                  "avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"),
}


def _cpu_flags() -> set | None:
    """The CPU's feature flags from /proc/cpuinfo (None where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as fh:
            line = next((ln for ln in fh if ln.startswith("flags")), None)
    except OSError:
        return None
    return None if line is None else set(line.split(":", 1)[1].split())


def march() -> str:
    """The -march of the compiled C: ``$PVTOL_MARCH`` if set (one of MARCHES), else ``native``.

    Raises ValueError naming the variable and its value if the value is not one of MARCHES, if an
    x86-64 level is asked on another architecture, or if this CPU lacks a flag the level needs.
    """
    value = os.environ.get(MARCH_ENV, "").strip() or "native"
    if value not in MARCHES:
        raise ValueError(f"{MARCH_ENV}={value!r}: unknown target; allowed: {', '.join(MARCHES)}")
    if value == "native":
        return value
    if platform.machine() not in ("x86_64", "AMD64"):
        raise ValueError(f"{MARCH_ENV}={value!r}: an x86-64 level, but this machine is {platform.machine()}; "
                         f"use {MARCH_ENV}=native")
    flags = _cpu_flags()
    missing = [f for f in _LEVEL_FLAGS.get(value, ()) if flags is not None and f not in flags]
    if missing:
        raise ValueError(f"{MARCH_ENV}={value!r}: this CPU lacks {', '.join(missing)}, which {value} needs "
                         f"(its code would stop with an illegal instruction); allowed here: a lower level or native")
    return value


def cflags() -> tuple:
    """CFLAGS with -march from ``march()`` (``$PVTOL_MARCH``): the flags every library is compiled with."""
    target = f"-march={march()}"
    return tuple(target if f.startswith("-march=") else f for f in CFLAGS)


def _machine() -> str:
    """What -march=native depends on: architecture and CPU model (in every cache key, whatever -march)."""
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")), "")
    except OSError:
        pass
    return f"{platform.machine()} {model}"


class CompilerUnavailable(RuntimeError):
    """No working C compiler: the compiled path cannot be used."""


def cache_dir() -> Path:
    if os.environ.get("PVTOL_CACHE_DIR"):
        return Path(os.environ["PVTOL_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pvtol"


def compiler() -> str:
    cc = os.environ.get("PVTOL_CC") or os.environ.get("CC") or "cc"
    path = shutil.which(cc)
    if path is None:
        raise CompilerUnavailable(f"no C compiler {cc!r} on PATH (set PVTOL_CC or CC)")
    return path


_LOCK = threading.Lock()
_LOCK_KERNELS = threading.RLock()
_LIBRARY_LOCKS: dict = {}  # a library's path -> the lock of its compile (different libraries compile in parallel)


def _library_lock(path: Path) -> threading.Lock:
    with _LOCK:
        return _LIBRARY_LOCKS.setdefault(str(path), threading.Lock())


@functools.lru_cache(maxsize=8)
def _version(cc: str) -> str:
    """``cc --version`` (part of the cache key), asked once per compiler and process."""
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise CompilerUnavailable(f"C compiler {cc} does not run: {exc}") from None


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def compile_source(source: Path, extra=(), libs=("-lm",), variant: str = "", rebuild: bool = False) -> Path:
    """The shared library of ``source``, compiled once into the cache.

    ``extra`` flags are added to ``cflags()`` (CFLAGS, -march from
    ``$PVTOL_MARCH``) and ``libs`` linked; all of them are part of the
    cache key, and ``variant`` names the library (``<stem><variant>.so``).
    The SHA-256 of each library is written next to it (``.so.sha256``) after
    the compile; a cached library that does not match it (truncated, say) is
    compiled again, as it is with ``rebuild``.
    """
    cc = compiler()
    version = _version(cc)
    flags = cflags()  # -march from $PVTOL_MARCH: in the key, so that builds for two targets never share a library
    data = source.read_bytes()
    key = hashlib.sha256(b"\0".join([data, cc.encode(), version.encode(), " ".join([*flags, *extra, *libs]).encode(),
                                      _machine().encode()]))
    out_dir = cache_dir() / key.hexdigest()[:24]
    lib = out_dir / f"{source.stem}{variant}.so"
    check = lib.with_name(lib.name + ".sha256")
    with _library_lock(lib):
        if lib.is_file() and not rebuild:
            try:
                if check.read_text().strip() == _digest(lib):
                    return lib
                warnings.warn(f"pvtol: the cached {lib} does not match its checksum (corrupted); compiling it again",
                              RuntimeWarning, stacklevel=2)
            except OSError:
                pass  # no checksum (or unreadable): compile again
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
        except OSError as exc:
            raise CompilerUnavailable(f"the compile cache {out_dir} is not writable ({exc}); set PVTOL_CACHE_DIR") \
                from None
        os.close(fd)
        try:
            proc = subprocess.run([cc, *flags, *extra, str(source), "-o", tmp, *libs], capture_output=True, text=True)
            if proc.returncode != 0:
                raise CompilerUnavailable(f"compiling {source.name} with {cc} failed: {proc.stderr.strip()[:500]}")
            tmp_check = tmp + ".sha256"
            Path(tmp_check).write_text(_digest(Path(tmp)) + "\n")
            os.replace(tmp_check, check)  # the checksum first: a library is never newer than its checksum
            os.replace(tmp, lib)
        finally:
            for leftover in (tmp, tmp + ".sha256"):
                if os.path.exists(leftover):
                    os.unlink(leftover)
    return lib


def load_library(source: Path, extra=(), libs=("-lm",), variant: str = ""):
    """``(path, ctypes.CDLL)`` of ``source`` compiled by ``compile_source``.

    A cached library that cannot be loaded is compiled again once; if that
    one cannot be loaded either, CompilerUnavailable (the runtime then falls
    back to the virtual machine and says so).
    """
    path = compile_source(source, extra, libs, variant)
    try:
        return path, ctypes.CDLL(str(path))
    except OSError as exc:
        warnings.warn(f"pvtol: the cached {path} cannot be loaded ({exc}); compiling it again",
                      RuntimeWarning, stacklevel=2)
    path = compile_source(source, extra, libs, variant, rebuild=True)
    try:
        return path, ctypes.CDLL(str(path))
    except OSError as exc:
        raise CompilerUnavailable(f"{path}, compiled from {source.name}, cannot be loaded: {exc}") from None


def _dense_shape(sp, what) -> tuple:
    """(nrow, ncol) of a CasADi compressed sparsity pattern that must be dense."""
    nrow, ncol = int(sp[0]), int(sp[1])
    if int(sp[2]) == 1 or int(sp[2 + ncol]) == nrow * ncol:  # [nrow, ncol, 1] is CasADi's compressed dense form
        return nrow, ncol
    raise RuntimeError(f"{what} is sparse; the compiled path binds dense arguments only")


def address(a: np.ndarray) -> int:
    """The address of the first element of the C-contiguous array ``a``.

    Through ctypes' buffer protocol, a quarter of the time of ``a.ctypes.data`` (which builds a
    helper object): a bind takes seven arrays or more, and a simulate binds twice.
    Read-only, empty and non-contiguous arrays fall back to ``a.ctypes.data``.
    """
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError, BufferError):
        return a.ctypes.data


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
            raise ValueError(f"{self.name}: {len(inputs)} inputs, expected {self._n_in}")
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
            raise ValueError(f"{self.name}: its arguments have rows of {[r for r, _ in self._shapes]} values; "
                             f"{other.name}'s, of {[r for r, _ in other._shapes]}")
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
            raise ValueError(f"{self.name}: {len(rows)} start rows, expected {self._n_in}")
        check_rows(self.name, self._names, self._shapes, self._rows, [*rows, out_row])  # names the argument
        raise ValueError(f"{self.name}: start rows {list(rows)}, {out_row} outside the bound buffers")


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
        jobs = [(c, nominal) for c in info["controllers"] for nominal in (False, True)]
        with ThreadPoolExecutor(max_workers=max(1, min(len(jobs), os.cpu_count() or 1))) as pool:
            for job in [pool.submit(self.library, c, nominal) for c, nominal in jobs]:
                job.result()

    def library(self, controller, nominal: bool = False) -> Path:
        """The compiled rk4_<tag>.c of the controller's split loop (or of its loop designed on the plant)."""
        key = (controller, bool(nominal))
        if key not in self._libs:
            self._libs[key] = load_library(self.gen.path(compiled_entry(self.gen, controller, nominal)["source"]))
        return self._libs[key][0]

    def evaluator(self, controller, role, nominal=False):
        check(self.gen, controller)
        cache = getattr(self._local, "evaluators", None)
        if cache is None:
            cache = self._local.evaluators = {}
        key = (controller, role, bool(nominal))
        if key not in cache:
            self.library(controller, nominal)
            name = compiled_entry(self.gen, controller, nominal)["functions"][role]
            cache[key] = CFunction(self._libs[key[0], key[2]][1], name)
        return cache[key]

    def batch(self, controller, math="fast"):
        """The Monte Carlo kernel of ``controller`` (pvtol.batch.BatchKernel), compiled on first use."""
        from .batch import BatchKernel

        key = (check(self.gen, controller), math)
        with _LOCK_KERNELS:
            if key not in self._kernels:
                self._kernels[key] = BatchKernel(self.gen, controller, math)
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
        """The uniform numbers of runs' parameter streams, drawn in C (pvtol.batch.WindMap.stream_uniforms)."""
        return self._wind_map().stream_uniforms(seed, first_run, runs, stream, n_words)

    def _wind_map(self):
        if self._wind is not None:  # made once; without the lock and the import after that (every simulate)
            return self._wind
        from .batch import WindMap

        with _LOCK_KERNELS:
            if self._wind is None:
                self._wind = WindMap(self.gen)
        return self._wind

    def external(self, controller, role, nominal=False) -> ca.Function:
        """The compiled function as a casadi.Function (``casadi.external``)."""
        lib = self.library(check(self.gen, controller), nominal)
        return ca.external(compiled_entry(self.gen, controller, nominal)["functions"][role], str(lib))


_BACKENDS: dict = {}


def compiled_backend(gen) -> Compiled:
    key = (str(gen.directory), gen.fingerprint)
    if key not in _BACKENDS:
        _BACKENDS[key] = Compiled(gen)
    return _BACKENDS[key]

"""The C toolchain: the system compiler, its flags, the compile cache, and loading a library.

Generated C is compiled on first use with the system C compiler into a cache outside the repository
(``$PVTOL_CACHE_DIR``, else ``$XDG_CACHE_HOME/pvtol``, else ``~/.cache/pvtol``), keyed by the source
hash, the compiler and the flags, then loaded with ctypes.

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
import re
import shutil
import subprocess
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from ..contract.errors import InputError

#: Compiler flags. No -ffast-math and no FMA contraction (-ffp-contract=off), so that
#: every operation rounds as in the CasADi VM and results are equal; -march=native
#: (the cache key names the machine) and -O3 are measurably faster (make bench);
#: hidden visibility (the API keeps CasADi's export attribute) lets helpers inline.
#: ``cflags()`` is what is compiled with: these, with -march from $PVTOL_MARCH.
CFLAGS = (
    "-O3",
    "-march=native",
    "-ffp-contract=off",
    "-fno-math-errno",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
    "-DGCC_HASCLASSVISIBILITY",
)

#: The environment variable that sets -march, and the values it takes (default: native)
MARCH_ENV = "PVTOL_MARCH"
MARCHES = ("native", "x86-64", "x86-64-v2", "x86-64-v3", "x86-64-v4")

#: /proc/cpuinfo flags each x86-64 level adds to the one below (the psABI's levels; a CPU without them stops
#: with SIGILL)
_V2 = ("cx16", "lahf_lm", "popcnt", "sse4_1", "sse4_2", "ssse3")
_V3 = _V2 + ("avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe", "xsave")
_V4 = _V3 + ("avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl")
#: the flags each level needs
_LEVEL_FLAGS = {"x86-64-v2": _V2, "x86-64-v3": _V3, "x86-64-v4": _V4}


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
        raise InputError(f"{MARCH_ENV}={value!r}: unknown target; allowed: {', '.join(MARCHES)}")
    if value == "native":
        return value
    if platform.machine() not in ("x86_64", "AMD64"):
        raise InputError(
            f"{MARCH_ENV}={value!r}: an x86-64 level, but this machine is {platform.machine()}; use {MARCH_ENV}=native"
        )
    flags = _cpu_flags()
    missing = [f for f in _LEVEL_FLAGS.get(value, ()) if flags is not None and f not in flags]
    if missing:
        raise InputError(
            f"{MARCH_ENV}={value!r}: this CPU lacks {', '.join(missing)}, which {value} needs "
            f"(its code would stop with an illegal instruction); allowed here: a lower level or native"
        )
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


_LOCAL_INCLUDE = re.compile(rb'^[ \t]*#[ \t]*include[ \t]*"([^"]+)"', re.MULTILINE)


def _sources(source: Path, seen=None) -> list:
    """The bytes of ``source`` and of every file it includes with ``#include "..."`` (beside it, recursively):
    all that the library is compiled from, so all that its cache key hashes."""
    seen = set() if seen is None else seen
    seen.add(source.resolve())
    data = source.read_bytes()
    out = [data]
    for name in _LOCAL_INCLUDE.findall(data):
        path = source.parent / name.decode()
        if path.resolve() not in seen and path.is_file():
            out.append(name)
            out.extend(_sources(path, seen))
    return out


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
    data = b"\0".join(_sources(source))
    key = hashlib.sha256(
        b"\0".join(
            [data, cc.encode(), version.encode(), " ".join([*flags, *extra, *libs]).encode(), _machine().encode()]
        )
    )
    out_dir = cache_dir() / key.hexdigest()[:24]
    lib = out_dir / f"{source.stem}{variant}.so"
    check = lib.with_name(lib.name + ".sha256")
    with _library_lock(lib):
        if lib.is_file() and not rebuild:
            try:
                if check.read_text().strip() == _digest(lib):
                    return lib
                warnings.warn(
                    f"pvtol: the cached {lib} does not match its checksum (corrupted); compiling it again",
                    RuntimeWarning,
                    stacklevel=2,
                )
            except OSError:
                pass  # no checksum (or unreadable): compile again
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
        except OSError as exc:
            raise CompilerUnavailable(
                f"the compile cache {out_dir} is not writable ({exc}); set PVTOL_CACHE_DIR"
            ) from None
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
        warnings.warn(
            f"pvtol: the cached {path} cannot be loaded ({exc}); compiling it again", RuntimeWarning, stacklevel=2
        )
    path = compile_source(source, extra, libs, variant, rebuild=True)
    try:
        return path, ctypes.CDLL(str(path))
    except OSError as exc:
        raise CompilerUnavailable(f"{path}, compiled from {source.name}, cannot be loaded: {exc}") from None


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

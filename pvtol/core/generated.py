"""Access to the functions in generated/, checked against the assumptions they came from."""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import json
import os
import threading
import time
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from ..contract import rk4
from ..contract.assumptions import (
    DEFAULT_ASSUMPTIONS,
    DEFAULT_DESIGN,
    load_assumptions,
    load_design,
    manifest_sha256,
    sha256_of,
    source_files,
    source_hash,
)
from ..contract.errors import InputError

_PACKAGE = Path(__file__).resolve().parent.parent  # pvtol/
# An installed wheel has generated/ as pvtol/generated (pyproject.toml); a
# checkout (editable install or PYTHONPATH) reads the repository's generated/,
# so that `make derive` is seen without reinstalling.
_PACKAGED = _PACKAGE / "generated"
DEFAULT_DIR = _PACKAGED if _PACKAGED.is_dir() else _PACKAGE.parent / "generated"


class GeneratedMismatchError(RuntimeError):
    """generated/ does not belong to the assumptions, design or generator sources on disk, or was edited."""


_RESOLVED: dict = {}  # (PVTOL_GENERATED, the working directory if that is relative) -> the resolved path


def default_directory() -> Path:
    """The default generated/ directory: ``$PVTOL_GENERATED`` if set (read on every call), else the repository's."""
    env = os.environ.get("PVTOL_GENERATED")
    key = (env, os.getcwd() if env and not os.path.isabs(env) else None)
    path = _RESOLVED.get(key)
    if path is None:
        path = _RESOLVED[key] = Path(env).resolve() if env else DEFAULT_DIR.resolve()
    return path


class Generated:
    """A generated/ directory: its manifest and its casadi.Functions.

    Parameters
    ----------
    directory : path-like, optional
        Defaults to ``default_directory()``: ``$PVTOL_GENERATED`` if set, else
        the repository's ``generated/`` (in an installed wheel: the copy shipped
        in the package).
    assumptions, design : path-like, optional
        The files the directory must have been derived from. For the
        repository's ``generated/`` (however it is named: default, a path or
        ``$PVTOL_GENERATED``) these default to ``derive/assumptions.toml`` and
        ``derive/design.toml``; for another directory, to nothing.

    Raises
    ------
    GeneratedMismatchError
        If the manifest is missing or was edited after ``make derive``; if the
        derive/ sources (where they are on disk), its RK4 chunking or the
        assumptions or design files differ from what the directory was derived
        from. Generated files edited after ``make derive`` are refused when loaded.

    Notes
    -----
    Every other directory is checked the same way except against assumption
    and design files, which it does not name: pass them to check those too.
    """

    def __init__(self, directory=None, assumptions=None, design=None):
        if directory is not None and not isinstance(directory, (str, os.PathLike)):
            raise InputError(f"directory = {directory!r} is not a path")
        self.directory = Path(directory).resolve() if directory is not None else default_directory()
        self.is_default = self.directory == DEFAULT_DIR.resolve()
        mpath = self.directory / "manifest.json"
        if not mpath.is_file():
            raise GeneratedMismatchError(f"{mpath} not found: {self.cure}")
        try:
            self.manifest = json.loads(mpath.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GeneratedMismatchError(f"{mpath} is not valid JSON ({exc}): {self.cure}") from None
        if not isinstance(self.manifest, dict) or self.manifest.get("manifest_sha256") != manifest_sha256(
            self.manifest
        ):
            raise GeneratedMismatchError(
                f"{mpath} differs from what `make derive` wrote (its content does not hash to its "
                f"manifest_sha256): {self.cure}"
            )
        here = source_hash()
        if here is not None and here != self.manifest["derive_source_sha256"]:
            raise GeneratedMismatchError(
                f"{self.directory} was derived by other sources of the generator (derive/, pvtol/contract/; sha256 "
                f"{self.manifest['derive_source_sha256'][:12]}...) than the ones on disk ({here[:12]}...): {self.cure}"
            )
        compiled = self.manifest.get("compiled") or {}
        for key, now in (("chunk", rk4.CHUNK), ("monitor", list(rk4.MONITOR))):
            if key in compiled and compiled[key] != now:
                raise GeneratedMismatchError(
                    f"{self.directory} was written with pvtol.contract.rk4 {key.upper()} = {compiled[key]!r}, "
                    f"pvtol/contract/rk4.py now has {now!r}: {self.cure}"
                )
        if self.is_default:
            assumptions = assumptions or DEFAULT_ASSUMPTIONS
            design = design or DEFAULT_DESIGN
        if assumptions is not None:
            have = load_assumptions(assumptions).hash
            if have != self.manifest["assumptions_sha256"]:
                raise GeneratedMismatchError(
                    f"{self.directory} was derived from assumptions sha256 "
                    f"{self.manifest['assumptions_sha256'][:12]}..., but {assumptions} now hashes to "
                    f"{have[:12]}...: {self.cure}"
                )
        if design is not None:
            have = sha256_of(load_design(design))
            if have != self.manifest["design_sha256"]:
                raise GeneratedMismatchError(
                    f"{self.directory} was derived from design sha256 "
                    f"{self.manifest['design_sha256'][:12]}..., but {design} now hashes to "
                    f"{have[:12]}...: {self.cure}"
                )
        self._cache: dict[str, ca.Function] = {}
        self._modules: dict = {}

    @property
    def cure(self) -> str:
        """What regenerates this directory (the end of every mismatch message)."""
        if self.is_default:
            return "run `make derive`"
        return (
            f"run `make derive` (the repository's generated/), or for this directory "
            f"`python -m derive --assumptions FILE --out {self.directory}`"
        )

    # -- functions --------------------------------------------------------
    def function_names(self) -> list[str]:
        return sorted(self.manifest["functions"])

    def load(self, name: str) -> ca.Function:
        """The generated casadi.Function ``name``."""
        if name in self._cache:
            return self._cache[name]
        if name not in self.manifest["functions"]:
            raise KeyError(f"no generated function {name!r}; available: {', '.join(self.function_names())}")
        fn = self.module(self.manifest["functions"][name]["module"]).build()
        self._cache[name] = fn
        return fn

    def path(self, filename: str) -> Path:
        """A generated file, checked against the manifest's hash."""
        path = self.directory / filename
        if filename not in self.manifest["files"]:
            raise GeneratedMismatchError(f"{path} is not listed in the manifest: {self.cure}")
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise GeneratedMismatchError(f"{path} cannot be read ({exc.strerror}): {self.cure}") from None
        if hashlib.sha256(data).hexdigest() != self.manifest["files"][filename]:
            raise GeneratedMismatchError(f"{path} differs from what `make derive` wrote: {self.cure}")
        return path

    def ziggurat(self):
        """generated/ziggurat.py: the tables of the measurement noise's ziggurat (pvtol/core/ziggurat.py)."""
        if "ziggurat.py" not in self._modules:
            self._modules["ziggurat.py"] = self.module("ziggurat.py")
        return self._modules["ziggurat.py"]

    def module(self, filename: str):
        """Import a generated Python module (checked against the manifest)."""
        path = self.path(filename)
        tag = self.manifest["files"][filename][:12]
        spec = importlib.util.spec_from_file_location(f"pvtol_generated_{path.stem}_{tag}", path)
        if spec is None or spec.loader is None:
            raise GeneratedMismatchError(f"{path}: not an importable Python module")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    # -- parameters and gains ---------------------------------------------
    def parameter_names(self) -> list[str]:
        return list(self.manifest["parameters"]["names"])

    def default_parameters(self) -> np.ndarray:
        return np.array(self.manifest["parameters"]["defaults"], dtype=float)

    @property
    def design(self) -> dict:
        return self.manifest["design"]

    def controller_names(self) -> list[str]:
        """The controllers of this directory, as the manifest lists them (the one list of controllers)."""
        return list(self.manifest["controllers"])

    def controller(self, name: str) -> dict:
        """The manifest entry of controller ``name`` (ValueError naming the allowed ones if unknown)."""
        if not isinstance(name, str) or name not in self.manifest["controllers"]:
            raise InputError(f"unknown controller {name!r}; allowed: {', '.join(self.controller_names())}")
        return self.manifest["controllers"][name]

    def state_index(self, controller: str, name: str) -> int:
        """Position of the closed-loop state ``name`` (e.g. 'theta') in the state of ``controller``."""
        return rk4.state_index(self.controller(controller)["state_names"], name)

    def plant_states(self, controller: str) -> int:
        """Number of plant states at the head of the closed-loop state of ``controller``."""
        info = self.controller(controller)
        return len(info["state_names"]) - int(info["observer_states"])

    @cached_property
    def fingerprint(self) -> str:
        """A hash of the manifest, hence of every generated file (keys caches of compiled code)."""
        return self.manifest["manifest_sha256"]


_DEFAULTS: dict = {}  # directory -> (its _stamp, the Generated read with it)
_DEFAULTS_LOCK = threading.Lock()


#: The files a default Generated depends on (its manifest, the assumption and design files, the
#: derive/ sources) are stat'ed again at most this often (s) by default_generated: a human edit or
#: a `make derive` is seconds apart, a simulate in a loop a millisecond, and the 36 stat calls
#: cost about a twentieth of one (a few after a run, with cold caches, still 2-3 %).
SOURCES_RECHECK = 0.5
_STAMPS: dict = {}  # generated/ directory -> (time of the reading, its _stamp)


def _stamp(directory: Path) -> tuple:
    """What a default Generated depends on: its manifest, the design and assumption files, the generator's sources.

    Names, mtimes, sizes and inodes, read at most every ``SOURCES_RECHECK`` seconds (default_generated()
    runs in every simulate).
    """
    now = time.monotonic()
    hit = _STAMPS.get(directory)
    if hit is not None and now - hit[0] < SOURCES_RECHECK:
        return hit[1]
    out = [_file_stamp(os.fspath(path), name) for name, path in source_files()]
    out.extend(_file_stamp(path, path) for path in _stamp_paths(directory))
    stamp = tuple(out)
    _STAMPS[directory] = (now, stamp)
    return stamp


def _file_stamp(path: str, name: str) -> tuple:
    try:
        st = os.stat(path)
        return name, st.st_mtime_ns, st.st_size, st.st_ino
    except OSError:
        return (name,)


@functools.lru_cache(maxsize=16)
def _stamp_paths(directory: Path) -> tuple:
    """The paths of the three files ``_stamp`` stats for ``directory`` besides the generator's sources."""
    return (
        os.path.join(os.fspath(directory), "manifest.json"),
        os.fspath(DEFAULT_ASSUMPTIONS),
        os.fspath(DEFAULT_DESIGN),
    )


def default_generated() -> Generated:
    """The default Generated: ``$PVTOL_GENERATED`` if set, else the repository's generated/.

    A change of ``PVTOL_GENERATED`` (read on every call) gives the Generated of
    the other directory; a change of its manifest, of the design or assumption
    files or of the derive/ sources on disk, seen within ``SOURCES_RECHECK``
    (0.5 s), a freshly checked Generated (one per directory and state is kept).

    Returns
    -------
    Generated
    """
    directory = default_directory()
    stamp = _stamp(directory)
    with _DEFAULTS_LOCK:
        hit = _DEFAULTS.get(directory)  # (stamp, Generated)
        if hit is not None and hit[0] is stamp:  # the same reading: its 37 tuples not walked (cold after a run)
            return hit[1]
        if hit is not None and hit[0] == stamp:  # a new reading of unchanged files: kept for the identity test
            _DEFAULTS[directory] = (stamp, hit[1])
            return hit[1]
        gen = Generated(directory)
        _DEFAULTS[directory] = (stamp, gen)
        return gen

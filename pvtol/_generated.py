"""Access to the functions in generated/, checked against the assumptions they came from."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from .derive import rk4
from .derive.assumptions import (DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN, load_assumptions, load_design, manifest_sha256,
                                 sha256_of, source_hash)

ROOT = Path(__file__).resolve().parent.parent
# An installed wheel has generated/ as pvtol/generated (pyproject.toml); a
# checkout (editable install or PYTHONPATH) reads the repository's generated/,
# so that `make derive` is seen without reinstalling.
_PACKAGED = Path(__file__).resolve().parent / "generated"
DEFAULT_DIR = _PACKAGED if _PACKAGED.is_dir() else ROOT / "generated"


class GeneratedMismatchError(RuntimeError):
    """generated/ does not belong to the assumptions, design or derive/ sources on disk, or was edited."""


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
            raise ValueError(f"directory = {directory!r} is not a path")
        self.directory = Path(directory).resolve() if directory is not None else default_directory()
        self.is_default = self.directory == DEFAULT_DIR.resolve()
        mpath = self.directory / "manifest.json"
        if not mpath.is_file():
            raise GeneratedMismatchError(f"{mpath} not found: {self.cure}")
        try:
            self.manifest = json.loads(mpath.read_text())
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise GeneratedMismatchError(f"{mpath} is not valid JSON ({exc}): {self.cure}") from None
        if not isinstance(self.manifest, dict) or self.manifest.get("manifest_sha256") != manifest_sha256(self.manifest):
            raise GeneratedMismatchError(
                f"{mpath} differs from what `make derive` wrote (its content does not hash to its "
                f"manifest_sha256): {self.cure}")
        here = source_hash()
        if here is not None and here != self.manifest["derive_source_sha256"]:
            raise GeneratedMismatchError(
                f"{self.directory} was derived by other derive/ sources (sha256 "
                f"{self.manifest['derive_source_sha256'][:12]}...) than the ones on disk ({here[:12]}...): {self.cure}")
        compiled = self.manifest.get("compiled") or {}
        for key, now in (("chunk", rk4.CHUNK), ("monitor", list(rk4.MONITOR))):
            if key in compiled and compiled[key] != now:
                raise GeneratedMismatchError(
                    f"{self.directory} was written with derive.rk4 {key.upper()} = {compiled[key]!r}, "
                    f"derive/rk4.py now has {now!r}: {self.cure}")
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

    @property
    def cure(self) -> str:
        """What regenerates this directory (the end of every mismatch message)."""
        if self.is_default:
            return "run `make derive`"
        return (f"run `make derive` (the repository's generated/), or for this directory "
                f"`python -m derive --assumptions FILE --out {self.directory}`")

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

    def module(self, filename: str):
        """Import a generated Python module (checked against the manifest)."""
        path = self.path(filename)
        tag = self.manifest["files"][filename][:12]
        spec = importlib.util.spec_from_file_location(f"pvtol_generated_{path.stem}_{tag}", path)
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
            raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(self.controller_names())}")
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

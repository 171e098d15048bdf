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

from .derive.assumptions import DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN, load_assumptions, load_design, sha256_of

ROOT = Path(__file__).resolve().parent.parent
# An installed wheel has generated/ as pvtol/generated (pyproject.toml); a
# checkout (editable install or PYTHONPATH) reads the repository's generated/,
# so that `make derive` is seen without reinstalling.
_PACKAGED = Path(__file__).resolve().parent / "generated"
DEFAULT_DIR = _PACKAGED if _PACKAGED.is_dir() else ROOT / "generated"


class GeneratedMismatchError(RuntimeError):
    """generated/ does not belong to the assumptions (or design) file on disk."""


class Generated:
    """A generated/ directory: its manifest and its casadi.Functions.

    Parameters
    ----------
    directory : path-like, optional
        Defaults to ``$PVTOL_GENERATED``, else the repository's ``generated/``
        (in an installed wheel: the copy shipped in the package).
    assumptions, design : path-like, optional
        The files the directory must have been derived from. For the default
        directory these default to ``derive/assumptions.toml`` and
        ``derive/design.toml``; for another directory, to nothing (only the
        file hashes of the manifest are checked).

    Raises
    ------
    GeneratedMismatchError
        If the manifest's assumptions or design hash differs from the files,
        or a generated file was edited after ``make derive``.
    """

    def __init__(self, directory=None, assumptions=None, design=None):
        env = os.environ.get("PVTOL_GENERATED")
        default = directory is None and env is None
        self.directory = Path(directory or env or DEFAULT_DIR).resolve()
        mpath = self.directory / "manifest.json"
        if not mpath.is_file():
            raise GeneratedMismatchError(f"{mpath} not found: run `make derive`")
        self.manifest = json.loads(mpath.read_text())
        if default:
            assumptions = assumptions or DEFAULT_ASSUMPTIONS
            design = design or DEFAULT_DESIGN
        if assumptions is not None:
            have = load_assumptions(assumptions).hash
            if have != self.manifest["assumptions_sha256"]:
                raise GeneratedMismatchError(
                    f"{self.directory} was derived from assumptions sha256 "
                    f"{self.manifest['assumptions_sha256'][:12]}..., but {assumptions} now hashes to "
                    f"{have[:12]}...: run `make derive`"
                )
        if design is not None:
            have = sha256_of(load_design(design))
            if have != self.manifest["design_sha256"]:
                raise GeneratedMismatchError(
                    f"{self.directory} was derived from design sha256 "
                    f"{self.manifest['design_sha256'][:12]}..., but {design} now hashes to "
                    f"{have[:12]}...: run `make derive`"
                )
        self._cache: dict[str, ca.Function] = {}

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
            raise GeneratedMismatchError(f"{path} is not listed in the manifest: run `make derive`")
        if hashlib.sha256(path.read_bytes()).hexdigest() != self.manifest["files"][filename]:
            raise GeneratedMismatchError(f"{path} differs from what `make derive` wrote: run `make derive`")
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
        return list(self.manifest["controllers"])

    def controller(self, name: str) -> dict:
        if name not in self.manifest["controllers"]:
            raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(self.controller_names())}")
        return self.manifest["controllers"][name]

    @cached_property
    def fingerprint(self) -> str:
        """A hash of every generated file (keys caches of compiled code)."""
        return sha256_of(self.manifest["files"])

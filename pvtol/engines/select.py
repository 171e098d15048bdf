"""The default Backend: compiled C when a compiler works (``PVTOL_BACKEND``), else the virtual machine."""

from __future__ import annotations

import os
import warnings

from ..contract.errors import InputError
from .backend import Backend
from .compiled import compiled_backend
from .toolchain import CompilerUnavailable
from .vm import VirtualMachine

_FALLBACK_WARNED = False


def default_backend(gen) -> Backend:
    """Compiled C when a compiler works (or ``PVTOL_BACKEND=c``), else the VM, said once."""
    global _FALLBACK_WARNED
    choice = os.environ.get("PVTOL_BACKEND", "auto")
    if choice not in ("auto", "c", "vm"):
        raise InputError(f"PVTOL_BACKEND={choice!r}; allowed: auto, c, vm")
    if choice == "vm":
        return VirtualMachine(gen)

    try:
        return compiled_backend(gen)
    except CompilerUnavailable as exc:
        if choice == "c":
            raise
        if not _FALLBACK_WARNED:
            warnings.warn(f"pvtol: {exc}; falling back to the CasADi virtual machine", RuntimeWarning, stacklevel=2)
            _FALLBACK_WARNED = True
        return VirtualMachine(gen)

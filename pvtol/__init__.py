"""pvtol: flatness-based ADRC of a PVTOL aircraft with an inverted pendular load.

The runtime over ``generated/``: the casadi.Functions that ``make derive``
emits from the symbolic stage in ``derive/``.

Examples
--------
>>> import pvtol
>>> f = pvtol.load("plant_ode")
>>> f.name_in()
['x', 'u', 'd', 'p']
"""

from __future__ import annotations

import functools
import os
import threading
import time
from pathlib import Path

# The repository has derive/ and generated/ beside pvtol/; the wheel nests
# them as pvtol/derive and pvtol/generated (pyproject.toml). In a checkout
# (editable install or PYTHONPATH) the repository root is searched too, so
# that `pvtol.derive` is this checkout's derive/, whatever else is installed.
_ROOT = os.path.dirname(os.path.abspath(__path__[0]))
if not os.path.isdir(os.path.join(__path__[0], "derive")) and os.path.isfile(os.path.join(_ROOT, "pyproject.toml")):
    __path__.append(_ROOT)

from ._generated import Generated, GeneratedMismatchError, default_directory  # noqa: E402
from .analysis import analyze
from .margins import MarginsResult, margins
from .stability_map import StabilityMap, stability_map
from .monte_carlo import MonteCarloResult, montecarlo
from .simulation import SimulationResult, simulate
from .statespace import statespace, system_names
from .tuning import TuneResult, load_gains, tune
from .sweeps import read_sweep, sweep

_DEFAULTS: dict = {}  # directory -> (its _stamp, the Generated read with it)
_DEFAULTS_LOCK = threading.Lock()


#: The files a default Generated depends on (its manifest, the assumption and design files, the
#: derive/ sources) are stat'ed again at most this often (s) by default_generated: a human edit or
#: a `make derive` is seconds apart, a simulate in a loop a millisecond, and the 36 stat calls
#: cost about a twentieth of one (a few after a run, with cold caches, still 2-3 %).
SOURCES_RECHECK = 0.5
_STAMPS: dict = {}  # generated/ directory -> (time of the reading, its _stamp)


def _stamp(directory: Path) -> tuple:
    """What a default Generated depends on: its manifest, the design and assumption files, the derive/ sources.

    Names, mtimes, sizes and inodes, read at most every ``SOURCES_RECHECK`` seconds (default_generated()
    runs in every simulate).
    """
    now = time.monotonic()
    hit = _STAMPS.get(directory)
    if hit is not None and now - hit[0] < SOURCES_RECHECK:
        return hit[1]
    here, paths = _stamp_paths(directory)
    out = []
    for name in sorted(e.name for e in os.scandir(here) if e.name.endswith(".py")):
        out.append(_file_stamp(os.path.join(here, name), name))
    out.extend(_file_stamp(path, path) for path in paths)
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
    """The derive/ directory, and the paths of the three files ``_stamp`` stats for ``directory``."""
    from .derive.assumptions import DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN, HERE

    return os.fspath(HERE), (os.path.join(os.fspath(directory), "manifest.json"), os.fspath(DEFAULT_ASSUMPTIONS),
                             os.fspath(DEFAULT_DESIGN))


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


def controller_names() -> list[str]:
    """The controllers of the default generated/ (from its manifest)."""
    return default_generated().controller_names()


def load(name: str):
    """The generated casadi.Function ``name``.

    Parameters
    ----------
    name : str
        One of ``function_names()``.

    Returns
    -------
    casadi.Function
        With named inputs and outputs, e.g. ``load("plant_ode")(x=..., u=..., d=..., p=...)["xdot"]``.
    """
    return default_generated().load(name)


def function_names() -> list[str]:
    """Names of every generated function."""
    return default_generated().function_names()


def parameter_names() -> list[str]:
    """Names of the entries of the parameter input ``p``, from the ``[parameters]`` table."""
    return default_generated().parameter_names()


def default_parameters():
    """Default ``p`` (numpy vector, ``parameter_names`` order)."""
    return default_generated().default_parameters()


def gain_names(controller: str) -> list[str]:
    """Names of the entries of the gain input ``k`` of a controller.

    Parameters
    ----------
    controller : str
        One of ``controller_names()`` (e.g. 'adrc', 'adrc-printed', 'smc').

    Returns
    -------
    list of str
    """
    return list(default_generated().controller(controller)["gain_names"])


def default_gains(controller: str, parameters=None):
    """Default gain vector ``k`` of a controller, from design.toml.

    Parameters
    ----------
    controller : str
        One of ``controller_names()``.
    parameters : dict or sequence, optional
        Model parameters; the LQR surfaces of smc are computed at them.

    Returns
    -------
    ndarray
    """
    from .gains import default_gains as _dg
    from .validation import resolve_parameters

    gen = default_generated()
    return _dg(gen, controller, resolve_parameters(gen, parameters))


__all__ = [
    "StabilityMap", "stability_map",
    "Generated", "GeneratedMismatchError", "MonteCarloResult", "SimulationResult", "analyze",
    "controller_names", "default_gains", "default_generated", "default_parameters", "function_names", "gain_names",
    "load", "montecarlo", "parameter_names", "simulate",
    "MarginsResult", "margins", "statespace", "system_names", "TuneResult", "load_gains", "tune",
    "read_sweep", "sweep",
]

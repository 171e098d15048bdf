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

from ._generated import Generated, GeneratedMismatchError
from .analysis import analyze
from .controllers import CONTROLLERS
from .margins import MarginsResult, margins
from .monte_carlo import MonteCarloResult, montecarlo
from .simulation import SimulationResult, simulate
from .statespace import statespace, system_names

_DEFAULT: Generated | None = None


def default_generated() -> Generated:
    """The repository's generated/ directory (checked against derive/*.toml)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = Generated()
    return _DEFAULT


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
    controller : {'adrc', 'adrc-printed', 'smc'}
    """
    return list(default_generated().controller(controller)["gain_names"])


def default_gains(controller: str, parameters=None):
    """Default gain vector ``k`` of a controller, from design.toml.

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed', 'smc'}
    parameters : dict or sequence, optional
        Model parameters; the LQR surfaces of smc are computed at them.
    """
    from .gains import default_gains as _dg
    from .validation import resolve_parameters

    gen = default_generated()
    return _dg(gen, controller, resolve_parameters(gen, parameters))


__all__ = [
    "CONTROLLERS", "Generated", "GeneratedMismatchError", "MonteCarloResult", "SimulationResult", "analyze",
    "default_gains", "default_generated", "default_parameters", "function_names", "gain_names",
    "load", "montecarlo", "parameter_names", "simulate",
    "MarginsResult", "margins", "statespace", "system_names",
]

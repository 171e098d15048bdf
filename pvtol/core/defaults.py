"""The public shortcuts over the default Generated: ``pvtol.load``, ``pvtol.controller_names``,
``pvtol.default_gains``...

Each reads ``default_generated()`` (``$PVTOL_GENERATED``, else the repository's or the wheel's generated/).
"""

from __future__ import annotations

from .gains import default_gains as _dg
from .generated import default_generated
from .validation import resolve_parameters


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
    gen = default_generated()
    return _dg(gen, controller, resolve_parameters(gen, parameters))

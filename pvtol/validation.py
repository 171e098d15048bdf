"""Checks of runtime input: numbers, parameter vectors, step counts."""

from __future__ import annotations

import math

import numpy as np

from .derive.assumptions import physical_error


def finite_scalar(name, value) -> float:
    """``value`` as a float; a ValueError naming ``name`` if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} = {value!r} is not finite")
    return v


def resolve_parameters(gen, parameters) -> np.ndarray:
    """Parameter vector from None (defaults), a dict by name, or a sequence in ``parameter_names`` order."""
    names = gen.parameter_names()
    p = gen.default_parameters()
    if parameters is None:
        return p
    if isinstance(parameters, dict):
        for key, value in parameters.items():
            if key not in names:
                raise ValueError(f"unknown parameter {key!r}; allowed: {', '.join(names)}")
            p[names.index(key)] = finite_scalar(f"parameter {key}", value)
    else:
        arr = np.asarray(parameters, dtype=float).ravel()
        if arr.size != len(names):
            raise ValueError(f"parameters: expected {len(names)} values ({', '.join(names)}), got {arr.size}")
        for key, value in zip(names, arr):
            p[names.index(key)] = finite_scalar(f"parameter {key}", value)
    for key, value in zip(names, p):
        why = physical_error(key, float(value))
        if why:
            raise ValueError(f"parameter {why}")
    return p


def step_count(dt, horizon) -> int:
    """Number of steps; horizon must be a positive multiple of dt."""
    dt = finite_scalar("dt", dt)
    horizon = finite_scalar("horizon", horizon)
    if dt <= 0:
        raise ValueError(f"dt = {dt!r} must be > 0")
    if horizon <= 0:
        raise ValueError(f"horizon = {horizon!r} must be > 0")
    n = round(horizon / dt)
    if n < 1 or abs(n * dt - horizon) > 1e-9 * max(1.0, horizon):
        raise ValueError(f"horizon = {horizon!r} is not a multiple of dt = {dt!r}")
    return n

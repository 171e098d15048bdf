"""Checks of runtime input: numbers, parameter vectors, seeds, step counts and the size of a run.

Every check raises ValueError with a message that names the argument, the
value and what is allowed.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..contract.assumptions import physical_error
from ..contract.errors import InputError
from .generated import Generated

#: At most this many RK4 steps per run (10^4 s at the default dt = 0.01 s).
MAX_STEPS = 1_000_000
#: At most this much memory (bytes) for the arrays of one run of ``simulate``, or for
#: the uniform numbers that the threads of ``montecarlo`` hold at once.
MAX_RUN_BYTES = 512 * 2**20


def finite_scalar(name, value) -> float:
    """``value`` as a float; a ValueError naming ``name`` if it is not a finite real number.

    Strings and booleans are refused (``"0.01"`` and ``True`` are not numbers here).
    """
    if type(value) is float or type(value) is int:  # the common case, without the check against numbers.Real
        v = float(value)
        if math.isfinite(v):
            return v
    elif isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} = {value!r} is not a number; allowed: a finite int or float")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{name} = {value!r} is not finite")
    return v


def positive_time(name, value) -> float:
    """``value`` (s) as a float; an InputError naming ``name`` unless it is a finite number > 0."""
    v = finite_scalar(name, value)
    if v <= 0:
        raise InputError(f"{name} = {v!r}; allowed: a number > 0 (s)")
    return v


def initial_angle(theta0) -> float:
    """The pendulum's initial angle theta0 (rad) as a float; an InputError unless |theta0| < pi/2."""
    v = finite_scalar("theta0", theta0)
    if abs(v) >= math.pi / 2:
        raise InputError(f"theta0 = {v!r}: the pendulum must start above the horizontal (|theta0| < pi/2)")
    return v


def integer(name, value, minimum: int, allow_none: bool = False):
    """``value`` as an int >= ``minimum`` (None passes if ``allow_none``); else a ValueError naming ``name``."""
    if value is None and allow_none:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral) or value < minimum:
        extra = " or None" if allow_none else ""
        raise InputError(f"{name} = {value!r}; allowed: an integer >= {minimum}{extra}")
    return int(value)


def wind_seed(seed):
    """Check a wind seed: None (no wind), an integer >= 0 or a numpy.random.SeedSequence."""
    if seed is None or isinstance(seed, np.random.SeedSequence) or (type(seed) is int and seed >= 0):
        return seed
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise InputError(
            f"wind_seed = {seed!r}; allowed: None (no wind), an integer >= 0 or a numpy.random.SeedSequence"
        )
    return int(seed)


def check_generated(generated):
    """``generated`` if it is None or a pvtol.Generated; else a ValueError saying how to make one."""
    if generated is not None and not isinstance(generated, Generated):
        raise InputError(
            f"generated = {generated!r} is not a pvtol.Generated; "
            f"pass pvtol.Generated({str(generated)!r}) (or set PVTOL_GENERATED)"
        )
    return generated


def resolve_parameters(gen, parameters) -> np.ndarray:
    """Parameter vector from None (defaults), a dict by name, or a flat sequence in ``parameter_names`` order."""
    names = gen.parameter_names()
    p = gen.default_parameters()
    if parameters is None:
        return p
    if isinstance(parameters, dict):
        for key, value in parameters.items():
            if key not in names:
                raise InputError(f"unknown parameter {key!r}; allowed: {', '.join(names)}")
            p[names.index(key)] = finite_scalar(f"parameter {key}", value)
    else:
        if isinstance(parameters, (str, bytes)):
            raise InputError(
                f"parameters = {parameters!r}; allowed: a dict by name or {len(names)} numbers ({', '.join(names)})"
            )
        try:
            arr = np.asarray(parameters, dtype=object)
        except ValueError:
            arr = None
        if arr is None or arr.ndim != 1 or arr.size != len(names):
            raise InputError(
                f"parameters = {parameters!r}; allowed: a dict by name or a flat sequence of "
                f"{len(names)} numbers ({', '.join(names)})"
            )
        for key, value in zip(names, arr):
            p[names.index(key)] = finite_scalar(f"parameter {key}", value)
    for key, value in zip(names, p):
        why = physical_error(key, float(value))
        if why:
            raise InputError(f"parameter {why}")
    return p


def resolve_model_parameters(gen, model_parameters, p) -> np.ndarray:
    """The controller's model of the parameters: ``p`` (the plant's) for None, else as ``resolve_parameters``.

    A dict names some parameters; the others take their defaults from the
    assumptions (the nominal design), not the plant's values.
    """
    if model_parameters is None:
        return np.array(p, dtype=float)
    try:
        return resolve_parameters(gen, model_parameters)
    except ValueError as exc:
        raise InputError(f"model_parameters: {exc}") from None


def step_count(dt, horizon) -> int:
    """Number of steps; horizon must be a positive multiple of dt, and the steps at most MAX_STEPS."""
    dt = positive_time("dt", dt)
    horizon = positive_time("horizon", horizon)
    n = round(horizon / dt)
    if n > MAX_STEPS:
        raise InputError(
            f"dt = {dt!r} and horizon = {horizon!r} give {n} RK4 steps; at most {MAX_STEPS} "
            "are allowed (pvtol.core.validation.MAX_STEPS): use a larger dt or a shorter horizon"
        )
    if n < 1 or abs(n * dt - horizon) > 1e-9 * max(1.0, horizon):
        raise InputError(f"horizon = {horizon!r} is not a multiple of dt = {dt!r}")
    return n


def check_memory(what, n_bytes: int, cure: str) -> None:
    """ValueError if ``n_bytes`` exceeds MAX_RUN_BYTES, naming both numbers and ``cure``.

    ``what`` (the text of what needs the memory) may be a function returning it: it is then
    formatted only for the error (simulate checks on every call).
    """
    if n_bytes > MAX_RUN_BYTES:
        what = what() if callable(what) else what
        raise InputError(
            f"{what} needs about {n_bytes / 2**20:.0f} MiB; at most {MAX_RUN_BYTES / 2**20:.0f} MiB "
            f"are allowed (pvtol.core.validation.MAX_RUN_BYTES): {cure}"
        )

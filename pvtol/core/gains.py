"""Gain vectors ``k`` of the generated controllers, with their defaults from design.toml."""

from __future__ import annotations

import numpy as np

from ..contract.assumptions import rule_error
from ..contract.errors import InputError
from .statefbk import lqr
from .validation import finite_scalar


def sliding_mode_surfaces(gen, p):
    """K_L1, K_L2 of (A4)-(A5): LQR of (A2), (A3) at parameters ``p``.

    Returns
    -------
    K_L1 : ndarray (2,)
    K_L2 : ndarray (6,)
    """
    sm = gen.design["sliding_mode"]
    out = gen.load("full_linearization_split")(p=np.asarray(p, dtype=float))
    A_h, B_h = np.array(out["A_Lh"]), np.array(out["B_Lh"])
    A_t, B_t = np.array(out["A_Ltheta"]), np.array(out["B_Ltheta"])
    R = [[sm["R_weight"]]]
    K1, _, _ = lqr(A_h, B_h, sm["Q_weight"] * np.eye(2), R)
    K2, _, _ = lqr(A_t, B_t, sm["Q_weight"] * np.eye(6), R)
    return K1.ravel(), K2.ravel()


def default_gains(gen, controller: str, p=None) -> np.ndarray:
    """The default ``k`` of ``controller``; LQR entries computed at ``p``."""
    info = gen.controller(controller)
    values = list(info["gain_defaults"])
    if any(v is None for v in values):
        p = gen.default_parameters() if p is None else p
        K1, K2 = sliding_mode_surfaces(gen, p)
        names = info["gain_names"]
        computed = dict(zip([f"K_L1_{i}" for i in (1, 2)], K1))
        computed.update(zip([f"K_L2_{i}" for i in range(1, 7)], K2))
        values = [computed[n] if v is None else v for n, v in zip(names, values)]
    return np.array(values, dtype=float)


def gain_vector(gen, controller: str, p, overrides=None) -> np.ndarray:
    """The default ``k`` of ``controller`` at ``p`` with ``overrides`` ({gain name: value}) applied.

    Every entry must satisfy its rule in the manifest (``gain_rules``, written
    by ``make derive`` from the rules of design.toml: sigma_1 > 0,
    r1_min_fraction in (0, 1), c_1 <= c_2, ...); a ValueError names the gain,
    its value and the rule.
    """
    info = gen.controller(controller)
    names = info["gain_names"]
    if overrides is not None and not isinstance(overrides, dict):
        raise InputError(
            f"gains_override = {overrides!r}; allowed: a dict {{gain name: number}} with names from {', '.join(names)}"
        )
    k = default_gains(gen, controller, p)
    given = set()
    for key, value in (overrides or {}).items():
        if key not in names:
            raise InputError(f"unknown gain {key!r} for {controller}; allowed: {', '.join(names)}")
        k[names.index(key)] = finite_scalar(f"gains_override[{key!r}]", value)
        given.add(key)
    key = (gen.fingerprint, controller, k.tobytes())
    if key in _VALID:  # these values met every rule before (simulate in a loop)
        return k
    values = dict(zip(names, k.tolist()))
    for name, rule in zip(names, info["gain_rules"]):
        where = f"gains_override[{name!r}]" if name in given else f"gain {name} of {controller}"
        why = rule_error(where, values[name], rule, values)
        if why:
            raise InputError(why)
    if len(_VALID) > 4096:
        _VALID.clear()
    _VALID.add(key)
    return k


_VALID: set = set()  # (manifest fingerprint, controller, k's bytes) of gain vectors that met their rules

"""Stability at hover: eigenvalues of the linearized closed loop."""

from __future__ import annotations

import numpy as np

from . import gains
from .controllers import check, function_name


def analyze(controller="adrc", parameters=None, gains_override=None, generated=None) -> dict:
    """Closed-loop eigenvalues at hover.

    For the ADRC variants: the eigenvalues of ``closed_loop_<name>_linearization``,
    the Jacobian of the whole closed loop (plant and observers) at hover.
    For smc and smc-printed, which have no smooth linearization: the
    eigenvalues of the equivalent-control dynamics on the two sliding
    surfaces (with the controller's K_L1, K_L2: LQR for smc, the printed
    (56)-(57) for smc-printed), less the one zero eigenvalue of each that
    belongs to the surface itself (reached in finite time by the switching
    term).

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed', 'smc', 'smc-printed'}
    parameters : dict or sequence, optional
        Model parameters (see ``parameter_names``); defaults from assumptions.toml.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``.
    generated : pvtol.Generated, optional
        Another generated/ directory.

    Returns
    -------
    dict
        ``controller``, ``method``, ``eigenvalues`` (list of [re, im]),
        ``max_real`` and ``stable`` (max_real < 0).
    """
    from . import default_generated
    from .validation import resolve_parameters

    gen = generated or default_generated()
    check(controller)
    p = resolve_parameters(gen, parameters)
    k = gains.gain_vector(gen, controller, p, gains_override)
    if controller in ("smc", "smc-printed"):  # the same law and gain layout
        out = gen.load("smc_sliding_dynamics")(p=p, k=k)
        ev = []
        for key in ("A_eq_h", "A_eq_theta"):
            e = np.linalg.eigvals(np.array(out[key]))
            ev.extend(np.delete(e, np.argmin(np.abs(e))))
        ev = np.array(ev)
        method = "equivalent-control dynamics on sigma_y = 0 and sigma = 0 (smc_sliding_dynamics)"
    else:
        name = f"{function_name(controller)}_linearization"
        A = np.array(gen.load(name)(p=p, k=k)["A_cl"])
        ev = np.linalg.eigvals(A)
        method = f"eigenvalues of {name} (plant and observers at hover)"
    ev = ev[np.lexsort((ev.imag, ev.real))]
    max_real = float(ev.real.max())
    return {
        "controller": controller,
        "method": method,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "max_real": max_real,
        "stable": bool(max_real < 0),
    }

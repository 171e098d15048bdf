"""Stability at hover: eigenvalues of the linearized closed loop."""

from __future__ import annotations

import numpy as np

from . import gains
from .controllers import check, function_name
from .equilibrium import hover_equilibrium, jacobian


def analyze(controller="adrc", parameters=None, gains_override=None, generated=None, model_parameters=None) -> dict:
    """Closed-loop eigenvalues at hover.

    For the ADRC variants: the eigenvalues of the Jacobian of the whole closed
    loop (plant and observers) at its hover equilibrium. With the controller
    designed on the plant (``model_parameters`` equal to ``parameters``) that
    equilibrium is the zero state and the Jacobian is the generated
    ``closed_loop_<name>_linearization``; otherwise it is found by Newton's
    method on the generated closed loop (pvtol.equilibrium) and the loop is
    linearized there. Where no equilibrium is found, no eigenvalues are
    returned (``stable`` is None and ``reason`` says why).

    For smc and smc-printed, which have no smooth linearization: the
    eigenvalues of the equivalent-control dynamics on the two sliding surfaces
    of the plant (with the controller's K_L1, K_L2: LQR at ``model_parameters``
    for smc, the printed (56)-(57) for smc-printed), less the one zero
    eigenvalue of each that belongs to the surface itself (reached in finite
    time by the switching term).

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    parameters : dict or sequence, optional
        The plant's parameters (see ``parameter_names``); defaults from assumptions.toml.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    model_parameters : dict or sequence, optional
        The controller's model of the parameters; default: the same as ``parameters``.

    Returns
    -------
    dict
        ``controller``, ``method``, ``eigenvalues`` (list of [re, im]),
        ``max_real`` and ``stable`` (max_real < 0); ``equilibrium`` (the state,
        or None), ``residual`` (``max |xdot|`` there) and ``reason`` ('' or why there
        are no eigenvalues); ``parameters`` and ``model_parameters``.
    """
    from . import default_generated
    from .validation import check_generated, resolve_model_parameters, resolve_parameters

    gen = check_generated(generated) or default_generated()
    check(gen, controller)
    p = resolve_parameters(gen, parameters)
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, gains_override)
    out = {"controller": controller, "parameters": p.tolist(), "model_parameters": pm.tolist(),
           "equilibrium": None, "residual": 0.0, "reason": ""}
    name = f"{function_name(gen, controller)}_linearization"
    if name not in gen.manifest["functions"]:
        sd = gen.load("smc_sliding_dynamics")(p=p, k=k)
        ev = []
        for key in ("A_eq_h", "A_eq_theta"):
            e = np.linalg.eigvals(np.array(sd[key]))
            ev.extend(np.delete(e, np.argmin(np.abs(e))))
        ev = np.array(ev)
        method = "equivalent-control dynamics on sigma_y = 0 and sigma = 0 (smc_sliding_dynamics)"
    else:
        eq = hover_equilibrium(gen, controller, p, pm, k)
        out["residual"] = eq.residual
        if not eq.found:
            return {**out, "method": eq.method, "eigenvalues": [], "max_real": float("nan"), "stable": None,
                    "reason": eq.reason}
        out["equilibrium"] = eq.x.tolist()
        if np.array_equal(p, pm):
            A = np.array(gen.load(name)(p=p, k=k)["A_cl"])
            method = f"eigenvalues of {name} (plant and observers at hover, the zero state)"
        else:
            A = jacobian(gen, controller, eq.x, p, pm, k)
            method = (f"eigenvalues of the Jacobian of {function_name(gen, controller)} at its hover equilibrium "
                      f"({eq.method}; residual {eq.residual:.2g})")
        ev = np.linalg.eigvals(A)
    ev = ev[np.lexsort((ev.imag, ev.real))]
    max_real = float(ev.real.max())
    return {
        **out,
        "method": method,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "max_real": max_real,
        "stable": bool(max_real < 0),
    }

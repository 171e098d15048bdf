"""Stability at hover: eigenvalues of the linearized closed loop."""

from __future__ import annotations

import numpy as np

from ..core import gains
from ..core.controllers import check, function_name
from . import sampled_analysis
from .equilibrium import hover_equilibrium, jacobian


def analyze(controller="adrc", parameters=None, gains_override=None, generated=None, model_parameters=None,
            sample_period=None, delay=None, discretization=None, actuator_lag=None) -> dict:
    """Closed-loop eigenvalues at hover: of the continuous loop, or of the sampled-data loop at its samples.

    For the ADRC variants: the eigenvalues of the Jacobian of the whole closed
    loop (plant and observers) at its hover equilibrium. With the controller
    designed on the plant (``model_parameters`` equal to ``parameters``) that
    equilibrium is the zero state and the Jacobian is the generated
    ``closed_loop_<name>_linearization``; otherwise it is found by Newton's
    method on the generated closed loop (pvtol.studies.equilibrium) and the loop is
    linearized there. Where no equilibrium is found, no eigenvalues are
    returned (``stable`` is None and ``reason`` says why).

    For smc and smc-printed, which have no smooth linearization: the
    eigenvalues of the equivalent-control dynamics on the two sliding surfaces
    of the plant (with the controller's K_L1, K_L2: LQR at ``model_parameters``
    for smc, the printed (56)-(57) for smc-printed), less the one zero
    eigenvalue of each that belongs to the surface itself (reached in finite
    time by the switching term).

    With a sample period (or an actuator lag) the loop of the implementation
    model is analyzed instead (pvtol.studies.sampled_analysis): with
    ``sample_period`` the discrete-time closed loop at the sample instants
    (plant and lagged actuators held exactly over the period, the delay split,
    the discrete observers of ``discretization``), its ``spectral_radius`` and
    ``equivalent_abscissa`` log(rho) / T_s; with ``actuator_lag`` alone the
    continuous loop with the actuator states. Both at the continuous loop's hover
    equilibrium, which is the sampled loop's fixed point too (see that module).
    The sliding-mode laws have no linearization: these are refused for them.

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
    sample_period : float, optional
        T_s (s) of the sampled-data loop; default ``[implementation]`` of design.toml (0: continuous).
    delay : float, optional
        Computation delay in [0, T_s] (s): u_k acts from t_k + delay, u_{k-1} before.
    discretization : {'forward-euler', 'zoh'}, optional
        Of the observers (pvtol.core.implementation.discrete_observer).
    actuator_lag : float or (float, float), optional
        First-order lag tau (s) of (u_1, u_2) (one value: both); 0: none.

    Returns
    -------
    dict
        ``controller``, ``method``, ``eigenvalues`` (list of [re, im]),
        ``max_real`` and ``stable`` (max_real < 0); ``equilibrium`` (the state,
        or None), ``residual`` (``max |xdot|`` there) and ``reason`` ('' or why there
        are no eigenvalues); ``parameters`` and ``model_parameters``; ``provenance``
        (see ``provenance``: the manifest's hashes, the parameter values and gains used).
        With a sample period: ``eigenvalues`` of the discrete loop, ``spectral_radius``,
        ``stable`` (rho < 1), ``equivalent_abscissa`` (log(rho) / T_s, 1/s), no ``max_real``;
        with a lag alone: ``max_real`` and ``stable`` of the continuous loop with its actuators.
        Both add ``sample_period``, ``delay``, ``discretization`` and ``actuator_lag`` (the
        values used) and ``states`` (the size of the analyzed loop).

    Raises
    ------
    ValueError
        For bad input (named), and for a sample period or lag with a sliding-mode law.
    """
    from ..core.generated import default_generated
    from ..core.validation import check_generated, resolve_model_parameters, resolve_parameters

    gen = check_generated(generated) or default_generated()
    check(gen, controller)
    p = resolve_parameters(gen, parameters)
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, gains_override)
    out = {"controller": controller, "parameters": p.tolist(), "model_parameters": pm.tolist(),
           "equilibrium": None, "residual": 0.0, "reason": "", "provenance": provenance(gen, controller, p, pm, k)}
    setting = sampled_analysis.resolve_setting(gen.design, sample_period, discretization, delay, actuator_lag)
    if setting.sample_period is not None or any(setting.lagged):
        return _implementation(gen, controller, p, pm, k, setting, out)
    ev, method, eq = hover_eigenvalues(gen, controller, p, pm, k)
    if eq is not None:
        out["residual"] = eq.residual
        if not eq.found:
            return {**out, "method": eq.method, "eigenvalues": [], "max_real": float("nan"), "stable": None,
                    "reason": eq.reason}
        out["equilibrium"] = eq.x.tolist()
    ev = ev[np.lexsort((ev.imag, ev.real))]
    max_real = float(ev.real.max())
    return {
        **out,
        "method": method,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "max_real": max_real,
        "stable": bool(max_real < 0),
    }


def _implementation(gen, controller, p, pm, k, setting, out) -> dict:
    """analyze() of the implementation model's linear loop (pvtol.studies.sampled_analysis)."""
    sampled_analysis.linearizable(gen, controller)
    used = {"sample_period": setting.sample_period, "delay": setting.delay,
            "discretization": setting.discretization if setting.sample_period is not None else None,
            "actuator_lag": list(setting.actuator_lag)}
    eq = hover_equilibrium(gen, controller, p, pm, k)
    out = {**out, **used, "residual": eq.residual}
    discrete = setting.sample_period is not None
    if not eq.found:
        empty = ({"spectral_radius": float("nan"), "equivalent_abscissa": float("nan")} if discrete
                 else {"max_real": float("nan")})
        return {**out, "method": eq.method, "eigenvalues": [], **empty, "stable": None, "reason": eq.reason,
                "states": 0}
    ev, M = sampled_analysis.eigen(gen, controller, eq.x, p, pm, k, setting)
    ev = ev[np.lexsort((ev.imag, ev.real))]
    lags = ", ".join(f"tau_u{i + 1} = {v:g} s" for i, v in enumerate(setting.actuator_lag) if v > 0)
    where = f"at the hover equilibrium ({eq.method})"
    res = {**out, "equilibrium": eq.x.tolist(), "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
           "states": int(M.shape[0])}
    if discrete:
        rho = float(np.abs(ev).max())
        res["method"] = (f"eigenvalues of the sampled-data loop at its samples, T_s = {setting.sample_period:g} s, "
                         f"delay {setting.delay:g} s, {setting.discretization} observers"
                         + (f", actuators {lags}" if lags else "") + f", {where}; plant held exactly (expm)")
        res.update(spectral_radius=rho, stable=bool(rho < 1),
                   equivalent_abscissa=float(np.log(rho) / setting.sample_period) if rho > 0 else float("-inf"))
        return res
    max_real = float(ev.real.max())
    res["method"] = f"eigenvalues of the continuous loop with its actuators ({lags}), {where}"
    res.update(max_real=max_real, stable=bool(max_real < 0))
    return res


def hover_eigenvalues(gen, controller, p, pm, k) -> tuple:
    """(eigenvalues, method, equilibrium) of ``controller`` at hover, as ``analyze`` finds them.

    ``p``, ``pm`` and ``k`` are checked vectors (plant, model, gains). ``equilibrium`` is None for
    the sliding-mode laws (their equivalent-control dynamics), else the pvtol.equilibrium result;
    where it was not found, ``eigenvalues`` is None.
    """
    name = f"{function_name(gen, controller)}_linearization"
    if name not in gen.manifest["functions"]:
        sd = gen.load("smc_sliding_dynamics")(p=p, k=k)
        ev = []
        for key in ("A_eq_h", "A_eq_theta"):
            e = np.linalg.eigvals(np.array(sd[key]))
            ev.extend(np.delete(e, np.argmin(np.abs(e))))
        return (np.array(ev), "equivalent-control dynamics on sigma_y = 0 and sigma = 0 (smc_sliding_dynamics)",
                None)
    eq = hover_equilibrium(gen, controller, p, pm, k)
    if not eq.found:
        return None, eq.method, eq
    if np.array_equal(p, pm):
        A = np.array(gen.load(name)(p=p, k=k)["A_cl"])
        method = f"eigenvalues of {name} (plant and observers at hover, the zero state)"
    else:
        A = jacobian(gen, controller, eq.x, p, pm, k)
        method = (f"eigenvalues of the Jacobian of {function_name(gen, controller)} at its hover equilibrium "
                  f"({eq.method}; residual {eq.residual:.2g})")
    return np.linalg.eigvals(A), method, eq


def provenance(gen, controller, p, pm, k, gains_file=None) -> dict:
    """What a result ran on: the hashes of generated/'s manifest, assumptions and design, the values used.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    p, pm, k : ndarray
        The plant's parameters, the controller's model of them, its gain vector.
    gains_file : str, optional
        The gains file the gains came from (None: design.toml's).

    Returns
    -------
    dict
        ``manifest_sha256``, ``assumptions_sha256``, ``design_sha256`` (of generated/manifest.json),
        ``generated`` (its directory), ``controller``, ``parameters`` and ``model_parameters``
        ({name: value}), ``gains`` ({name: value}) and ``gains_file``.
    """
    names = gen.parameter_names()
    m = gen.manifest
    return {"manifest_sha256": m["manifest_sha256"], "assumptions_sha256": m["assumptions_sha256"],
            "design_sha256": m["design_sha256"], "generated": str(gen.directory), "controller": controller,
            "parameters": dict(zip(names, map(float, p))), "model_parameters": dict(zip(names, map(float, pm))),
            "gains": dict(zip(gen.controller(controller)["gain_names"], map(float, k))),
            "gains_file": None if gains_file is None else str(gains_file)}


def provenance_line(prov) -> str:
    """One line of text for a ``provenance`` dict (or a list of them, of one generated/ and plant)."""
    provs = prov if isinstance(prov, list) else [prov]
    first = provs[0]
    short = ", ".join(f"{key.removesuffix('_sha256')} {first[key][:12]}"
                      for key in ("manifest_sha256", "assumptions_sha256", "design_sha256"))
    plant = ", ".join(f"{n}={v:.6g}" for n, v in first["parameters"].items())
    model = ("the plant's" if first["model_parameters"] == first["parameters"] else
             ", ".join(f"{n}={v:.6g}" for n, v in first["model_parameters"].items()))
    gains = "; ".join(f"{q.get('variant', q['controller'])}: {q['gains_file'] or 'design.toml'}" for q in provs)
    return f"provenance: {short} (sha256 prefixes, from generated/manifest.json); plant {plant}; model {model}; gains {gains}"

"""Stability at hover: eigenvalues of the linearized closed loop."""

from __future__ import annotations

import numpy as np

from ..core import gains
from ..core import implementation as implementation_model
from ..core.controllers import check, function_name
from ..core.options import options
from . import sampled_analysis
from .equilibrium import hover_equilibrium, jacobian


def analyze(
    controller="adrc",
    *,
    implementation=None,
    scenario=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    **shorthand,
) -> dict:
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

    With a sample period (or an actuator lag) in ``implementation`` the loop of the implementation
    model is analyzed instead (pvtol.studies.sampled_analysis): with
    ``sample_period`` the discrete-time closed loop at the sample instants
    (plant and lagged actuators held exactly over the period, the delay split,
    the discrete observers of ``discretization``), its ``spectral_radius`` and
    ``equivalent_abscissa`` log(rho) / T_s; with ``actuator_lag`` alone the
    continuous loop with the actuator states. Both at the continuous loop's hover
    equilibrium, which is the sampled loop's fixed point too (see that module).
    The sliding-mode laws have no linearization: these are refused for them.

    The scenario's RK4 step dt is judged against the continuous loop's eigenvalues (``rk4``):
    whether RK4 at that step is stable for every stable mode (lambda dt inside its stability
    region) and ``max |lambda| dt``, the accuracy bound ``[tuning] rk4_bound`` of design.toml,
    as ``simulate`` checks them before a run.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    implementation : pvtol.Implementation, optional
        The implementation model (pvtol.core.implementation); default ``[implementation]`` of
        design.toml. Its sample period, delay, discretization and actuator lags enter the linear
        loop; noise, quantization and inactive limits have no linear effect.
    scenario : pvtol.Scenario, optional
        Its RK4 step ``dt`` is the one judged in ``rk4`` (default design.toml's); the rest of a
        scenario (horizon, reference, wind) does not enter a loop at hover.
    parameters : dict or sequence, optional
        The plant's parameters (see ``parameter_names``); defaults from assumptions.toml.
    model_parameters : dict or sequence, optional
        The controller's model of the parameters; default: the same as ``parameters``.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    **shorthand
        ``dt`` and the implementation's fields loose (``sample_period``, ``delay``,
        ``discretization``, ``actuator_lag``, ...), as for ``pvtol.simulate``.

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
        values used) and ``states`` (the size of the analyzed loop). ``implementation`` (its
        ``as_dict``) and, for the continuous loop of an ADRC variant, ``rk4``: ``dt``,
        ``max_abs_lambda_dt`` and ``stable`` (RK4 at dt stable for every stable mode) and
        ``accurate`` (``max_abs_lambda_dt <= rk4_bound``).

    Raises
    ------
    ValueError
        For bad input (named), and for a sample period or lag with a sliding-mode law.
    """
    from ..core.generated import default_generated
    from ..core.validation import check_generated, resolve_model_parameters, resolve_parameters

    gen = check_generated(generated) or default_generated()
    check(gen, controller)
    scn, impl = options(
        gen,
        scenario,
        implementation,
        shorthand,
        "analyze",
        simulated=False,
        allowed=("dt",) + implementation_model.KEYWORDS,
    )
    impl.check_sampled("the linear analysis")
    p = resolve_parameters(gen, parameters)
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, gains_override)
    out = {
        "controller": controller,
        "parameters": p.tolist(),
        "model_parameters": pm.tolist(),
        "equilibrium": None,
        "residual": 0.0,
        "reason": "",
        "provenance": provenance(gen, controller, p, pm, k),
        "implementation": impl.as_dict(),
    }
    if impl.sample_period is not None or any(impl.lagged):
        return _implementation(gen, controller, p, pm, k, impl, out)
    ev, method, eq = hover_eigenvalues(gen, controller, p, pm, k)
    if eq is not None:
        out["residual"] = eq.residual
        if not eq.found:
            return {
                **out,
                "method": eq.method,
                "eigenvalues": [],
                "max_real": float("nan"),
                "stable": None,
                "reason": eq.reason,
            }
        out["equilibrium"] = eq.x.tolist()
    ev = ev[np.lexsort((ev.imag, ev.real))]
    max_real = float(ev.real.max())
    if eq is not None:  # the loop's own eigenvalues (not the sliding mode's reduced dynamics): RK4 at dt
        out["rk4"] = rk4_verdict(ev, scn.dt, float(gen.design["tuning"]["rk4_bound"]))
    return {
        **out,
        "method": method,
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "max_real": max_real,
        "stable": bool(max_real < 0),
    }


def rk4_amplification(z) -> np.ndarray:
    """|R(z)| of RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: a mode exp(lambda t) is stable under RK4 at step dt iff
    |R(lambda dt)| <= 1 (on the real axis for -2.785 <= z <= 0, on the imaginary axis for |z| <= 2.83)."""
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z * (1 + z * (1 / 2 + z * (1 / 6 + z / 24))))


def rk4_stable(ev, dt: float) -> bool:
    """Whether every stable mode of ``ev`` (Re < 0) has |R(lambda dt)| <= 1: RK4 at ``dt`` keeps it stable (the
    unstable modes are the loop's own)."""
    stable = np.asarray(ev, dtype=complex)
    stable = stable[stable.real < 0]
    return bool(not stable.size or (rk4_amplification(stable * dt) <= 1.0).all())


def largest_stable_dt(ev, start: float = 1e-12) -> float:
    """The largest step at which every stable mode of ``ev`` stays inside RK4's region, bisected (inf if none
    is stable); ``start`` is where the doubling search begins."""
    stable = np.asarray(ev, dtype=complex)
    stable = stable[stable.real < 0]
    if not stable.size:
        return float("inf")
    lo, hi = 0.0, max(start, 1e-12)
    while (rk4_amplification(stable * hi) <= 1.0).all() and hi < 1e6:
        lo, hi = hi, 2 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if (rk4_amplification(stable * mid) <= 1.0).all() else (lo, mid)
    return float(lo)


def rk4_verdict(ev, dt: float, bound: float) -> dict:
    """RK4 at step ``dt`` for a loop of eigenvalues ``ev``: ``stable`` (``rk4_stable``), ``max_abs_lambda_dt``,
    ``accurate`` (<= ``bound``), and ``largest_stable_dt`` (``largest_stable_dt``)."""
    ev = np.asarray(ev, dtype=complex)
    top = float(np.abs(ev).max()) * dt if ev.size else 0.0
    return {
        "dt": float(dt),
        "stable": rk4_stable(ev, dt),
        "max_abs_lambda_dt": top,
        "accurate": bool(top <= bound),
        "bound": bound,
        "largest_stable_dt": largest_stable_dt(ev, dt),
    }


def _implementation(gen, controller, p, pm, k, impl, out) -> dict:
    """analyze() of the implementation model's linear loop (pvtol.studies.sampled_analysis)."""
    sampled_analysis.linearizable(gen, controller)
    used = {
        "sample_period": impl.sample_period,
        "delay": impl.delay,
        "discretization": impl.discretization if impl.sample_period is not None else None,
        "actuator_lag": list(impl.actuator_lag),
    }
    eq = hover_equilibrium(gen, controller, p, pm, k)
    out = {**out, **used, "residual": eq.residual}
    discrete = impl.sample_period is not None
    if not eq.found:
        empty = (
            {"spectral_radius": float("nan"), "equivalent_abscissa": float("nan")}
            if discrete
            else {"max_real": float("nan")}
        )
        return {
            **out,
            "method": eq.method,
            "eigenvalues": [],
            **empty,
            "stable": None,
            "reason": eq.reason,
            "states": 0,
        }
    ev, M = sampled_analysis.eigen(gen, controller, eq.x, p, pm, k, impl)
    ev = ev[np.lexsort((ev.imag, ev.real))]
    lags = ", ".join(f"tau_u{i + 1} = {v:g} s" for i, v in enumerate(impl.actuator_lag) if v > 0)
    where = f"at the hover equilibrium ({eq.method})"
    res = {
        **out,
        "equilibrium": eq.x.tolist(),
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ev],
        "states": int(M.shape[0]),
    }
    if discrete:
        rho = float(np.abs(ev).max())
        res["method"] = (
            f"eigenvalues of the sampled-data loop at its samples, T_s = {impl.sample_period:g} s, "
            f"delay {impl.delay:g} s, {impl.discretization} observers"
            + (f", actuators {lags}" if lags else "")
            + f", {where}; plant held exactly (expm)"
        )
        res.update(
            spectral_radius=rho,
            stable=bool(rho < 1),
            equivalent_abscissa=float(np.log(rho) / impl.sample_period) if rho > 0 else float("-inf"),
        )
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
        return (np.array(ev), "equivalent-control dynamics on sigma_y = 0 and sigma = 0 (smc_sliding_dynamics)", None)
    eq = hover_equilibrium(gen, controller, p, pm, k)
    if not eq.found:
        return None, eq.method, eq
    if np.array_equal(p, pm):
        A = np.array(gen.load(name)(p=p, k=k)["A_cl"])
        method = f"eigenvalues of {name} (plant and observers at hover, the zero state)"
    else:
        A = jacobian(gen, controller, eq.x, p, pm, k)
        method = (
            f"eigenvalues of the Jacobian of {function_name(gen, controller)} at its hover equilibrium "
            f"({eq.method}; residual {eq.residual:.2g})"
        )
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
    return {
        "manifest_sha256": m["manifest_sha256"],
        "assumptions_sha256": m["assumptions_sha256"],
        "design_sha256": m["design_sha256"],
        "generated": str(gen.directory),
        "controller": controller,
        "parameters": dict(zip(names, map(float, p))),
        "model_parameters": dict(zip(names, map(float, pm))),
        "gains": dict(zip(gen.controller(controller)["gain_names"], map(float, k))),
        "gains_file": None if gains_file is None else str(gains_file),
    }


def provenance_line(prov) -> str:
    """One line of text for a ``provenance`` dict (or a list of them, of one generated/ and plant)."""
    provs = prov if isinstance(prov, list) else [prov]
    first = provs[0]
    short = ", ".join(
        f"{key.removesuffix('_sha256')} {first[key][:12]}"
        for key in ("manifest_sha256", "assumptions_sha256", "design_sha256")
    )
    plant = ", ".join(f"{n}={v:.6g}" for n, v in first["parameters"].items())
    model = (
        "the plant's"
        if first["model_parameters"] == first["parameters"]
        else ", ".join(f"{n}={v:.6g}" for n, v in first["model_parameters"].items())
    )
    gains = "; ".join(f"{q.get('variant', q['controller'])}: {q['gains_file'] or 'design.toml'}" for q in provs)
    return (
        f"provenance: {short} (sha256 prefixes, from generated/manifest.json); plant {plant}; model {model}; "
        f"gains {gains}"
    )

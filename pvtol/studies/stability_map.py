"""The linear stability map: the spectral abscissa of a closed loop at hover over a grid of parameters or gains.

The grid (its axes, ``vary``, its points) is pvtol.studies.map_grid's. For the
ADRC loops a point's value is the largest real part of the eigenvalues of the
closed loop linearized at its hover equilibrium, as ``pvtol.analyze`` computes it:
the generated ``closed_loop_<c>_linearization`` where p = p_model (the equilibrium
is the zero state), else the Jacobian at the root Newton's method finds
(pvtol.studies.equilibrium). Both are evaluated as CasADi maps over all points at
once, the eigenvalues by numpy's batched LAPACK. For the sliding-mode loops it is
the largest real part of the equivalent-control dynamics on the sliding surfaces
(``smc_sliding_dynamics``), as ``analyze`` reports it. A point without equilibrium
is NaN with a reason.

The implementation model's linear loop (pvtol.studies.sampled_analysis) maps
over the axes ``sample_period``, ``delay`` and ``actuator_lag`` (one lag for
both inputs), alone or with a parameter or gain axis, and over any grid given an
``implementation`` with a sample period or lags: a point's value is then the
equivalent abscissa log(rho) / T_s of the discrete loop (rho its spectral
radius: negative where rho < 1), or with lags alone the spectral abscissa of the
continuous loop with its actuators. ``stability_boundary`` bisects the largest
stable value along one such axis. Noise and quantization have no effect on a
linear analysis: they are no axes (the nonlinear map, pvtol.studies.nonlinear_map,
takes them).

The eigenvalues of a linear map are computed in chunks of points on every core
(numpy's LAPACK releases the GIL), each point by the same calls as alone.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..contract.errors import InputError
from ..core import implementation as implementation_model
from ..core.controllers import check, function_name
from ..core.options import split
from . import sampled_analysis
from .equilibrium import _functions, _params, converged, no_equilibrium
from .map_grid import (
    IMPLEMENTATION_AXES,
    NO_LINEAR_EFFECT,
    StabilityMap,
    away_from_axes,
    base_point,
    check_axes,
    check_log,
    implementation_points,
    no_linear_effect,
    nominal_point,
    options_of,
    points,
)

_MAPS: dict = {}


def mapped(fn, columns) -> list:
    """``fn`` at n points at once (``fn.map(n)``), its outputs as numpy arrays (n, rows, cols).

    ``columns``: one (rows_i, n) array per input, column j the point j. The map is built
    once per function, n and number of threads (every core for large n), and evaluated through CasADi's buffer
    interface straight
    into numpy memory (no conversion of its large dense outputs).
    """
    n = columns[0].shape[1]
    workers = sampled_analysis.threads() if n >= 2 * sampled_analysis.CHUNK else 1
    key = (id(fn), n, workers)
    if key not in _MAPS:
        if len(_MAPS) > 32:
            _MAPS.clear()
        # the buffers hold dense matrices: densify outputs that CasADi stores sparse (Jacobians)
        args = [ca.MX.sym(f"i{i}", fn.sparsity_in(i)) for i in range(fn.n_in())]
        dense = ca.Function(f"{fn.name()}_dense", args, [ca.densify(o) for o in fn.call(args)])
        # every core: CasADi's thread map evaluates each point by the same code as the serial map
        fm = dense.map(n, "thread", workers) if workers > 1 else dense.map(n)
        buf, run = fm.buffer()
        _MAPS[key] = (fn, fm, buf, run)  # fn kept: its id stays unique while cached
    _, fm, buf, run = _MAPS[key]
    ins = [np.ascontiguousarray(np.asarray(c, dtype=float).T) for c in columns]  # (n, rows): column-major blocks
    outs = [np.empty((n, fn.size2_out(i), fn.size1_out(i))) for i in range(fn.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, r in enumerate(outs):
        buf.set_res(i, memoryview(r))
    run()
    return [r.transpose(0, 2, 1) for r in outs]


def _abscissa(A) -> np.ndarray:
    """max Re(eig) of a stack of matrices (n, size, size), in chunks on every core (sampled_analysis.in_chunks)."""
    return sampled_analysis.in_chunks(lambda a: np.linalg.eigvals(a).real.max(axis=1), A.shape[0], A)


def _params_columns(gen, controller, P, PM, K) -> np.ndarray:
    """The columns of pvtol.studies.equilibrium's params (p, p_model, k with the reference amplitude 0)."""
    K = np.array(K, dtype=float)
    info = gen.controller(controller)
    amplitude = info["reference_amplitude"]
    if amplitude in info["gain_names"]:
        K[info["gain_names"].index(amplitude)] = 0.0
    return np.vstack([P, PM, K])


def _newton(gen, controller, P, PM, K, idx):
    """(X, ok, reasons, par, A) of the points ``idx``: Newton's root from the zero state, whether it converged
    (pvtol.studies.equilibrium.converged) and, where not, why; A the Jacobians there (points, n, n)."""
    F, J, solver = _functions(gen, controller)
    par = np.stack([_params(gen, controller, P[:, j], PM[:, j], K[:, j]) for j in idx], axis=1)
    nx = F.size1_in(0)
    with np.errstate(all="ignore"):
        (X,) = mapped(solver, [np.zeros((nx, idx.size)), par])
        X = X[:, :, 0].T  # (nx, points)
        (R,) = mapped(F, [X, par])
        (A,) = mapped(J, [X, par])
    R = R[:, :, 0]
    ok, correction = converged(X.T, R, A)
    with np.errstate(invalid="ignore"):
        residual = np.where(np.isfinite(R).all(axis=1), np.abs(R).max(axis=1), np.inf)
    reasons = {
        j: no_equilibrium(float(r), float(c), X[:, i])
        for i, (j, r, c) in enumerate(zip(idx, residual, correction))
        if not ok[i]
    }
    return X, ok, reasons, par, A


def _adrc_max_real(gen, controller, P, PM, K):
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    same = np.all(P == PM, axis=0)
    name = f"{function_name(gen, controller)}_linearization"
    if same.any():
        (A,) = mapped(gen.load(name), [P[:, same], K[:, same]])
        out[same] = _abscissa(A)
    idx = np.flatnonzero(~same)
    if idx.size:
        _, ok, reasons, _, A = _newton(gen, controller, P, PM, K, idx)
        if ok.any():
            out[idx[ok]] = _abscissa(A[ok])
        for j, why in reasons.items():
            reason[j] = why
    return out, reason


def _implementation_values(gen, controller, P, PM, K, settings):
    """Per point: the equivalent abscissa (sampled loop) or the abscissa with actuator lags
    (pvtol.studies.sampled_analysis)."""
    sampled_analysis.linearizable(gen, controller)
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    F = _functions(gen, controller)[0]
    X = np.zeros((F.size1_in(0), n))
    ok = np.ones(n, dtype=bool)
    idx = np.flatnonzero(~np.all(P == PM, axis=0))  # p = p_model: the zero state
    if idx.size:
        Xn, okn, reasons, _, _ = _newton(gen, controller, P, PM, K, idx)
        X[:, idx] = np.where(okn, Xn, 0.0)
        ok[idx] = okn
        for j, why in reasons.items():
            reason[j] = why
    if ok.any():
        fn = sampled_analysis.jacobians(gen, controller)
        par = _params_columns(gen, controller, P, PM, K)
        jac = dict(zip(fn.name_out(), mapped(fn, [X[:, ok], par[:, ok]])))
        out[ok] = sampled_analysis.evaluate(
            jac, [settings[j] for j in np.flatnonzero(ok)], implementation_model.observer_blocks(gen, controller)
        )
    return out, reason


def _smc_max_real(gen, P, K):
    n = P.shape[1]
    fn = gen.load("smc_sliding_dynamics")
    res = dict(zip(fn.name_out(), mapped(fn, [P, K])))
    out = np.full(n, -np.inf)
    for key in ("A_eq_h", "A_eq_theta"):
        ev = sampled_analysis.in_chunks(np.linalg.eigvals, n, res[key])
        drop = np.argmin(np.abs(ev), axis=1)  # the surface's own zero eigenvalue
        ev[np.arange(n), drop] = -np.inf
        out = np.maximum(out, ev.real.max(axis=1))
    return out, np.full(n, "", dtype=object)


def _evaluate(gen, controller, P, PM, K, settings=None):
    """(values, reasons) of the points (P, PM, K): with ``settings`` (an Implementation per point) the
    implementation's linear loop, else the generated linearization (ADRC) or the sliding dynamics (smc)."""
    if settings is not None:
        return _implementation_values(gen, controller, P, PM, K, settings)
    if f"{function_name(gen, controller)}_linearization" in gen.manifest["functions"]:
        return _adrc_max_real(gen, controller, P, PM, K)
    return _smc_max_real(gen, P, K)


def _settings(axes, kinds, base, keywords=None):
    """One Implementation per grid point (C order) from the implementation axes, ``base`` and the shorthand
    ``keywords``; None when there is no implementation axis and the loop is the ideal one (the continuous map of
    the generated linearization)."""
    impl = [nm for nm in axes if kinds[nm] == "implementation"]
    keywords = keywords or {}
    if not impl:
        base = base.replace(**keywords)
        if base.sample_period is None and not any(base.lagged):
            return None
    if (
        "delay" in impl
        and base.sample_period is None
        and "sample_period" not in impl
        and keywords.get("sample_period") is None
    ):
        raise InputError(
            "axis 'delay' needs a sample period: give implementation=Implementation(sample_period=...) "
            "(CLI: --sample-period) or a sample_period axis"
        )
    return implementation_points(axes, kinds, base, keywords)


def stability_map(
    controller,
    axes,
    vary=None,
    *,
    implementation=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    log=(),
    crossings=True,
    **shorthand,
) -> StabilityMap:
    """The spectral abscissa of ``controller``'s closed loop at hover over a grid of one or two axes.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    axes : dict of str to array_like
        One or two names, in order, to their values: a parameter (``parameter_names``,
        including any symbol moved to ``[parameters]`` in assumptions.toml) or a gain
        of the controller (``gain_names``), or of the implementation model:
        ``sample_period``, ``delay`` (both s) or ``actuator_lag`` (s, both inputs).
    vary : {'both', 'plant', 'model'}, optional
        What the parameter axes move (pvtol.studies.map_grid); default 'both' for parameter
        axes; must be None for gain axes.
    implementation : pvtol.Implementation, optional
        The implementation model away from the axes (default ``[implementation]`` of
        design.toml). With a sample period a point's value is the equivalent abscissa
        log(rho) / T_s of the sampled-data loop; with lags alone the abscissa of the continuous
        loop with its actuators. Its noise, quantization and limits have no linear effect.
    parameters, model_parameters : dict or sequence, optional
        The plant and the controller's model away from the axes (as for ``pvtol.analyze``;
        model_parameters defaults to the nominal values when vary is 'plant', else to
        ``parameters``).
    gains_override : dict, optional
        {gain name: value} for the gains not on an axis.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    log : sequence of str
        Axes to draw on a log scale.
    crossings : bool
        Also locate where the value crosses 0 along each axis through the nominal point
        (``StabilityMap.crossings``) and the boundaries along implementation axes.
    **shorthand
        ``sample_period``, ``delay``, ``discretization``, ``actuator_lag`` loose (fields of
        ``implementation``). ``index=`` and ``runs=`` (a nonlinear map) are the old spelling
        of ``pvtol.nonlinear_map``, which they call, with a DeprecationWarning.

    Returns
    -------
    StabilityMap

    Raises
    ------
    ValueError
        For bad input, named: an axis that is not a parameter, gain or implementation axis (a noise
        axis or keyword: no linear effect), a value out of its range (a delay above the sample
        period at a grid point), a sliding-mode law with a sample period or lag.

    Examples
    --------
    >>> m = pvtol.stability_map("adrc", {"m_p": np.linspace(0.1, 1.0, 10)}, vary="plant")
    >>> m.values.shape
    (10,)
    """
    from ..core.generated import default_generated

    if "index" in shorthand or "runs" in shorthand:
        from ..core.deprecation import deprecated
        from .nonlinear_map import nonlinear_map

        deprecated("stability_map(index=..., runs=...)", "pvtol.nonlinear_map(controller, axes, index, runs, ...)")
        index, runs = shorthand.pop("index", None), shorthand.pop("runs", None)
        if index is None:
            raise InputError("runs is for nonlinear maps: give index= too (pvtol.nonlinear_map; CLI: --index)")
        return nonlinear_map(
            controller,
            axes,
            index,
            runs,
            vary=vary,
            implementation=implementation,
            parameters=parameters,
            model_parameters=model_parameters,
            gains_override=gains_override,
            generated=generated,
            log=log,
            **shorthand,
        )
    gen = generated or default_generated()
    check(gen, controller)
    for key in NO_LINEAR_EFFECT:
        if shorthand.get(key) is not None:
            raise InputError(
                f"{key} = {shorthand[key]!r} given to a linear map: {key} has no effect on the loop "
                "linearized at hover; use pvtol.nonlinear_map (CLI: --index) or leave it out"
            )
    if shorthand.get("dt") is not None:
        raise InputError(
            f"dt = {shorthand['dt']!r} is the RK4 step of a nonlinear map's runs: a linear map has "
            "no time step (pvtol.nonlinear_map takes it)"
        )
    _, keywords = split(
        shorthand, "stability_map", allowed=tuple(k for k in implementation_model.KEYWORDS if k not in NO_LINEAR_EFFECT)
    )
    base = implementation_model.resolve(gen.design, implementation)
    axes, kinds = check_axes(gen, controller, axes, vary)
    if vary is None and any(k == "parameter" for k in kinds.values()):
        vary = "both"
    log = check_log(axes, log)
    p0, pm0 = base_point(gen, controller, vary, parameters, model_parameters, gains_override)
    P, PM, K = points(gen, controller, axes, kinds, vary, p0, pm0, gains_override)
    settings = _settings(axes, kinds, base, keywords)
    if settings is not None:
        base = away_from_axes(base, keywords, settings)
    values, reasons = _evaluate(gen, controller, P, PM, K, settings)
    shape = tuple(v.size for v in axes.values())
    nominal = nominal_point(
        gen, controller, axes, kinds, vary, p0, pm0, gains_override, base, gen.design["simulation"]["theta0"]
    )
    quantity = "max_real"
    if f"{function_name(gen, controller)}_linearization" in gen.manifest["functions"]:
        method = (
            "Jacobian of the closed loop at its hover equilibrium (generated linearization where "
            "p_model = p, Newton's method and AD elsewhere)"
        )
    else:
        method = "equivalent-control dynamics on the sliding surfaces (smc_sliding_dynamics)"
    if settings is not None:
        discrete = base.sample_period is not None or "sample_period" in axes
        quantity = "equivalent_abscissa" if discrete else "max_real"
        method = (
            "equivalent abscissa log(rho)/T_s of the sampled-data loop at its samples (plant and lagged "
            f"actuators held exactly, {base.discretization} observers)"
            if discrete
            else "spectral abscissa of the continuous loop with its actuator lags"
        ) + ", at the continuous loop's hover equilibrium (pvtol.studies.sampled_analysis)"
    if base.nonlinear_only:
        method += "; the implementation's noise, quantization, limits and measured start have no linear effect"
    result = StabilityMap(
        controller,
        axes,
        vary,
        values.reshape(shape),
        reasons.reshape(shape),
        nominal,
        quantity,
        log,
        method,
        implementation=None if settings is None else base,
        options=options_of(parameters, model_parameters, gains_override),
    )
    if crossings:

        def along(name, v):
            sub = {name: np.atleast_1d(v)}
            P1, PM1, K1 = points(gen, controller, sub, kinds, vary, p0, pm0, gains_override)
            return _evaluate(gen, controller, P1, PM1, K1, _settings(sub, kinds, base))[0]

        result.boundaries = {
            n: _boundaries(gen, controller, n, axes, kinds, vary, p0, pm0, gains_override, base, result.values)
            for n in axes
            if kinds[n] == "implementation"
        }
        result.crossings = {}
        for n in axes:
            try:
                result.crossings[n] = _crossings(along, n, axes[n])
            except ValueError:  # the axis alone is no loop (a delay axis without a sample period)
                result.crossings[n] = []
    return result


def _crossings(along, name, values, refine=40) -> list:
    """Where the value changes sign along ``name`` (the other axes at nominal), bisected to 1e-6 relative.

    ``along(name, values)`` gives the map's values at those points of the axis.
    """

    def f(v):
        return along(name, v)

    lo, hi = float(values.min()), float(values.max())
    grid = np.linspace(lo, hi, max(refine, values.size)) if lo < hi else np.array([lo])
    fx = f(grid)
    out = []
    for a, b, fa, fb in zip(grid[:-1], grid[1:], fx[:-1], fx[1:]):
        if not (np.isfinite(fa) and np.isfinite(fb)) or (fa < 0) == (fb < 0):
            continue
        for _ in range(60):
            m = 0.5 * (a + b)
            fm = f(np.array([m]))[0]
            if not np.isfinite(fm):
                break
            if (fm < 0) == (fa < 0):
                a, fa = m, fm
            else:
                b, fb = m, fm
            if b - a <= 1e-6 * max(1.0, abs(m)):
                break
        out.append(
            {
                "value": float(0.5 * (a + b)),
                "from": "stable" if fa < 0 else "unstable",
                "to": "stable" if fb < 0 else "unstable",
            }
        )
    return out


def _boundaries(gen, controller, name, axes, kinds, vary, p0, pm0, overrides, base, grid_values) -> list:
    """The largest stable value along the implementation axis ``name`` at each value of the other axis.

    Returns a list of {"at": {other axis: value} (empty for a 1-D map), "value": the first
    stable-to-unstable crossing from the axis' first value, bisected to 1e-6 relative (None if the
    first value is unstable or no such crossing is in the range), "stable_throughout": bool}.
    """
    names = list(axes)
    i = names.index(name)
    values = grid_values if len(names) == 1 else np.moveaxis(grid_values, i, 0)
    others = [m for m in names if m != name]
    out = []
    for j in range(1 if not others else axes[others[0]].size):
        at = {} if not others else {others[0]: float(axes[others[0]][j])}
        col = values if not others else values[:, j]
        v = axes[name]
        entry = {"at": at, "value": None, "stable_throughout": bool(np.all(col < 0))}
        if np.isfinite(col[0]) and col[0] < 0 and not entry["stable_throughout"]:
            k = int(np.argmax(~(col < 0)))  # the first point not stable (unstable or without equilibrium)

            def f(x, at=at):
                sub = {**{m: np.array([at[m]]) for m in others}, name: np.array([x])}
                sub = {m: sub[m] for m in names}
                P, PM, K = points(gen, controller, sub, kinds, vary, p0, pm0, overrides)
                return _evaluate(gen, controller, P, PM, K, _settings(sub, kinds, base))[0][0]

            a, b = float(v[k - 1]), float(v[k])
            for _ in range(80):
                m = 0.5 * (a + b)
                if f(m) < 0:
                    a = m
                else:
                    b = m
                if abs(b - a) <= 1e-6 * abs(m):
                    break
            entry["value"] = 0.5 * (a + b)
        out.append(entry)
    return out


#: the default search range of ``stability_boundary`` per axis (s); a delay's is [0, T_s]
BOUNDARY_RANGE = {"sample_period": (1e-4, 0.1), "actuator_lag": (0.0, 0.5)}


def stability_boundary(controller, axis, lo=None, hi=None, points=40, *, implementation=None, **kwargs) -> dict:
    """The largest stable value of an implementation axis: the first stable-to-unstable crossing from ``lo``.

    The value (the equivalent abscissa, or the abscissa with lags) is evaluated on ``points`` values
    from ``lo`` to ``hi`` and the first change of sign after a stable start is bisected to 1e-6
    relative (``StabilityMap.boundaries``).

    Parameters
    ----------
    controller : str
        An ADRC variant (the sliding-mode laws have no linearization).
    axis : {'sample_period', 'delay', 'actuator_lag'}
    lo, hi : float, optional
        The search range; defaults ``BOUNDARY_RANGE`` (delay: [0, sample_period]).
    points : int
        Values of the scan before the bisection.
    implementation : pvtol.Implementation, optional
        The implementation model away from the axis (default design.toml's ``[implementation]``).
    **kwargs
        Of ``stability_map``: ``parameters``, ``model_parameters``, ``gains_override``, ``generated``,
        or the implementation's fields loose (``sample_period``, ``delay``, ``discretization``,
        ``actuator_lag``: the shorthand that builds the same object).

    Returns
    -------
    dict
        ``axis``, ``value`` (the largest stable value: the bisected crossing; None when the whole
        range is stable or its start unstable), ``stable_throughout`` (bool), ``stable_at_lo``
        (bool), ``crossings`` (every change of sign in the range, ``StabilityMap.crossings``),
        ``range`` ([lo, hi]), ``method`` and ``implementation`` (the keywords used).

    Examples
    --------
    >>> pvtol.stability_boundary("adrc", "sample_period", discretization="zoh")["value"]  # doctest: +SKIP
    """
    if axis not in IMPLEMENTATION_AXES:
        if isinstance(axis, str) and axis.startswith(NO_LINEAR_EFFECT):
            raise InputError(no_linear_effect(axis))
        raise InputError(f"axis = {axis!r}; allowed: {', '.join(IMPLEMENTATION_AXES)}")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise InputError(f"points = {points!r}; allowed: an integer >= 2")
    if axis == "delay":
        T = kwargs.get("sample_period", None if implementation is None else implementation.sample_period)
        if T is None:
            raise InputError(
                "axis 'delay' needs a sample period: give implementation=Implementation(sample_period=...)"
                " or sample_period="
            )
        default = (0.0, float(T))
    else:
        default = BOUNDARY_RANGE[axis]
    lo = default[0] if lo is None else lo
    hi = default[1] if hi is None else hi
    for nm, v in (("lo", lo), ("hi", hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
            raise InputError(f"{nm} = {v!r}; allowed: a finite number")
    if not lo < hi:
        raise InputError(f"lo = {lo!r}, hi = {hi!r}; allowed: lo < hi")
    grid = np.linspace(float(lo), float(hi), points)
    m = stability_map(controller, {axis: grid}, implementation=implementation, **kwargs)
    b = m.boundaries[axis][0]
    return {
        "axis": axis,
        "value": b["value"],
        "stable_throughout": b["stable_throughout"],
        "stable_at_lo": bool(m.stable[0]),
        "crossings": m.crossings[axis],
        "range": [float(lo), float(hi)],
        "method": m.method,
        "implementation": None if m.implementation is None else m.implementation.as_dict(),
    }


__all__ = ["stability_boundary", "stability_map"]

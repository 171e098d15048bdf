"""Stability maps: the spectral abscissa of a closed loop at hover over a grid of parameters or gains.

Each grid point is a plant ``p``, the controller's model ``p_model`` and gains
``k``; which of p and p_model an axis of model parameters moves is ``vary``:

* ``"both"``: plant and model together, the controller redesigned at every
  point (is the design method valid there?);
* ``"plant"``: the plant only, the controller kept at its design (is this
  controller robust?);
* ``"model"``: the model only (what if the controller's model is wrong?).

A gain axis changes the gains (``gains_override``) and takes no ``vary``.

For the ADRC loops a point's value is the largest real part of the
eigenvalues of the closed loop linearized at its hover equilibrium, as
``pvtol.analyze`` computes it: the generated ``closed_loop_<c>_linearization``
where p = p_model (the equilibrium is the zero state), else the Jacobian at
the root Newton's method finds (pvtol.studies.equilibrium). Both are evaluated as
CasADi maps over all points at once, the eigenvalues by numpy's batched
LAPACK. For the sliding-mode loops it is the largest real part of the
equivalent-control dynamics on the sliding surfaces (``smc_sliding_dynamics``),
as ``analyze`` reports it. A point without equilibrium is NaN with a reason.

The implementation model's linear loop (pvtol.studies.sampled_analysis) maps
over the axes ``sample_period``, ``delay`` and ``actuator_lag`` (one lag for
both inputs), alone or with a parameter or gain axis, and over any grid given
the keywords ``sample_period``, ``delay``, ``discretization``, ``actuator_lag``:
a point's value is then the equivalent abscissa log(rho) / T_s of the discrete
loop (rho its spectral radius: negative where rho < 1), or with lags alone the
spectral abscissa of the continuous loop with its actuators.
``stability_boundary`` bisects the largest stable value along one such axis.
Noise and quantization have no effect on a linear analysis: they are no axes.

The eigenvalues of a linear map are computed in chunks of points on every core
(numpy's LAPACK releases the GIL), each point by the same calls as alone.
"""

from __future__ import annotations

import csv
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ..core import gains, implementation
from ..core.controllers import check, function_name
from ..contract.assumptions import physical_error
from .equilibrium import _functions, _params, converged, no_equilibrium
from .simulation import metric_keys as pvtol_metric_keys
from ..core.units import label as unit_label
from ..core.units import unit
from . import sampled_analysis

#: the axes of the implementation model a linear map takes (actuator_lag: the same lag for both inputs)
IMPLEMENTATION_AXES = ("sample_period", "delay", "actuator_lag")
#: the further ones of a nonlinear map (index=): the noise std of a channel, noise_std_<channel>
NONLINEAR_IMPLEMENTATION_AXES = tuple(a for a in implementation.AXES if a not in IMPLEMENTATION_AXES)
#: implementation keywords that have no linear effect (refused as axes and keywords of linear maps, by name)
NO_LINEAR_EFFECT = ("noise", "quantization", "limits")

VARY = ("both", "plant", "model")

#: grid points at most (a 1000 x 1000 map), checked before anything is evaluated
MAX_POINTS = 1_000_000


@dataclass
class StabilityMap:
    """The spectral abscissa over a grid.

    Attributes
    ----------
    controller : str
    axes : dict of str to ndarray
        The axes in order (first: rows of ``max_real``, second: columns).
    vary : str or None
        What the parameter axes move ('both', 'plant', 'model'); None for gain axes.
    max_real : ndarray
        Largest real part of the closed-loop eigenvalues at hover, shaped like
        the grid; NaN where no equilibrium was found. For a nonlinear map
        (``index`` set): the fraction diverged or the mean index per point.
    reason : ndarray of str
        '' or why a point is NaN.
    nominal : dict of str to float
        The axes' values at the nominal design (the point marked on the plot).
    log : tuple of str
        Axes drawn on a log scale.
    method : str
        How the values were computed.
    crossings : dict
        Per axis, where max_real changes sign along it through the nominal point.
    index : str or None
        The index of a nonlinear map (None: the linearization).
    implementation : dict or None
        The implementation model of a linear map of the sampled loop or of the actuator lags
        (``discrete``: whether the values are equivalent abscissas log(rho)/T_s, and the
        keywords away from the axes); None: the continuous loop.
    boundaries : dict
        Per implementation axis: the largest stable value along it (its first stable-to-unstable
        crossing from the axis' first value, bisected to 1e-6 relative) at each value of the other
        axis (``_boundaries``); empty without such an axis.
    """

    controller: str
    axes: dict
    vary: str | None
    max_real: np.ndarray
    reason: np.ndarray
    nominal: dict
    log: tuple = ()
    method: str = ""
    crossings: dict = field(default_factory=dict)
    index: str | None = None
    implementation: dict | None = None
    boundaries: dict = field(default_factory=dict)

    @property
    def stable(self) -> np.ndarray:
        """True where max_real < 0 (linear map) or no run diverged (map of 'diverged'); False where NaN.

        A map of the mean of an index has no stability verdict: NaN points are False, the others True.
        """
        with np.errstate(invalid="ignore"):
            if self.index is None:
                return self.max_real < 0
            if self.index == "diverged":
                return self.max_real == 0
            return np.isfinite(self.max_real)

    @property
    def label(self) -> str:
        """What ``max_real`` holds, for axes and colour bars."""
        if self.index is None and self.implementation and self.implementation.get("discrete"):
            return "equivalent abscissa log(rho)/T_s at hover (1/s)"
        if self.index is None:
            return "max Re(eigenvalue) at hover (1/s)"
        if self.index == "diverged":
            return "fraction of runs diverged"
        u = unit(self.index)
        return f"mean {self.index} ({u + ', ' if u else ''}completed runs)"

    def to_csv(self, path) -> Path:
        """One row per grid point: the axes' values, max_real, stable, reason."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = list(self.axes)
        grids = np.meshgrid(*self.axes.values(), indexing="ij")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([*names, "max_real", "stable", "reason"])
            for idx in np.ndindex(self.max_real.shape):
                w.writerow([*(repr(float(g[idx])) for g in grids), repr(float(self.max_real[idx])),
                            bool(self.stable[idx]), self.reason[idx]])
        return path

    def plot(self, path) -> Path:
        """A heatmap (2 axes) or a curve (1 axis) of max_real, the contour max_real = 0, the nominal point."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.colors import TwoSlopeNorm

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = list(self.axes)
        title = (f"{self.controller}: largest real part of the closed-loop eigenvalues at hover"
                 if self.index is None else f"{self.controller}: {self.method}")
        if self.index is None and self.implementation and self.implementation.get("discrete"):
            title = f"{self.controller}: equivalent abscissa log(rho)/T_s of the sampled-data loop at hover"
        if self.vary:
            title += {"both": "\n(plant and controller's model varied together: redesigned at each point)",
                      "plant": "\n(plant varied, controller at its design)",
                      "model": "\n(controller's model varied, plant fixed)"}[self.vary]
        finite = self.max_real[np.isfinite(self.max_real)]
        if len(names) == 1:
            fig, ax = plt.subplots(figsize=(7, 4))
            x = self.axes[names[0]]
            ax.plot(x, self.max_real, "C0-")
            if self.index is None:
                ax.axhline(0.0, color="k", lw=0.8)
                ax.fill_between(x, 0, 1, where=self.stable, transform=ax.get_xaxis_transform(), color="C2",
                                alpha=0.12, label="stable")
            ax.set_xlabel(unit_label(names[0]))
            ax.set_ylabel(self.label)
            if names[0] in self.log:
                ax.set_xscale("log")
            if names[0] in self.nominal:
                ax.axvline(self.nominal[names[0]], color="k", ls="--", lw=0.8, label="nominal")
            ax.legend(fontsize=8)
        else:
            fig, ax = plt.subplots(figsize=(7, 5.5))
            x, y = self.axes[names[0]], self.axes[names[1]]
            vmin = float(finite.min()) if finite.size else -1.0
            vmax = float(finite.max()) if finite.size else 1.0
            if self.index is None:
                norm = TwoSlopeNorm(vcenter=0.0, vmin=min(vmin, -1e-6), vmax=max(vmax, 1e-6))
                mesh = ax.pcolormesh(x, y, self.max_real.T, cmap="RdBu_r", norm=norm, shading="nearest")
            else:
                mesh = ax.pcolormesh(x, y, self.max_real.T, cmap="viridis", shading="nearest")
            bar = fig.colorbar(mesh, ax=ax, label=self.label)
            if self.index is None:  # the two halves of the diverging scale have their own ranges: tick both
                lo, hi = norm.vmin, norm.vmax
                bar.set_ticks([lo, lo / 2, 0.0, hi / 2, hi])
                bar.set_ticklabels([f"{v:.3g}" for v in (lo, lo / 2, 0.0, hi / 2, hi)])
            if self.index is None and finite.size and finite.min() < 0 < finite.max():
                cs = ax.contour(x, y, self.max_real.T, levels=[0.0], colors="k", linewidths=1.2)
                ax.clabel(cs, fmt={0.0: "max Re = 0"}, fontsize=8)
            if all(n in self.nominal for n in names):
                ax.plot(self.nominal[names[0]], self.nominal[names[1]], "k*", ms=12, label="nominal design")
                ax.legend(fontsize=8, loc="best")
            ax.set_xlabel(unit_label(names[0]))
            ax.set_ylabel(unit_label(names[1]))
            if names[0] in self.log:
                ax.set_xscale("log")
            if names[1] in self.log:
                ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path

    def to_json(self) -> dict:
        """Axes, nominal point and the stability boundary crossings along each axis through the nominal point."""
        return {"controller": self.controller, "vary": self.vary, "method": self.method, "index": self.index,
                "axes": {n: [float(v) for v in a] for n, a in self.axes.items()},
                "nominal": self.nominal, "crossings": self.crossings, "implementation": self.implementation,
                "boundaries": self.boundaries,
                "stable_fraction": float(self.stable.mean()),
                "no_equilibrium": int(np.isnan(self.max_real).sum())}


def parse_range(text: str, option="--axis") -> tuple:
    """NAME=LO:HI:N (N values from LO to HI) or NAME=V1,V2,... into (name, values)."""
    name, sep, spec = text.partition("=")
    if not sep or not name or not spec:
        raise ValueError(f"{option} {text!r}: expected NAME=LO:HI:N or NAME=V1,V2,...")
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            values = np.linspace(float(lo), float(hi), n)
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise ValueError(f"{option} {text!r}: expected NAME=LO:HI:N (N an integer >= 1) or NAME=V1,V2,...") from None
    return name, values


def _no_linear_effect(name) -> str:
    return (f"axis {name!r}: {name.split('_')[0]} has no effect on a linear analysis (the loop linearized at "
            "hover sees no measurement noise, no quantization and no inactive limit); study it by simulation: "
            "pvtol.simulate(..., sample_period=..., noise={channel: std}), or in a nonlinear map (index=, runs=) "
            "over noise_std_<channel>")


def _check_axes(gen, controller, axes, vary, nonlinear=False):
    if not isinstance(axes, dict) or not 1 <= len(axes) <= 2:
        raise ValueError(f"axes = {axes!r}: allowed: a dict of one or two names to value arrays")
    pnames = gen.parameter_names()
    gnames = gen.controller(controller)["gain_names"]
    out, kinds = {}, {}
    for name, values in axes.items():
        if name in pnames:
            kinds[name] = "parameter"
        elif name in gnames:
            kinds[name] = "gain"
        elif name in IMPLEMENTATION_AXES or (nonlinear and name in NONLINEAR_IMPLEMENTATION_AXES):
            kinds[name] = "implementation"
        elif nonlinear and name.startswith(implementation.NOISE_AXIS):
            raise ValueError(f"axis {name!r}: unknown noise channel {name[len(implementation.NOISE_AXIS):]!r}; "
                             f"allowed: {', '.join(NONLINEAR_IMPLEMENTATION_AXES)}")
        elif name.startswith(NO_LINEAR_EFFECT):
            raise ValueError(_no_linear_effect(name) if not nonlinear else
                             f"axis {name!r} is not an axis of a map; the implementation axes are "
                             f"{', '.join(implementation.AXES)} (set quantization and limits as keywords)")
        elif name == "theta0":
            if not nonlinear:
                raise ValueError("axis 'theta0' (the initial pendulum angle) needs a nonlinear map: give index= "
                                 "and runs= (CLI: --index and --runs)")
            kinds[name] = "initial"
        else:
            raise ValueError(f"axis {name!r} is neither a parameter ({', '.join(pnames)}) nor a gain of "
                             f"{controller} ({', '.join(gnames)})"
                             + (f", nor theta0, nor one of {', '.join(implementation.AXES)}" if nonlinear else
                                f", nor one of {', '.join(IMPLEMENTATION_AXES)}"))
        try:
            v = np.asarray(values, dtype=float).ravel()
        except (TypeError, ValueError):
            raise ValueError(f"axis {name!r}: values {values!r} are not numbers") from None
        if v.size == 0:
            raise ValueError(f"axis {name!r}: the range is empty")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"axis {name!r}: a value is not finite ({v[~np.isfinite(v)][0]!r})")
        if kinds[name] == "parameter":
            for x in v:
                why = physical_error(name, float(x))
                if why:
                    raise ValueError(f"axis {name!r}: value {float(x)!r} is not physical: {why}")
        if kinds[name] == "implementation":
            low_ok = v > 0 if name == "sample_period" else v >= 0
            if not np.all(low_ok):
                bad = float(v[~low_ok][0])
                raise ValueError(f"axis {name!r}: value {bad!r}; allowed: "
                                 + ("a period > 0 (s)" if name == "sample_period" else
                                    "a standard deviation >= 0 (m or rad)" if name.startswith(
                                        implementation.NOISE_AXIS) else "a number >= 0 (s)"))
        if kinds[name] == "initial" and np.any(np.abs(v) >= np.pi / 2):
            raise ValueError("axis 'theta0': |theta0| must be < pi/2 (the pendulum above the horizontal)")
        out[name] = v
    if vary is not None and not any(k == "parameter" for k in kinds.values()):
        raise ValueError(f"vary = {vary!r} applies to parameter axes; the axes "
                         f"{', '.join(n for n, k in kinds.items() if k != 'parameter')} take no vary")
    if vary is not None and vary not in VARY:
        raise ValueError(f"vary = {vary!r}; allowed: {', '.join(VARY)}")
    n = int(np.prod([v.size for v in out.values()]))
    if n > MAX_POINTS:
        raise ValueError(f"{n} grid points; at most {MAX_POINTS} (pvtol.studies.stability_map.MAX_POINTS)")
    return out, kinds


def _points(gen, controller, axes, kinds, vary, p0, pm0, overrides):
    """(P, PM, K): one column per grid point, in C order of the grid."""
    pnames = gen.parameter_names()
    grids = np.meshgrid(*axes.values(), indexing="ij")
    n = grids[0].size
    P = np.repeat(p0[:, None], n, axis=1)
    PM = np.repeat(pm0[:, None], n, axis=1)
    gain_axes = [nm for nm in axes if kinds[nm] == "gain"]
    for nm, g in zip(axes, grids):
        if kinds[nm] != "parameter":
            continue
        i = pnames.index(nm)
        if vary in ("both", "plant"):
            P[i] = g.ravel()
        if vary in ("both", "model"):
            PM[i] = g.ravel()
    info = gen.controller(controller)
    lqr = any(v is None for v in info["gain_defaults"])
    if not gain_axes and not (lqr and vary in ("both", "model")):
        k = gains.gain_vector(gen, controller, pm0, overrides)
        K = np.repeat(k[:, None], n, axis=1)
    else:  # gains per point: a gain axis, or LQR surfaces redesigned at each model
        K = np.empty((len(info["gain_names"]), n))
        flat = {nm: g.ravel() for nm, g in zip(axes, grids)}
        seen = {}  # a gain vector per distinct (model, gain values): a grid repeats them along its other axes
        for j in range(n):
            at = tuple(float(flat[nm][j]) for nm in gain_axes)
            key = (PM[:, j].tobytes(), at)
            if key not in seen:
                over = dict(overrides or {})
                over.update(zip(gain_axes, at))
                seen[key] = gains.gain_vector(gen, controller, PM[:, j], over)
            K[:, j] = seen[key]
    return P, PM, K


_MAPS: dict = {}


def _mapped(fn, columns) -> list:
    """``fn`` at n points at once (``fn.map(n)``), its outputs as numpy arrays (n, rows, cols).

    ``columns``: one (rows_i, n) array per input, column j the point j. The map is built
    once per function, n and number of threads (every core for large n), and evaluated through CasADi's buffer interface straight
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
    """(X, ok, reasons, par) of the points ``idx``: Newton's root from the zero state, whether it converged
    (pvtol.studies.equilibrium.converged) and, where not, why."""
    F, J, solver = _functions(gen, controller)
    par = np.stack([_params(gen, controller, P[:, j], PM[:, j], K[:, j]) for j in idx], axis=1)
    nx = F.size1_in(0)
    with np.errstate(all="ignore"):
        (X,) = _mapped(solver, [np.zeros((nx, idx.size)), par])
        X = X[:, :, 0].T  # (nx, points)
        (R,) = _mapped(F, [X, par])
        (A,) = _mapped(J, [X, par])
    R = R[:, :, 0]
    ok, correction = converged(X.T, R, A)
    with np.errstate(invalid="ignore"):
        residual = np.where(np.isfinite(R).all(axis=1), np.abs(R).max(axis=1), np.inf)
    reasons = {j: no_equilibrium(float(r), float(c), X[:, i]) for i, (j, r, c) in
               enumerate(zip(idx, residual, correction)) if not ok[i]}
    return X, ok, reasons, par


def _adrc_max_real(gen, controller, P, PM, K):
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    same = np.all(P == PM, axis=0)
    name = f"{function_name(gen, controller)}_linearization"
    if same.any():
        (A,) = _mapped(gen.load(name), [P[:, same], K[:, same]])
        out[same] = _abscissa(A)
    idx = np.flatnonzero(~same)
    if idx.size:
        X, ok, reasons, par = _newton(gen, controller, P, PM, K, idx)
        _, J, _ = _functions(gen, controller)
        if ok.any():
            (A,) = _mapped(J, [X[:, ok], par[:, ok]])
            out[idx[ok]] = _abscissa(A)
        for j, why in reasons.items():
            reason[j] = why
    return out, reason


def _implementation_values(gen, controller, P, PM, K, settings):
    """Per point: the equivalent abscissa (sampled loop) or the abscissa with actuator lags (pvtol.studies.sampled_analysis)."""
    sampled_analysis.linearizable(gen, controller)
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    F = _functions(gen, controller)[0]
    X = np.zeros((F.size1_in(0), n))
    ok = np.ones(n, dtype=bool)
    idx = np.flatnonzero(~np.all(P == PM, axis=0))  # p = p_model: the zero state
    if idx.size:
        Xn, okn, reasons, _ = _newton(gen, controller, P, PM, K, idx)
        X[:, idx] = np.where(okn, Xn, 0.0)
        ok[idx] = okn
        for j, why in reasons.items():
            reason[j] = why
    if ok.any():
        fn = sampled_analysis.jacobians(gen, controller)
        par = _params_columns(gen, controller, P, PM, K)
        jac = dict(zip(fn.name_out(), _mapped(fn, [X[:, ok], par[:, ok]])))
        out[ok] = sampled_analysis.evaluate(jac, [settings[j] for j in np.flatnonzero(ok)],
                                            implementation.observer_blocks(gen, controller))
    return out, reason


def _smc_max_real(gen, P, K):
    n = P.shape[1]
    fn = gen.load("smc_sliding_dynamics")
    res = dict(zip(fn.name_out(), _mapped(fn, [P, K])))
    out = np.full(n, -np.inf)
    for key in ("A_eq_h", "A_eq_theta"):
        ev = sampled_analysis.in_chunks(np.linalg.eigvals, n, res[key])
        drop = np.argmin(np.abs(ev), axis=1)  # the surface's own zero eigenvalue
        ev[np.arange(n), drop] = -np.inf
        out = np.maximum(out, ev.real.max(axis=1))
    return out, np.full(n, "", dtype=object)


def _evaluate(gen, controller, P, PM, K, settings=None):
    if settings is not None:
        return _implementation_values(gen, controller, P, PM, K, settings)
    if f"{function_name(gen, controller)}_linearization" in gen.manifest["functions"]:
        return _adrc_max_real(gen, controller, P, PM, K)
    return _smc_max_real(gen, P, K)


def _settings(gen, axes, kinds, base):
    """One sampled_analysis.Setting per grid point (C order) from the implementation axes and ``base``; None
    when there is no implementation axis and ``base`` is the ideal loop (the continuous map of today)."""
    impl = [nm for nm in axes if kinds[nm] == "implementation"]
    if not impl and base.sample_period is None and not any(base.lagged):
        return None
    grids = np.meshgrid(*axes.values(), indexing="ij")
    flat = {nm: g.ravel() for nm, g in zip(axes, grids) if nm in impl}
    n = grids[0].size
    if "delay" in flat and base.sample_period is None and "sample_period" not in flat:
        raise ValueError("axis 'delay' needs a sample period: give sample_period= (CLI: --sample-period) or a "
                         "sample_period axis")
    cache, out = {}, []
    for j in range(n):
        T = float(flat["sample_period"][j]) if "sample_period" in flat else base.sample_period
        delay = float(flat["delay"][j]) if "delay" in flat else base.delay
        lag = (float(flat["actuator_lag"][j]),) * 2 if "actuator_lag" in flat else base.actuator_lag
        key = (T, delay, lag)
        if key not in cache:
            try:
                cache[key] = sampled_analysis.resolve_setting(gen.design, T, base.discretization, delay, lag)
            except ValueError as exc:
                raise ValueError(f"grid point {dict(zip(impl, (flat[nm][j] for nm in impl)))}: {exc}") from None
        out.append(cache[key])
    return out


def _point_implementations(gen, axes, kinds, impl_base, dt) -> list:
    """The implementation keywords of every grid point (C order) of a nonlinear map: ``impl_base`` with the
    point's implementation axes set (``implementation.axis_keywords``), each distinct one checked at the
    RK4 step ``dt`` before any run (``implementation.resolve``, ``check_lag``: what pvtol.montecarlo checks)."""
    from .simulation import check_lag

    names = [nm for nm in axes if kinds[nm] == "implementation"]
    grids = np.meshgrid(*axes.values(), indexing="ij")
    flat = {nm: g.ravel() for nm, g in zip(axes, grids) if nm in names}
    out, seen = [], {}
    for j in range(grids[0].size):
        coords = tuple((nm, float(flat[nm][j])) for nm in names)
        if coords not in seen:
            kw = implementation.axis_keywords(impl_base, dict(coords))
            try:
                check_lag(implementation.resolve(gen.design, dt, **kw), dt)
            except ValueError as exc:
                where = f"grid point {dict(coords)}: " if coords else ""
                raise ValueError(f"{where}{exc}") from None
            seen[coords] = kw
        out.append(seen[coords])
    return out


def _nonlinear(gen, controller, axes, P, PM, K, index, runs, seed, theta0, math_, progress, impl, dt):
    """Each grid point by ``runs`` crosswind runs of the Section 4 scenario (pvtol.montecarlo); ``impl`` the
    points' implementation keywords (``_point_implementations``)."""
    from .monte_carlo import montecarlo

    grids = np.meshgrid(*axes.values(), indexing="ij")
    flat = {nm: g.ravel() for nm, g in zip(axes, grids)}
    gnames = gen.controller(controller)["gain_names"]
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    for j in range(n):
        th = flat["theta0"][j] if "theta0" in flat else theta0
        res = montecarlo(controller, runs=runs, seed=seed, parameters=P[:, j], model_parameters=PM[:, j],
                         gains_override=dict(zip(gnames, K[:, j])), theta0=th, progress=False, math=math_,
                         generated=gen, dt=dt, **impl[j])
        if index == "diverged":
            out[j] = res.summary["diverged"] / runs
        elif res.summary["completed"]:
            out[j] = res.summary["indices"][index]["mean"]
        else:
            reason[j] = f"all {runs} runs diverged: no mean of {index} over completed runs"
        if progress:
            print(f"\r{j + 1}/{n} grid points", end="", flush=True, file=sys.stderr)
    if progress:
        print(file=sys.stderr)
    return out, reason


def stability_map(controller, axes, vary=None, parameters=None, model_parameters=None, gains_override=None,
                  generated=None, log=(), crossings=True, index=None, runs=None, seed=0, theta0=None,
                  math="fast", progress=None, sample_period=None, delay=None, discretization=None,
                  actuator_lag=None, noise=None, quantization=None, limits=None, dt=None) -> StabilityMap:
    """The spectral abscissa of ``controller``'s closed loop at hover over a grid of one or two axes.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    axes : dict of str to array_like
        One or two names, in order, to their values: a parameter (``parameter_names``,
        including any symbol moved to ``[parameters]`` in assumptions.toml) or a gain
        of the controller (``gain_names``), or of the implementation model:
        ``sample_period``, ``delay`` (both s) or ``actuator_lag`` (s, both inputs), and in a
        nonlinear map (``index``) also ``noise_std_<channel>`` (the noise std of x_v, y_v, alpha
        or theta: m or rad).
    vary : {'both', 'plant', 'model'}, optional
        What the parameter axes move (see the module docstring); default 'both'
        for parameter axes; must be None for gain axes.
    parameters, model_parameters : dict or sequence, optional
        The plant and the controller's model away from the axes (as for
        ``pvtol.analyze``; model_parameters defaults to the nominal values when
        vary is 'plant', else to ``parameters``).
    gains_override : dict, optional
        {gain name: value} for the gains not on an axis.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    log : sequence of str
        Axes to draw on a log scale.
    crossings : bool
        Also locate where max_real crosses 0 along each axis through the nominal
        point (``StabilityMap.crossings``; linear maps only).
    index : str, optional
        A nonlinear map instead of the linearization: each point is ``runs``
        crosswind runs of the 30 s scenario (pvtol.montecarlo, wind seeds of
        ``seed``), and the map holds the fraction of diverged runs
        (``index='diverged'``) or the mean of an index over the completed runs
        (any key of ``metric_keys``, e.g. 'ise_ey'). The axes may then include
        ``theta0`` and ``noise_std_<channel>``, and each point runs the implementation model
        of its axes and keywords (the sampled-data loop, when it has a sample period). The
        result's ``max_real`` holds these values.
    runs : int, optional
        Runs per point (required with ``index``).
    seed : int
        Seed of the wind of every point's runs.
    theta0 : float, optional
        Initial pendulum angle of the nonlinear runs (when not an axis).
    math : {'fast', 'exact'}
        Elementary functions of the Monte Carlo kernel (nonlinear maps).
    progress : bool, optional
        A progress line per grid point on stderr (nonlinear maps); default when stderr is a terminal.
    sample_period, delay, discretization, actuator_lag : optional
        The implementation model away from the axes (as for ``pvtol.analyze``; defaults:
        ``[implementation]`` of design.toml). With a sample period a point's value is the
        equivalent abscissa log(rho) / T_s of the sampled-data loop; with lags alone the
        abscissa of the continuous loop with its actuators. In a nonlinear map, the
        implementation model of the runs (with the keywords below).
    noise, quantization, limits : dict, optional
        The rest of the implementation model (as for ``pvtol.montecarlo``): nonlinear maps only,
        as they have no effect on the linearization at hover.
    dt : float, optional
        The RK4 step of a nonlinear map's runs (default design.toml's; sample periods and delays
        are multiples of it).

    Returns
    -------
    StabilityMap

    Raises
    ------
    ValueError
        For bad input, named: an axis that is not a parameter, gain or implementation axis (a noise
        axis or keyword of a linear map: no linear effect), a value out of its range (a delay
        above the sample period at a grid point), a sliding-mode law with a sample period or lag
        in a linear map.

    Examples
    --------
    >>> m = pvtol.stability_map("adrc", {"m_p": np.linspace(0.1, 1.0, 10)}, vary="plant")
    >>> m.max_real.shape
    (10,)
    """
    from ..core.generated import default_generated
    from ..core.validation import resolve_model_parameters, resolve_parameters

    gen = generated or default_generated()
    check(gen, controller)
    if index is None and runs is not None:
        raise ValueError("runs is for nonlinear maps: give index= too (CLI: --index)")
    if index is not None:
        allowed = ["diverged"] + [k for k in pvtol_metric_keys(gen, controller) if k not in ("diverged", "t_end",
                                                                                             "below_ground")]
        if index not in allowed:
            raise ValueError(f"index = {index!r}; allowed for {controller}: {', '.join(allowed)}")
        if runs is None:
            raise ValueError(f"index = {index!r} needs runs= (CLI: --runs N): the crosswind runs per grid point")
    impl_given = {k: v for k, v in (("sample_period", sample_period), ("delay", delay),
                                    ("discretization", discretization), ("actuator_lag", actuator_lag),
                                    ("noise", noise), ("quantization", quantization), ("limits", limits))
                  if v is not None}
    if index is None and dt is not None:
        raise ValueError(f"dt = {dt!r} is the RK4 step of a nonlinear map's runs: give index= too (a linear map "
                         "has no time step)")
    if index is not None:
        from ..core.validation import finite_scalar

        dt = float(gen.design["simulation"]["dt"] if dt is None else finite_scalar("dt", dt))
        if dt <= 0:
            raise ValueError(f"dt = {dt!r}; allowed: a step > 0 (s)")
    if index is None:
        for key in NO_LINEAR_EFFECT:
            if key in impl_given:
                raise ValueError(f"{key} = {impl_given[key]!r} given to a linear map: {key} has no effect on the "
                                 "loop linearized at hover; give index= (a nonlinear map) or leave it out")
        base = sampled_analysis.resolve_setting(gen.design, sample_period, discretization, delay, actuator_lag)
    axes, kinds = _check_axes(gen, controller, axes, vary, nonlinear=index is not None)
    if vary is None and any(k == "parameter" for k in kinds.values()):
        vary = "both"
    for name in log:
        if name not in axes:
            raise ValueError(f"log axis {name!r} is not an axis ({', '.join(axes)})")
        if np.any(axes[name] <= 0):
            raise ValueError(f"log axis {name!r}: its values must be > 0")
    p0 = resolve_parameters(gen, parameters)
    if model_parameters is None and vary == "plant":
        pm0 = gen.default_parameters()
    else:
        pm0 = resolve_model_parameters(gen, model_parameters, p0)
    gains.gain_vector(gen, controller, pm0, gains_override)  # bad overrides fail here, named
    P, PM, K = _points(gen, controller, axes, kinds, vary, p0, pm0, gains_override)
    settings = _settings(gen, axes, kinds, base) if index is None else None
    if index is None:
        values, reasons = _evaluate(gen, controller, P, PM, K, settings)
    else:
        point_impl = _point_implementations(gen, axes, kinds, impl_given, dt)
        values, reasons = _nonlinear(gen, controller, axes, P, PM, K, index, runs, seed, theta0, math,
                                     sys.stderr.isatty() if progress is None else bool(progress), point_impl, dt)
    shape = tuple(v.size for v in axes.values())
    pnames = gen.parameter_names()
    k0 = gains.gain_vector(gen, controller, pm0, gains_override)
    gnames = gen.controller(controller)["gain_names"]
    th0 = gen.design["simulation"]["theta0"] if theta0 is None else theta0
    if index is None:
        at_base = {"sample_period": base.sample_period, "delay": base.delay, "actuator_lag": base.actuator_lag[0]}
    else:  # the keywords given, else design.toml's
        defaults = implementation.defaults(gen.design)
        lag = impl_given.get("actuator_lag", defaults["actuator_lag"])
        noise_at = {**defaults["noise"], **impl_given.get("noise", {})}
        at_base = {"sample_period": impl_given.get("sample_period", defaults["sample_period"]),
                   "delay": impl_given.get("delay", defaults["delay"]),
                   "actuator_lag": float(lag) if np.ndim(lag) == 0 else float(lag[0]),
                   **{implementation.NOISE_AXIS + c: noise_at.get(c, 0.0) for c in implementation.CHANNELS}}
    nominal = {n: float(p0[pnames.index(n)] if vary in ("both", "plant") else pm0[pnames.index(n)])
               if kinds[n] == "parameter" else float(th0) if kinds[n] == "initial" else
               at_base[n] if kinds[n] == "implementation" else float(k0[gnames.index(n)])
               for n in axes}
    nominal = {n: v for n, v in nominal.items() if v is not None}  # no sample period: the continuous loop
    if index is not None:
        method = (f"{'fraction of diverged runs' if index == 'diverged' else f'mean {index} over completed runs'}"
                  f" of {runs} crosswind runs per point (seed {seed}), the 30 s scenario at dt = {dt:g} s")
        if any(point.get("sample_period", defaults["sample_period"]) is not None for point in point_impl):
            method += ", the sampled-data loop (pvtol.core.implementation)"
    elif f"{function_name(gen, controller)}_linearization" in gen.manifest["functions"]:
        method = ("Jacobian of the closed loop at its hover equilibrium (generated linearization where "
                  "p_model = p, Newton's method and AD elsewhere)")
    else:
        method = "equivalent-control dynamics on the sliding surfaces (smc_sliding_dynamics)"
    impl_info = None
    if index is not None and (impl_given or "implementation" in kinds.values()):
        # the runs' implementation keywords away from the axes, as given (JSON-able)
        impl_info = {"discrete": False, "keywords": {k: dict(v) if isinstance(v, dict) else
                                                          list(v) if isinstance(v, tuple) else v
                                                          for k, v in impl_given.items()}}
    if settings is not None:
        discrete = base.sample_period is not None or "sample_period" in axes
        impl_info = {"discrete": discrete, "sample_period": base.sample_period, "delay": base.delay,
                          "discretization": base.discretization, "actuator_lag": list(base.actuator_lag)}
        method = ("equivalent abscissa log(rho)/T_s of the sampled-data loop at its samples (plant and lagged "
                  f"actuators held exactly, {base.discretization} observers)" if discrete else
                  "spectral abscissa of the continuous loop with its actuator lags") + \
            ", at the continuous loop's hover equilibrium (pvtol.studies.sampled_analysis)"
    result = StabilityMap(controller, axes, vary, values.reshape(shape), reasons.reshape(shape), nominal,
                          tuple(log), method, index=index, implementation=impl_info)
    if crossings and index is None:
        def along(name, v):
            sub = {name: np.atleast_1d(v)}
            P1, PM1, K1 = _points(gen, controller, sub, kinds, vary, p0, pm0, gains_override)
            return _evaluate(gen, controller, P1, PM1, K1, _settings(gen, sub, kinds, base))[0]

        result.boundaries = {n: _boundaries(gen, controller, n, axes, kinds, vary, p0, pm0, gains_override, base,
                                            result.max_real) for n in axes if kinds[n] == "implementation"}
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
        out.append({"value": float(0.5 * (a + b)), "from": "stable" if fa < 0 else "unstable",
                    "to": "stable" if fb < 0 else "unstable"})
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

            def f(x):
                sub = {**{m: np.array([at[m]]) for m in others}, name: np.array([x])}
                sub = {m: sub[m] for m in names}
                P, PM, K = _points(gen, controller, sub, kinds, vary, p0, pm0, overrides)
                return _evaluate(gen, controller, P, PM, K, _settings(gen, sub, kinds, base))[0][0]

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


def stability_boundary(controller, axis, lo=None, hi=None, points=40, **kwargs) -> dict:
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
    **kwargs
        Of ``stability_map``: the implementation model away from the axis (``sample_period``,
        ``delay``, ``discretization``, ``actuator_lag``), ``parameters``, ``model_parameters``,
        ``gains_override``, ``generated``.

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
            raise ValueError(_no_linear_effect(axis))
        raise ValueError(f"axis = {axis!r}; allowed: {', '.join(IMPLEMENTATION_AXES)}")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise ValueError(f"points = {points!r}; allowed: an integer >= 2")
    if axis == "delay":
        T = kwargs.get("sample_period")
        if T is None:
            raise ValueError("axis 'delay' needs a sample period: give sample_period=")
        default = (0.0, float(T))
    else:
        default = BOUNDARY_RANGE[axis]
    lo = default[0] if lo is None else lo
    hi = default[1] if hi is None else hi
    for nm, v in (("lo", lo), ("hi", hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
            raise ValueError(f"{nm} = {v!r}; allowed: a finite number")
    if not lo < hi:
        raise ValueError(f"lo = {lo!r}, hi = {hi!r}; allowed: lo < hi")
    grid = np.linspace(float(lo), float(hi), points)
    m = stability_map(controller, {axis: grid}, **kwargs)
    b = m.boundaries[axis][0]
    return {"axis": axis, "value": b["value"], "stable_throughout": b["stable_throughout"],
            "stable_at_lo": bool(m.stable[0]), "crossings": m.crossings[axis], "range": [float(lo), float(hi)],
            "method": m.method, "implementation": m.implementation}


def write(result: StabilityMap, out_dir) -> list:
    """The PNG, the CSV and the JSON of boundary crossings of ``result`` in ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"map_{result.controller.replace('-', '_')}_{'_'.join(result.axes)}" + (
        f"_{result.vary}" if result.vary else "")
    paths = [result.plot(out_dir / f"{stem}.png"), result.to_csv(out_dir / f"{stem}.csv")]
    (out_dir / f"{stem}.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
    paths.append(out_dir / f"{stem}.json")
    return paths


__all__ = ["StabilityMap", "parse_range", "stability_boundary", "stability_map", "write"]

"""The grid that the stability maps share: its axes, its points, and the map they give (``StabilityMap``).

A map is one value per point of a grid of one or two axes. Each point is a plant
``p``, the controller's model ``p_model`` and gains ``k`` (and, on implementation
axes, an implementation); which of p and p_model an axis of model parameters moves
is ``vary``:

* ``"both"``: plant and model together, the controller redesigned at every
  point (is the design method valid there?);
* ``"plant"``: the plant only, the controller kept at its design (is this
  controller robust?);
* ``"model"``: the model only (what if the controller's model is wrong?).

A gain axis changes the gains and takes no ``vary``. Two maps fill such a grid:
the linear one (pvtol.studies.stability_map: the loop linearized at hover) and the
nonlinear one (pvtol.studies.nonlinear_map: Monte Carlo runs at every point).
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..contract.assumptions import physical_error
from ..contract.errors import InputError
from ..core import gains, implementation
from ..core.implementation import Implementation
from ..core.units import unit

VARY = ("both", "plant", "model")
#: the axes of the implementation model a linear map takes (actuator_lag: the same lag for both inputs)
IMPLEMENTATION_AXES = ("sample_period", "delay", "actuator_lag")
#: the further ones of a nonlinear map: the noise std of a channel, noise_std_<channel>
NONLINEAR_IMPLEMENTATION_AXES = tuple(a for a in implementation.AXES if a not in IMPLEMENTATION_AXES)
#: implementation fields that have no linear effect (refused as axes and keywords of linear maps, by name)
NO_LINEAR_EFFECT = ("noise", "quantization", "limits")
#: grid points at most (a 1000 x 1000 map), checked before anything is evaluated
MAX_POINTS = 1_000_000

#: what a map's values are, by ``StabilityMap.quantity``: (text, unit)
QUANTITIES = {
    "max_real": ("max Re(eigenvalue) at hover", "1/s"),
    "equivalent_abscissa": ("equivalent abscissa log(rho)/T_s at hover", "1/s"),
    "diverged_fraction": ("fraction of runs diverged", None),
    "unsettled_fraction": ("fraction of runs diverged or not settled", None),
}


@dataclass
class StabilityMap:
    """One value per point of a grid of one or two axes: a stability map, linear or nonlinear.

    Attributes
    ----------
    controller : str
    axes : dict of str to ndarray
        The axes in order (first: rows of ``values``, second: columns).
    vary : str or None
        What the parameter axes move ('both', 'plant', 'model'); None for gain axes.
    values : ndarray
        The map, shaped like the grid; what it holds is ``quantity``: ``max_real`` (the largest real
        part of the closed-loop eigenvalues at hover), ``equivalent_abscissa`` (log(rho)/T_s of the
        sampled-data loop), ``diverged_fraction``, ``unsettled_fraction`` or ``mean_<index>`` (over the
        completed runs). NaN where a point has no value (``reason``).
    reason : ndarray of str
        '' or why a point is NaN.
    nominal : dict of str to float
        The axes' values at the nominal design (the point marked on the plot).
    quantity : str
        What ``values`` holds (its CSV column; ``QUANTITIES``, or ``mean_<index>``).
    log : tuple of str
        Axes drawn on a log scale.
    method : str
        How the values were computed.
    crossings : dict
        Per axis, where the value changes sign along it through the nominal point (linear maps).
    index : str or None
        The index of a nonlinear map (None: the linearization).
    implementation : pvtol.Implementation or None
        The implementation away from the implementation axes; None: the continuous loop of the paper's
        generated linearization.
    boundaries : dict
        Per implementation axis: the largest stable value along it (its first stable-to-unstable
        crossing from the axis' first value, bisected to 1e-6 relative) at each value of the other
        axis; empty without such an axis.
    options : dict
        What else made the map, beyond the axes (the fixed parameters, model parameters, gains, the
        runs and seed of a nonlinear map): plain data, and part of ``stem``.
    """

    controller: str
    axes: dict
    vary: str | None
    values: np.ndarray
    reason: np.ndarray
    nominal: dict
    quantity: str = "max_real"
    log: tuple = ()
    method: str = ""
    crossings: dict = field(default_factory=dict)
    index: str | None = None
    implementation: Implementation | None = None
    boundaries: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)

    @property
    def max_real(self) -> np.ndarray:
        """The values (the name of the first maps, whatever they hold: see ``quantity``)."""
        return self.values

    @property
    def linear(self) -> bool:
        return self.index is None

    @property
    def stable(self) -> np.ndarray:
        """True where the value is < 0 (linear map) or no run diverged or failed to settle (map of those
        fractions); False where NaN. A map of the mean of an index has no stability verdict: NaN points are
        False, the others True."""
        with np.errstate(invalid="ignore"):
            if self.linear:
                return self.values < 0
            if self.quantity in ("diverged_fraction", "unsettled_fraction"):
                return self.values == 0
            return np.isfinite(self.values)

    @property
    def unit(self) -> str | None:
        if self.quantity in QUANTITIES:
            return QUANTITIES[self.quantity][1]
        return unit(self.index) if self.index else None

    @property
    def label(self) -> str:
        """What ``values`` holds, with its unit, for axes and colour bars."""
        if self.quantity in QUANTITIES:
            text = QUANTITIES[self.quantity][0]
        else:
            text = f"mean {self.index} (completed runs)"
        return f"{text} ({self.unit})" if self.unit else text

    @property
    def stem(self) -> str:
        """The file name (without suffix) that tells this map from the others: controller, axes, vary, the
        quantity of a nonlinear map, the sampled loop's discretization and fixed period, delay and lag, and
        a digest of everything else that made it (``options``, noise, quantization, limits) when any is set."""
        parts = ["map", self.controller.replace("-", "_"), *self.axes]
        if self.vary:
            parts.append(self.vary)
        if not self.linear:
            parts.append(self.quantity)
        impl = self.implementation
        sampled = impl is not None and (impl.sample_period is not None or "sample_period" in self.axes)
        if impl is not None:
            if sampled:
                parts.append(impl.discretization.replace("-", "_"))
            if impl.sample_period is not None and "sample_period" not in self.axes:
                parts.append(f"T{impl.sample_period:g}s")
            if impl.delay and "delay" not in self.axes:
                parts.append(f"delay{impl.delay:g}s")
            if any(impl.actuator_lag) and "actuator_lag" not in self.axes:
                parts.append("lag" + "_".join(f"{v:g}" for v in dict.fromkeys(impl.actuator_lag)) + "s")
            # the controller's choices where they are not the paper's (the rest of them in the digest)
            parts += [
                getattr(impl, n) for n in ("estimator", "observer_input", "observer_start") if not _paper(impl, n)
            ]
        extra = {k: v for k, v in self.options.items() if k not in ("runs", "seed")}
        if not self.linear:
            parts += [f"{self.options.get('runs')}runs", f"seed{self.options.get('seed')}"]
        if impl is not None and (impl.nonlinear_only or not impl.paper_controller or any(impl.controller_actuator_lag)):
            extra["implementation"] = impl.as_dict()
        if extra:
            digest = hashlib.sha256(json.dumps(extra, sort_keys=True, default=str).encode()).hexdigest()[:8]
            parts.append(digest)
        return "_".join(parts)

    def plot(self, path) -> Path:
        """A heatmap (2 axes) or a curve (1 axis) as a PNG at ``path`` (pvtol.interface.figures.maps)."""
        from ..interface.figures.maps import plot_map  # the hand-off to the interface (docs/architecture.md)

        return plot_map(self, path)

    def to_csv(self, path) -> Path:
        """One row per grid point: the axes' values, the value (in a column named by ``quantity``), stable, reason.

        The header names each column with its unit where it has one: ``m_p (kg)``, ``max_real (1/s)``.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = list(self.axes)
        grids = np.meshgrid(*self.axes.values(), indexing="ij")
        head = [_with_unit(n, unit(n)) for n in names] + [_with_unit(self.quantity, self.unit), "stable", "reason"]
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(head)
            for idx in np.ndindex(self.values.shape):
                w.writerow(
                    [
                        *(repr(float(g[idx])) for g in grids),
                        repr(float(self.values[idx])),
                        bool(self.stable[idx]),
                        self.reason[idx],
                    ]
                )
        return path

    def to_dataframe(self):
        """The map as a pandas DataFrame, a row per point: the axes, the value (column ``quantity``), stable,
        reason; the units in ``DataFrame.attrs["units"]`` ({column: unit})."""
        import pandas as pd

        grids = np.meshgrid(*self.axes.values(), indexing="ij")
        df = pd.DataFrame(
            {
                **{n: g.ravel() for n, g in zip(self.axes, grids)},
                self.quantity: self.values.ravel(),
                "stable": self.stable.ravel(),
                "reason": self.reason.ravel(),
            }
        )
        df.attrs["units"] = {c: u for c in df.columns if (u := (self.unit if c == self.quantity else unit(c)))}
        return df

    def to_json(self) -> dict:
        """Axes (with units), nominal point, crossings and boundaries, counts."""
        return {
            "controller": self.controller,
            "vary": self.vary,
            "method": self.method,
            "index": self.index,
            "quantity": self.quantity,
            "unit": self.unit,
            "axes": {n: [float(v) for v in a] for n, a in self.axes.items()},
            "axis_units": {n: unit(n) for n in self.axes},
            "nominal": self.nominal,
            "crossings": self.crossings,
            "implementation": None if self.implementation is None else self.implementation.as_dict(),
            "options": self.options,
            "boundaries": self.boundaries,
            "stable_fraction": float(self.stable.mean()),
            "no_value": int(np.isnan(self.values).sum()),
        }

    def __repr__(self) -> str:
        shape = " x ".join(str(a.size) for a in self.axes.values())
        return (
            f"StabilityMap({self.controller}, {shape} over {', '.join(self.axes)}"
            + (f", vary={self.vary}" if self.vary else "")
            + f": {self.quantity}, stable at "
            f"{int(self.stable.sum())} of {self.values.size})"
        )


def _with_unit(name: str, u: str | None) -> str:
    return f"{name} ({u})" if u else name


def _paper(impl, name) -> bool:
    """Whether the controller's choice ``name`` of ``impl`` is the paper's (pvtol.core.implementation.CHOICES)."""
    return getattr(impl, name) == implementation.CHOICES[name][1]


def no_linear_effect(name) -> str:
    return (
        f"axis {name!r}: {name.split('_')[0]} has no effect on a linear analysis (the loop linearized at "
        "hover sees no measurement noise, no quantization and no inactive limit); study it by simulation: "
        "pvtol.simulate(..., sample_period=..., noise={channel: std}), or in a nonlinear map "
        "(pvtol.nonlinear_map) over noise_std_<channel>"
    )


def check_axes(gen, controller, axes, vary, nonlinear=False) -> tuple:
    """(axes, kinds): each axis' values as a float array and its kind ('parameter', 'gain', 'implementation',
    'initial'), checked (ValueError naming the axis and the value)."""
    if not isinstance(axes, dict) or not 1 <= len(axes) <= 2:
        raise InputError(f"axes = {axes!r}: allowed: a dict of one or two names to value arrays")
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
            raise InputError(
                f"axis {name!r}: unknown noise channel {name[len(implementation.NOISE_AXIS) :]!r}; "
                f"allowed: {', '.join(NONLINEAR_IMPLEMENTATION_AXES)}"
            )
        elif name.startswith(NO_LINEAR_EFFECT):
            raise InputError(
                no_linear_effect(name)
                if not nonlinear
                else f"axis {name!r} is not an axis of a map; the implementation axes are "
                f"{', '.join(implementation.AXES)} (set quantization and limits in implementation=)"
            )
        elif name == "theta0":
            if not nonlinear:
                raise InputError(
                    "axis 'theta0' (the initial pendulum angle) needs a nonlinear map: "
                    "pvtol.nonlinear_map (CLI: --index and --runs)"
                )
            kinds[name] = "initial"
        else:
            raise InputError(
                f"axis {name!r} is neither a parameter ({', '.join(pnames)}) nor a gain of "
                f"{controller} ({', '.join(gnames)})"
                + (
                    f", nor theta0, nor one of {', '.join(implementation.AXES)}"
                    if nonlinear
                    else f", nor one of {', '.join(IMPLEMENTATION_AXES)}"
                )
            )
        try:
            v = np.asarray(values, dtype=float).ravel()
        except (TypeError, ValueError):
            raise InputError(f"axis {name!r}: values {values!r} are not numbers") from None
        if v.size == 0:
            raise InputError(f"axis {name!r}: the range is empty")
        if not np.all(np.isfinite(v)):
            raise InputError(f"axis {name!r}: a value is not finite ({v[~np.isfinite(v)][0]!r})")
        if kinds[name] == "parameter":
            for x in v:
                why = physical_error(name, float(x))
                if why:
                    raise InputError(f"axis {name!r}: value {float(x)!r} is not physical: {why}")
        if kinds[name] == "implementation":
            low_ok = v > 0 if name == "sample_period" else v >= 0
            if not np.all(low_ok):
                bad = float(v[~low_ok][0])
                raise InputError(
                    f"axis {name!r}: value {bad!r}; allowed: "
                    + (
                        "a period > 0 (s)"
                        if name == "sample_period"
                        else "a standard deviation >= 0 (m or rad)"
                        if name.startswith(implementation.NOISE_AXIS)
                        else "a number >= 0 (s)"
                    )
                )
        if kinds[name] == "initial" and np.any(np.abs(v) >= np.pi / 2):
            raise InputError("axis 'theta0': |theta0| must be < pi/2 (the pendulum above the horizontal)")
        out[name] = v
    if vary is not None and not any(k == "parameter" for k in kinds.values()):
        raise InputError(
            f"vary = {vary!r} applies to parameter axes; the axes "
            f"{', '.join(n for n, k in kinds.items() if k != 'parameter')} take no vary"
        )
    if vary is not None and vary not in VARY:
        raise InputError(f"vary = {vary!r}; allowed: {', '.join(VARY)}")
    n = int(np.prod([v.size for v in out.values()]))
    if n > MAX_POINTS:
        raise InputError(f"{n} grid points; at most {MAX_POINTS} (pvtol.studies.map_grid.MAX_POINTS)")
    return out, kinds


def check_log(axes: dict, log) -> tuple:
    for name in log:
        if name not in axes:
            raise InputError(f"log axis {name!r} is not an axis ({', '.join(axes)})")
        if np.any(axes[name] <= 0):
            raise InputError(f"log axis {name!r}: its values must be > 0")
    return tuple(log)


def base_point(gen, controller, vary, parameters, model_parameters, gains_override) -> tuple:
    """(p0, pm0): the plant and the controller's model away from the axes (the model at its design for
    vary='plant' unless given), the overrides checked."""
    from ..core.validation import resolve_model_parameters, resolve_parameters

    p0 = resolve_parameters(gen, parameters)
    if model_parameters is None and vary == "plant":
        pm0 = gen.default_parameters()
    else:
        pm0 = resolve_model_parameters(gen, model_parameters, p0)
    gains.gain_vector(gen, controller, pm0, gains_override)  # bad overrides fail here, named
    return p0, pm0


def points(gen, controller, axes, kinds, vary, p0, pm0, overrides) -> tuple:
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


def implementation_points(axes, kinds, base: Implementation, keywords: dict, dt=None) -> list:
    """The Implementation of every grid point (C order): ``base`` with the shorthand ``keywords`` and the point's
    implementation axes set in one ``Implementation.replace`` (so that a noise keyword may rest on a
    sample_period axis; a noise axis sets one channel over the keyword's), each distinct one checked (at the
    RK4 step ``dt`` where given, as a simulation needs): a ValueError naming the grid point."""
    names = [nm for nm in axes if kinds[nm] == "implementation"]
    grids = np.meshgrid(*axes.values(), indexing="ij")
    flat = {nm: g.ravel() for nm, g in zip(axes, grids) if nm in names}
    out, seen = [], {}
    for j in range(grids[0].size):
        coords = tuple((nm, float(flat[nm][j])) for nm in names)
        if coords not in seen:
            try:
                impl = implementation.at_axes(base, dict(coords), keywords)
                seen[coords] = impl if dt is None else impl.at_step(dt)
            except ValueError as exc:
                where = f"grid point {dict(coords)}: " if coords else ""
                raise InputError(f"{where}{exc}") from None
        out.append(seen[coords])
    return out


def away_from_axes(base: Implementation, keywords: dict, points: list) -> Implementation:
    """The implementation away from the axes, as a map reports it: ``base`` with ``keywords``, or, where those need
    an axis to be an implementation (a noise keyword over a sample_period axis), the first grid point's."""
    try:
        return base.replace(**keywords)
    except ValueError:
        return points[0]


def nominal_point(gen, controller, axes, kinds, vary, p0, pm0, overrides, base: Implementation, theta0: float) -> dict:
    """The axes' values at the nominal design: the plant (or model) away from the axes, the gains, the base
    implementation, ``theta0``; an implementation axis without a value there (no sample period) is left out."""
    pnames = gen.parameter_names()
    gnames = gen.controller(controller)["gain_names"]
    k0 = gains.gain_vector(gen, controller, pm0, overrides)
    out = {}
    for n in axes:
        if kinds[n] == "parameter":
            out[n] = float(p0[pnames.index(n)] if vary in ("both", "plant") else pm0[pnames.index(n)])
        elif kinds[n] == "initial":
            out[n] = float(theta0)
        elif kinds[n] == "implementation":
            v = implementation.axis_value(base, n)
            if v is not None:
                out[n] = float(v)
        else:
            out[n] = float(k0[gnames.index(n)])
    return out


def options_of(parameters, model_parameters, gains_override, **more) -> dict:
    """The ``StabilityMap.options`` of a map: what was given besides the axes, as plain data."""

    def plain(v):
        if v is None:
            return None
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        if isinstance(v, (list, tuple, np.ndarray)):
            return [plain(x) for x in np.asarray(v, dtype=object).tolist()]
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        if isinstance(v, (int, np.integer)):
            return int(v)
        return float(v) if isinstance(v, (float, np.floating)) else str(v)

    given = {"parameters": parameters, "model_parameters": model_parameters, "gains_override": gains_override, **more}
    return {k: plain(v) for k, v in given.items() if v is not None}

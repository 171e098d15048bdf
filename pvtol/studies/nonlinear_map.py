"""The nonlinear stability map: Monte Carlo runs of the Section 4 scenario at every point of a grid.

The grid (its axes, ``vary``, its points) is pvtol.studies.map_grid's; each point is
``runs`` crosswind runs of ``pvtol.montecarlo`` (wind seeds of ``seed``, the same at
every point), with the point's plant, model, gains, initial angle (an axis
``theta0``) and implementation (the axes ``sample_period``, ``delay``,
``actuator_lag``, ``noise_std_<channel>``, over ``implementation``). The map holds the
fraction of runs that diverged (``index='diverged'``), the fraction that diverged or
did not settle (``index='settled'``: pvtol.studies.simulation.SETTLED), or the mean of
an index over the completed runs.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from ..contract.errors import InputError
from ..core import implementation as implementation_mod
from ..core import scenario as scenario_mod
from ..core.controllers import check
from ..core.options import split
from ..core.scenario import HeightProfile, reference_gains
from .map_grid import (
    StabilityMap,
    away_from_axes,
    base_point,
    check_axes,
    check_log,
    implementation_points,
    nominal_point,
    options_of,
    points,
)
from .simulation import metric_keys

#: the verdicts a nonlinear map can hold besides an index's mean: index -> the quantity of its map
VERDICTS = {"diverged": ("diverged_fraction",), "settled": ("unsettled_fraction",)}


def map_indices(gen, controller) -> list:
    """The ``index`` values a nonlinear map of ``controller`` takes: the verdicts, then the indices."""
    return list(VERDICTS) + [
        k for k in metric_keys(gen, controller) if k not in ("diverged", "settled", "t_end", "below_ground")
    ]


def nonlinear_map(
    controller,
    axes,
    index,
    runs,
    *,
    vary=None,
    seed=0,
    scenario=None,
    implementation=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    log=(),
    math="fast",
    progress=None,
    **shorthand,
) -> StabilityMap:
    """A nonlinear index of crosswind runs at every point of a grid of one or two axes.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    axes : dict of str to array_like
        One or two names, in order, to their values: a parameter, a gain, ``theta0``, or an
        implementation axis (``sample_period``, ``delay``, ``actuator_lag``, ``noise_std_<channel>``).
    index : str
        'diverged' (the fraction of runs that diverged), 'settled' (the fraction that diverged or did not
        settle at hover: ``StabilityMap.values`` is then ``unsettled_fraction``), or an index of
        ``metric_keys`` (its mean over the completed runs), e.g. 'ise_ey'.
    runs : int
        Crosswind runs per point.
    vary : {'both', 'plant', 'model'}, optional
        What the parameter axes move (pvtol.studies.map_grid).
    seed : int
        Seed of the wind of every point's runs.
    scenario, implementation : optional
        As for ``pvtol.montecarlo``: the scenario of every run (an axis ``theta0`` sets its initial
        angle), and the implementation away from the implementation axes.
    parameters, model_parameters, gains_override, generated, log
        As for ``pvtol.stability_map``.
    math : {'fast', 'exact'}
        Elementary functions of the Monte Carlo kernel.
    progress : bool, optional
        A progress line per grid point on stderr; default when stderr is a terminal.
    **shorthand
        The scenario's and the implementation's fields loose, as for ``pvtol.montecarlo``.

    Returns
    -------
    StabilityMap
        ``values`` holds ``quantity``: ``diverged_fraction``, ``unsettled_fraction`` or ``mean_<index>``.
    """
    from ..core.generated import default_generated
    from ..core.validation import integer
    from .monte_carlo import montecarlo

    gen = generated or default_generated()
    check(gen, controller)
    allowed = map_indices(gen, controller)
    if index not in allowed:
        raise InputError(f"index = {index!r}; allowed for {controller}: {', '.join(allowed)}")
    runs = integer("runs", runs, 1)
    seed = integer("seed", seed, 0)
    scn_kw, impl_kw = split(shorthand, "nonlinear_map")
    scn = scenario_mod.resolve(gen.design, scenario, scn_kw)
    base = implementation_mod.resolve(gen.design, implementation)
    axes, kinds = check_axes(gen, controller, axes, vary, nonlinear=True)
    if vary is None and any(k == "parameter" for k in kinds.values()):
        vary = "both"
    log = check_log(axes, log)
    override = reference_gains(scenario, gains_override)
    p0, pm0 = base_point(gen, controller, vary, parameters, model_parameters, override)
    P, PM, K = points(gen, controller, axes, kinds, vary, p0, pm0, override)
    impls = implementation_points(axes, kinds, base, impl_kw, scn.dt)  # every point checked before any run
    base = away_from_axes(base, impl_kw, impls)
    grids = np.meshgrid(*axes.values(), indexing="ij")
    flat = {nm: g.ravel() for nm, g in zip(axes, grids)}
    gnames = gen.controller(controller)["gain_names"]
    n = P.shape[1]
    out = np.full(n, np.nan)
    reason = np.full(n, "", dtype=object)
    show = sys.stderr.isatty() if progress is None else bool(progress)
    for j in range(n):
        # the reference is in the point's gains (its overrides made K): the runs' scenario gives the rest
        at = dataclasses.replace(
            scn, reference=HeightProfile(), theta0=float(flat["theta0"][j]) if "theta0" in flat else scn.theta0
        )
        res = montecarlo(
            controller,
            runs=runs,
            seed=seed,
            scenario=at,
            implementation=impls[j],
            parameters=P[:, j],
            model_parameters=PM[:, j],
            gains_override=dict(zip(gnames, K[:, j])),
            progress=False,
            math=math,
            generated=gen,
        )
        if index == "diverged":
            out[j] = res.summary["diverged"] / runs
        elif index == "settled":  # diverged or completed and not settled
            out[j] = (res.summary["diverged"] + res.summary["unsettled"]) / runs
        elif res.summary["completed"]:
            out[j] = res.summary["indices"][index]["mean"]
        else:
            reason[j] = f"all {runs} runs diverged: no mean of {index} over completed runs"
        if show:
            print(f"\r{j + 1}/{n} grid points", end="", flush=True, file=sys.stderr)
    if show:
        print(file=sys.stderr)
    shape = tuple(v.size for v in axes.values())
    quantity = VERDICTS[index][0] if index in VERDICTS else f"mean_{index}"
    what = {"diverged": "fraction of diverged runs", "settled": "fraction of runs diverged or not settled"}.get(
        index, f"mean {index} over completed runs"
    )
    method = (
        f"{what} of {runs} crosswind runs per point (seed {seed}), the {scn.horizon:g} s scenario at dt = {scn.dt:g} s"
    )
    if any(not i.ideal for i in impls):
        method += ", the sampled-data loop (pvtol.core.implementation)"
    nominal = nominal_point(gen, controller, axes, kinds, vary, p0, pm0, override, base, scn.theta0)
    default_scn = scenario_mod.resolve(gen.design)
    return StabilityMap(
        controller,
        axes,
        vary,
        out.reshape(shape),
        reason.reshape(shape),
        nominal,
        quantity,
        log,
        method,
        index=index,
        implementation=base,
        options=options_of(
            parameters,
            model_parameters,
            gains_override,
            runs=runs,
            seed=seed,
            math=math,
            scenario=None if scn == default_scn else scn.as_dict(),
        ),
    )


__all__ = ["VERDICTS", "map_indices", "nonlinear_map"]

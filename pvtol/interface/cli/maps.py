"""`pvtol map`: a stability map over one or two axes, linear (the loop at hover) or nonlinear (--index)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...contract.errors import InputError
from . import options as opt
from . import values


def register(sub, names) -> None:
    mp = opt.command(
        sub,
        "map",
        "stability map: spectral abscissa at hover (or a nonlinear index) over a grid",
        "The spectral abscissa at hover over a grid of one or two parameters, gains or implementation "
        "axes (the plant, the controller's model, or both), or with --index a nonlinear index of "
        "crosswind runs per point; writes a CSV, a JSON and a PNG into --out, named by everything that "
        "made the map.",
    )
    opt.add_controller(mp, names)
    mp.add_argument(
        "--axis",
        action=values.Pairs,
        type=values.grid_range,
        required=True,
        metavar="NAME=LO:HI:N",
        help="a parameter, a gain, an implementation axis (sample_period, delay, actuator_lag; "
        "nonlinear maps also noise_std_<channel>), or theta0 (nonlinear maps), and its values: "
        "LO:HI:N or V1,V2,...; once or twice",
    )
    mp.add_argument(
        "--vary",
        choices=("both", "plant", "model"),
        default=None,
        help="what the parameter axes move: plant and model together (default), the plant only "
        "(controller at its design), or the controller's model only",
    )
    mp.add_argument("--log", action="append", metavar="NAME", help="draw this axis on a log scale")
    mp.add_argument(
        "--index",
        default=None,
        help="nonlinear map: 'diverged' (fraction of runs), 'settled' (fraction diverged or not "
        "settled) or an index (mean over completed runs) of --runs crosswind runs per point",
    )
    mp.add_argument("--runs", type=values.integer(1), default=None, help="crosswind runs per point (with --index)")
    mp.add_argument("--seed", type=values.integer(0), default=0, help="wind seed of every point (default 0)")
    opt.add_progress(mp, "points")
    mp.add_argument("--out", default="results/maps", metavar="DIR", help="output directory (default results/maps)")
    opt.add_gains(mp, "gains file (pvtol tune's output) for the gains not on an axis; default design.toml's")
    opt.add_parameters(mp)
    opt.add_scenario(mp)
    opt.add_implementation(
        mp,
        note="A linear map takes the sample period, discretization, delay and lag (noise, "
        "quantization and limits have no linear effect: nonlinear maps only); "
        "--dt, --horizon, --theta0 are a nonlinear map's.",
    )
    mp.set_defaults(func=run)


def run(args) -> int:
    from ...core.scenario import KEYWORDS as SCENARIO_KEYWORDS
    from ...studies.map_grid import NO_LINEAR_EFFECT
    from ...studies.nonlinear_map import nonlinear_map
    from ...studies.stability_map import stability_map
    from ..figures.maps import write_map

    axes = dict(args.axis)
    if args.runs is not None and args.index is None:
        raise InputError("--runs is for nonlinear maps: give --index too (e.g. --index diverged)")
    if args.index is not None and args.runs is None:
        raise InputError(f"--index {args.index} needs --runs N: the crosswind runs per grid point")
    given = opt.shorthand(args)
    if args.index is None:
        for key in (*SCENARIO_KEYWORDS, *NO_LINEAR_EFFECT):
            if key in given:
                raise InputError(
                    f"{opt.FLAGS[key]} is for nonlinear maps (--index): "
                    + (
                        "a linear map has no time step or horizon"
                        if key in SCENARIO_KEYWORDS
                        else f"{key} has no effect on the loop linearized at hover"
                    )
                )
    opt.check_directory("--out", Path(args.out))
    common = dict(
        vary=args.vary,
        gains_override=opt.gains(args, args.controller),
        log=tuple(args.log or ()),
        **opt.plant_and_model(args),
    )
    if args.index is None:
        _, implementation = opt.study_options(args, "stability_map", simulated=False)
        res = stability_map(args.controller, axes, implementation=implementation, **common)
    else:
        scenario, implementation = opt.study_options(args, "nonlinear_map", simulated=False)
        res = nonlinear_map(
            args.controller,
            axes,
            args.index,
            args.runs,
            seed=args.seed,
            scenario=scenario,
            implementation=implementation,
            progress=opt.progress(args),
            **common,
        )
    paths = write_map(res, args.out)
    n = res.values.size
    print(
        f"{res.controller}: {n} grid points over {', '.join(res.axes)}"
        + (f", vary = {res.vary}" if res.vary else "")
        + f"; {res.method}"
    )
    if res.linear or res.quantity in ("diverged_fraction", "unsettled_fraction"):
        missing = int(np.isnan(res.values).sum())
        print(
            f"stable at {int(res.stable.sum())} of {n} points"
            + (f"; no value at {missing} (their reasons are in the CSV)" if missing else "")
        )
    for name, cross in res.crossings.items():
        if cross:
            where = ", ".join(f"{c['value']:.6g} ({c['from']} -> {c['to']})" for c in cross)
            print(f"along {name} through the nominal point: {res.quantity} = 0 at {where}")
        else:
            print(f"along {name} through the nominal point: no stability boundary in the range")
    for name, rows in res.boundaries.items():
        for b in rows:
            at = "".join(f" at {k} = {v:.6g}" for k, v in b["at"].items())
            if b["stable_throughout"]:
                print(f"largest stable {name}{at}: stable over the whole range (up to {res.axes[name].max():.6g})")
            elif b["value"] is None:
                print(f"largest stable {name}{at}: unstable at the range's first value {res.axes[name][0]:.6g}")
            else:
                print(f"largest stable {name}{at}: {b['value']:.6g} (bisected)")
    print("written: " + ", ".join(str(p) for p in paths))
    return 0

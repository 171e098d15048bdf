"""`pvtol vehicle`: the scenario as a flight computer runs it, at 100, 200 and 500 Hz (docs/vehicle.md)."""

from __future__ import annotations

import json
from pathlib import Path

from . import options as opt
from . import values


def register(sub, names) -> None:
    vh = opt.command(
        sub,
        "vehicle",
        "the scenario as a flight computer runs it: rates, noise, motors, limits",
        "Section 4 for adrc and smc sampled at 100, 200 and 500 Hz, with sensor noise, motor lags and "
        "limits (pvtol.studies.vehicle), against the ideal loop; the sampled sign law's chattering; "
        "the cost of observer bandwidth under noise. Tables in OUT/vehicle.md.",
    )
    vh.add_argument("--runs", type=values.integer(1), default=100, help="Monte Carlo runs a configuration")
    vh.add_argument("--seed", type=values.integer(0), default=1, help="seed of the crosswind (and noise) streams")
    vh.add_argument(
        "--bandwidth-seeds", type=values.integer(1), default=8, help="crosswind seeds a point of the bandwidth study"
    )
    vh.add_argument("--threads", type=values.integer(1), default=None, help="worker threads")
    opt.add_progress(vh)
    vh.add_argument(
        "--out", default="results/vehicle", metavar="DIR", help="output directory (default results/vehicle)"
    )
    opt.add_gains(vh, "gains file of the ADRC runs (as `pvtol tune` writes it); default design.toml's")
    opt.add_scenario(vh, dt_help="the RK4 step (s), default the study's own step (pvtol.studies.vehicle.DT)")
    opt.add_implementation(
        vh,
        keys=("discretization",),
        note="The base of every configuration (each sets its sample period, noise, lags, limits).",
    )
    vh.set_defaults(func=run)


def run(args) -> int:
    from ...studies import vehicle
    from ..figures import chattering_figure

    out = Path(args.out)
    opt.check_directory("--out", out)
    if args.dt is None:  # the study's step, not design.toml's (a horizon or theta0 alone keeps it)
        args.dt = vehicle.DT
    scenario, implementation = opt.study_options(args, "vehicle", simulated=False)
    out.mkdir(parents=True, exist_ok=True)
    rows = vehicle.flight_computer_study(
        runs=args.runs,
        seed=args.seed,
        threads=args.threads,
        progress=opt.progress(args),
        scenario=scenario,
        implementation=implementation,
        gains_override=opt.gains(args, "adrc"),
    )
    chatter = vehicle.chattering_study(seed=args.seed, scenario=scenario, implementation=implementation)
    bandwidth = vehicle.bandwidth_study(
        seeds=args.bandwidth_seeds, seed=args.seed, scenario=scenario, implementation=implementation
    )
    text = vehicle.render(rows, chatter, bandwidth)
    (out / "vehicle.md").write_text(text)
    with open(out / "vehicle.json", "w") as fh:
        json.dump(
            {"monte_carlo": [r.__dict__ for r in rows], "chattering": chatter, "bandwidth": bandwidth},
            fh,
            indent=2,
            default=float,
        )
    fig = chattering_figure(out / "smc_chattering.png", seed=args.seed)
    print(text)
    print(f"written: {out / 'vehicle.md'}, {out / 'vehicle.json'}, {fig}")
    return 0

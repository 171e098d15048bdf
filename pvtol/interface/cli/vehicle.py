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
    vh.add_argument(
        "--rates",
        type=values.number_list("sample rates > 0 (Hz)", strict=True),
        default=None,
        metavar="HZ[,HZ...]",
        help="the flight computer's rates (default 100,200,500)",
    )
    vh.add_argument(
        "--motors",
        type=values.number_list("two motor lags > 0 (s)", strict=True, count=2),
        default=None,
        metavar="TAU,TAU",
        help="the motor lags of the configurations' motor rows (default 0.02,0.05)",
    )
    vh.add_argument(
        "--choice-motors",
        type=values.number_list("motor lags > 0 (s)", strict=True),
        default=None,
        metavar="TAU[,TAU...]",
        help="the motor lags of the controller-choices study (default 0.02,0.035,0.05)",
    )
    opt.add_implementation(
        vh,
        keys=(
            "discretization",
            "limits",
            "observer_input",
            "observer_start",
            "estimator",
            "controller_limits",
            "controller_actuator_lag",
        ),
        note="The base of every configuration (each sets its sample period, noise, lags; --limit replaces entries "
        "of the study's limits); the controller-choices study replaces the controller's choices by each of its own.",
    )
    vh.set_defaults(func=run)


def run(args) -> int:
    from ...studies import vehicle
    from ..figures import chattering_figure

    out = Path(args.out)
    opt.check_directory("--out", out)
    if args.dt is None:  # the study's step, not design.toml's (a horizon or theta0 alone keeps it)
        args.dt = vehicle.DT
    limits_override = args.limits
    args.limits = None  # entries of the study's limits, not of the base
    if args.observer_input is None and (args.controller_limits or args.controller_actuator_lag):
        args.observer_input = "applied"  # the actuator model's flags imply it for the base of every row
    scenario, implementation = opt.study_options(args, "vehicle", simulated=False)
    out.mkdir(parents=True, exist_ok=True)
    gains = opt.gains(args, "adrc")
    rates = tuple(args.rates) if args.rates else vehicle.RATES
    rows = vehicle.flight_computer_study(
        runs=args.runs,
        seed=args.seed,
        threads=args.threads,
        progress=opt.progress(args),
        scenario=scenario,
        implementation=implementation,
        gains_override=gains,
        rates=rates,
        motors=tuple(args.motors) if args.motors else vehicle.MOTORS,
        limits_override=limits_override,
    )
    choices = vehicle.controller_choices_study(
        runs=args.runs,
        seed=args.seed,
        rates=rates,
        motors=tuple(args.choice_motors) if args.choice_motors else vehicle.CHOICE_MOTORS,
        scenario=scenario,
        implementation=implementation,
        gains_override=gains,
        limits_override=limits_override,
        threads=args.threads,
        progress=opt.progress(args),
    )
    chatter = vehicle.chattering_study(seed=args.seed, scenario=scenario, implementation=implementation)
    bandwidth = vehicle.bandwidth_study(
        seeds=args.bandwidth_seeds, seed=args.seed, scenario=scenario, implementation=implementation
    )
    text = vehicle.render(rows, chatter, bandwidth) + "\n" + vehicle.render_choices(choices)
    (out / "vehicle.md").write_text(text)
    with open(out / "vehicle.json", "w") as fh:
        json.dump(
            {
                "monte_carlo": [r.__dict__ for r in rows],
                "controller_choices": [r.__dict__ for r in choices],
                "chattering": chatter,
                "bandwidth": bandwidth,
            },
            fh,
            indent=2,
            default=float,
        )
    fig = chattering_figure(out / "smc_chattering.png", seed=args.seed)
    print(text)
    print(f"written: {out / 'vehicle.md'}, {out / 'vehicle.json'}, {fig}")
    return 0

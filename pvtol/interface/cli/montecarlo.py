"""`pvtol montecarlo`: indices over many crosswind realisations (and drawn plants), in the compiled kernels."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from . import options as opt
from . import values


def register(sub, names) -> None:
    m = opt.command(
        sub,
        "montecarlo",
        "indices over many crosswind realisations (compiled, all cores)",
        "The Section 4 scenario over many crosswind realisations (and, optionally, plant parameters drawn "
        "per run), in the compiled kernels on every core: statistics of every index, the diverged and the "
        "unsettled runs apart; --csv FILE writes the per-run values.",
    )
    opt.add_controller(m, names)
    m.add_argument("--runs", type=values.integer(1), default=1000, help="number of runs (default 1000)")
    m.add_argument("--seed", type=values.integer(0), default=0, help="seed of the batch (default 0)")
    m.add_argument("--threads", type=values.integer(1), default=None, help="worker threads (default: every core)")
    m.add_argument("--csv", default=None, metavar="FILE", help="CSV file for the per-run indices")
    m.add_argument(
        "--out", dest="csv", action=opt.Deprecated, new="--csv FILE", metavar="FILE", help=argparse.SUPPRESS
    )  # deprecated spelling of --csv
    opt.add_progress(m)
    opt.add_json(m, "the summary")
    opt.add_parameters(m, distributions=True)
    opt.add_gains(m)
    m.add_argument(
        "--exact",
        action="store_true",
        help="scalar libm in every lane: run i is bit for bit `simulate` with its seed (slower)",
    )
    opt.add_scenario(m)
    opt.add_implementation(m)
    m.set_defaults(func=run)


def run(args) -> int:
    from ...studies.monte_carlo import montecarlo

    option = opt.spelling(args, "csv", "--csv")
    if args.csv:  # checked before the runs, not after them
        opt.check_file(option, args.csv)
    scenario, implementation = opt.study_options(args, "montecarlo")
    res = montecarlo(
        args.controller,
        runs=args.runs,
        seed=args.seed,
        threads=args.threads,
        scenario=scenario,
        implementation=implementation,
        gains_override=opt.gains(args, args.controller),
        progress=opt.progress(args),
        math="exact" if args.exact else "fast",
        **opt.plant_and_model(args),
    )
    text = opt.print_to(args)
    if args.json:
        print(
            json.dumps(
                {
                    "controller": res.controller,
                    "runs": len(res.runs["diverged"]),
                    "seed": res.seed,
                    "drawn": list(res.parameters),
                    "math": res.math,
                    "summary": res.summary,
                    "gains_file": opt.gains_file(args, args.controller),
                    "implementation": res.implementation.as_dict(),
                    "scenario": res.scenario.as_dict(),
                },
                indent=2,
                default=float,
            )
        )
    else:
        drawn = "".join(f", {key} drawn per run" for key in res.parameters)
        print(f"{res.controller}: {len(res.runs['diverged'])} crosswind realisations, seed {res.seed}{drawn}")
        print(res.table())
    if args.csv:
        out = Path(args.csv)
        out.parent.mkdir(parents=True, exist_ok=True)
        keys, drawn = list(res.runs), list(res.parameters)
        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["run", *drawn, *keys])
            for i in range(len(res.runs[keys[0]])):
                w.writerow(
                    [
                        i,
                        *(repr(float(res.parameters[k][i])) for k in drawn),
                        *(repr(float(res.runs[k][i])) for k in keys),
                    ]
                )
        print(f"per-run {'parameters and ' if drawn else ''}indices written to {out}", file=text)
    return 0

"""`pvtol tune`: gains of an ADRC loop by exact gradients, checked on held-out runs; a gains file."""

from __future__ import annotations

import argparse
import json
import sys

from ...contract.errors import InputError
from ...core.deprecation import deprecated
from . import options as opt
from . import values


class _GainOrVaried(values.NamedValues):
    """tune's ``--gain``: NAME=VALUE sets a starting gain (as on every command); a bare NAME is the old spelling
    of ``--vary-gain NAME``."""

    def __call__(self, parser, namespace, text, option_string=None):
        if "=" in text:
            return super().__call__(parser, namespace, text, option_string)
        deprecated(f"{option_string} NAME (a gain to vary)", "--vary-gain NAME")
        namespace.vary_gain = [*(namespace.vary_gain or []), text]


def register(sub, tunable) -> None:
    t = opt.command(
        sub,
        "tune",
        "tune ADRC gains by exact gradients through the compiled closed loop",
        "Tune the loop gains of an ADRC variant: minimize the weighted indices of the scenario over "
        "crosswind seeds (and a box of plants) by exact gradients through the compiled closed loop, with "
        "the stability of the loop tuned for (the continuous loop's abscissa at hover <= -sigma, or the "
        "sampled loop's equivalent abscissa under --sample-period) as a constraint; then check start "
        "and result on held-out runs. The gains file (--gains-out) is written only for a feasible "
        "result, unless --allow-infeasible; an infeasible result exits with status 1 and says why.",
    )
    t.add_argument(
        "--controller",
        default="adrc",
        choices=tunable,
        help="the controller to tune (default adrc); the sliding-mode laws are not differentiable",
    )
    t.add_argument(
        "--vary-gain",
        action="append",
        default=None,
        metavar="NAME",
        help="a gain to vary (repeatable; default: every loop gain)",
    )
    t.add_argument(
        "--seeds",
        type=values.integer(1),
        default=None,
        help="crosswind seeds of the objective (default [tuning] seeds of design.toml)",
    )
    t.add_argument("--seed", type=values.integer(0), default=None, help="seed of those winds (default [tuning] seed)")
    t.add_argument(
        "--box",
        action=values.Pairs,
        type=values.interval,
        default=None,
        metavar="NAME=LO:HI",
        help="a parameter range of the plant box (repeatable); controller at the nominal model",
    )
    t.add_argument(
        "--sigma",
        type=values.number("a number >= 0 (1/s)", 0.0),
        default=None,
        help="stability margin (1/s; default [tuning] sigma)",
    )
    t.add_argument("--max-iter", type=values.integer(1), default=100, help="iterations of each phase (default 100)")
    t.add_argument(
        "--heldout-runs", type=values.integer(0), default=1000, help="runs of the held-out Monte Carlo (default 1000)"
    )
    t.add_argument("--threads", type=values.integer(1), default=None, help="worker threads (default: every core)")
    t.add_argument("--gains-out", default="tuned.toml", metavar="FILE", help="gains file to write (default tuned.toml)")
    t.add_argument(
        "--out", dest="gains_out", action=opt.Deprecated, new="--gains-out FILE", metavar="FILE", help=argparse.SUPPRESS
    )  # deprecated spelling
    t.add_argument(
        "--allow-infeasible",
        action="store_true",
        help="write the gains file of an infeasible result too (its header says NOT feasible)",
    )
    t.add_argument("--plot", default=None, metavar="FILE", help="PNG of convergence and held-out indices")
    t.add_argument(
        "--json",
        nargs="?",
        const=True,
        default=False,
        metavar="FILE",
        help="print the whole result as JSON on stdout instead of text (`--json FILE`, deprecated: "
        "use --json-out FILE)",
    )
    t.add_argument("--json-out", default=None, metavar="FILE", help="JSON file with the whole result")
    opt.add_progress(t, "lines")
    t.add_argument(
        "--quiet", dest="no_progress", action=opt.Deprecated, nargs=0, new="--no-progress", help=argparse.SUPPRESS
    )  # deprecated spelling
    t.add_argument(
        "--gains",
        action="append",
        default=None,
        metavar="[NAME=]FILE",
        help="starting gains (a gains file; default design.toml's)",
    )
    t.add_argument(
        "--gain",
        dest="gain_values",
        action=_GainOrVaried,
        default=None,
        metavar="NAME=VALUE",
        value=values.number("a number"),
        help="one starting gain over the gains file; repeatable",
    )
    opt.add_scenario(t)
    opt.add_implementation(t)
    t.set_defaults(func=run, vary_gain=None)


def run(args) -> int:
    from ...studies.tuning import tune
    from ...studies.tuning.gains_file import write_text_atomic

    if isinstance(args.json, str):  # the old `--json FILE`: the whole result into FILE
        deprecated("--json FILE", "--json-out FILE (--json alone prints the result as JSON on stdout)")
        if args.json_out:
            raise InputError("--json FILE and --json-out FILE together: give --json-out FILE only")
        args.json_out, args.json = args.json, False
    outs = [
        (o, p)
        for o, p in (
            (opt.spelling(args, "gains_out", "--gains-out"), args.gains_out),
            ("--plot", args.plot),
            ("--json-out", args.json_out),
        )
        if p
    ]
    paths = {o: opt.check_file(o, p) for o, p in outs}  # checked before the (long) run: nothing is written on bad input
    scenario, implementation = opt.study_options(args, "tune")
    if implementation.discretization != "forward-euler" and not implementation.ideal:
        args.options_parser.error(
            f"argument --discretization: {implementation.discretization!r}: tune "
            "differentiates the discrete observer of 'forward-euler' only; allowed: forward-euler"
        )
    res = tune(
        args.controller,
        gains=args.vary_gain,
        seeds=args.seeds,
        box=args.box,
        sigma=args.sigma,
        seed=args.seed,
        max_iter=args.max_iter,
        heldout_runs=args.heldout_runs,
        progress=not args.no_progress,
        threads=args.threads,
        start=opt.gains(args, args.controller),
        scenario=scenario,
        implementation=implementation,
    )
    for path in paths.values():
        path.parent.mkdir(parents=True, exist_ok=True)
    gains_path = paths[outs[0][0]]
    write_gains = res.feasible or args.allow_infeasible
    if write_gains:
        res.save(gains_path)
    if args.plot:
        res.plot(args.plot)
    if args.json_out:
        write_text_atomic(args.json_out, json.dumps(res.to_dict(), indent=1) + "\n")
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
    else:
        print(res.toml())
        print(res.report())
    said = opt.print_to(args)
    if write_gains:
        print(
            f"gains written to {gains_path}" + ("" if res.feasible else " (NOT feasible: --allow-infeasible)"),
            file=said,
        )
    else:
        print(f"pvtol tune: {res.message}; no gains file written (--allow-infeasible writes it)", file=sys.stderr)
    return 0 if res.feasible else 1

"""`pvtol convergence`: every index of every controller at dt = 0.01, 0.005 and 0.0025 s."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from . import options as opt
from . import values
from .tables import columns


def register(sub, names) -> None:
    v = opt.command(
        sub,
        "convergence",
        "every index of every controller at dt = 0.01, 0.005, 0.0025",
        "Every index of every controller at dt = 0.01, 0.005 and 0.0025 s, with and without wind, and "
        "which rankings of the controllers hold across dt.",
    )
    v.add_argument(
        "--controller",
        "--controllers",
        dest="controller",
        action="append",
        type=values.controller_list(names),
        metavar="NAME[,NAME...]",
        help="controllers (comma-separated or repeated; default: every one)",
    )
    v.add_argument("--csv", default=None, metavar="FILE", help="CSV file for the table")
    v.add_argument(
        "--out", dest="csv", action=opt.Deprecated, new="--csv FILE", metavar="FILE", help=argparse.SUPPRESS
    )  # deprecated spelling of --csv
    opt.add_json(v, "the table")
    opt.add_progress(v, "none")
    v.set_defaults(func=run)


def run(args) -> int:
    from ...studies.convergence import dt_convergence, format_table

    option = opt.spelling(args, "csv", "--csv")
    if args.csv:
        opt.check_file(option, args.csv)
    controllers = None if not args.controller else list(dict.fromkeys(c for g in args.controller for c in g))
    rows = dt_convergence(controllers)
    if args.json:
        print(json.dumps(rows, indent=2, default=float))
    else:
        print(format_table(rows))
    if args.csv:
        out = Path(args.csv)
        with open(out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=columns(rows))
            w.writeheader()
            w.writerows(rows)
        print(f"table written to {out}", file=opt.print_to(args))
    return 0

"""The pvtol command line: simulate, analyze, montecarlo.

Bad input ends with a message on stderr and exit status 2, never a traceback;
the defaults of the scenario are those of design.toml (as written into the
manifest of the generated/ in use, ``$PVTOL_GENERATED`` or the repository's).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from ._generated import GeneratedMismatchError
from .compiled import CompilerUnavailable

DEFAULT_WIND_SEED = 1


def _columns(rows) -> list:
    """Every metric of the rows, in first-seen order (a controller's own indices included)."""
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    return keys


def _cell(v) -> str:
    return "-" if v is None else f"{v:.6g}" if isinstance(v, float) else str(v)


def _table(rows) -> str:
    """Rows of metrics as text; an index a controller does not define shows as '-'."""
    head = _columns(rows)
    lines = [head] + [[_cell(r.get(h)) for h in head] for r in rows]
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join(fmt.format(*line) for line in lines)


def _check_directory(option: str, path: Path, label: str | None = None) -> None:
    """ValueError unless ``path`` is a directory or can be created (its nearest existing ancestor is one)."""
    for a in (path, *path.parents):
        if a.exists():
            if not a.is_dir():
                what = "exists and is not a directory" if a == path and label is None else f"{a} is not a directory"
                raise ValueError(f"{label or f'{option} {path}'}: {what}")
            return


def _parameters(option: str, items) -> dict | None:
    """{name: value} from repeated ``--parameter NAME=VALUE`` options (None if there are none).

    A value is a number, or (``--parameter`` of ``montecarlo`` only) a distribution
    DIST:A:B, kept as text for pvtol.distributions to check.
    """
    if not items:
        return None
    out = {}
    for text in items:
        name, sep, value = text.partition("=")
        if not sep or not name or not value:
            raise ValueError(f"{option} {text!r}: expected NAME=VALUE, e.g. {option} m_p=0.4")
        if name in out:
            raise ValueError(f"{option} {name} is given twice")
        try:
            out[name] = float(value)
        except ValueError:
            out[name] = value
    return out


def _numbers(option: str, params: dict | None) -> dict | None:
    if params:
        for name, value in params.items():
            if isinstance(value, str):
                raise ValueError(f"{option} {name}={value!r}: not a number")
    return params


def _add_parameter_options(parser, distributions=False):
    what = "a number" + (", or a distribution uniform:LO:HI or normal:MEAN:STD (drawn per run)" if distributions
                         else "")
    parser.add_argument("--parameter", action="append", metavar="NAME=VALUE", default=None,
                        help=f"a parameter of the true plant ({what}); repeatable; the others from assumptions.toml")
    parser.add_argument("--model-parameter", action="append", metavar="NAME=VALUE", default=None,
                        help="a parameter of the controller's model (a number); repeatable; default: the plant's "
                             + ("nominal values" if distributions else "values"))


def cmd_simulate(args) -> int:
    import pvtol
    from .figures import write_figures

    controllers = args.controller or ["adrc", "smc"]
    winds = [None] if args.no_wind else ([args.wind_seed] if args.wind_seed is not None else [None, DEFAULT_WIND_SEED])
    out = Path(args.out)
    _check_directory("--out", out)
    for c in controllers:
        pvtol.default_generated().controller(c)  # unknown controllers fail before any run
    rows = []
    for seed in winds:
        tag = "no-wind" if seed is None else f"wind-seed-{seed}"
        results = []
        for c in controllers:
            r = pvtol.simulate(c, wind_seed=seed, theta0=args.theta0, dt=args.dt, horizon=args.horizon,
                               parameters=_numbers("--parameter", _parameters("--parameter", args.parameter)),
                               model_parameters=_numbers("--model-parameter",
                                                         _parameters("--model-parameter", args.model_parameter)))
            results.append(r)
            d = out / tag / c
            d.mkdir(parents=True, exist_ok=True)
            (d / "metrics.json").write_text(json.dumps(r.metrics, indent=2) + "\n")
            rows.append({"controller": c, "wind": tag, **r.metrics})
            if r.divergence:
                print(f"{c} ({tag}): {r.divergence}", file=sys.stderr)
        write_figures(results, out / tag, f" ({tag})")
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_columns(rows))
        w.writeheader()
        w.writerows(rows)
    print(_table(rows))
    print(f"\nfigures and metrics written to {out}/")
    return 0


def cmd_analyze(args) -> int:
    import pvtol

    if args.margins:
        return _analyze_margins(args)
    res = pvtol.analyze(args.controller, parameters=_numbers("--parameter", _parameters("--parameter", args.parameter)),
                        model_parameters=_numbers("--model-parameter",
                                                  _parameters("--model-parameter", args.model_parameter)))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['controller']}: {res['method']}")
        if res["reason"]:
            print(f"no eigenvalues: {res['reason']}")
            return 1
        if res["equilibrium"] is not None and any(res["equilibrium"]):
            names = pvtol.default_generated().controller(args.controller)["state_names"]
            nz = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, res["equilibrium"]) if abs(v) > 1e-9)
            print(f"hover equilibrium (residual {res['residual']:.2g}; entries below 1e-9 not shown): {nz or 'zero'}")
        for re, im in res["eigenvalues"]:
            print(f"  {re: .6f} {im:+.6f}j")
        print(f"largest real part: {res['max_real']:.6f} ({'stable' if res['stable'] else 'UNSTABLE'})")
    return 0


def _analyze_margins(args) -> int:
    from .margins import margins, not_applicable

    why = not_applicable(args.controller)
    if why:
        print(f"pvtol: {why}", file=sys.stderr)
        return 2
    res = margins(args.controller, parameters=_numbers("--parameter", _parameters("--parameter", args.parameter)),
                  model_parameters=_numbers("--model-parameter", _parameters("--model-parameter", args.model_parameter)))
    if args.json:
        print(json.dumps(res.to_dict(), indent=2))
    else:
        print(f"{res.controller}: loops broken one at a time at hover, the others closed")
        print(res.table())
    if args.out:
        paths = res.plot(args.out)
        print(f"Bode and Nyquist plots: {len(paths)} files written to {args.out}/", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_montecarlo(args) -> int:
    from .monte_carlo import montecarlo

    if args.out:  # checked before the runs, not after them
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {out}: is a directory; give the path of a CSV file")
        _check_directory("--out", out.parent, f"--out {out}")
    res = montecarlo(args.controller, runs=args.runs, seed=args.seed, threads=args.threads,
                     progress=not args.no_progress, math="exact" if args.exact else "fast",
                     parameters=_parameters("--parameter", args.parameter),
                     model_parameters=_numbers("--model-parameter",
                                               _parameters("--model-parameter", args.model_parameter)))
    drawn = "".join(f", {key} drawn per run" for key in res.parameters)
    print(f"{res.controller}: {len(res.runs['diverged'])} crosswind realisations, seed {res.seed}{drawn}")
    print(res.table())
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        keys, drawn = list(res.runs), list(res.parameters)
        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["run", *drawn, *keys])
            for i in range(len(res.runs[keys[0]])):
                w.writerow([i, *(repr(float(res.parameters[k][i])) for k in drawn),
                            *(repr(float(res.runs[k][i])) for k in keys)])
        print(f"per-run {'parameters and ' if drawn else ''}indices written to {out}")
    return 0


def cmd_convergence(args) -> int:
    from .convergence import dt_convergence, format_table

    rows = dt_convergence(args.controller)
    print(format_table(rows))
    if args.out:
        out = Path(args.out)
        with open(out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=_columns(rows))
            w.writeheader()
            w.writerows(rows)
        print(f"table written to {out}")
    return 0


def _int_at_least(minimum: int):
    """An argparse type: an integer >= minimum, with a message naming the value."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be >= {minimum}")
        return v

    return parse


def _design_default(key: str) -> str:
    """Help text for a scenario default: the value in the manifest of the generated/ in use, and where it lives."""
    where = f"[simulation] {key} of derive/design.toml"
    try:
        import pvtol

        return f"default {pvtol.default_generated().design['simulation'][key]:g}, {where}"
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return f"default: {where}"


def _controller_choices():
    """The manifest's controllers, or None when generated/ cannot be read (the command then says why)."""
    try:
        import pvtol

        return pvtol.controller_names()
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pvtol", description="PVTOL with an inverted pendular load: ADRC vs sliding mode")
    sub = ap.add_subparsers(dest="command", required=True)
    names = _controller_choices()
    s = sub.add_parser("simulate", help="run the paper's Section 4 scenario, write figures and metrics")
    s.add_argument("--controller", action="append", choices=names,
                   help="controller (repeat for several; default: adrc and smc)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--wind-seed", type=_int_at_least(0), default=None,
                   help=f"crosswind seed (default: both no wind and seed {DEFAULT_WIND_SEED})")
    g.add_argument("--no-wind", action="store_true", help="only the run without wind")
    s.add_argument("--theta0", type=float, default=None, help=f"initial pendulum angle (rad), {_design_default('theta0')}")
    s.add_argument("--dt", type=float, default=None, help=f"RK4 step (s), {_design_default('dt')}")
    s.add_argument("--horizon", type=float, default=None, help=f"final time (s), {_design_default('horizon')}")
    s.add_argument("--out", default="results", help="output directory (default results/)")
    _add_parameter_options(s)
    s.set_defaults(func=cmd_simulate)
    a = sub.add_parser("analyze", help="closed-loop eigenvalues at hover")
    a.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.add_argument("--margins", action="store_true",
                   help="gain, phase, delay and disk margins of each loop (python-control) instead of eigenvalues")
    a.add_argument("--out", default=None, help="with --margins: directory for the Bode and Nyquist PNGs")
    _add_parameter_options(a)
    a.set_defaults(func=cmd_analyze)
    m = sub.add_parser("montecarlo", help="indices over many crosswind realisations (compiled, all cores)")
    m.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    m.add_argument("--runs", type=_int_at_least(1), default=1000, help="number of runs (default 1000)")
    m.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of the batch (default 0)")
    m.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads (default: every core)")
    m.add_argument("--out", default=None, help="CSV file for the per-run indices")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_parameter_options(m, distributions=True)
    m.add_argument("--exact", action="store_true",
                   help="scalar libm in every lane: run i is bit for bit `simulate` with its seed (slower)")
    m.set_defaults(func=cmd_montecarlo)
    v = sub.add_parser("convergence", help="every index of every controller at dt = 0.01, 0.005, 0.0025, "
                                          "with and without wind, and which rankings hold across dt")
    v.add_argument("--controller", action="append", choices=names,
                   help="controller (repeat for several; default: every controller)")
    v.add_argument("--out", default=None, help="CSV file for the table")
    v.set_defaults(func=cmd_convergence)
    return ap


def main(argv=None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0, or 2 after a message on stderr for bad input, a
        generated/ that does not match, an unusable compiler or an output
        path that cannot be written; 130 on Ctrl-C.
    """
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyError as exc:
        print(f"pvtol: error: {exc.args[0] if exc.args else exc}", file=sys.stderr)
    except (ValueError, GeneratedMismatchError, CompilerUnavailable) as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
    except OSError as exc:
        print(f"pvtol: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("pvtol: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    sys.exit(main())

"""The pvtol command line: simulate, analyze, montecarlo, map, convergence, tune, sweep.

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

import numpy as np

from ..core.defaults import controller_names
from ..core.generated import GeneratedMismatchError, default_generated
from ..engines.toolchain import CompilerUnavailable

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
    DIST:A:B, kept as text for pvtol.studies.distributions to check.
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


def _plant_and_model(args, distributions=False) -> dict:
    """``parameters=`` and ``model_parameters=`` from ``--parameter`` and ``--model-parameter``, parsed once.

    With ``distributions`` a plant parameter may be a distribution (montecarlo); else numbers only.
    """
    plant = _parameters("--parameter", args.parameter)
    return {"parameters": plant if distributions else _numbers("--parameter", plant),
            "model_parameters": _numbers("--model-parameter", _parameters("--model-parameter", args.model_parameter))}


def _add_parameter_options(parser, distributions=False):
    what = "a number" + (", or a distribution uniform:LO:HI or normal:MEAN:STD (drawn per run)" if distributions
                         else "")
    parser.add_argument("--parameter", action="append", metavar="NAME=VALUE", default=None,
                        help=f"a parameter of the true plant ({what}); repeatable; the others from assumptions.toml")
    parser.add_argument("--model-parameter", action="append", metavar="NAME=VALUE", default=None,
                        help="a parameter of the controller's model (a number); repeatable; default: the plant's "
                             + ("nominal values" if distributions else "values"))


def _gains(args, controller):
    """``gains_override`` of ``--gains FILE`` for ``controller`` (None without the option)."""
    if not getattr(args, "gains", None):
        return None
    from ..studies.tuning import load_gains

    return load_gains(args.gains, controller)


def cmd_simulate(args) -> int:
    from ..studies.simulation import simulate
    from .figures import write_figures

    controllers = args.controller or ["adrc", "smc"]
    winds = [None] if args.no_wind else ([args.wind_seed] if args.wind_seed is not None else [None, DEFAULT_WIND_SEED])
    out = Path(args.out)
    _check_directory("--out", out)
    for c in controllers:
        default_generated().controller(c)  # unknown controllers fail before any run
    overrides = {c: _gains(args, c) for c in controllers}  # and so do bad gains files
    plant_and_model = _plant_and_model(args)  # and bad --parameter, --model-parameter options
    rows = []
    for seed in winds:
        tag = "no-wind" if seed is None else f"wind-seed-{seed}"
        results = []
        for c in controllers:
            r = simulate(c, wind_seed=seed, theta0=args.theta0, dt=args.dt, horizon=args.horizon,
                               gains_override=overrides[c], **plant_and_model)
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
    from ..studies.analysis import analyze

    if args.margins:
        return _analyze_margins(args)
    res = analyze(args.controller, gains_override=_gains(args, args.controller),
                        **_plant_and_model(args))
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['controller']}: {res['method']}")
        if res["reason"]:
            print(f"no eigenvalues: {res['reason']}")
            return 1
        if res["equilibrium"] is not None and any(res["equilibrium"]):
            names = default_generated().controller(args.controller)["state_names"]
            nz = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, res["equilibrium"]) if abs(v) > 1e-9)
            print(f"hover equilibrium (residual {res['residual']:.2g}; entries below 1e-9 not shown): {nz or 'zero'}")
        for re, im in res["eigenvalues"]:
            print(f"  {re: .6f} {im:+.6f}j")
        print(f"largest real part: {res['max_real']:.6f} ({'stable' if res['stable'] else 'UNSTABLE'})")
    return 0


def _analyze_margins(args) -> int:
    from ..studies.margins import margins, not_applicable

    why = not_applicable(args.controller)
    if why:
        print(f"pvtol: {why}", file=sys.stderr)
        return 2
    res = margins(args.controller, gains_override=_gains(args, args.controller),
                  **_plant_and_model(args))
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
    from ..studies.monte_carlo import montecarlo

    if args.out:  # checked before the runs, not after them
        out = Path(args.out)
        if out.is_dir():
            raise ValueError(f"--out {out}: is a directory; give the path of a CSV file")
        _check_directory("--out", out.parent, f"--out {out}")
    res = montecarlo(args.controller, runs=args.runs, seed=args.seed, threads=args.threads,
                     gains_override=_gains(args, args.controller),
                     progress=not args.no_progress, math="exact" if args.exact else "fast",
                     **_plant_and_model(args, distributions=True))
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


def _box(items) -> dict | None:
    """{name: (lo, hi)} from repeated ``--box NAME=LO:HI`` options (None if there are none)."""
    if not items:
        return None
    out = {}
    for text in items:
        name, sep, rng = text.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2 or not name:
            raise ValueError(f"--box {text!r}: expected NAME=LO:HI, e.g. --box m_p=0.15:0.6")
        if name in out:
            raise ValueError(f"--box {name} is given twice")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError:
            raise ValueError(f"--box {text!r}: LO and HI must be numbers") from None
    return out


def cmd_tune(args) -> int:
    from ..studies.tuning import tune
    from ..studies.tuning.gains_file import write_text_atomic

    outs = [Path(p) for p in (args.out, args.plot, args.json) if p]
    for path in outs:  # checked before the (long) run, and nothing is written on bad input
        if path.is_dir():
            raise ValueError(f"{path}: is a directory; give a file path")
        _check_directory("--out", path.parent, f"{path}")
    res = tune(args.controller, gains=args.gain, seeds=args.seeds, box=_box(args.box), sigma=args.sigma,
               seed=args.seed, max_iter=args.max_iter, heldout_runs=args.heldout_runs, progress=not args.quiet,
               threads=args.threads, start=_gains(args, args.controller))
    for path in outs:
        path.parent.mkdir(parents=True, exist_ok=True)
    res.save(args.out)
    print(res.toml())
    print(f"sigma reached: {res.sigma_achieved:.4g} (asked {res.sigma:g}: {'feasible' if res.feasible else 'NOT feasible'})"
          f"; {res.message or 'ok'}")
    for label in ("start", "tuned"):
        e = res.eigen[label]
        print(f"{label}: max Re at hover per plant {', '.join(f'{v:+.4f}' for v in e['max_real'])}; "
              f"max |lambda| dt {max(e['rk4']):.3f}")
        if res.heldout:
            h = res.heldout[label]
            means = ", ".join(f"{k} {h['indices'][k]['mean']:.4g}" for k in ("int_alpha_sq", "ise_ey", "int_u1_sq",
                                                                             "int_u2_sq"))
            print(f"  held-out: {h['runs']} runs over {h['plants']} plant(s), diverged {h['diverged']}; means {means}")
    if args.plot:
        res.plot(args.plot)
    if args.json:
        write_text_atomic(args.json, json.dumps(res.to_dict(), indent=1) + "\n")
    print(f"gains written to {args.out}")
    return 0


def cmd_sweep(args) -> int:
    from ..studies.sweeps import SweepError, read_sweep, sweep
    from .sweep_plot import plot_sweep

    if args.plot:
        if args.spec or args.out or args.scheduler or args.workers:
            raise ValueError("--plot DIR takes no spec, --out, --scheduler or --workers: "
                             "`pvtol sweep --plot DIR` draws the sweep in DIR")
        paths = plot_sweep(args.plot)
        print(f"{len(paths)} figures written to {paths[0].parent}/" if paths else "no figures: no index to draw")
        return 0
    if not args.spec or not args.out:
        raise ValueError("expected `pvtol sweep SPEC.toml --out DIR` (or `pvtol sweep --plot DIR`)")
    try:
        res = sweep(args.spec, args.out, scheduler=args.scheduler, workers=args.workers,
                    progress=not args.no_progress)
    except SweepError as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
        return 2
    summary = read_sweep(res.directory, summary=True)
    print(f"{res.tasks} tasks ({res.skipped} already written, skipped), {res.runs} runs of {len(summary)} points; "
          f"{res.runs_done} runs now in {res.elapsed:.1f} s"
          + (f" ({res.runs_per_s:.0f} runs/s on {len(res.workers)} worker(s))" if res.runs_done else ""))
    print(f"runs: {res.directory / 'runs'}/ (Parquet), per-point summary: {res.directory / 'summary.parquet'}")
    return 0


def cmd_convergence(args) -> int:
    from ..studies.convergence import dt_convergence, format_table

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


def cmd_map(args) -> int:
    from ..studies.stability_map import parse_range, stability_map, write

    axes = {}
    for text in args.axis:
        name, values = parse_range(text)
        if name in axes:
            raise ValueError(f"--axis {name} is given twice")
        axes[name] = values
    if args.runs is not None and args.index is None:
        raise ValueError("--runs is for nonlinear maps: give --index too (e.g. --index diverged)")
    _check_directory("--out", Path(args.out))
    res = stability_map(args.controller, axes, vary=args.vary, gains_override=_gains(args, args.controller),
                        **_plant_and_model(args),
                        log=tuple(args.log or ()), index=args.index, runs=args.runs, seed=args.seed,
                        progress=not args.no_progress and args.index is not None)
    paths = write(res, args.out)
    n = res.max_real.size
    print(f"{res.controller}: {n} grid points over {', '.join(res.axes)}"
          + (f", vary = {res.vary}" if res.vary else "") + f"; {res.method}")
    if res.index is None or res.index == "diverged":
        print(f"stable at {int(res.stable.sum())} of {n} points"
              + (f"; no hover equilibrium found at {int(np.isnan(res.max_real).sum())}"
                 if np.isnan(res.max_real).any() else ""))
    for name, cross in res.crossings.items():
        if cross:
            where = ", ".join(f"{c['value']:.6g} ({c['from']} -> {c['to']})" for c in cross)
            print(f"along {name} through the nominal point: max Re = 0 at {where}")
        else:
            print(f"along {name} through the nominal point: no stability boundary in the range")
    print("written: " + ", ".join(str(p) for p in paths))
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
    
        return f"default {default_generated().design['simulation'][key]:g}, {where}"
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return f"default: {where}"


def _controller_choices():
    """The manifest's controllers, or None when generated/ cannot be read (the command then says why)."""
    try:
    
        return controller_names()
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
    s.add_argument("--gains", default=None, metavar="FILE",
                   help="gains file (as `pvtol tune` writes it: design.toml's loop tables) for the ADRC loops")
    s.set_defaults(func=cmd_simulate)
    a = sub.add_parser("analyze", help="closed-loop eigenvalues at hover")
    a.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.add_argument("--margins", action="store_true",
                   help="gain, phase, delay and disk margins of each loop (python-control) instead of eigenvalues")
    a.add_argument("--out", default=None, help="with --margins: directory for the Bode and Nyquist PNGs")
    _add_parameter_options(a)
    a.add_argument("--gains", default=None, metavar="FILE",
                   help="gains file (as `pvtol tune` writes it: design.toml's loop tables) for the ADRC loops")
    a.set_defaults(func=cmd_analyze)
    m = sub.add_parser("montecarlo", help="indices over many crosswind realisations (compiled, all cores)")
    m.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    m.add_argument("--runs", type=_int_at_least(1), default=1000, help="number of runs (default 1000)")
    m.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of the batch (default 0)")
    m.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads (default: every core)")
    m.add_argument("--out", default=None, help="CSV file for the per-run indices")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_parameter_options(m, distributions=True)
    m.add_argument("--gains", default=None, metavar="FILE",
                   help="gains file (as `pvtol tune` writes it: design.toml's loop tables) for the ADRC loops")
    m.add_argument("--exact", action="store_true",
                   help="scalar libm in every lane: run i is bit for bit `simulate` with its seed (slower)")
    m.set_defaults(func=cmd_montecarlo)
    w = sub.add_parser("sweep", help="a grid of gains and parameters, many wind seeds per point, on Dask; "
                                     "results as a Parquet dataset")
    w.add_argument("spec", nargs="?", help="the sweep spec (TOML; see examples/sweep.toml)")
    w.add_argument("--out", default=None, help="output directory (the same command again resumes)")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler, e.g. tcp://host:8786 (default: a local cluster on this machine)")
    w.add_argument("--workers", type=_int_at_least(1), default=None,
                   help="worker processes of the local cluster (default: one per core); with --scheduler, "
                        "wait for this many")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    w.add_argument("--plot", default=None, metavar="DIR", help="draw heatmaps and distributions of the sweep in DIR")
    w.set_defaults(func=cmd_sweep)
    mp = sub.add_parser("map", help="stability map: spectral abscissa at hover (or a nonlinear index) over a grid")
    mp.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    mp.add_argument("--axis", action="append", required=True, metavar="NAME=LO:HI:N",
                    help="a parameter or gain (or theta0, nonlinear maps) and its values: LO:HI:N or V1,V2,...; "
                         "once or twice")
    mp.add_argument("--vary", choices=("both", "plant", "model"), default=None,
                    help="what the parameter axes move: plant and model together (default), the plant only "
                         "(controller at its design), or the controller's model only")
    mp.add_argument("--log", action="append", metavar="NAME", help="draw this axis on a log scale")
    mp.add_argument("--index", default=None,
                    help="nonlinear map: 'diverged' (fraction of runs) or an index (mean over completed runs) "
                         "of --runs crosswind runs of the 30 s scenario per point")
    mp.add_argument("--runs", type=_int_at_least(1), default=None, help="crosswind runs per point (with --index)")
    mp.add_argument("--seed", type=_int_at_least(0), default=0, help="wind seed of every point (default 0)")
    mp.add_argument("--no-progress", action="store_true", help="no progress line (nonlinear maps)")
    mp.add_argument("--out", default="results/maps", help="output directory (default results/maps)")
    mp.add_argument("--gains", default=None, metavar="FILE",
                    help="gains file (pvtol tune's output) for the gains not on an axis; default design.toml's")
    _add_parameter_options(mp)
    mp.set_defaults(func=cmd_map)
    t = sub.add_parser("tune", help="tune ADRC gains by exact gradients through the compiled closed loop")
    t.add_argument("--controller", default="adrc", choices=names, help="an ADRC variant (default adrc)")
    t.add_argument("--gain", action="append", default=None, metavar="NAME",
                   help="a gain to vary (repeatable; default: every loop gain)")
    t.add_argument("--seeds", type=_int_at_least(1), default=None, help="crosswind seeds of the objective "
                   "(default [tuning] seeds of design.toml)")
    t.add_argument("--seed", type=_int_at_least(0), default=None, help="seed of those winds (default [tuning] seed)")
    t.add_argument("--box", action="append", default=None, metavar="NAME=LO:HI",
                   help="a parameter range of the plant box (repeatable); controller at the nominal model")
    t.add_argument("--sigma", type=float, default=None, help="stability margin (default [tuning] sigma)")
    t.add_argument("--max-iter", type=_int_at_least(1), default=100, help="iterations of each phase (default 100)")
    t.add_argument("--heldout-runs", type=_int_at_least(0), default=1000,
                   help="runs of the held-out Monte Carlo (default 1000)")
    t.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads (default: every core)")
    t.add_argument("--out", default="tuned.toml", help="gains file to write (default tuned.toml)")
    t.add_argument("--plot", default=None, help="PNG of convergence and held-out indices")
    t.add_argument("--json", default=None, help="JSON file with the whole result")
    t.add_argument("--quiet", action="store_true", help="no progress lines")
    t.add_argument("--gains", default=None, metavar="FILE", help="starting gains (a gains file; default design.toml's)")
    t.set_defaults(func=cmd_tune)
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

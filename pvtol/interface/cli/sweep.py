"""`pvtol sweep` and `pvtol sweep-plot`: a grid of gains, parameters and seeds on Dask, into Parquet; its figures."""

from __future__ import annotations

import sys

from ...contract.errors import InputError
from . import options as opt
from . import values


def register(sub, names) -> None:
    w = opt.command(
        sub,
        "sweep",
        "a grid of gains and parameters, many wind seeds per point, on Dask",
        "Run a sweep spec (TOML: controllers, axes of parameters and gains, wind seeds per point) on a "
        "Dask cluster (a local one by default) and write its runs as a Parquet dataset into "
        "--out DIR/<fingerprint>/; the same command again resumes. `pvtol sweep --example` prints a "
        "commented example spec; `pvtol sweep-plot DIR` draws the result. The implementation flags set "
        "keys of the spec's [implementation] table for every point (its axes still apply over them).",
    )
    w.add_argument("spec", nargs="?", help="the sweep spec (TOML; `pvtol sweep --example` prints one)")
    w.add_argument("--out", default=None, metavar="DIR", help="output directory (the same command again resumes)")
    w.add_argument("--example", action="store_true", help="print a commented example spec on stdout and exit")
    w.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, e.g. tcp://host:8786 (default: a local cluster on this machine)",
    )
    w.add_argument(
        "--workers",
        type=values.integer(1),
        default=None,
        help="worker processes of the local cluster (default: one per core); with --scheduler, wait for this many",
    )
    opt.add_progress(w)
    w.add_argument("--plot", default=None, metavar="DIR", help="deprecated: use `pvtol sweep-plot DIR`")
    opt.add_implementation(w, note="Each sets that key of the spec's [implementation] table.")
    w.set_defaults(func=run)
    wp = opt.command(
        sub,
        "sweep-plot",
        "heatmaps and distributions of a sweep (PNG)",
        "Draw the heatmaps (per controller and index over the sweep's axes) and the distributions of a "
        "sweep written by `pvtol sweep SPEC --out DIR`: the PNGs go to DIR/<fingerprint>/plots/, in the "
        "directory of the last sweep run into DIR (as `pvtol sweep` printed it).",
    )
    wp.add_argument("directory", metavar="DIR", help="the --out DIR of `pvtol sweep` (or its <fingerprint>/ directory)")
    opt.add_progress(wp, "none")
    wp.set_defaults(func=run_plot)


def run(args) -> int:
    from ...core.deprecation import deprecated
    from ...studies.sweeps import SweepError, read_sweep, sweep

    if args.example:
        if args.spec or args.out or args.plot:
            raise InputError("--example takes no spec, --out or --plot: `pvtol sweep --example > spec.toml`")
        from ...studies.sweeps.spec import EXAMPLE_SPEC

        sys.stdout.write(EXAMPLE_SPEC.read_text())
        return 0
    if args.plot:
        deprecated("`pvtol sweep --plot DIR`", "`pvtol sweep-plot DIR`")
        if args.spec or args.out or args.scheduler or args.workers:
            raise InputError(
                "--plot DIR takes no spec, --out, --scheduler or --workers: "
                "`pvtol sweep-plot DIR` draws the sweep in DIR"
            )
        args.directory = args.plot
        return run_plot(args)
    if not args.spec or not args.out:
        raise InputError(
            "expected `pvtol sweep SPEC.toml --out DIR` (`pvtol sweep --example > SPEC.toml` writes an "
            "example spec; `pvtol sweep-plot DIR` draws a sweep)"
        )
    keywords = opt.shorthand(args)  # checked with the spec's dt, per point, by pvtol.sweep
    try:
        res = sweep(
            args.spec, args.out, scheduler=args.scheduler, workers=args.workers, progress=opt.progress(args), **keywords
        )
    except SweepError as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
        return 2
    summary = read_sweep(res.directory, summary=True)
    print(
        f"{res.tasks} tasks ({res.skipped} already written, skipped), {res.runs} runs of {len(summary)} points; "
        f"{res.runs_done} runs now in {res.elapsed:.1f} s"
        + (f" ({res.runs_per_s:.0f} runs/s on {len(res.workers)} worker(s))" if res.runs_done else "")
    )
    print(f"runs: {res.directory / 'runs'}/ (Parquet), per-point summary: {res.directory / 'summary.parquet'}")
    return 0


def run_plot(args) -> int:
    from ..figures.sweeps import plot_sweep

    paths = plot_sweep(args.directory)
    print(f"{len(paths)} figures written to {paths[0].parent}/" if paths else "no figures: no index to draw")
    return 0

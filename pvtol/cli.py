"""The pvtol command line: simulate, analyze, montecarlo."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from .controllers import CONTROLLERS
from .simulation import METRIC_KEYS

DEFAULT_WIND_SEED = 1


def _table(rows) -> str:
    head = ["controller", "wind"] + list(METRIC_KEYS)
    lines = [head] + [[str(r[h]) if not isinstance(r[h], float) else f"{r[h]:.6g}" for h in head] for r in rows]
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join(fmt.format(*line) for line in lines)


def cmd_simulate(args) -> int:
    import pvtol
    from .figures import write_figures

    controllers = args.controller or ["adrc", "smc"]
    winds = [None] if args.no_wind else ([args.wind_seed] if args.wind_seed is not None else [None, DEFAULT_WIND_SEED])
    out = Path(args.out)
    rows = []
    for seed in winds:
        tag = "no-wind" if seed is None else f"wind-seed-{seed}"
        results = []
        for c in controllers:
            r = pvtol.simulate(c, wind_seed=seed, theta0=args.theta0, dt=args.dt, horizon=args.horizon)
            results.append(r)
            d = out / tag / c
            d.mkdir(parents=True, exist_ok=True)
            (d / "metrics.json").write_text(json.dumps(r.metrics, indent=2) + "\n")
            rows.append({"controller": c, "wind": tag, **r.metrics})
            if r.divergence:
                print(f"{c} ({tag}): {r.divergence}", file=sys.stderr)
        write_figures(results, out / tag, f" ({tag})")
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["controller", "wind"] + list(METRIC_KEYS))
        w.writeheader()
        w.writerows(rows)
    print(_table(rows))
    print(f"\nfigures and metrics written to {out}/")
    return 0


def cmd_analyze(args) -> int:
    import pvtol

    if args.margins:
        return _analyze_margins(args)
    res = pvtol.analyze(args.controller)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['controller']}: {res['method']}")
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
    res = margins(args.controller)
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

    res = montecarlo(args.controller, runs=args.runs, seed=args.seed, threads=args.threads,
                     progress=not args.no_progress, math="exact" if args.exact else "fast")
    print(f"{res.controller}: {len(res.runs['diverged'])} crosswind realisations, seed {res.seed}")
    print(res.table())
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        keys = list(res.runs)
        with open(out, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["run", *keys])
            for i in range(len(res.runs[keys[0]])):
                w.writerow([i, *(repr(float(res.runs[k][i])) for k in keys)])
        print(f"per-run indices written to {out}")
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


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pvtol", description="PVTOL with an inverted pendular load: ADRC vs sliding mode")
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run the paper's Section 4 scenario, write figures and metrics")
    s.add_argument("--controller", action="append", choices=CONTROLLERS,
                   help="controller (repeat for several; default: adrc and smc)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--wind-seed", type=int, default=None, help="crosswind seed (default: both no wind and seed 1)")
    g.add_argument("--no-wind", action="store_true", help="only the run without wind")
    s.add_argument("--theta0", type=float, default=None, help="initial pendulum angle (rad), default 0.1")
    s.add_argument("--dt", type=float, default=None, help="RK4 step (s), default 0.01")
    s.add_argument("--horizon", type=float, default=None, help="final time (s), default 30")
    s.add_argument("--out", default="results", help="output directory (default results/)")
    s.set_defaults(func=cmd_simulate)
    a = sub.add_parser("analyze", help="closed-loop eigenvalues at hover")
    a.add_argument("--controller", default="adrc", choices=CONTROLLERS)
    a.add_argument("--json", action="store_true", help="print JSON")
    a.add_argument("--margins", action="store_true",
                   help="gain, phase, delay and disk margins of each loop (python-control) instead of eigenvalues")
    a.add_argument("--out", default=None, help="with --margins: directory for the Bode and Nyquist PNGs")
    a.set_defaults(func=cmd_analyze)
    m = sub.add_parser("montecarlo", help="indices over many crosswind realisations (compiled, all cores)")
    m.add_argument("--controller", default="adrc", choices=CONTROLLERS)
    m.add_argument("--runs", type=_int_at_least(1), default=1000, help="number of runs (default 1000)")
    m.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of the batch (default 0)")
    m.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads (default: every core)")
    m.add_argument("--out", default=None, help="CSV file for the per-run indices")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")
    m.add_argument("--exact", action="store_true",
                   help="scalar libm in every lane: run i is bit for bit `simulate` with its seed (slower)")
    m.set_defaults(func=cmd_montecarlo)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, KeyError) as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

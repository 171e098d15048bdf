"""`pvtol simulate`: the paper's Section 4 scenario for one or more controllers, figures and metrics."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from ...contract.errors import InputError
from . import options as opt
from . import values
from .tables import BELOW_GROUND_NOTE, columns, metrics_table

DEFAULT_WIND_SEED = 1


def register(sub, names) -> None:
    s = opt.command(
        sub,
        "simulate",
        "run the paper's Section 4 scenario, write figures and metrics",
        "Run the paper's Section 4 scenario (take-off, hover, landing; with and without crosswind) with "
        "each controller and write the figures (PNG), metrics.json per run and metrics.csv into --out. "
        "--gains NAME=FILE adds a run of NAME with the gains of FILE (labelled with the file), so that "
        "tuned gains are overlaid on the design's; a bare --gains FILE replaces the gains of every "
        "controller run (each must be an ADRC variant); --gain NAME=VALUE sets one gain of every run "
        "that has it.",
    )
    s.add_argument(
        "--controller",
        "--controllers",
        dest="controller",
        action="append",
        type=values.controller_list(names),
        metavar="NAME[,NAME...]",
        help="controllers (comma-separated or repeated; default: adrc,smc); "
        f"one of {', '.join(names or ['(see generated/manifest.json)'])}",
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--wind-seed",
        type=values.integer(0),
        default=None,
        help=f"crosswind seed (default: both no wind and seed {DEFAULT_WIND_SEED})",
    )
    g.add_argument("--no-wind", action="store_true", help="only the run without wind")
    s.add_argument("--out", default="results", metavar="DIR", help="output directory (default results/)")
    opt.add_parameters(s)
    opt.add_gains(
        s,
        "gains file (as `pvtol tune` writes it) for every controller run; NAME=FILE (repeatable): "
        "an added run of controller NAME with the gains of FILE, e.g. --gains adrc=tuned.toml",
    )
    opt.add_json(s, "the metrics of every run and their provenance")
    opt.add_progress(s, "none")
    opt.add_scenario(s)
    opt.add_implementation(s)
    s.set_defaults(func=run)


def _variants(args, controllers) -> list:
    """(controller, gains file or None) of each run: ``--controller`` and ``--gains``.

    A bare ``--gains FILE`` is for every controller of ``--controller`` (each must take a gains file);
    each ``--gains NAME=FILE`` adds a variant: NAME with those gains, besides the controllers as designed.
    """
    from ...core.generated import default_generated
    from ...studies.tuning.gains_file import takes_gains_file

    items = opt.gains_items(args)
    bare = [path for name, path in items if name is None]
    if len(bare) > 1:
        raise InputError(
            f"--gains FILE is given {len(bare)} times without NAME=: give each file to its controller, "
            f"e.g. --gains adrc={bare[0]}"
        )
    if bare:
        if len(bare) < len(items):
            raise InputError(
                f"--gains {bare[0]} (for every controller) and --gains NAME=FILE together: give every file as NAME=FILE"
            )
        cannot = [c for c in controllers if not takes_gains_file(default_generated(), c)]
        if cannot:
            raise InputError(
                f"--gains {bare[0]}: a gains file without NAME= is for every controller run "
                f"({', '.join(controllers)}), and {', '.join(cannot)} takes no gains file (only the "
                f"ADRC variants do); give it to one controller with --gains NAME=FILE, e.g. "
                f"--gains adrc={bare[0]}"
            )
        return [(c, bare[0]) for c in controllers]
    return [(c, None) for c in controllers] + list(items)


def variant_name(controller, path) -> str:
    """How a run is named in tables: 'adrc', or 'adrc (tuned.toml)' with a gains file."""
    return controller if path is None else f"{controller} ({Path(path).name})"


def variant_directory(controller, path) -> str:
    """A run's directory under ``--out``: 'adrc', or 'adrc_gains_tuned' for a gains file tuned.toml."""
    return controller if path is None else f"{controller}_gains_{Path(path).stem}"


def run(args) -> int:
    from ...core.gains import gain_vector
    from ...core.generated import default_generated
    from ...studies.analysis import provenance, provenance_line
    from ...studies.simulation import simulate
    from ..figures import label, write_figures

    controllers = list(dict.fromkeys(c for group in (args.controller or [["adrc", "smc"]]) for c in group))
    winds = [None] if args.no_wind else ([args.wind_seed] if args.wind_seed is not None else [None, DEFAULT_WIND_SEED])
    out = Path(args.out)
    opt.check_directory("--out", out)
    gen = default_generated()
    for c in controllers:
        gen.controller(c)  # unknown controllers fail before any run
    opt.check_gain_values(args, controllers, gen)  # before any file is read
    variants = _variants(args, controllers)
    names = [variant_name(c, path) for c, path in variants]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise InputError(f"--gains: the run {n!r} is given twice")
    overrides = [opt.gains(args, c, path, gen, among=controllers) for c, path in variants]  # bad files fail here
    labels = [label(c, None if path is None else Path(path).name) for c, path in variants]
    scenario, implementation = opt.study_options(args, "simulate")  # bad flags fail before any run
    rows, provs = [], []
    for seed in winds:
        tag = "no-wind" if seed is None else f"wind-seed-{seed}"
        results = []
        for (c, path), name, override in zip(variants, names, overrides):
            r = simulate(
                c,
                wind_seed=seed,
                scenario=scenario,
                implementation=implementation,
                gains_override=override,
                **opt.plant_and_model(args),
            )
            results.append(r)
            prov = provenance(
                gen, c, r.parameters, r.model_parameters, gain_vector(gen, c, r.model_parameters, override), path
            )
            prov["variant"] = name
            prov["implementation"] = r.implementation.as_dict()
            prov["scenario"] = r.scenario.as_dict()
            if seed == winds[0]:
                provs.append(prov)
            d = out / tag / variant_directory(c, path)
            d.mkdir(parents=True, exist_ok=True)
            (d / "metrics.json").write_text(json.dumps({**r.metrics, "provenance": prov}, indent=2) + "\n")
            rows.append({"controller": c, "variant": name, "gains": path or "design.toml", "wind": tag, **r.metrics})
            if r.divergence:
                print(f"{name} ({tag}): {r.divergence}", file=sys.stderr)
        write_figures(results, out / tag, f" ({tag})", labels=labels)
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns(rows) + ["manifest_sha256"])
        w.writeheader()
        w.writerows({**r, "manifest_sha256": gen.manifest["manifest_sha256"]} for r in rows)
    if args.json:
        print(json.dumps({"runs": rows, "provenance": provs, "out": str(out)}, indent=2))
        return 0
    print(metrics_table([{k: v for k, v in r.items() if k not in ("controller", "gains")} for r in rows]))
    print(BELOW_GROUND_NOTE)
    if not implementation.ideal:
        print(f"implementation: {implementation.describe()}")
    print(provenance_line(provs))
    print(f"\nfigures and metrics written to {out}/")
    return 0

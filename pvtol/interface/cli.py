"""The pvtol command line: simulate, analyze, margins, montecarlo, map, convergence, tune, sweep, sweep-plot.

Conventions of every command: ``--out`` is a directory (a single file is named
for what it is: ``--csv``, ``--gains-out``, ``--json-out``); ``--json`` prints
the result as JSON on stdout instead of text; ``--no-progress`` turns off the
progress output, which is otherwise on stderr only when stderr is a terminal
(bars) or always (tune's iteration lines). Bad input ends with a message on
stderr and exit status 2, never a traceback;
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

from ..contract.assumptions import DISCRETIZATIONS
from ..core import implementation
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


class _Deprecated(argparse.Action):
    """An old spelling of an option: stores into the new one's dest, with a deprecation message on stderr."""

    def __init__(self, option_strings, dest, new=None, **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"pvtol: warning: {option_string} is deprecated; use {self.new}", file=sys.stderr)
        setattr(namespace, self.dest, True if self.nargs == 0 else values)
        setattr(namespace, f"{self.dest}_option", option_string)


def _spelling(args, dest: str, option: str) -> str:
    """The option's spelling as given (an old, deprecated one included), for messages."""
    return getattr(args, f"{dest}_option", None) or option


def _gains_items(args) -> list:
    """(controller or None, path) of each ``--gains [NAME=]FILE``; NAME only where it is a controller's name."""
    names = set(_controller_choices() or ())
    out = []
    for text in getattr(args, "gains", None) or ():
        name, sep, path = text.partition("=")
        if sep and name in names and path:
            out.append((name, path))
        elif sep and not path and name in names:
            raise ValueError(f"--gains {text!r}: expected NAME=FILE, e.g. --gains {name}=tuned.toml")
        else:
            out.append((None, text))
    return out


def _gains_file(args, controller):
    """The gains file of ``--gains`` for a command of one ``controller`` (None without the option)."""
    items = _gains_items(args)
    if len(items) > 1:
        raise ValueError(f"--gains is given {len(items)} times; this command runs one controller: give one file")
    if not items:
        return None
    name, path = items[0]
    if name is not None and name != controller:
        raise ValueError(f"--gains {name}={path}: this command runs {controller} (--controller), not {name}")
    return path


def _gains(args, controller):
    """``gains_override`` of ``--gains [NAME=]FILE`` for ``controller`` (None without the option)."""
    path = _gains_file(args, controller)
    if path is None:
        return None
    from ..studies.tuning import load_gains

    return load_gains(path, controller)


def _variants(args, controllers) -> list:
    """(controller, gains file or None) of each run of ``simulate``: ``--controller`` and ``--gains``.

    A bare ``--gains FILE`` is for every controller of ``--controller`` (each must take a gains file);
    each ``--gains NAME=FILE`` adds a variant: NAME with those gains, besides the controllers as designed.
    """
    items = _gains_items(args)
    bare = [path for name, path in items if name is None]
    if len(bare) > 1:
        raise ValueError(f"--gains FILE is given {len(bare)} times without NAME=: give each file to its controller, "
                         f"e.g. --gains adrc={bare[0]}")
    if bare:
        if len(bare) < len(items):
            raise ValueError(f"--gains {bare[0]} (for every controller) and --gains NAME=FILE together: "
                             f"give every file as NAME=FILE")
        from ..studies.tuning.gains_file import takes_gains_file

        cannot = [c for c in controllers if not takes_gains_file(default_generated(), c)]
        if cannot:
            raise ValueError(f"--gains {bare[0]}: a gains file without NAME= is for every controller run "
                             f"({', '.join(controllers)}), and {', '.join(cannot)} takes no gains file (only the "
                             f"ADRC variants do); give it to one controller with --gains NAME=FILE, e.g. "
                             f"--gains adrc={bare[0]}")
        return [(c, bare[0]) for c in controllers]
    return [(c, None) for c in controllers] + list(items)


def _variant_name(controller, path) -> str:
    """How a run is named in tables: 'adrc', or 'adrc (tuned.toml)' with a gains file."""
    return controller if path is None else f"{controller} ({Path(path).name})"


def _variant_directory(controller, path) -> str:
    """A run's directory under ``--out``: 'adrc', or 'adrc_gains_tuned' for a gains file tuned.toml."""
    return controller if path is None else f"{controller}_gains_{Path(path).stem}"


def _controller_list(names):
    """An argparse type: a controller, or several separated by commas, each one of ``names``."""

    def parse(text):
        out = [c.strip() for c in text.split(",")]
        for c in out:
            if names is not None and c not in names:
                raise argparse.ArgumentTypeError(f"invalid choice: {c!r} (choose from {', '.join(names)})")
        return out

    return parse


#: the flag of each implementation keyword (pvtol.core.implementation.KEYWORDS)
IMPLEMENTATION_FLAGS = {"sample_period": "--sample-period", "discretization": "--discretization", "delay": "--delay",
                        "noise": "--noise", "quantization": "--quantization", "actuator_lag": "--actuator-lag",
                        "limits": "--limit"}


def _number_at_least(minimum: float, what: str, strict=False, allow_inf=False):
    """An argparse type: a float >= minimum (> with ``strict``), finite unless ``allow_inf``."""

    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: {what}") from None
        if v != v or (not allow_inf and v in (float("inf"), float("-inf"))) or (v <= minimum if strict else
                                                                                 v < minimum):
            raise argparse.ArgumentTypeError(f"{text!r}; allowed: {what}")
        return v

    return parse


def _lag(text):
    """``--actuator-lag``: one tau >= 0 for both inputs, or TAU_U1,TAU_U2."""
    parts = text.split(",")
    if len(parts) not in (1, 2):
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: one tau >= 0 (s) for both inputs, or TAU_U1,TAU_U2")
    one = _number_at_least(0.0, "one tau >= 0 (s) for both inputs, or TAU_U1,TAU_U2")
    values = [one(p) for p in parts]
    return values[0] if len(values) == 1 else tuple(values)


class _NamedValues(argparse.Action):
    """A repeatable ``--flag NAME=VALUE`` into a dict {NAME: VALUE}: NAME one of ``names``, VALUE by ``value``."""

    def __init__(self, option_strings, dest, names=(), value=None, **kw):
        self.names, self.value = tuple(names), value
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, text, option_string=None):
        name, sep, raw = text.partition("=")
        if not sep or not name or not raw:
            raise argparse.ArgumentError(self, f"{text!r}: expected NAME=VALUE, NAME one of {', '.join(self.names)}")
        if name not in self.names:
            raise argparse.ArgumentError(self, f"unknown name {name!r}; allowed: {', '.join(self.names)}")
        try:
            v = self.value(raw)
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentError(self, f"{name}={exc}") from None
        given = dict(getattr(namespace, self.dest, None) or {})
        if name in given:
            raise argparse.ArgumentError(self, f"{name} is given twice")
        given[name] = v
        setattr(namespace, self.dest, given)


def _add_measurement_options(g, where=""):
    """--noise, --quantization and --limit (pvtol.core.implementation) on ``g``; ``where`` opens their help."""
    channels = ", ".join(implementation.CHANNELS)
    g.add_argument("--noise", action=_NamedValues, names=implementation.CHANNELS,
                   value=_number_at_least(0.0, "a standard deviation >= 0 (m or rad)"), default=None,
                   metavar="NAME=STD", help=f"{where}white Gaussian noise on a measured channel ({channels}); repeatable")
    g.add_argument("--quantization", action=_NamedValues, names=implementation.CHANNELS,
                   value=_number_at_least(0.0, "a step >= 0 (m or rad)"), default=None,
                   metavar="NAME=STEP", help=f"{where}quantization step of a measured channel ({channels}); repeatable")
    g.add_argument("--limit", action=_NamedValues, names=implementation.LIMIT_KEYS,
                   value=_number_at_least(float("-inf"), "a number (inf: no limit)", allow_inf=True), default=None,
                   metavar="NAME=VALUE", help=f"{where}an actuator limit ({', '.join(implementation.LIMIT_KEYS)}; the "
                   "rate limits need a lag); repeatable")


def _add_implementation_options(parser):
    """The implementation model's flags (pvtol.core.implementation), one group, the same on every command."""
    g = parser.add_argument_group(
        "implementation model", "how the controller runs on the vehicle (pvtol.core.implementation); default: "
        "[implementation] of design.toml, the continuous (ideal) loop. --delay, --noise, --quantization, "
        "--actuator-lag and --limit need --sample-period.")
    _add_timing_options(g, "sample period of the controller (s), a multiple of dt",
                        "discretization of the observers (default forward-euler)")
    g.add_argument("--actuator-lag", type=_lag, default=None, metavar="TAU[,TAU_U2]",
                   help="first-order lag of the actuators (s): one value for both inputs, or U1,U2")
    _add_measurement_options(g)
    parser.set_defaults(implementation_parser=parser)


def _add_timing_options(g, period_help: str, discretization_help: str, required: bool = False) -> None:
    """--sample-period, --discretization and --delay (pvtol.core.implementation) on ``g``, the same syntax on every
    command that takes them (simulate's group, map, export)."""
    g.add_argument("--sample-period", type=_number_at_least(0.0, "a number > 0 (s), a multiple of dt", strict=True),
                   default=None, required=required, metavar="T_S", help=period_help)
    g.add_argument("--discretization", choices=implementation.DISCRETIZATIONS, default=None, help=discretization_help)
    g.add_argument("--delay", type=_number_at_least(0.0, "a number in [0, T_s] (s), a multiple of dt"), default=None,
                   metavar="SECONDS", help="computation delay in [0, T_s] (s), a multiple of dt")


def _implementation(args, dt=None) -> dict:
    """The implementation keywords of the flags (only those given), checked by ``implementation.resolve`` at
    ``dt`` (default design.toml's): a bad combination is an argparse error naming the flag (exit status 2)."""
    kw = {key: getattr(args, "limit" if key == "limits" else key) for key in implementation.KEYWORDS}
    kw = {key: v for key, v in kw.items() if v is not None}
    if kw and dt is not False:
        gen = default_generated()
        step = gen.design["simulation"]["dt"] if dt is None else dt
        from ..studies.simulation import check_lag

        try:
            check_lag(implementation.resolve(gen.design, step, **kw), step)
        except ValueError as exc:
            text = str(exc)
            key = next((k for k in implementation.KEYWORDS if text.startswith(k)), None)
            flag = IMPLEMENTATION_FLAGS.get(key)
            args.implementation_parser.error(f"argument {flag}: {text}" if flag else text)
    return kw


def _progress(args):
    """``progress=`` of the studies: False with ``--no-progress``, else None (on when stderr is a terminal)."""
    return False if args.no_progress else None


def cmd_simulate(args) -> int:
    from ..studies.analysis import provenance, provenance_line
    from ..studies.simulation import simulate
    from .figures import label, write_figures
    from ..core.gains import gain_vector
    from ..studies.tuning import load_gains

    controllers = list(dict.fromkeys(c for group in (args.controller or [["adrc", "smc"]]) for c in group))
    winds = [None] if args.no_wind else ([args.wind_seed] if args.wind_seed is not None else [None, DEFAULT_WIND_SEED])
    out = Path(args.out)
    _check_directory("--out", out)
    gen = default_generated()
    for c in controllers:
        gen.controller(c)  # unknown controllers fail before any run
    variants = _variants(args, controllers)
    names = [_variant_name(c, path) for c, path in variants]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ValueError(f"--gains: the run {n!r} is given twice")
    overrides = [None if path is None else load_gains(path, c) for c, path in variants]  # bad files fail here
    labels = [label(c, None if path is None else Path(path).name) for c, path in variants]
    plant_and_model = _plant_and_model(args)  # and bad --parameter, --model-parameter options
    impl = _implementation(args, args.dt)  # and bad implementation flags, before any run
    rows, provs = [], []
    for seed in winds:
        tag = "no-wind" if seed is None else f"wind-seed-{seed}"
        results = []
        for (c, path), name, override in zip(variants, names, overrides):
            r = simulate(c, wind_seed=seed, theta0=args.theta0, dt=args.dt, horizon=args.horizon,
                               gains_override=override, **plant_and_model, **impl)
            results.append(r)
            prov = provenance(gen, c, r.parameters, r.model_parameters,
                              gain_vector(gen, c, r.model_parameters, override), path)
            prov["variant"] = name
            if r.implementation is not None:
                prov["implementation"] = r.implementation
            if seed == winds[0]:
                provs.append(prov)
            d = out / tag / _variant_directory(c, path)
            d.mkdir(parents=True, exist_ok=True)
            (d / "metrics.json").write_text(json.dumps({**r.metrics, "provenance": prov}, indent=2) + "\n")
            rows.append({"controller": c, "variant": name, "gains": path or "design.toml", "wind": tag, **r.metrics})
            if r.divergence:
                print(f"{name} ({tag}): {r.divergence}", file=sys.stderr)
        write_figures(results, out / tag, f" ({tag})", labels=labels)
    with open(out / "metrics.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_columns(rows) + ["manifest_sha256"])
        w.writeheader()
        w.writerows({**r, "manifest_sha256": gen.manifest["manifest_sha256"]} for r in rows)
    if args.json:
        print(json.dumps({"runs": rows, "provenance": provs, "out": str(out)}, indent=2))
        return 0
    print(_table([{k: v for k, v in r.items() if k not in ("controller", "gains")} for r in rows]))
    print(provenance_line(provs))
    print(f"\nfigures and metrics written to {out}/")
    return 0


def cmd_analyze(args) -> int:
    from ..studies.analysis import analyze, provenance_line

    if args.margins:
        return cmd_margins(args)
    if args.out:
        raise ValueError("--out DIR is for the margins' plots: `pvtol margins --out DIR` (or analyze --margins)")
    path = _gains_file(args, args.controller)
    res = analyze(args.controller, gains_override=_gains(args, args.controller),
                        **_plant_and_model(args))
    res["provenance"]["gains_file"] = path
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"{res['controller']}: {res['method']}")
        print(provenance_line(res["provenance"]))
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


def cmd_margins(args) -> int:
    from ..studies.analysis import provenance, provenance_line
    from ..core.gains import gain_vector
    from ..studies.margins import margins, not_applicable
    from ..core.validation import resolve_model_parameters, resolve_parameters

    why = not_applicable(args.controller)
    if why:
        print(f"pvtol: {why}", file=sys.stderr)
        return 2
    if args.out:
        _check_directory("--out", Path(args.out))
    override, pm_args = _gains(args, args.controller), _plant_and_model(args)
    res = margins(args.controller, gains_override=override, **pm_args)
    gen = default_generated()
    p = resolve_parameters(gen, pm_args["parameters"])
    pm = resolve_model_parameters(gen, pm_args["model_parameters"], p)
    prov = provenance(gen, args.controller, p, pm, gain_vector(gen, args.controller, pm, override),
                      _gains_file(args, args.controller))
    if args.json:
        print(json.dumps({**res.to_dict(), "provenance": prov}, indent=2))
    else:
        print(f"{res.controller}: loops broken one at a time at hover, the others closed")
        print(provenance_line(prov))
        print(res.table())
    if args.out:
        paths = res.plot(args.out)
        print(f"Bode and Nyquist plots: {len(paths)} files written to {args.out}/", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_montecarlo(args) -> int:
    from ..studies.monte_carlo import montecarlo

    opt = _spelling(args, "csv", "--csv")
    if args.csv:  # checked before the runs, not after them
        out = Path(args.csv)
        if out.is_dir():
            raise ValueError(f"{opt} {out}: is a directory; give the path of a CSV file")
        _check_directory(opt, out.parent, f"{opt} {out}")
    impl = _implementation(args)
    res = montecarlo(args.controller, runs=args.runs, seed=args.seed, threads=args.threads,
                     gains_override=_gains(args, args.controller),
                     progress=_progress(args), math="exact" if args.exact else "fast",
                     **_plant_and_model(args, distributions=True), **impl)
    text = sys.stderr if args.json else sys.stdout
    if args.json:
        print(json.dumps({"controller": res.controller, "runs": len(res.runs["diverged"]), "seed": res.seed,
                          "drawn": list(res.parameters), "math": res.math, "summary": res.summary,
                          "gains_file": _gains_file(args, args.controller),
                          **({"implementation": res.implementation} if res.implementation is not None else {})},
                         indent=2, default=float))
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
                w.writerow([i, *(repr(float(res.parameters[k][i])) for k in drawn),
                            *(repr(float(res.runs[k][i])) for k in keys)])
        print(f"per-run {'parameters and ' if drawn else ''}indices written to {out}", file=text)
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

    if isinstance(args.json, str):  # the old `--json FILE`: the whole result into FILE
        print(f"pvtol: warning: --json FILE is deprecated; use --json-out FILE (--json alone prints the result as "
              f"JSON on stdout)", file=sys.stderr)
        if args.json_out:
            raise ValueError("--json FILE and --json-out FILE together: give --json-out FILE only")
        args.json_out, args.json = args.json, False
    outs = [(o, Path(p)) for o, p in ((_spelling(args, "gains_out", "--gains-out"), args.gains_out),
                                      ("--plot", args.plot), ("--json-out", args.json_out)) if p]
    for option, path in outs:  # checked before the (long) run, and nothing is written on bad input
        if path.is_dir():
            raise ValueError(f"{option} {path}: is a directory; give a file path")
        _check_directory(option, path.parent, f"{path}")
    impl = _implementation(args)
    if impl.get("discretization", "forward-euler") != "forward-euler":
        args.implementation_parser.error(f"argument --discretization: {impl['discretization']!r}: tune differentiates "
                                         "the discrete observer of 'forward-euler' only; allowed: forward-euler")
    res = tune(args.controller, gains=args.gain, seeds=args.seeds, box=_box(args.box), sigma=args.sigma,
               seed=args.seed, max_iter=args.max_iter, heldout_runs=args.heldout_runs, progress=not args.no_progress,
               threads=args.threads, start=_gains(args, args.controller), **impl)
    for _, path in outs:
        path.parent.mkdir(parents=True, exist_ok=True)
    res.save(args.gains_out)
    if args.plot:
        res.plot(args.plot)
    if args.json_out:
        write_text_atomic(args.json_out, json.dumps(res.to_dict(), indent=1) + "\n")
    if args.json:
        print(json.dumps(res.to_dict(), indent=1))
        print(f"gains written to {args.gains_out}", file=sys.stderr)
        return 0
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
    print(f"gains written to {args.gains_out}")
    return 0


def cmd_sweep(args) -> int:
    from ..studies.sweeps import SweepError, read_sweep, sweep

    if args.example:
        if args.spec or args.out or args.plot:
            raise ValueError("--example takes no spec, --out or --plot: `pvtol sweep --example > spec.toml`")
        from ..studies.sweeps.spec import EXAMPLE_SPEC

        sys.stdout.write(EXAMPLE_SPEC.read_text())
        return 0
    if args.plot:
        print("pvtol: warning: `pvtol sweep --plot DIR` is deprecated; use `pvtol sweep-plot DIR`", file=sys.stderr)
        if args.spec or args.out or args.scheduler or args.workers:
            raise ValueError("--plot DIR takes no spec, --out, --scheduler or --workers: "
                             "`pvtol sweep-plot DIR` draws the sweep in DIR")
        args.directory = args.plot
        return cmd_sweep_plot(args)
    if not args.spec or not args.out:
        raise ValueError("expected `pvtol sweep SPEC.toml --out DIR` (`pvtol sweep --example > SPEC.toml` writes an "
                         "example spec; `pvtol sweep-plot DIR` draws a sweep)")
    impl = _implementation(args, dt=False)  # checked with the spec's dt, per point, by pvtol.sweep
    try:
        res = sweep(args.spec, args.out, scheduler=args.scheduler, workers=args.workers,
                    progress=_progress(args), **({"implementation": impl} if impl else {}))
    except SweepError as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
        return 2
    summary = read_sweep(res.directory, summary=True)
    print(f"{res.tasks} tasks ({res.skipped} already written, skipped), {res.runs} runs of {len(summary)} points; "
          f"{res.runs_done} runs now in {res.elapsed:.1f} s"
          + (f" ({res.runs_per_s:.0f} runs/s on {len(res.workers)} worker(s))" if res.runs_done else ""))
    print(f"runs: {res.directory / 'runs'}/ (Parquet), per-point summary: {res.directory / 'summary.parquet'}")
    return 0


def cmd_sweep_plot(args) -> int:
    from .sweep_plot import plot_sweep

    paths = plot_sweep(args.directory)
    print(f"{len(paths)} figures written to {paths[0].parent}/" if paths else "no figures: no index to draw")
    return 0


def cmd_convergence(args) -> int:
    from ..studies.convergence import dt_convergence, format_table

    opt = _spelling(args, "csv", "--csv")
    if args.csv:
        _check_directory(opt, Path(args.csv).parent, f"{opt} {args.csv}")
    controllers = None if not args.controller else list(dict.fromkeys(c for g in args.controller for c in g))
    rows = dt_convergence(controllers)
    if args.json:
        print(json.dumps(rows, indent=2, default=float))
    else:
        print(format_table(rows))
    if args.csv:
        out = Path(args.csv)
        with open(out, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=_columns(rows))
            w.writeheader()
            w.writerows(rows)
        print(f"table written to {out}", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_vehicle(args) -> int:
    from ..studies import vehicle
    from .figures import chattering_figure

    out = Path(args.out)
    _check_directory("--out", out)
    out.mkdir(parents=True, exist_ok=True)
    rows = vehicle.flight_computer_study(runs=args.runs, seed=args.seed, threads=args.threads,
                                         progress=not args.no_progress)
    chatter = vehicle.chattering_study(seed=args.seed)
    bandwidth = vehicle.bandwidth_study(seeds=args.bandwidth_seeds, seed=args.seed)
    text = vehicle.render(rows, chatter, bandwidth)
    (out / "vehicle.md").write_text(text)
    with open(out / "vehicle.json", "w") as fh:
        json.dump({"monte_carlo": [r.__dict__ for r in rows], "chattering": chatter, "bandwidth": bandwidth}, fh,
                  indent=2, default=float)
    fig = chattering_figure(out / "smc_chattering.png", seed=args.seed)
    print(text)
    print(f"written: {out / 'vehicle.md'}, {out / 'vehicle.json'}, {fig}")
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
                        progress=_progress(args) if args.index is not None else False, **_map_implementation(args))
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
    for name, rows in res.boundaries.items():
        for b in rows:
            at = "".join(f" at {k} = {v:.6g}" for k, v in b["at"].items())
            if b["stable_throughout"]:
                print(f"largest stable {name}{at}: stable over the whole range (up to {res.axes[name].max():.6g})")
            elif b["value"] is None:
                print(f"largest stable {name}{at}: unstable at the range's first value {res.axes[name][0]:.6g}")
            else:
                print(f"largest stable {name}{at}: {b['value']:.6g} (bisected)")
    print("written: " + ", ".join(str(p) for p in paths))
    return 0


def _map_implementation(args) -> dict:
    """The implementation keywords of `pvtol map` (None where not given: design.toml's)."""
    return {"sample_period": args.sample_period, "delay": args.delay, "discretization": args.discretization,
            "actuator_lag": args.actuator_lag, "noise": args.noise, "quantization": args.quantization,
            "limits": args.limit, "dt": args.dt}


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


def _tunable_choices():
    """The controllers ``tune`` takes (pvtol.studies.tuning.tune.tunable_controllers), or None as ``_controller_choices``."""
    try:
        from ..studies.tuning.tune import tunable_controllers

        return tunable_controllers(default_generated())
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return None


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pvtol")
    except PackageNotFoundError:
        return "unknown (not installed)"


GAINS_HELP = ("gains file (as `pvtol tune` writes it: design.toml's loop tables), for the ADRC variants; "
              "NAME=FILE names the controller")


def _add_gains_option(parser, help=GAINS_HELP):
    parser.add_argument("--gains", action="append", default=None, metavar="[NAME=]FILE", help=help)


def _add_json_option(parser, what="the result"):
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON on stdout instead of text")


def _add_progress_option(parser, what="progress bar"):
    parser.add_argument("--no-progress", action="store_true",
                        help=f"no {what} (by default on stderr when it is a terminal)")


def _command(sub, name, summary, description=None):
    """A subcommand with its one-line help (the list of `pvtol --help`) and a description (its own --help)."""
    return sub.add_parser(name, help=summary, description=description or summary[0].upper() + summary[1:] + ".")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pvtol", description="PVTOL with an inverted pendular load: ADRC vs sliding mode")
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = _controller_choices()
    s = _command(sub, "simulate", "run the paper's Section 4 scenario, write figures and metrics",
                 "Run the paper's Section 4 scenario (take-off, hover, landing; with and without crosswind) with "
                 "each controller and write the figures (PNG), metrics.json per run and metrics.csv into --out. "
                 "--gains NAME=FILE adds a run of NAME with the gains of FILE (labelled with the file), so that "
                 "tuned gains are overlaid on the design's; a bare --gains FILE replaces the gains of every "
                 "controller run (each must be an ADRC variant).")
    s.add_argument("--controller", "--controllers", dest="controller", action="append", type=_controller_list(names),
                   metavar="NAME[,NAME...]", help="controllers (comma-separated or repeated; default: adrc,smc); "
                   f"one of {', '.join(names or ['(see generated/manifest.json)'])}")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--wind-seed", type=_int_at_least(0), default=None,
                   help=f"crosswind seed (default: both no wind and seed {DEFAULT_WIND_SEED})")
    g.add_argument("--no-wind", action="store_true", help="only the run without wind")
    s.add_argument("--theta0", type=float, default=None, help=f"initial pendulum angle (rad), {_design_default('theta0')}")
    s.add_argument("--dt", type=float, default=None, help=f"RK4 step (s), {_design_default('dt')}; refused where RK4 "
                   "is unstable for the closed loop's eigenvalues at hover")
    s.add_argument("--horizon", type=float, default=None, help=f"final time (s), {_design_default('horizon')}")
    s.add_argument("--out", default="results", metavar="DIR", help="output directory (default results/)")
    _add_parameter_options(s)
    _add_gains_option(s, "gains file (as `pvtol tune` writes it) for every controller run; NAME=FILE (repeatable): "
                         "an added run of controller NAME with the gains of FILE, e.g. --gains adrc=tuned.toml")
    _add_json_option(s, "the metrics of every run and their provenance")
    _add_implementation_options(s)
    s.set_defaults(func=cmd_simulate)
    a = _command(sub, "analyze", "closed-loop eigenvalues at hover",
                 "The eigenvalues of the closed loop linearized at its hover equilibrium (for the sliding-mode laws: "
                 "of the equivalent-control dynamics on the sliding surfaces), with the manifest's hashes, the "
                 "parameter values and the gains they ran on.")
    a.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    _add_json_option(a)
    a.add_argument("--margins", action="store_true", help="the loop margins instead (as `pvtol margins`)")
    a.add_argument("--out", default=None, metavar="DIR", help="with --margins: directory for the Bode and Nyquist PNGs")
    _add_parameter_options(a)
    _add_gains_option(a)
    a.set_defaults(func=cmd_analyze)
    mg = _command(sub, "margins", "gain, phase, delay and disk margins of each loop at hover (python-control)",
                  "Break each loop of an ADRC variant at hover, one at a time with the others closed, and give its "
                  "gain, phase, delay and disk margins and the Nyquist count (python-control); --out DIR writes "
                  "Bode and Nyquist plots. The sliding-mode laws have no linearization: no margins.")
    mg.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    _add_json_option(mg)
    mg.add_argument("--out", default=None, metavar="DIR", help="directory for the Bode and Nyquist PNGs")
    _add_parameter_options(mg)
    _add_gains_option(mg)
    mg.set_defaults(func=cmd_margins)
    m = _command(sub, "montecarlo", "indices over many crosswind realisations (compiled, all cores)",
                 "The Section 4 scenario over many crosswind realisations (and, optionally, plant parameters drawn "
                 "per run), in the compiled kernels on every core: statistics of every index, the diverged runs "
                 "apart; --csv FILE writes the per-run values.")
    m.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    m.add_argument("--runs", type=_int_at_least(1), default=1000, help="number of runs (default 1000)")
    m.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of the batch (default 0)")
    m.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads (default: every core)")
    m.add_argument("--csv", default=None, metavar="FILE", help="CSV file for the per-run indices")
    m.add_argument("--out", dest="csv", action=_Deprecated, new="--csv FILE", metavar="FILE",
                   help=argparse.SUPPRESS)  # deprecated spelling of --csv
    _add_progress_option(m)
    _add_json_option(m, "the summary")
    _add_parameter_options(m, distributions=True)
    _add_gains_option(m)
    m.add_argument("--exact", action="store_true",
                   help="scalar libm in every lane: run i is bit for bit `simulate` with its seed (slower)")
    _add_implementation_options(m)
    m.set_defaults(func=cmd_montecarlo)
    w = _command(sub, "sweep", "a grid of gains and parameters, many wind seeds per point, on Dask",
                 "Run a sweep spec (TOML: controllers, axes of parameters and gains, wind seeds per point) on a "
                 "Dask cluster (a local one by default) and write its runs as a Parquet dataset into "
                 "--out DIR/<fingerprint>/; the same command again resumes. `pvtol sweep --example` prints a "
                 "commented example spec; `pvtol sweep-plot DIR` draws the result. The implementation flags set "
                 "keys of the spec's [implementation] table for every point (its axes still apply over them).")
    w.add_argument("spec", nargs="?", help="the sweep spec (TOML; `pvtol sweep --example` prints one)")
    w.add_argument("--out", default=None, metavar="DIR", help="output directory (the same command again resumes)")
    w.add_argument("--example", action="store_true", help="print a commented example spec on stdout and exit")
    w.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a Dask scheduler, e.g. tcp://host:8786 (default: a local cluster on this machine)")
    w.add_argument("--workers", type=_int_at_least(1), default=None,
                   help="worker processes of the local cluster (default: one per core); with --scheduler, "
                        "wait for this many")
    _add_progress_option(w)
    w.add_argument("--plot", default=None, metavar="DIR", help="deprecated: use `pvtol sweep-plot DIR`")
    _add_implementation_options(w)
    w.set_defaults(func=cmd_sweep)
    wp = _command(sub, "sweep-plot", "heatmaps and distributions of a sweep (PNG)",
                  "Draw the heatmaps (per controller and index over the sweep's axes) and the distributions of a "
                  "sweep written by `pvtol sweep SPEC --out DIR`: the PNGs go to DIR/<fingerprint>/plots/, in the "
                  "directory of the last sweep run into DIR (as `pvtol sweep` printed it).")
    wp.add_argument("directory", metavar="DIR", help="the --out DIR of `pvtol sweep` (or its <fingerprint>/ directory)")
    wp.set_defaults(func=cmd_sweep_plot)
    mp = _command(sub, "map", "stability map: spectral abscissa at hover (or a nonlinear index) over a grid",
                  "The spectral abscissa at hover over a grid of one or two parameters or gains (the plant, the "
                  "controller's model, or both), or with --index a nonlinear index of crosswind runs per point; "
                  "writes a CSV, a JSON and a PNG into --out.")
    mp.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    mp.add_argument("--axis", action="append", required=True, metavar="NAME=LO:HI:N",
                    help="a parameter, a gain, an implementation axis (sample_period, delay, actuator_lag; "
                         "nonlinear maps also noise_std_<channel>), or theta0 (nonlinear maps), and its values: "
                         "LO:HI:N or V1,V2,...; once or twice")
    mp.add_argument("--vary", choices=("both", "plant", "model"), default=None,
                    help="what the parameter axes move: plant and model together (default), the plant only "
                         "(controller at its design), or the controller's model only")
    mp.add_argument("--log", action="append", metavar="NAME", help="draw this axis on a log scale")
    mp.add_argument("--index", default=None,
                    help="nonlinear map: 'diverged' (fraction of runs) or an index (mean over completed runs) "
                         "of --runs crosswind runs of the 30 s scenario per point")
    mp.add_argument("--runs", type=_int_at_least(1), default=None, help="crosswind runs per point (with --index)")
    mp.add_argument("--seed", type=_int_at_least(0), default=0, help="wind seed of every point (default 0)")
    _add_progress_option(mp, "progress line (nonlinear maps)")
    _add_timing_options(mp, "the sampled-data loop's period (s): the map of its equivalent abscissa log(rho)/T_s; "
                            "also an --axis (sample_period, delay, actuator_lag)",
                        "of the observers (default design.toml's)")
    mp.add_argument("--actuator-lag", type=_lag, default=None, metavar="TAU[,TAU_U2]",
                    help="first-order lag (s): one value for both inputs, or U1,U2")
    mp.add_argument("--dt", type=_number_at_least(0.0, "a step > 0 (s)", strict=True), default=None, metavar="S",
                    help="nonlinear maps: the RK4 step of the runs (default design.toml's)")
    _add_measurement_options(mp, "nonlinear maps (a noise std is also an --axis noise_std_<channel>): ")
    mp.add_argument("--out", default="results/maps", metavar="DIR", help="output directory (default results/maps)")
    _add_gains_option(mp, "gains file (pvtol tune's output) for the gains not on an axis; default design.toml's")
    _add_parameter_options(mp)
    mp.set_defaults(func=cmd_map)
    tunable = _tunable_choices()
    t = _command(sub, "tune", "tune ADRC gains by exact gradients through the compiled closed loop",
                 "Tune the loop gains of an ADRC variant: minimize the weighted 30 s indices over crosswind seeds "
                 "(and a box of plants) by exact gradients through the compiled closed loop, with the spectral "
                 "abscissa at hover <= -sigma as a constraint; write the gains file (--gains-out), then check "
                 "start and result on held-out runs.")
    t.add_argument("--controller", default="adrc", choices=tunable,
                   help="the controller to tune (default adrc); the sliding-mode laws are not differentiable")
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
    t.add_argument("--gains-out", default="tuned.toml", metavar="FILE", help="gains file to write (default tuned.toml)")
    t.add_argument("--out", dest="gains_out", action=_Deprecated, new="--gains-out FILE", metavar="FILE",
                   help=argparse.SUPPRESS)  # deprecated spelling
    t.add_argument("--plot", default=None, metavar="FILE", help="PNG of convergence and held-out indices")
    t.add_argument("--json", nargs="?", const=True, default=False, metavar="FILE",
                   help="print the whole result as JSON on stdout instead of text (`--json FILE`, deprecated: "
                        "use --json-out FILE)")
    t.add_argument("--json-out", default=None, metavar="FILE", help="JSON file with the whole result")
    _add_progress_option(t, "iteration lines on stderr (shown by default)")
    t.add_argument("--quiet", dest="no_progress", action=_Deprecated, nargs=0, new="--no-progress",
                   help=argparse.SUPPRESS)  # deprecated spelling
    _add_gains_option(t, "starting gains (a gains file; default design.toml's)")
    _add_implementation_options(t)
    t.set_defaults(func=cmd_tune)
    x = _command(sub, "export", "the sampled controller as a self-contained C99 library (flight code)",
                 "Write the sampled controller as C99 flight code into --out: pvtol_<c>.h and pvtol_<c>.c (no heap, "
                 "no global state, <math.h> only; init, step, reset), an interface document pvtol_<c>.md, a "
                 "minimal flight loop example_<c>.c and pvtol_<c>.json. In double precision its step computes "
                 "what `pvtol simulate` computes at the samples, bit for bit (docs/implementing.md).")
    x.add_argument("--controller", default="adrc", choices=names, help="controller (default adrc)")
    _add_timing_options(x, "sample period (s) of the defaults; a multiple of the RK4 step dt",
                        "the discrete observer (zoh: init computes its matrix exponentials in C; "
                        "docs/implementing.md); default design.toml's", required=True)
    x.add_argument("--precision", choices=("double", "single"), default="double", help="real type (default double)")
    x.add_argument("--out", required=True, metavar="DIR", help="output directory")
    x.add_argument("--gains", default=None, metavar="FILE", help="gains file (as `pvtol tune` writes it) for the "
                   "defaults; default design.toml's")
    x.add_argument("--model-parameter", action="append", metavar="NAME=VALUE", default=None,
                   help="a parameter of the controller's model (a number); repeatable; default assumptions.toml's")
    x.set_defaults(func=cmd_export)
    v = _command(sub, "convergence", "every index of every controller at dt = 0.01, 0.005, 0.0025",
                 "Every index of every controller at dt = 0.01, 0.005 and 0.0025 s, with and without wind, and "
                 "which rankings of the controllers hold across dt.")
    v.add_argument("--controller", "--controllers", dest="controller", action="append", type=_controller_list(names),
                   metavar="NAME[,NAME...]", help="controllers (comma-separated or repeated; default: every one)")
    v.add_argument("--csv", default=None, metavar="FILE", help="CSV file for the table")
    v.add_argument("--out", dest="csv", action=_Deprecated, new="--csv FILE", metavar="FILE",
                   help=argparse.SUPPRESS)  # deprecated spelling of --csv
    _add_json_option(v, "the table")
    v.set_defaults(func=cmd_convergence)
    vh = _command(sub, "vehicle", "the scenario as a flight computer runs it: rates, noise, motors, limits",
                  "Section 4 for adrc and smc sampled at 100, 200 and 500 Hz, with sensor noise, motor lags and "
                  "limits (pvtol.studies.vehicle), against the ideal loop; the sampled sign law's chattering; "
                  "the cost of observer bandwidth under noise. Tables in OUT/vehicle.md.")
    vh.add_argument("--runs", type=_int_at_least(1), default=100, help="Monte Carlo runs a configuration")
    vh.add_argument("--seed", type=_int_at_least(0), default=1, help="seed of the crosswind (and noise) streams")
    vh.add_argument("--bandwidth-seeds", type=_int_at_least(1), default=8,
                    help="crosswind seeds a point of the bandwidth study")
    vh.add_argument("--threads", type=_int_at_least(1), default=None, help="worker threads")
    vh.add_argument("--no-progress", action="store_true", help="no progress bar")
    vh.add_argument("--out", default="results/vehicle", metavar="DIR", help="output directory (default results/vehicle)")
    vh.set_defaults(func=cmd_vehicle)
    return ap


def cmd_export(args) -> int:
    """`pvtol export`: the flight code of one controller (pvtol.export)."""
    from ..core.generated import default_generated
    from ..engines.flight_code import export
    from ..studies.tuning import load_gains

    gen = default_generated()
    override = None if args.gains is None else load_gains(args.gains, args.controller, gen)
    pm = _numbers("--model-parameter", _parameters("--model-parameter", args.model_parameter))
    exp = export(args.controller, args.sample_period, args.out, discretization=args.discretization,
                 delay=args.delay, precision=args.precision, gains_override=override, model_parameters=pm,
                 generated=gen)
    print(f"wrote {', '.join(str(p) for p in exp.files.values())}")
    return 0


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

"""The options that many commands share, and the objects they build: a Scenario, an Implementation, the gains.

Every command that runs a scenario takes ``--dt``, ``--horizon``, ``--theta0``; every
command of the implementation model its flags (``--sample-period`` ... ``--limit``); every
command that takes gains ``--gains [NAME=]FILE`` and ``--gain NAME=VALUE``. The flags of a
command build one ``pvtol.Scenario`` and one ``pvtol.Implementation``
(``study_options``), through the same checks as the Python API (pvtol.core.options); a
refused value ends the command with the flag's name and exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ...contract.errors import InputError
from ...core import implementation as implementation_model
from ...core.defaults import controller_names
from ...core.deprecation import deprecated
from ...core.generated import GeneratedMismatchError, default_generated
from . import values

#: the flag of each field of the scenario and of the implementation
FLAGS = {
    "dt": "--dt",
    "horizon": "--horizon",
    "theta0": "--theta0",
    "sample_period": "--sample-period",
    "discretization": "--discretization",
    "delay": "--delay",
    "noise": "--noise",
    "quantization": "--quantization",
    "actuator_lag": "--actuator-lag",
    "limits": "--limit",
    "observer_input": "--observer-input",
    "observer_start": "--observer-start",
    "estimator": "--estimator",
    "controller_limits": "--controller-limit",
    "controller_actuator_lag": "--controller-lag",
    "actuators": "--actuators",
    "mixer": "--mixer",
}
#: the implementation model's flags (pvtol.core.implementation.KEYWORDS)
IMPLEMENTATION_FLAGS = {k: FLAGS[k] for k in implementation_model.KEYWORDS}


def design_default(table: str, key: str) -> str:
    """Help text for a default: its value in the manifest of the generated/ in use, and where it lives."""
    where = f"[{table}] {key} of derive/design.toml"
    try:
        return f"default {default_generated().design[table][key]:g}, {where}"
    except (GeneratedMismatchError, OSError, ValueError, KeyError, TypeError):
        return f"default: {where}"


def controller_choices():
    """The manifest's controllers, or None when generated/ cannot be read (the command then says why)."""
    try:
        return controller_names()
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return None


def parameter_choices():
    """The manifest's parameter names, or None when generated/ cannot be read."""
    try:
        return default_generated().parameter_names()
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return None


class Deprecated(argparse.Action):
    """An old spelling of an option: stores into the new one's dest, and says so (pvtol.core.deprecation)."""

    def __init__(self, option_strings, dest, new=None, **kw):
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values_, option_string=None):
        deprecated(option_string, self.new)
        setattr(namespace, self.dest, True if self.nargs == 0 else values_)
        setattr(namespace, f"{self.dest}_option", option_string)


def spelling(args, dest: str, option: str) -> str:
    """The option's spelling as given (an old, deprecated one included), for messages."""
    return getattr(args, f"{dest}_option", None) or option


def check_directory(option: str, path: Path, label: str | None = None) -> None:
    """ValueError unless ``path`` is a directory or can be created (its nearest existing ancestor is one)."""
    for a in (path, *path.parents):
        if a.exists():
            if not a.is_dir():
                what = "exists and is not a directory" if a == path and label is None else f"{a} is not a directory"
                raise InputError(f"{label or f'{option} {path}'}: {what}")
            return


def check_file(option: str, path) -> Path:
    """The path of an output file, checked before a long run: not a directory, its parent creatable."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} {path}: is a directory; give a file path")
    check_directory(option, path.parent, f"{option} {path}")
    return path


# -- the options ---------------------------------------------------------------------------------------------------
def add_controller(parser, names, default="adrc", choices=None):
    parser.add_argument(
        "--controller",
        default=default,
        choices=choices if choices is not None else names,
        help=f"controller (default {default})",
    )


def add_json(parser, what="the result"):
    parser.add_argument("--json", action="store_true", help=f"print {what} as JSON on stdout instead of text")


#: what --no-progress turns off, by the kind of progress a command shows
PROGRESS = {
    "bar": "no progress bar (otherwise one on stderr when stderr is a terminal)",
    "lines": "no iteration lines (otherwise on stderr, whether or not it is a terminal)",
    "points": "no line per grid point of a nonlinear map (otherwise on stderr when it is a terminal)",
    "none": "accepted for uniformity: this command shows no progress",
}


def add_progress(parser, kind="bar"):
    """``--no-progress``, on every command (``PROGRESS``: what it turns off there)."""
    parser.add_argument("--no-progress", action="store_true", help=PROGRESS[kind])


def progress(args):
    """``progress=`` of the studies: False with ``--no-progress``, else None (on when stderr is a terminal)."""
    return False if args.no_progress else None


def add_scenario(parser, keys=("dt", "horizon", "theta0"), dt_help=None):
    """The scenario's flags (pvtol.Scenario): ``--dt``, ``--horizon``, ``--theta0``; ``dt_help`` replaces
    ``--dt``'s text where the command's study has its own step."""
    g = parser.add_argument_group(
        "scenario", "what the vehicle flies through (pvtol.Scenario); defaults: [simulation] of design.toml"
    )
    helps = {
        "dt": (
            "S",
            "the RK4 step (s), "
            + design_default("simulation", "dt")
            + "; refused where RK4 is unstable for the closed loop at hover",
        ),
        "horizon": ("S", "the final time (s), a multiple of dt, " + design_default("simulation", "horizon")),
        "theta0": ("RAD", "the pendulum's initial angle (rad), " + design_default("simulation", "theta0")),
    }
    if dt_help is not None:
        helps["dt"] = ("S", dt_help)
    for key in keys:
        metavar, text = helps[key]
        g.add_argument(
            FLAGS[key],
            dest=key,
            type=values.number("a number" + (" > 0 (s)" if key != "theta0" else " (rad)"), None),
            default=None,
            metavar=metavar,
            help=text,
        )
    parser.set_defaults(scenario_keys=tuple(keys), options_parser=parser)


def add_implementation(parser, keys=implementation_model.KEYWORDS, period_required=False, period_help=None, note=""):
    """The implementation model's flags (pvtol.Implementation), in one group, the same syntax on every command."""
    g = parser.add_argument_group(
        "implementation model",
        "how the controller runs on the vehicle (pvtol.Implementation); default: "
        "[implementation] of design.toml, the continuous (ideal) loop. --delay, --noise, --quantization and --limit "
        "need --sample-period." + (" " + note if note else ""),
    )
    channels = ", ".join(implementation_model.CHANNELS)
    if "sample_period" in keys:
        g.add_argument(
            "--sample-period",
            dest="sample_period",
            default=None,
            required=period_required,
            type=values.number("a number > 0 (s)", 0.0, strict=True),
            metavar="T_S",
            help=period_help or "the controller's sample period (s), a multiple of the RK4 step dt",
        )
    if "discretization" in keys:
        g.add_argument(
            "--discretization",
            choices=implementation_model.DISCRETIZATIONS,
            default=None,
            help="the discrete observers: forward-euler (default) or zoh (exact for their linear dynamics)",
        )
    if "delay" in keys:
        g.add_argument(
            "--delay",
            type=values.number("a number in [0, T_s] (s)", 0.0),
            default=None,
            metavar="S",
            help="computation delay in [0, T_s] (s), a multiple of dt",
        )
    if "actuator_lag" in keys:
        g.add_argument(
            "--actuator-lag",
            dest="actuator_lag",
            type=values.lag,
            default=None,
            metavar="TAU[,TAU_U2]",
            help="first-order lag of the actuators (s): one value for both inputs, or U1,U2",
        )
    if "noise" in keys:
        g.add_argument(
            "--noise",
            action=values.NamedValues,
            names=implementation_model.CHANNELS,
            value=values.number("a standard deviation >= 0 (m or rad)", 0.0),
            default=None,
            metavar="NAME=STD",
            help=f"white Gaussian noise, std per sample, on a measured channel ({channels}); repeatable",
        )
    if "quantization" in keys:
        g.add_argument(
            "--quantization",
            action=values.NamedValues,
            names=implementation_model.CHANNELS,
            value=values.number("a step >= 0 (m or rad)", 0.0),
            default=None,
            metavar="NAME=STEP",
            help=f"quantization step of a measured channel ({channels}); repeatable",
        )
    if "limits" in keys:
        g.add_argument(
            "--limit",
            dest="limits",
            action=values.NamedValues,
            names=implementation_model.LIMIT_KEYS,
            value=values.number("a number (inf: no limit)", allow_inf=True),
            default=None,
            metavar="NAME=VALUE",
            help="an actuator limit ("
            + ", ".join(implementation_model.LIMIT_KEYS)
            + "; N, N m, N/s, N m/s, N; the rate limits need a lag; f_max, a rotor's, needs --actuators rotors); "
            "repeatable",
        )
    for key, what in (
        (
            "actuators",
            "what drives the vehicle: box (the paper's u_1, u_2 with --limit's box) or rotors (f_1, f_2 in "
            "[0, f_max], --limit f_max=..., u_2 = a (f_2 - f_1), a the assumptions' [rotors] moment_arm)",
        ),
        (
            "mixer",
            "with rotors, what a command they cannot give gives up: attitude (keep u_2, the default), thrust "
            "(keep u_1) or clip (each rotor)",
        ),
        (
            "observer_input",
            "what the observers take as the plant's input: commanded (the paper) or applied (the "
            "command as the controller's actuator model says it arrives: clipped to the limits it knows, through its "
            "lag model)",
        ),
        (
            "observer_start",
            "zero (the paper) or measured: the observer states that estimate a measured output start "
            "at the first measurement (a bumpless start)",
        ),
        (
            "estimator",
            "predictive (the paper's loop sampled: u_k from the observers' prediction) or current (u_k "
            "from the observers corrected with the sample's measurement)",
        ),
    ):
        if key in keys:
            allowed = (implementation_model.PLANT_CHOICES | implementation_model.CHOICES)[key][0]
            g.add_argument(FLAGS[key], dest=key, choices=allowed, default=None, help=what)
    if "controller_limits" in keys:
        g.add_argument(
            "--controller-limit",
            dest="controller_limits",
            action=values.NamedValues,
            names=implementation_model.CONTROLLER_LIMIT_KEYS,
            value=values.number("a number (inf: no limit)", allow_inf=True),
            default=None,
            metavar="NAME=VALUE",
            help="a limit of the controller's actuator model ("
            + ", ".join(implementation_model.CONTROLLER_LIMIT_KEYS)
            + "; default the --limit ones); repeatable; needs --observer-input applied",
        )
    if "controller_actuator_lag" in keys:
        g.add_argument(
            "--controller-lag",
            dest="controller_actuator_lag",
            type=values.lag,
            default=None,
            metavar="TAU[,TAU_U2]",
            help="the controller's model of the actuators' lag (s), apart from --actuator-lag; needs "
            "--observer-input applied",
        )
    parser.set_defaults(implementation_keys=tuple(keys), options_parser=parser)


def shorthand(args) -> dict:
    """The scenario's and the implementation's fields given as flags (None where not given)."""
    keys = tuple(getattr(args, "scenario_keys", ())) + tuple(getattr(args, "implementation_keys", ()))
    return {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}


def study_options(args, where: str, simulated: bool = True) -> tuple:
    """(Scenario, Implementation) of the flags, checked by pvtol.core.options (a refused value: an argparse error
    naming the flag, exit status 2)."""
    from ...core.options import options

    given = shorthand(args)
    try:
        return options(default_generated(), None, None, given, where, simulated)
    except ValueError as exc:
        text = str(exc)
        key = next((k for k in FLAGS if text.startswith((f"{k} ", f"{k}[", f"{k}:", f"{k} ="))), None)
        flag = FLAGS.get(key)
        if "multiple of dt" in text and "dt" in getattr(args, "scenario_keys", ()):
            text += " (the RK4 step is --dt)"
        args.options_parser.error(f"argument {flag}: {text}" if flag else text)


def add_parameters(parser, distributions=False):
    """``--parameter NAME=VALUE`` (the plant's) and ``--model-parameter NAME=VALUE`` (the controller's model)."""
    names = parameter_choices()
    what = "a number" + (
        ", or a distribution uniform:LO:HI or normal:MEAN:STD (drawn per run)" if distributions else ""
    )
    parser.add_argument(
        "--parameter",
        dest="parameters",
        action=values.NamedValues,
        names=names,
        default=None,
        value=values.number_or_distribution if distributions else values.number("a number"),
        metavar="NAME=VALUE",
        help=f"a parameter of the true plant ({what}); repeatable; the others from assumptions.toml",
    )
    parser.add_argument(
        "--model-parameter",
        dest="model_parameters",
        action=values.NamedValues,
        names=names,
        value=values.number("a number"),
        default=None,
        metavar="NAME=VALUE",
        help="a parameter of the controller's model (a number); repeatable; default: the plant's "
        + ("nominal values" if distributions else "values"),
    )


def plant_and_model(args) -> dict:
    return {"parameters": args.parameters, "model_parameters": args.model_parameters}


GAINS_HELP = (
    "gains file (as `pvtol tune` writes it: design.toml's loop tables), for the ADRC variants; "
    "NAME=FILE names the controller"
)


def add_gains(parser, files_help=GAINS_HELP, gain_help=None):
    """``--gains [NAME=]FILE`` (a gains file) and ``--gain NAME=VALUE`` (one gain, repeatable, over the file)."""
    parser.add_argument("--gains", action="append", default=None, metavar="[NAME=]FILE", help=files_help)
    parser.add_argument(
        "--gain",
        dest="gain_values",
        action=values.NamedValues,
        default=None,
        value=values.number("a number"),
        metavar="NAME=VALUE",
        help=gain_help or "one gain (pvtol.gain_names), over the gains file and design.toml's; repeatable",
    )


def gains_items(args) -> list:
    """(controller or None, path) of each ``--gains [NAME=]FILE``; NAME only where it is a controller's name."""
    names = set(controller_choices() or ())
    out = []
    for text in getattr(args, "gains", None) or ():
        name, sep, path = text.partition("=")
        if sep and name in names and path:
            out.append((name, path))
        elif sep and not path and name in names:
            raise InputError(f"--gains {text!r}: expected NAME=FILE, e.g. --gains {name}=tuned.toml")
        else:
            out.append((None, text))
    return out


def gains_file(args, controller):
    """The gains file of ``--gains`` for a command of one ``controller`` (None without the option)."""
    items = gains_items(args)
    if len(items) > 1:
        raise InputError(f"--gains is given {len(items)} times; this command runs one controller: give one file")
    if not items:
        return None
    name, path = items[0]
    if name is not None and name != controller:
        raise InputError(f"--gains {name}={path}: this command runs {controller} (--controller), not {name}")
    return path


def gain_values(args, controller, gen=None) -> dict:
    """The ``--gain NAME=VALUE`` values that ``controller`` has (every name must be some controller's gain)."""
    given = getattr(args, "gain_values", None) or {}
    if not given:
        return {}
    gen = gen or default_generated()
    names = gen.controller(controller)["gain_names"]
    return {k: v for k, v in given.items() if k in names}


def check_gain_values(args, controllers, gen=None) -> None:
    """Refuse a ``--gain NAME=VALUE`` whose NAME no controller of the command has, naming the allowed ones."""
    given = getattr(args, "gain_values", None) or {}
    gen = gen or default_generated()
    allowed = sorted({n for c in controllers for n in gen.controller(c)["gain_names"]})
    unknown = [k for k in given if k not in allowed]
    if unknown:
        raise InputError(f"--gain {unknown[0]}: not a gain of {', '.join(controllers)}; allowed: {', '.join(allowed)}")


_FROM_ARGS = object()


def gains(args, controller, path=_FROM_ARGS, gen=None, among=None):
    """``gains_override`` for ``controller``: its gains file (``--gains``, or ``path``: a file, or None for
    design.toml's) with the ``--gain`` values it has over it. Every ``--gain`` must name a gain of one of
    ``among``, the command's controllers (default: ``controller`` alone)."""
    check_gain_values(args, [controller] if among is None else among, gen)
    path = gains_file(args, controller) if path is _FROM_ARGS else path
    over = {}
    if path is not None:
        from ...studies.tuning import load_gains

        over.update(load_gains(path, controller, gen))
    over.update(gain_values(args, controller, gen))
    return over or None


def command(sub, name, summary, description=None):
    """A subcommand with its one-line help (the list of `pvtol --help`) and a description (its own --help)."""
    return sub.add_parser(name, help=summary, description=description or summary[0].upper() + summary[1:] + ".")


def print_to(args):
    """Where a command's human text goes: stderr when stdout carries --json."""
    return sys.stderr if getattr(args, "json", False) else sys.stdout

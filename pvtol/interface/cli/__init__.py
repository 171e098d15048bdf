"""The pvtol command line: one module a command, the options they share, one parser per value form.

Commands: ``simulate``, ``analyze``, ``margins``, ``montecarlo``, ``map``, ``convergence``,
``tune``, ``sweep``, ``sweep-plot``, ``export``, ``vehicle`` (``pvtol --help`` lists them).
Conventions of every command: ``--out`` is a directory (a single file is named for what it
is: ``--csv``, ``--gains-out``, ``--json-out``); ``--json`` prints the result as JSON on
stdout instead of text; ``--no-progress`` turns off the progress output, which is otherwise
on stderr only when stderr is a terminal (bars) or always (tune's iteration lines). The
flags of a command build one ``pvtol.Scenario`` and one ``pvtol.Implementation``
(``options``). Bad input ends with one line on stderr and exit status 2, never a traceback;
a warning is one line too (``pvtol: warning: ...``). Any other exception is a bug and keeps
its traceback. The defaults of the scenario are those of design.toml (as written into the
manifest of the generated/ in use, ``$PVTOL_GENERATED`` or the package's).
"""

from __future__ import annotations

import argparse
import sys
import warnings

from ...contract.errors import InputError
from ...core.generated import GeneratedMismatchError
from ...engines.toolchain import CompilerUnavailable
from . import analyze, convergence, export, maps, margins, montecarlo, sil, simulate, sweep, tune, vehicle
from . import options as opt

#: the command modules, in the order of `pvtol --help`
COMMANDS = (simulate, analyze, margins, montecarlo, maps, convergence, tune, sweep, export, sil, vehicle)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pvtol")
    except PackageNotFoundError:
        return "unknown (not installed)"


def _tunable_choices():
    """The controllers ``tune`` takes (pvtol.studies.tuning.tune.tunable_controllers), or None without generated/."""
    try:
        from ...core.generated import default_generated
        from ...studies.tuning.tune import tunable_controllers

        return tunable_controllers(default_generated())
    except (GeneratedMismatchError, OSError, ValueError, KeyError):
        return None


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pvtol", description="PVTOL with an inverted pendular load: ADRC vs sliding mode")
    ap.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    names = opt.controller_choices()
    for module in COMMANDS:
        module.register(sub, _tunable_choices() if module is tune else names)
    return ap


def _one_line(message, category, filename, lineno, file=None, line=None):
    """warnings.showwarning of the command line: ``pvtol: warning: <message>``, no source line."""
    print(f"pvtol: warning: {message}", file=sys.stderr if file is None else file)


def main(argv=None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0; 1 where a command's result is a failure it reports (an infeasible tune, an
        analysis without eigenvalues); 2 after one line on stderr for bad input (pvtol's InputError,
        argparse's own), a generated/ that does not match, an unusable compiler or an output path
        that cannot be written; 130 on Ctrl-C. Any other exception propagates with its traceback:
        it is a bug.
    """
    shown = warnings.showwarning
    warnings.showwarning = _one_line
    try:
        try:
            args = build_parser().parse_args(argv)
            return args.func(args)
        except SystemExit as exc:  # argparse's own exit (--help, a bad option: status 2), or a parser.error
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except (InputError, GeneratedMismatchError, CompilerUnavailable) as exc:
        print(f"pvtol: error: {exc}", file=sys.stderr)
    except OSError as exc:
        print(f"pvtol: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("pvtol: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
    return 2


__all__ = ["COMMANDS", "build_parser", "main"]

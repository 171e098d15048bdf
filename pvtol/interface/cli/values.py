"""The value forms of the command line, one parser each: numbers, NAME=VALUE, ranges, lags, controller lists.

Each parser is an argparse ``type`` or ``Action``: a bad value ends the command with
argparse's one-line message naming the option and what is allowed (exit status 2).
"""

from __future__ import annotations

import argparse
import math

import numpy as np


def number(what: str, minimum: float | None = None, strict: bool = False, allow_inf: bool = False):
    """An argparse type: a float, >= minimum (> with ``strict``) where given, finite unless ``allow_inf``."""

    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: {what}") from None
        if (
            math.isnan(v)
            or (not allow_inf and math.isinf(v))
            or (minimum is not None and (v <= minimum if strict else v < minimum))
        ):
            raise argparse.ArgumentTypeError(f"{text!r}; allowed: {what}")
        return v

    return parse


def number_list(what: str, strict: bool = False, count: int | None = None):
    """An argparse type: comma-separated numbers > 0 (>= 0 without ``strict``), ``count`` of them where given."""
    one = number(what, 0.0, strict=strict)

    def parse(text):
        values = [one(p) for p in text.split(",")]
        if count is not None and len(values) != count:
            raise argparse.ArgumentTypeError(f"{text!r}: {len(values)} values; allowed: {what}")
        return values

    return parse


def integer(minimum: int):
    """An argparse type: an integer >= minimum."""

    def parse(text):
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be >= {minimum}")
        return v

    return parse


def lag(text):
    """``--actuator-lag``: one tau >= 0 (s) for both inputs, or TAU_U1,TAU_U2."""
    parts = text.split(",")
    if len(parts) not in (1, 2):
        raise argparse.ArgumentTypeError(f"{text!r}; allowed: one tau >= 0 (s) for both inputs, or TAU_U1,TAU_U2")
    one = number("one tau >= 0 (s) for both inputs, or TAU_U1,TAU_U2", 0.0)
    values = [one(p) for p in parts]
    return values[0] if len(values) == 1 else tuple(values)


def number_or_distribution(text):
    """A number, or a distribution DIST:A:B kept as text (pvtol.studies.distributions checks it)."""
    try:
        return float(text)
    except ValueError:
        if ":" not in text:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a number (nor a distribution uniform:LO:HI or normal:MEAN:STD)"
            ) from None
        return text


def grid_range(text):
    """NAME=LO:HI:N (N values from LO to HI) or NAME=V1,V2,... into (name, values)."""
    name, sep, spec = text.partition("=")
    if not sep or not name or not spec:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=LO:HI:N or NAME=V1,V2,...")
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            n = int(n)
            if n < 1:
                raise ValueError
            values = np.linspace(float(lo), float(hi), n)
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected NAME=LO:HI:N (N an integer >= 1) or NAME=V1,V2,..."
        ) from None
    return name, values


def interval(text):
    """NAME=LO:HI into (name, (lo, hi))."""
    name, sep, rng = text.partition("=")
    lo, sep2, hi = rng.partition(":")
    if not sep or not sep2 or not name:
        raise argparse.ArgumentTypeError(f"{text!r}: expected NAME=LO:HI, e.g. m_p=0.15:0.6")
    try:
        return name, (float(lo), float(hi))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: LO and HI must be numbers") from None


def controller_list(names):
    """An argparse type: a controller, or several separated by commas, each one of ``names`` (None: any)."""

    def parse(text):
        out = [c.strip() for c in text.split(",")]
        for c in out:
            if names is not None and c not in names:
                raise argparse.ArgumentTypeError(f"invalid choice: {c!r} (choose from {', '.join(names)})")
        return out

    return parse


class NamedValues(argparse.Action):
    """A repeatable ``--flag NAME=VALUE`` into a dict {NAME: VALUE}: NAME one of ``names`` (None: any name),
    VALUE parsed by ``value``; a name given twice is refused."""

    def __init__(self, option_strings, dest, names=None, value=None, **kw):
        self.names, self.value = (None if names is None else tuple(names)), value
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, text, option_string=None):
        name, sep, raw = text.partition("=")
        if not sep or not name or not raw:
            example = f", NAME one of {', '.join(self.names)}" if self.names else ""
            raise argparse.ArgumentError(self, f"{text!r}: expected NAME=VALUE{example}")
        if self.names is not None and name not in self.names:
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


class Pairs(argparse.Action):
    """A repeatable option whose values are (name, value) pairs of ``type`` into a dict; a name twice refused."""

    def __call__(self, parser, namespace, pair, option_string=None):
        name, value = pair
        given = dict(getattr(namespace, self.dest, None) or {})
        if name in given:
            raise argparse.ArgumentError(self, f"{name} is given twice")
        given[name] = value
        setattr(namespace, self.dest, given)

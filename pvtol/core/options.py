"""The studies' two option objects from their arguments: ``scenario=``, ``implementation=`` and the shorthand.

Every time-domain study takes ``scenario=`` (pvtol.core.scenario) and ``implementation=``
(pvtol.core.implementation), and, as a documented shorthand, their fields loose
(``dt=``, ``horizon=``, ``theta0=``; ``sample_period=``, ``noise=``, ...), which replace
those fields of the objects. This module is the one path from those arguments to the
two checked objects, so that the shorthand and the objects give the same thing and are
checked the same way.
"""

from __future__ import annotations

import functools

from . import implementation as implementation_mod
from . import scenario as scenario_mod

#: every keyword of the shorthand: the scenario's, then the implementation's
SHORTHAND = scenario_mod.KEYWORDS + implementation_mod.KEYWORDS


def split(shorthand: dict, where: str, allowed=SHORTHAND) -> tuple:
    """(scenario keywords, implementation keywords) of ``shorthand``, the None values left out.

    Raises
    ------
    TypeError
        For a keyword that is neither (as Python does for an unknown keyword), naming ``where`` and the
        allowed ones.
    """
    unknown = [k for k in shorthand if k not in allowed]
    if unknown:
        raise TypeError(
            f"{where}() got unexpected keyword argument(s) {', '.join(map(repr, unknown))}; its "
            f"shorthand keywords are {', '.join(allowed)} (or give scenario= and implementation=)"
        )
    scn = {k: v for k, v in shorthand.items() if k in scenario_mod.KEYWORDS and v is not None}
    impl = {k: v for k, v in shorthand.items() if k in implementation_mod.KEYWORDS and v is not None}
    return scn, impl


@functools.lru_cache(maxsize=16)  # each holds its design alive through its Generated
def _defaults(gen) -> tuple:
    scn = scenario_mod.resolve(gen.design)
    return scn, implementation_mod.resolve(gen.design, None, None, scn.dt)


def options(
    gen, scenario, implementation, shorthand: dict, where: str, simulated: bool = True, allowed=SHORTHAND
) -> tuple:
    """(Scenario, Implementation) of a study's arguments: resolved, checked, the implementation at the
    scenario's RK4 step where the study simulates (``simulated``).

    Parameters
    ----------
    gen : pvtol.Generated
        Its design gives the defaults.
    scenario : pvtol.Scenario or None
    implementation : pvtol.Implementation or None
    shorthand : dict
        The study's loose keywords (``split``).
    where : str
        The study's name, for messages.
    simulated : bool
        Whether the implementation must run in RK4 at the scenario's dt (``Implementation.at_step``).
    """
    if scenario is None and implementation is None and not shorthand and simulated:
        return _defaults(gen)
    try:
        key = (_frozen(dict(shorthand)), scenario, implementation, where, simulated, allowed)
        hash(key)
    except TypeError:  # an unhashable value (a list for a lag, say): checked afresh, not cached
        return _options(gen, scenario, implementation, shorthand, where, simulated, allowed)
    return _cached(gen, key)


def _frozen(value):
    """A hashable image of the shorthand's values, each tagged with its type (``_thawed`` gives them back)."""
    if isinstance(value, dict):
        return ("dict",) + tuple(sorted((k, _frozen(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return (type(value).__name__,) + tuple(_frozen(v) for v in value)
    return ("value", type(value).__name__, value)


@functools.lru_cache(maxsize=256)  # each holds its Generated alive; only checked results are cached
def _cached(gen, key) -> tuple:
    shorthand = _thawed(key[0])
    return _options(gen, key[1], key[2], shorthand, key[3], key[4], key[5])


def _thawed(frozen) -> dict:
    return {k: _value(v) for k, v in frozen[1:]}


def _value(v):
    tag = v[0]
    if tag == "dict":
        return {k: _value(x) for k, x in v[1:]}
    if tag in ("list", "tuple"):
        items = [_value(x) for x in v[1:]]
        return items if tag == "list" else tuple(items)
    return v[2]


def _options(gen, scenario, implementation, shorthand, where, simulated, allowed) -> tuple:
    scn_kw, impl_kw = split(shorthand, where, allowed)
    scn = scenario_mod.resolve(gen.design, scenario, scn_kw)
    impl = implementation_mod.resolve(gen.design, implementation, impl_kw, scn.dt if simulated else None)
    return scn, impl

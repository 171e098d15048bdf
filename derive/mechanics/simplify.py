"""Cheap, deterministic simplification for the trigonometric polynomials of this model.

``sympy.simplify`` is slow and its result depends on heuristics; the
expressions here are polynomials in sin and cos of the angles, rational in
the parameters, so expanding, removing sin^2 and factoring is enough.
"""

import sympy as sp

from . import symbols as s


def trig_normal(expr):
    """Expand, replace sin^n by sin^(n mod 2) (1 - cos^2)^(n div 2) for both angles, and factor."""
    e = sp.expand(expr)
    for a in (s.theta, s.alpha):
        sin = sp.sin(a)

        def is_even_power(x, sin=sin):
            return x.is_Pow and x.base == sin and x.exp.is_Integer and x.exp >= 2

        def reduce(x, sin=sin, a=a):
            n = int(x.exp)
            return (1 - sp.cos(a) ** 2) ** (n // 2) * sin ** (n % 2)

        e = sp.expand(e.replace(is_even_power, reduce))
    return sp.factor(e)


def is_zero(expr) -> bool:
    """True when ``expr`` is identically zero.

    The numerator of ``expr`` over a common denominator, with compound angles
    expanded, is a polynomial in the sines and cosines; it vanishes
    identically exactly when it does after removing sin^2 = 1 - cos^2.
    """
    numerator, _ = sp.fraction(sp.together(sp.expand(expr, trig=True)))
    return trig_normal(numerator) == 0

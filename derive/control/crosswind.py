"""The crosswind of Section 4 as a map from uniform numbers, by inversion of the CDF.

Section 4 draws d = scale * rand(), rand() "a random number in the interval
(-1, 1) with the Gaussian distribution": a standard normal w truncated to
(-1, 1). With Phi the standard normal CDF and u uniform on (0, 1),

    w = Phi^-1(Phi(-1) + u (Phi(1) - Phi(-1))) = Phi^-1(1/2 + q),
    q = (u - 1/2) erf(1/sqrt(2)),

has exactly that distribution. Since |q| < erf(1/sqrt(2))/2 < 0.425, only
the central branch of Wichura's Phi^-1 (Algorithm AS 241, PPND16, relative
error about 1e-16) is ever needed, so the map is one rational function of q:
branch-free and made of +, -, *, / only. Every path (the CasADi virtual
machine for ``pvtol.simulate``, the compiled Monte Carlo kernel, 4 runs per
SIMD lane group) evaluates the same operations in the same order, so the
wind of a seed is bit-for-bit the same on all of them.

A uniform u = j 2^-53 from numpy's ``Generator.random`` (0 <= u < 1) is
shifted by half a step, u + 2^-54, so it lies in the open interval (0, 1)
and w in the open interval (-1, 1).
"""

from __future__ import annotations

import sympy as sp

from ..emit import casadi_functions as emit

#: Wichura (1988), Algorithm AS 241, PPND16, |q| <= 0.425: Phi^-1(1/2 + q) = q A(r) / B(r), r = 0.180625 - q^2
AS241_A = (
    "3.3871328727963666080",
    "1.3314166789178437745e2",
    "1.9715909503065514427e3",
    "1.3731693765509461125e4",
    "4.5921953931549871457e4",
    "6.7265770927008700853e4",
    "3.3430575583588128105e4",
    "2.5090809287301226727e3",
)
AS241_B = (
    "1",
    "4.2313330701600911252e1",
    "6.8718700749205790830e2",
    "5.3941960214247511077e3",
    "2.1213794301586595867e4",
    "3.9307895800092710610e4",
    "2.8729085735721942674e4",
    "5.2264952788528545610e3",
)
AS241_R0 = "0.180625"  # 0.425^2
AS241_SUMMARY = (
    "$w = v\\,c\\,A(r)/B(r)$, $v = u - 1/2 + 2^{-54}$, $c = \\operatorname{erf}(1/\\sqrt2)$, "
    "$r = 0.180625 - c^2 v^2$, $A, B$ of degree 7, absolute error below $10^{-15}$ (tests/test_batch.py)"
)

#: half the spacing of numpy's uniform doubles: u + HALF_ULP lies in (0, 1)
HALF_ULP = sp.Rational(1, 2**54)


def _horner(coeffs, r):
    acc = sp.Rational(coeffs[-1])
    for c in reversed(coeffs[:-1]):
        acc = sp.Add(sp.Mul(acc, r, evaluate=False), sp.Rational(c), evaluate=False)
    return acc


def truncated_normal(u):
    """w = Phi^-1(Phi(-1) + (u + 2^-54) (Phi(1) - Phi(-1))) of a uniform u in [0, 1): the symbolic map.

    Written as w = v (c A(r)) / B(r) with v = u - 1/2 + 2^-54 (exact in
    doubles for every u = j 2^-53), c = Phi(1) - Phi(-1) = erf(1/sqrt(2)),
    r = 0.180625 - c^2 v^2, so that the only rounding before the rational
    function is that of c^2 v^2.
    """
    c = sp.erf(1 / sp.sqrt(2)).evalf(30)
    v = u + (HALF_ULP - sp.Rational(1, 2))
    r = sp.Rational(AS241_R0) - sp.Float(c**2, 30) * v**2
    return v * (sp.Float(c, 30) * _horner(AS241_A, r)) / _horner(AS241_B, r)


def spec() -> emit.FunctionSpec:
    """The generated function ``wind_from_uniform(u, scale) -> d``."""
    u = sp.symbols("u_x u_y u_alpha")
    scale = sp.symbols("scale_x scale_y scale_alpha")
    d = sp.Matrix([si * truncated_normal(ui) for ui, si in zip(u, scale)])
    return emit.FunctionSpec(
        "wind_from_uniform",
        "Crosswind of Section 4 from uniform numbers: d_i = scale_i w_i, w_i a standard normal truncated\n"
        "to (-1, 1), by inversion of its CDF (AS 241 central branch); see derive/control/crosswind.py.",
        "derive/control/crosswind.py",
        [
            ("u", list(u), "uniform numbers in [0, 1), one per wind component"),
            ("scale", list(scale), "(d_x, d_y, d_alpha) per unit w, design.toml [wind] scale"),
        ],
        [("d", d, "wind amplitudes (d_x, d_y, d_alpha)")],
    )

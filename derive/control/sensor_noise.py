"""Measurement noise of the sampled loop as a map from uniform numbers, by inversion of the normal CDF.

Each sample of the sampled-data loop adds white Gaussian noise to the measured
channels (x_v, y_v, alpha, theta): n_i = std_i w_i, w_i standard normal. As the
crosswind (crosswind.py), w is made from a uniform number u of numpy's
``Generator.random`` by a generated function, so that every path (the CasADi
virtual machine, the compiled kernels that draw u in C) gives the same bits:

    w = Phi^-1(u + 2^-54),

Phi^-1 by Wichura's Algorithm AS 241 (PPND16, relative error about 1e-16):
the central branch |q| <= 0.425 (q = p - 1/2) is the rational function of
crosswind.py; the tails use r = sqrt(-log(min(p, 1 - p))) and two rational
functions of r, for r <= 5 and beyond. u + 2^-54 lies in (0, 1), so w is finite
(|w| < 8.3). The branches are selected by if-else (each evaluated, one kept),
so the function has no data-dependent control flow.
"""

from __future__ import annotations

import sympy as sp

from . import crosswind
from ..emit import casadi_functions as emit

#: AS 241, PPND16: 0.425 < |q|, r = sqrt(-log(min(p, 1-p))) <= 5: C(r - 1.6) / D(r - 1.6)
AS241_C = ("1.42343711074968357734", "4.63033784615654529590", "5.76949722146069140550",
           "3.64784832476320460504", "1.27045825245236838258", "2.41780725177450611770e-1",
           "2.27238449892691845833e-2", "7.74545014278341407640e-4")
AS241_D = ("1", "2.05319162663775882187", "1.67638483018380384940", "6.89767334985100004550e-1",
           "1.48103976427480074590e-1", "1.51986665636164571966e-2", "5.47593808499534494600e-4",
           "1.05075007164441684324e-9")
#: r > 5: E(r - 5) / F(r - 5)
AS241_E = ("6.65790464350110377720", "5.46378491116411436990", "1.78482653991729133580",
           "2.96560571828504891230e-1", "2.65321895265761230930e-2", "1.24266094738807843860e-3",
           "2.71155556874348757815e-5", "2.01033439929228813265e-7")
AS241_F = ("1", "5.99832206555887937690e-1", "1.36929880922735805310e-1", "1.48753612908506148525e-2",
           "7.86869131145613259100e-4", "1.84631831751005468180e-5", "1.42151175831644588870e-7",
           "2.04426310338993978564e-15")

CHANNELS = ("x_v", "y_v", "alpha", "theta")


def standard_normal(u):
    """w = Phi^-1(u + 2^-54) of a uniform u in [0, 1) (AS 241, all three branches)."""
    h = crosswind._horner
    q = u + (crosswind.HALF_ULP - sp.Rational(1, 2))  # p - 1/2, exact in doubles for u = j 2^-53
    r0 = sp.Rational(crosswind.AS241_R0) - q**2
    central = q * h(crosswind.AS241_A, r0) / h(crosswind.AS241_B, r0)
    tail_p = sp.Min(q, -q) + sp.Rational(1, 2)  # min(p, 1 - p) = 1/2 - |q|
    r = sp.sqrt(-sp.log(tail_p))
    near = h(AS241_C, r - sp.Rational("1.6")) / h(AS241_D, r - sp.Rational("1.6"))
    far = h(AS241_E, r - 5) / h(AS241_F, r - 5)
    tail = sp.Piecewise((near, r <= 5), (far, True))
    signed = sp.Piecewise((-tail, q < 0), (tail, True))
    return sp.Piecewise((central, sp.Abs(q) <= sp.Rational("0.425")), (signed, True))


def spec() -> emit.FunctionSpec:
    """The generated function ``noise_from_uniform(u, std) -> n``."""
    u = sp.symbols("u_x u_y u_alpha u_theta")
    std = sp.symbols("std_x std_y std_alpha std_theta")
    n = sp.Matrix([si * standard_normal(ui) for ui, si in zip(u, std)])
    return emit.FunctionSpec(
        "noise_from_uniform",
        "Measurement noise of the sampled loop from uniform numbers: n_i = std_i w_i, w_i standard\n"
        "normal, by inversion of its CDF (AS 241); see derive/control/sensor_noise.py.",
        "derive/control/sensor_noise.py",
        [("u", list(u), "uniform numbers in [0, 1), one per channel (x_v, y_v, alpha, theta)"),
         ("std", list(std), "standard deviation of each channel (m, m, rad, rad)")],
        [("n", n, "noise added to (x_v, y_v, alpha, theta)")],
    )

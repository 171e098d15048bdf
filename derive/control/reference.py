"""Desired height y_d(t) of Section 4: MATLAB's gauss2mf times an amplitude.

gauss2mf(t, [sigma_1 c_1 sigma_2 c_2]) is exp(-(t - c_1)^2 / (2 sigma_1^2)) for
t < c_1, 1 on [c_1, c_2], and exp(-(t - c_2)^2 / (2 sigma_2^2)) for t > c_2
(for c_1 <= c_2): take-off around c_1, landing around c_2.
"""

import sympy as sp

from ..mechanics.symbols import t

sigma_1, c_1, sigma_2, c_2, amplitude = REFERENCE = sp.symbols("sigma_1 c_1 sigma_2 c_2 A_ref", real=True)
CODE_NAMES = {sigma_1: "sigma_1", c_1: "c_1", sigma_2: "sigma_2", c_2: "c_2", amplitude: "A_ref"}


def gauss2mf_piecewise(tt=t):
    """y_d(t) as MATLAB defines gauss2mf: a Piecewise of two Gaussian shoulders."""
    left = sp.exp(-((tt - c_1) ** 2) / (2 * sigma_1**2))
    right = sp.exp(-((tt - c_2) ** 2) / (2 * sigma_2**2))
    return amplitude * sp.Piecewise((left, tt < c_1), (right, tt > c_2), (1, True))


def gauss2mf(tt=t):
    """y_d(t) in the branch-free form used by the closed loops.

    For c_1 <= c_2 at most one of min(t - c_1, 0) and max(t - c_2, 0) is
    non-zero, so one exponential equals the Piecewise of
    ``gauss2mf_piecewise`` everywhere (tests check it); it costs one exp and
    no branch per evaluation instead of two exps behind an if-else.
    """
    lo = sp.Min(tt - c_1, 0)
    hi = sp.Max(tt - c_2, 0)
    return amplitude * sp.exp(-(lo**2) / (2 * sigma_1**2) - hi**2 / (2 * sigma_2**2))


def y_d():
    """(y_d, y_d') at time t."""
    yd = gauss2mf()
    # d/dt Min(t - c_1, 0)^2 = 2 Min(t - c_1, 0), and likewise for Max: written
    # out so that no Heaviside appears
    lo = sp.Min(t - c_1, 0)
    hi = sp.Max(t - c_2, 0)
    dyd = yd * (-lo / sigma_1**2 - hi / sigma_2**2)
    return yd, dyd

"""Desired height y_d(t) of Section 4: MATLAB's gauss2mf times an amplitude.

gauss2mf(t, [sigma_1 c_1 sigma_2 c_2]) is exp(-(t - c_1)^2 / (2 sigma_1^2)) for
t < c_1, 1 on [c_1, c_2], and exp(-(t - c_2)^2 / (2 sigma_2^2)) for t > c_2
(for c_1 <= c_2): take-off around c_1, landing around c_2.
"""

import sympy as sp

from .symbols import t

sigma_1, c_1, sigma_2, c_2, amplitude = REFERENCE = sp.symbols(
    "sigma_1 c_1 sigma_2 c_2 A_ref", real=True
)
CODE_NAMES = {sigma_1: "sigma_1", c_1: "c_1", sigma_2: "sigma_2", c_2: "c_2", amplitude: "A_ref"}


def gauss2mf(tt=t):
    """y_d(t) as a sympy Piecewise."""
    left = sp.exp(-((tt - c_1) ** 2) / (2 * sigma_1**2))
    right = sp.exp(-((tt - c_2) ** 2) / (2 * sigma_2**2))
    return amplitude * sp.Piecewise((left, tt < c_1), (right, tt > c_2), (1, True))


def y_d():
    """(y_d, y_d') at time t."""
    yd = gauss2mf()
    return yd, sp.diff(yd, t)

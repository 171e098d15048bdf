"""The height loop: tracking error (28)-(29), ESO (30), ADRC law (31).

e_y = y_d - y_1delta, so e_y'' = b_y r_1delta + D_y_d with b_y = -B_h[1] from
the derived height subsystem (26) (-1/(m_v + m_p)).
"""

import sympy as sp

from .adrc import adrc_law
from .eso import eso_dynamics
from .observer_gains import hurwitz_gains

STATE = sp.symbols(r"\hat{e}_{1y} \hat{e}_{2y} \hat{D}_{1y} \hat{D}_{2y}", real=True)
CODE = ["e1_y_hat", "e2_y_hat", "D1_y_hat", "D2_y_hat"]
GAINS = sp.symbols(r"k_{y1} k_{y2} \omega_{ny} \epsilon_y", real=True)
GAIN_CODE = ["k_y_1", "k_y_2", "omega_n_y", "epsilon_y"]


def input_gain(tangent):
    """b_y of (29), from (26)."""
    return -tangent.B_h[1, 0]


def law(tangent, e_1):
    """r_1delta of (31) for the measured error e_1 = y_d - y."""
    k_1, k_2, _, _ = GAINS
    return adrc_law(e_1, STATE[1], STATE[2], input_gain(tangent), k_1, k_2)


def observer(tangent, e_1, r_1delta_applied):
    """ESO (30) driven by the applied r_1delta."""
    _, _, wn, eps = GAINS
    b = input_gain(tangent)
    return eso_dynamics(list(STATE), e_1, b * r_1delta_applied, 2, hurwitz_gains(wn, eps, 2))

"""The alpha loop: tracking error (13)-(14), ESO (15), ADRC law (16).

e_alpha = alpha_d - alpha, so e_alpha'' = alpha_d'' - alpha'' = b_alpha u_2 + D_alpha_d
with b_alpha = -d(alpha'')/d(u_2) taken from the derived model (-1/i_v).
"""

import sympy as sp

from ..mechanics import symbols as s
from .adrc import adrc_law
from .eso import eso_dynamics
from .observer_gains import hurwitz_gains

#: ESO state (e_1alpha^, e_2alpha^, D_1alpha_d^, D_2alpha_d^)
STATE = sp.symbols(r"\hat{e}_{1\alpha} \hat{e}_{2\alpha} \hat{D}_{1\alpha} \hat{D}_{2\alpha}", real=True)
CODE = ["e1_alpha_hat", "e2_alpha_hat", "D1_alpha_hat", "D2_alpha_hat"]
GAINS = sp.symbols(r"k_{\alpha1} k_{\alpha2} \omega_{n\alpha} \epsilon_\alpha", real=True)
GAIN_CODE = ["k_alpha_1", "k_alpha_2", "omega_n_alpha", "epsilon_alpha"]


def input_gain(lag):
    """b_alpha of (14), from the derived alpha''."""
    return sp.simplify(-sp.diff(lag.qdd[2], s.u_2))


def law_and_observer(lag, alpha_d):
    """u_2 of (16) and the ESO right-hand side of (15).

    Returns
    -------
    u_2, eso_rhs, e_1, b_alpha
    """
    k_1, k_2, _, _ = GAINS
    b = input_gain(lag)
    e_1 = alpha_d - s.alpha
    u_2 = adrc_law(e_1, STATE[1], STATE[2], b, k_1, k_2)
    return u_2, observer(lag, e_1, u_2), e_1, b


def observer(lag, e_1, u_2):
    """ESO (15) driven by the measured error ``e_1`` and the input ``u_2`` (expressions or placeholders)."""
    _, _, wn, eps = GAINS
    return eso_dynamics(list(STATE), e_1, input_gain(lag) * u_2, 2, hurwitz_gains(wn, eps, 2))

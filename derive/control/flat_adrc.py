"""The horizontal-pendulum loop: flat output ADRC, (39)-(47).

From the flat output F = c_f X_hp and F'' = c_f A^2 X_hp (both functions of
the measured positions x and theta only), the cascaded observers (44)

    F_1^' = F_2^ + k_1 (F_1 - F_1^)          F_3^' = F_4^ + l_1 (F_3 - F_3^)
    F_2^' = F_3  + k_2 (F_1 - F_1^)          F_4^' = v_f + l_2 (F_3 - F_3^) + z_1^
                                             z_j^' = z_(j+1)^ + l_(j+2) (F_3 - F_3^), z_4^' = l_6 (...)

the law (46) v_f = -K (F_1, F_2^, F_3, F_4^) - z_1^, and r_2delta from v_f:

* ``printed``: (41), r_2delta = v_f / b_f, which leaves the model term
  a (F..F''') of (38) to the observer as part of zeta (40);
* ``inverse``: the flatness inverse (37) with F^(4) replaced by v_f,
  r_2delta = (v_f - a (F_1, F_2^, F_3, F_4^)) / b_f.

b_f = c_f A^3 B and a come from the symbolic stage (flat_output.py).
"""

import sympy as sp

from ..mechanics import symbols as s
from .eso import eso_dynamics
from .observer_gains import hurwitz_gains

STATE_F1 = sp.symbols(r"\hat{F}_1 \hat{F}_2", real=True)
STATE_F3 = sp.symbols(r"\hat{F}_3 \hat{F}_4 \hat{z}_1 \hat{z}_2 \hat{z}_3 \hat{z}_4", real=True)
CODE = ["F1_hat", "F2_hat", "F3_hat", "F4_hat", "z1_hat", "z2_hat", "z3_hat", "z4_hat"]
GAINS = sp.symbols(r"K_1 K_2 K_3 K_4 \omega_{nF1} \epsilon_{F1} \omega_{nF3} \epsilon_{F3}", real=True)
GAIN_CODE = ["K_1", "K_2", "K_3", "K_4", "omega_n_F1", "epsilon_F1", "omega_n_F3", "epsilon_F3"]
VARIANTS = ("inverse", "printed")


def measured_flat(tangent, flat):
    """(F_1, F_3) from the measured positions; checks they need no velocity."""
    A = tangent.A_hp
    rows = [flat.c_f, flat.c_f * A**2]
    for r in rows:
        if r[1] != 0 or r[3] != 0:
            raise AssertionError("F or F'' depends on a velocity: not measurable under Assumption 2")
    X = sp.Matrix([s.x_v, 0, s.theta, 0])
    return [sp.expand((r * X)[0]) for r in rows]


def true_flat(tangent, flat):
    """(F, F', F'', F''') of (35) from the full plant state (for observer errors)."""
    X = sp.Matrix([s.x_v, s.dx_v, s.theta, s.dtheta])
    return [sp.expand((flat.c_f * tangent.A_hp**i * X)[0]) for i in range(4)]


def law(tangent, flat, variant: str):
    """(v_f, r_2delta) of (46) and (41) or (37)."""
    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r}; allowed: {VARIANTS}")
    K = GAINS[:4]
    feedback = _feedback(tangent, flat)
    v_f = -sum(k * f for k, f in zip(K, feedback)) - STATE_F3[2]
    return v_f, _r_2(flat, variant, v_f, feedback)


def _feedback(tangent, flat):
    """(F_1, F_2^, F_3, F_4^): the flat output's derivatives the law and (37) read."""
    F_1, F_3 = measured_flat(tangent, flat)
    return [F_1, STATE_F1[1], F_3, STATE_F3[1]]


def _r_2(flat, variant, v_f, feedback):
    """r_2delta of (41) or (37) for the virtual input ``v_f``."""
    if variant == "printed":
        return v_f / flat.b_f
    return (v_f - sum(a * f for a, f in zip(flat.a, feedback))) / flat.b_f


def r_2_of(tangent, flat, variant: str, v_f):
    """r_2delta of (41) or (37) for the virtual input ``v_f`` (a placeholder), at the law's feedback."""
    return _r_2(flat, variant, v_f, _feedback(tangent, flat))


def input_slope(tangent, flat, variant: str):
    """d r_2delta / d v_f of (41) or (37): the flat loop's input gain 1 / b_f (the slope ``virtual_input`` inverts)."""
    v = sp.Dummy("v_f", real=True)
    return sp.diff(_r_2(flat, variant, v, _feedback(tangent, flat)), v)


def virtual_input(tangent, flat, variant: str, r_2):
    """The v_f that (41) or (37) turns into ``r_2``: the law's r_2delta solved for its v_f (affine in it).

    The observers' known input v_f of (44) as the flat loop's r_2delta is realized: ``r_2`` the r_2delta
    the actuators deliver (derive/control/sampled.py, the applied input)."""
    v = sp.Dummy("v_f", real=True)
    expr = _r_2(flat, variant, v, _feedback(tangent, flat))
    slope, offset = sp.diff(expr, v), expr.xreplace({v: 0})
    if sp.diff(expr, v, 2) != 0 or slope == 0 or slope.has(v):
        raise AssertionError(f"r_2delta of {variant} is not affine in v_f with a non-zero slope")
    return (r_2 - offset) / slope


def observer(tangent, flat, v_f, measured=None):
    """The cascaded observers (44), corrected as in the module docstring.

    ``measured`` is (F_1, F_3), default their values from the measured positions
    (``measured_flat``); the sampled loop passes placeholders for the values held over a period.
    """
    wn1, eps1, wn3, eps3 = GAINS[4:]
    F_1, F_3 = measured_flat(tangent, flat) if measured is None else measured
    rhs1 = eso_dynamics(list(STATE_F1), F_1, F_3, 2, hurwitz_gains(wn1, eps1, 1))
    rhs3 = eso_dynamics(list(STATE_F3), F_3, v_f, 2, hurwitz_gains(wn3, eps3, 3))
    return sp.Matrix.vstack(rhs1, rhs3)

"""Units of the model's parameters, the gains, the closed loops' signals and indices: the axis labels of every figure.

SI throughout. The model symbols' units are those of
``pvtol/contract/assumptions.py`` ``MODEL_SYMBOLS`` (the parenthesis of each
meaning), read from there. The inputs: u_1 = f_1 + f_2 is a force (N);
u_2 enters the generalized forces U of (2) as the force of the angle alpha,
so it is a torque (N m), with alpha'' = u_2 / i_v (7) and i_v = 1 kg m^2
(the paper's u_2 = f_2 - f_1 takes the propellers' lever arm as 1 m). The
flat output F = theta - x / l_p (36) is an angle (x / l_p is m / m): F_1 and
the observation error O_F1 are in rad, F_3 = F'' and O_F3 in rad/s^2. The
ADRC laws u = (-k_1 e_1 - k_2 e_2^ - D^) / b ((16), (31)) make k_1 a 1/s^2 and
k_2 a 1/s; the flat law (46) v_f = -K (F_1, F_2^, F_3, F_4^) with
F^(4) = v_f makes K_i a 1/s^(5-i); the LQR surfaces K_L1, K_L2 of (A4)-(A5)
weigh the states (y, y') and (alpha, alpha', x, x', theta, theta') into u_1
and u_2.
"""

from __future__ import annotations

from ..contract.assumptions import MODEL_SYMBOLS

#: the unit of a quantity without one (dampings, fractions)
NO_UNIT = "–"

UNITS = {
    **{
        name: meaning.rsplit("(", 1)[1].rstrip(")").replace("kg m^2", "kg·m²").replace("m/s^2", "m/s²")
        for name, (meaning, _) in MODEL_SYMBOLS.items()
    },
    # time, states
    "t": "s",
    "x_v": "m",
    "y_v": "m",
    "alpha": "rad",
    "theta": "rad",
    "dx_v": "m/s",
    "dy_v": "m/s",
    "dalpha": "rad/s",
    "dtheta": "rad/s",
    # inputs and the signals of the closed loops
    "u_1": "N",
    "u_2": "N·m",
    "y_d": "m",
    "e_y": "m",
    "alpha_d": "rad",
    "O_alpha": "rad",
    "O_y": "m",
    "O_F1": "rad",
    "O_F3": "rad/s²",
    "F_1": "rad",
    "F_3": "rad/s²",
    # integral indices over the horizon
    "int_alpha_sq": "rad²·s",
    "int_u1_sq": "N²·s",
    "int_u2_sq": "N²·m²·s",
    "ise_ey": "m²·s",
    "ise_e_alpha": "rad²·s",
    "hover_alpha_sq": "rad²·s",
    "hover_theta_sq": "rad²·s",
    # the ADRC gains (design.toml's loop tables, whose keys are these names)
    "k_alpha_1": "1/s²",
    "k_alpha_2": "1/s",
    "omega_n_alpha": "rad/s",
    "epsilon_alpha": NO_UNIT,
    "k_y_1": "1/s²",
    "k_y_2": "1/s",
    "omega_n_y": "rad/s",
    "epsilon_y": NO_UNIT,
    "K_1": "1/s⁴",
    "K_2": "1/s³",
    "K_3": "1/s²",
    "K_4": "1/s",
    "omega_n_F1": "rad/s",
    "epsilon_F1": NO_UNIT,
    "omega_n_F3": "rad/s",
    "epsilon_F3": NO_UNIT,
    "r1_min_fraction": NO_UNIT,
    # the reference y_d (gauss2mf) and the sliding mode
    "sigma_1": "s",
    "c_1": "s",
    "sigma_2": "s",
    "c_2": "s",
    "A_ref": "m",
    "v_1": "N",
    "v_2": "N·m",
    "K_L1_1": "N/m",
    "K_L1_2": "N·s/m",
    "K_L2_1": "N·m/rad",
    "K_L2_2": "N·m·s/rad",
    "K_L2_3": "N",
    "K_L2_4": "N·s",
    "K_L2_5": "N·m/rad",
    "K_L2_6": "N·m·s/rad",
    # the implementation model's and the scenario's axes
    "sample_period": "s",
    "delay": "s",
    "actuator_lag": "s",
    "dt": "s",
    "horizon": "s",
    "theta0": "rad",
    "noise_std_x_v": "m",
    "noise_std_y_v": "m",
    "noise_std_alpha": "rad",
    "noise_std_theta": "rad",
    # per-run results of a sweep or Monte Carlo
    "max_abs_x": "m",
    "max_abs_theta": "rad",
    "min_y": "m",
    "below_ground": NO_UNIT,
    "diverged": NO_UNIT,
    "settled": NO_UNIT,
    "unsettled_fraction": NO_UNIT,
    "diverged_fraction": NO_UNIT,
    "t_end": "s",
}


def unit(name: str) -> str | None:
    """The unit of ``name`` (a parameter, gain, signal or index); None where it is not known."""
    return UNITS.get(name)


def label(name: str, text: str | None = None) -> str:
    """An axis label: ``text`` (default ``name``) followed by the unit of ``name`` in parentheses, when known."""
    u = UNITS.get(name)
    text = name if text is None else text
    return text if u is None else f"{text} ({u})"

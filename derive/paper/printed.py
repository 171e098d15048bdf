"""The paper's printed equations, transcribed as printed, for the equations report.

Each entry gives the printed form (LaTeX, as in the paper), our *reading*
of it as a sympy expression (a typesetting glitch repaired where the intent
is unambiguous, said in ``glitch``), and the derived result it is compared
with. The comparison itself is computed by report.py: the reading either
equals the derivation, equals it in the opposite theta convention
(theta -> -theta), or differs. These transcriptions are the only place where
printed formulas appear; nothing here is used to build a generated function.

All readings are under the paper's assumptions i_p = 0, i_v = 1.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import sympy as sp

from ..mechanics import flat_output as fo
from ..mechanics import symbols as s

m_v, m_p, l_p, g = s.m_v, s.m_p, s.l_p, s.g
M = m_v + m_p
th, dth, al = s.theta, s.dtheta, s.alpha
r_1, r_2, u_1 = s.r_1, s.r_2, s.u_1
d_x, d_y = s.d_x, s.d_y
rho = sp.sqrt(r_1**2 + r_2**2)
F, dF, ddF, d3F, d4F = fo.F_SYMS
r2d = fo.r_2delta


@dataclass
class Printed:
    """One printed equation.

    Attributes
    ----------
    eq : str
        Equation number in the paper.
    what : str
        The quantity.
    printed : str
        The printed right-hand side (LaTeX).
    reading : sympy.Expr or Matrix
        The printed form as sympy, with ``glitch`` repaired.
    derived : callable
        ModelDerivation -> the derived counterpart.
    theta_odd : bool or callable
        For the theta -> -theta comparison: True if the quantity itself
        changes sign with theta (a theta acceleration), or a function that
        maps a derived matrix to the opposite convention.
    glitch : str
        Typesetting repairs made in ``reading``.
    note : str
        What the difference means.
    """

    eq: str
    what: str
    printed: str
    reading: object
    derived: Callable
    theta_odd: object = False
    glitch: str = ""
    note: str = ""


def _S(n, idx):
    """Sign matrix flipping the theta rows of an n-state linear model."""
    D = sp.eye(n)
    for i in idx:
        D[i, i] = -1
    return D


def flip_linear(idx_theta):
    def f(pair):
        A, B = pair
        S = _S(A.shape[0], idx_theta)
        return (S * A * S, S * B)

    return f


def _nd(md, i, name):  # u part of an acceleration (d = 0)
    return md.lagrangian.qdd[i].subs({s.d_x: 0, s.d_y: 0, s.d_alpha: 0})


#: (A3)'s A_Ltheta as printed, m read as m_v; state (alpha, alpha', x, x', theta, theta').
#: Also the "printed model" of the sliding-mode gain check (printed_gains.py).
A3_READING = sp.Matrix(
    [
        [0, 1, 0, 0, 0, 0],
        [0, 0, 0, 0, 0, 0],
        [0, 0, 0, 1, 0, 0],
        [-g * M / m_v, 0, 0, 0, g * M / m_v, 0],
        [0, 0, 0, 0, 0, 1],
        [-g * M / (l_p * m_v), 0, 0, 0, g * M / (l_p * m_v), 0],
    ]
)

ENTRIES = [
    Printed(
        "(1)",
        "Lagrangian L",
        r"\frac{-2gl_p m_p \cos\theta - 2g(m_v + m_p)y_v + (m_v + m_p)(\dot{x}_v^2 + \dot{y}_v^2)}{2}"
        r" + \frac{i_v \dot{\alpha}^2 - 2l_p m_p (\cos\theta\dot{x}_v + \sin\theta\dot{y}_v)\dot{\theta} + (i_p + l_p^2 m_p)\dot{\theta}^2}{2}",
        (-2 * g * l_p * m_p * sp.cos(th) - 2 * g * M * s.y_v + M * (s.dx_v**2 + s.dy_v**2)) / 2
        + (s.dalpha**2 - 2 * l_p * m_p * (sp.cos(th) * s.dx_v + sp.sin(th) * s.dy_v) * dth + (l_p**2 * m_p) * dth**2)
        / 2,
        lambda md: md.lagrangian.L,
        note="The Lagrangian follows from the printed kinematics; it fixes the sign convention used throughout.",
    ),
    Printed(
        "(4)",
        "x_v'' (d = 0)",
        r"\frac{-0.5u_1((2m_v + m_p)\sin(\alpha) + m_p \sin(\alpha) + 2\theta) + l_p m_v m_p \sin(\theta)\dot{\theta}^2}{m(m_v + m_p)}",
        (
            -sp.Rational(1, 2) * u_1 * ((2 * m_v + m_p) * sp.sin(al) + m_p * sp.sin(al + 2 * th))
            + l_p * m_v * m_p * sp.sin(th) * dth**2
        )
        / (m_v * M),
        lambda md: _nd(md, 0, "x"),
        glitch=r"read $m_p\sin(\alpha)+2\theta$ as $m_p\sin(\alpha+2\theta)$ and $m$ as $m_v$",
    ),
    Printed(
        "(5)",
        "y_v'' (d = 0)",
        r"\frac{-2gm_v(m_v + m_p) + (2m_v + m_p)u_1 \cos(\alpha) - m_p u_1 \cos(\alpha + 2\theta) + 2l_p m_v m_p \cos(\theta)\dot{\theta}^2}{2m_v(m_v + m_p)}",
        (
            -2 * g * m_v * M
            + (2 * m_v + m_p) * u_1 * sp.cos(al)
            - m_p * u_1 * sp.cos(al + 2 * th)
            + 2 * l_p * m_v * m_p * sp.cos(th) * dth**2
        )
        / (2 * m_v * M),
        lambda md: _nd(md, 1, "y"),
    ),
    Printed(
        "(7)",
        "alpha'' (d = 0)",
        r"u_2",
        s.u_2,
        lambda md: _nd(md, 2, "alpha"),
    ),
    Printed(
        "(8)",
        "theta'' (d = 0)",
        r"\frac{u_1 \sin(\alpha + \theta)}{l_p m_v}",
        u_1 * sp.sin(al + th) / (l_p * m_v),
        lambda md: _nd(md, 3, "theta"),
        theta_odd=True,
    ),
    Printed(
        "(9)",
        "D_x",
        r"- \frac{0.5d_x(2m_v + m_p + m_p \cos(2\theta)) \sin(\theta) + d_y m_p \cos(\alpha) \cos(\theta) \sin(\theta)}{m_v(m_v + m_p)}",
        -(
            sp.Rational(1, 2) * d_x * (2 * m_v + m_p + m_p * sp.cos(2 * th)) * sp.sin(al)
            + d_y * m_p * sp.cos(al) * sp.cos(th) * sp.sin(th)
        )
        / (m_v * M),
        lambda md: md.lagrangian.D[0],
        glitch=r"read the first $\sin(\theta)$ as $\sin(\alpha)$",
    ),
    Printed(
        "(10)",
        "D_y",
        r"\frac{d_y \cos(\alpha)(2m_v + m_p - m_p \cos(2\theta)) + d_x m_p \sin(\alpha) \sin(2\theta)}{2m_v(m_v + m_p)}",
        (d_y * sp.cos(al) * (2 * m_v + m_p - m_p * sp.cos(2 * th)) + d_x * m_p * sp.sin(al) * sp.sin(2 * th))
        / (2 * m_v * M),
        lambda md: md.lagrangian.D[1],
    ),
    Printed("(11)", "D_alpha", r"d_\alpha", s.d_alpha, lambda md: md.lagrangian.D[2]),
    Printed(
        "(12)",
        "D_theta",
        r"\frac{d_x \cos(\theta) \sin(\alpha) + d_y \cos(\alpha) \sin(\theta)}{l_p m_v}",
        (d_x * sp.cos(th) * sp.sin(al) + d_y * sp.cos(al) * sp.sin(th)) / (l_p * m_v),
        lambda md: md.lagrangian.D[3],
        theta_odd=True,
    ),
    Printed(
        "(19)",
        "x_v'' of the reduced model (d = 0)",
        r"-\frac{r_2(2m_v + m_p + m_p \cos(2\theta)) + m_p r_1 \sin(2\theta) - 2l_p m_v m_p \sin(\theta) \dot{\theta}^2}{2m_v(m_v + m_p)}",
        -(
            r_2 * (2 * m_v + m_p + m_p * sp.cos(2 * th))
            + m_p * r_1 * sp.sin(2 * th)
            - 2 * l_p * m_v * m_p * sp.sin(th) * dth**2
        )
        / (2 * m_v * M),
        lambda md: md.reduced.acc[0] - md.reduced.D[0],
    ),
    Printed(
        "(20)",
        "y_v'' of the reduced model (d = 0)",
        r"\frac{-2gm_v(m_v + m_p) + (2m_v + m_p)r_1 - m_p r_1 \cos(2\theta) + m_p r_2 \sin(2\theta) + l_p m_v m_p \cos(\theta) \dot{\theta}^2}{2m_v(m_v + m_p)}",
        (
            -2 * g * m_v * M
            + (2 * m_v + m_p) * r_1
            - m_p * r_1 * sp.cos(2 * th)
            + m_p * r_2 * sp.sin(2 * th)
            + l_p * m_v * m_p * sp.cos(th) * dth**2
        )
        / (2 * m_v * M),
        lambda md: md.reduced.acc[1] - md.reduced.D[1],
        note=r"besides the theta convention, the $\dot\theta^2$ term lacks the factor 2 of (5).",
    ),
    Printed(
        "(21)",
        "theta'' of the reduced model (d = 0)",
        r"\frac{r_2 \cos(\theta) + r_1 \sin(\theta)}{l_p m_v}",
        (r_2 * sp.cos(th) + r_1 * sp.sin(th)) / (l_p * m_v),
        lambda md: md.reduced.acc[2] - md.reduced.D[2],
        theta_odd=True,
    ),
    Printed(
        "(22)",
        "D_x of the reduced model",
        r"\frac{-d_x(m_v + m_p)r_2 + m_p \sin(\theta)(-d_y r_1 \cos(\theta) + d_x r_2 \sin(\theta))}{m_v(m_v + m_p)\sqrt{r_1^2 + r_2^2}}",
        (-d_x * M * r_2 + m_p * sp.sin(th) * (-d_y * r_1 * sp.cos(th) + d_x * r_2 * sp.sin(th))) / (m_v * M * rho),
        lambda md: md.reduced.D[0],
    ),
    Printed(
        "(23)",
        "D_y of the reduced model",
        r"\frac{d_y r_1(m_v + m_p - m_p \cos(\theta)^2) + d_x m_p r_2 \cos(\theta) \sin(\theta)}{m_v(m_v + m_p)\sqrt{r_1^2 + r_2^2}}",
        (d_y * r_1 * (M - m_p * sp.cos(th) ** 2) + d_x * m_p * r_2 * sp.cos(th) * sp.sin(th)) / (m_v * M * rho),
        lambda md: md.reduced.D[1],
    ),
    Printed(
        "(24)",
        "D_theta of the reduced model",
        r"\frac{d_x r_2 \cos(\theta) + d_y r_1 \sin(\theta)}{l_p m_v \sqrt{r_1^2 + r_2^2}}",
        (d_x * r_2 * sp.cos(th) + d_y * r_1 * sp.sin(th)) / (l_p * m_v * rho),
        lambda md: md.reduced.D[2],
        theta_odd=True,
    ),
    Printed(
        "(25)",
        "tangent linearization (A, B)",
        r"A_{2,5} = -\frac{gm_p}{m_v},\ A_{6,5} = \frac{g(m_v+m_p)}{l_p m_v};\ "
        r"B = [0\ 0; 0\ -\tfrac{1}{m_v}; 0\ 0; 1\ 0; \tfrac{1}{m_v+m_p}\ 0; 0\ 0; 0\ \tfrac{1}{l_p m_v}]",
        (
            sp.Matrix(
                [
                    [0, 1, 0, 0, 0, 0],
                    [0, 0, 0, 0, -g * m_p / m_v, 0],
                    [0, 0, 0, 1, 0, 0],
                    [0, 0, 0, 0, 0, 0],
                    [0, 0, 0, 0, 0, 1],
                    [0, 0, 0, 0, g * M / (l_p * m_v), 0],
                ]
            ),
            sp.Matrix([[0, 0], [0, -1 / m_v], [0, 0], [1 / M, 0], [0, 0], [0, 1 / (l_p * m_v)]]),
        ),
        lambda md: (md.tangent.A, md.tangent.B),
        theta_odd=flip_linear([4, 5]),
        glitch="B is printed with 7 rows (a stray row `1 0`); read with rows (x_2: -1/m_v r_2, y_2: 1/(m_v+m_p) r_1, theta_2: 1/(l_p m_v) r_2)",
    ),
    Printed(
        "(27), (33)",
        "horizontal-pendulum subsystem A_hp",
        r"A_{hp} = [0\ 1\ 0\ 0; 0\ 0\ -\tfrac{gm_p}{m_v}\ 0; 0\ 0\ 0\ 1; 0\ 1\ \tfrac{g(m_v+m_p)}{l_p m_v}\ 0]",
        sp.Matrix([[0, 1, 0, 0], [0, 0, -g * m_p / m_v, 0], [0, 0, 0, 1], [0, 0, g * M / (l_p * m_v), 0]]),
        lambda md: md.tangent.A_hp,
        theta_odd=lambda A: _S(4, [2, 3]) * A * _S(4, [2, 3]),
        glitch="the stray 1 in row 4, column 2 of A_hp dropped",
    ),
    Printed(
        "(27)",
        "horizontal-pendulum subsystem B_hp",
        r"B_{hp} = [0; -\tfrac{1}{m_v}; 0; 1; m_v + m_p]",
        sp.Matrix([0, -1 / m_v, 0, 1 / M]),
        lambda md: md.tangent.B_hp,
        theta_odd=lambda B: _S(4, [2, 3]) * B,
        glitch=r"five printed rows for four states: the last two, $1$ over $m_v + m_p$, read as the fraction "
        r"$\frac{1}{m_v+m_p}$, as the same two rows are in $B_h$ of (26)",
        note=r"the last entry, the input gain of $r_{2\delta}$ in $\ddot\theta$, is $\pm\frac{1}{l_p m_v}$ "
        r"(as (25) prints it), not $\frac{1}{m_v+m_p}$, in either $\theta$ convention; it looks copied "
        r"from $B_h$ of (26). The flat output (34)-(38) is built with the right entry (they agree with the "
        r"derivation), so the misprint does not propagate. (33) prints $B_{hp} = [0; 1; m_v; 1; m_v+m_p]$, "
        r"the same column with the minus sign and the third zero lost.",
    ),
    Printed(
        "(34)",
        "Gamma",
        r"-\frac{g}{l_p^2 m}",
        -g / (l_p**2 * m_v),
        lambda md: md.flat.Gamma,
        glitch="read $m$ as $m_v$",
    ),
    Printed(
        "(36)",
        "flat output F (and F', F'', F''') in X_hp",
        r"F = \theta_{1\delta} - \frac{x_{1\delta}}{l_p},\ \dot F = \theta_{2\delta} - \frac{x_{2\delta}}{l_p},\ "
        r"\ddot F = \frac{g\theta_{1\delta}}{l_p},\ F^{(3)} = \frac{g\theta_{2\delta}}{l_p}",
        sp.Matrix([[-1 / l_p, 0, 1, 0], [0, -1 / l_p, 0, 1], [0, 0, g / l_p, 0], [0, 0, 0, g / l_p]]),
        lambda md: md.flat.T,
    ),
    Printed(
        "(36)",
        "F^(4)",
        r"\frac{g(-r_{2\delta} + g(m + m_p)\theta_{1\delta})}{l_p^2 m_v}",
        g * (-r2d + g * M * (l_p * ddF / g)) / (l_p**2 * m_v),
        lambda md: md.flat.F4,
        glitch=r"read $m$ as $m_v$; $\theta_{1\delta} = l_p \ddot F / g$ substituted",
    ),
    Printed(
        "(37)",
        "differential parametrization X_hp(F)",
        r"x_{1\delta} = -l_p F + \frac{l_p^2 \ddot{F}}{g},\ x_{2\delta} = -l_p \dot{F} + \frac{l_p^2 F^{(3)}}{g},\ "
        r"\theta_{1\delta} = \frac{l_p \ddot{F}}{g},\ \theta_{2\delta} = \frac{l_p F^{(3)}}{g}",
        sp.Matrix([-l_p * F + l_p**2 * ddF / g, -l_p * dF + l_p**2 * d3F / g, l_p * ddF / g, l_p * d3F / g]),
        lambda md: md.flat.X_of_F,
    ),
    Printed(
        "(37)",
        "r_2delta(F)",
        r"\frac{-l_p^2 m_v F^{(4)} + g(m_v + m_p)l_p \ddot{F}}{g}",
        (-(l_p**2) * m_v * d4F + g * M * l_p * ddF) / g,
        lambda md: md.flat.r2_of_F,
    ),
    Printed(
        "(38)",
        "input-output model F^(4)",
        r"\frac{gl_p \ddot{F}(m_v + m_p) - gr_{2\delta}}{l_p^2 m_v}",
        (g * l_p * ddF * M - g * r2d) / (l_p**2 * m_v),
        lambda md: md.flat.F4,
    ),
    Printed(
        "(39)",
        "input gain of r_2delta in F^(4)",
        r"-\frac{g}{l_p^2 m_v}",
        -g / (l_p**2 * m_v),
        lambda md: md.flat.b_f,
    ),
    Printed(
        "(A1)",
        "full linearization A_L, rows x' and theta'' (columns alpha, theta)",
        r"A_{L,6,3} = -\frac{g(m_v+m_p)}{m},\ A_{L,6,7} = \frac{g(m_v+m_p)}{m_v},\ "
        r"A_{L,8,3} = -\frac{g(m_v+m_p)}{l_p m},\ A_{L,8,7} = \frac{g(m_v+m_p)}{l_p m_v}",
        sp.Matrix([[-g * M / m_v, g * M / m_v], [-g * M / (l_p * m_v), g * M / (l_p * m_v)]]),
        lambda md: md.full.A_L.extract([5, 7], [2, 6]),
        glitch="read $m$ as $m_v$",
        note=r"the $\theta$ column of the $\ddot x$ row is $g m_p/m_v$ (the rod's push on the vehicle), "
        r"not $g(m_v+m_p)/m_v$; the same entry of (A3) carries the same error.",
    ),
    Printed(
        "(A3)",
        "(alpha, x, theta) subsystem A_Ltheta",
        r"A_{L\theta,4,1} = -\frac{g(m_v+m_p)}{m},\ A_{L\theta,4,5} = \frac{g(m_v+m_p)}{m},\ "
        r"A_{L\theta,6,1} = -\frac{g(m_v+m_p)}{l_p m},\ A_{L\theta,6,5} = \frac{g(m_v+m_p)}{l_p m}",
        A3_READING,
        lambda md: md.full.A_Ltheta,
        theta_odd=lambda A: _S(6, [4, 5]) * A * _S(6, [4, 5]),
        glitch="read $m$ as $m_v$",
        note=r"the $\theta$ entry of the $\ddot x$ row is $g m_p/m_v$, as in (A1); LQR on this printed matrix "
        r"does not give (57) either (see the sliding-mode gains below).",
    ),
    Printed(
        "(A1)",
        "full linearization B_L",
        r"B_{L,2,1} = \frac{1}{m_v+m_p},\ B_{L,4,2} = 1",
        sp.Matrix([[0, 0], [1 / M, 0], [0, 0], [0, 1], [0, 0], [0, 0], [0, 0], [0, 0]]),
        lambda md: md.full.B_L,
    ),
]

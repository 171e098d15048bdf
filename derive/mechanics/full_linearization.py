"""Full tangent linearization of the original model in (u_1, u_2), (A1)-(A3).

State order of Appendix A: (y, y', alpha, alpha', x, x', theta, theta');
inputs (u_1delta, u_2) about u_1 = g (m_v + m_p), u_2 = 0. The height part
(A2) in (y, y') with u_1 decouples from (A3) in
(alpha, alpha', x, x', theta, theta') with u_2. Basis of the sliding-mode
comparison (A4)-(A5).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import symbols as s
from .linearize import linearize_split

STATE = [s.y_v, s.dy_v, s.alpha, s.dalpha, s.x_v, s.dx_v, s.theta, s.dtheta]


@dataclass
class FullLinearization:
    A_L: sp.Matrix
    B_L: sp.Matrix
    A_Lh: sp.Matrix
    B_Lh: sp.Matrix
    A_Ltheta: sp.Matrix
    B_Ltheta: sp.Matrix


def first_order(lag) -> sp.Matrix:
    """The plant as x' = f(x, u, d) in the state order of Appendix A."""
    acc = dict(zip(s.q, lag.qdd))
    return sp.Matrix([s.dy_v, acc[s.y_v], s.dalpha, acc[s.alpha], s.dx_v, acc[s.x_v], s.dtheta, acc[s.theta]])


def derive(lag, fixed: dict) -> FullLinearization:
    point = {v: 0 for v in STATE}
    point.update({s.u_1: (s.g * (s.m_v + s.m_p)).subs(fixed), s.u_2: 0, s.d_x: 0, s.d_y: 0, s.d_alpha: 0})
    A, B, (A_h, B_h), (A_t, B_t) = linearize_split(
        first_order(lag), STATE, [s.u_1, s.u_2], point, ([0, 1], 0), ([2, 3, 4, 5, 6, 7], 1), "full model"
    )
    return FullLinearization(A_L=A, B_L=B, A_Lh=A_h, B_Lh=B_h, A_Ltheta=A_t, B_Ltheta=B_t)

"""Tangent linearization of the reduced model at hover, (25)-(27).

Equilibrium: all positions and rates zero, r_1 = g (m_v + m_p), r_2 = 0,
d = 0. States (x_1, x_2, y_1, y_2, theta_1, theta_2), inputs
(r_1delta, r_2delta). The linear system splits into the height subsystem
(26) in (y_1, y_2) driven by r_1delta and the horizontal-pendulum subsystem
(27) = (32) in (x_1, x_2, theta_1, theta_2) driven by r_2delta.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import symbols as s
from .linearize import linearize_split
from .reduced_model import STATE


@dataclass
class TangentLinearization:
    A: sp.Matrix
    B: sp.Matrix
    A_h: sp.Matrix
    B_h: sp.Matrix
    A_hp: sp.Matrix
    B_hp: sp.Matrix
    hover: dict


def hover_point() -> dict:
    """The equilibrium of (25) as a substitution."""
    point = {v: 0 for v in STATE}
    point.update({s.r_1: s.g * (s.m_v + s.m_p), s.r_2: 0, s.d_x: 0, s.d_y: 0, s.d_alpha: 0})
    return point


def derive(reduced, fixed: dict) -> TangentLinearization:
    """Jacobians of ``reduced.f`` at hover and their split into (26), (27)."""
    point = {k: sp.sympify(v).subs(fixed) for k, v in hover_point().items()}
    A, B, (A_h, B_h), (A_hp, B_hp) = linearize_split(
        reduced.f, STATE, [s.r_1, s.r_2], point, ([2, 3], 0), ([0, 1, 4, 5], 1), "reduced model"
    )
    return TangentLinearization(A=A, B=B, A_h=A_h, B_h=B_h, A_hp=A_hp, B_hp=B_hp, hover=point)

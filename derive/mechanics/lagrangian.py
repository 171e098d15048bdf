"""Euler-Lagrange dynamics of the PVTOL with an inverted pendular load, (1)-(12).

Kinematics exactly as printed: the pendulum mass sits at
eps_p = eps_v + R_theta [0, l_p]^T, i.e. (x_v - l_p sin theta, y_v + l_p cos theta).

Sign convention implied by the printed Lagrangian (1) and inputs U of (2):
x_v to the right, y_v up, both angles counter-clockwise from the vertical
(theta > 0 leans the pendulum to the left, -x); the thrust u_1 points along
(-sin alpha, cos alpha), so alpha > 0 tilts it to the left too.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import symbols as s
from .simplify import is_zero, trig_normal


@dataclass
class LagrangianModel:
    """Results of the Euler-Lagrange derivation.

    Attributes
    ----------
    L : sympy.Expr
        The Lagrangian (1).
    energy : sympy.Expr
        Total energy K + P (conserved when u = 0, d = 0).
    M, C, G : sympy.Matrix
        Inertia matrix, Coriolis matrix (Christoffel form) and gravity vector
        of M q'' + C q' + G = U + d.
    U, d : sympy.Matrix
        Generalized inputs and wind forces of (2).
    qdd : sympy.Matrix
        q'' of (3), (4)-(8): M^-1 (U - C q' - G) + D.
    D : sympy.Matrix
        Disturbance terms (D_x, D_y, D_alpha, D_theta) = M^-1 d of (9)-(12).
    """

    L: sp.Expr
    energy: sp.Expr
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    U: sp.Matrix
    d: sp.Matrix
    qdd: sp.Matrix
    D: sp.Matrix
    euler_lagrange: sp.Matrix


def kinematics():
    """Positions of the vehicle and the pendulum mass, eps_v and eps_p."""
    R = sp.Matrix([[sp.cos(s.theta), -sp.sin(s.theta)], [sp.sin(s.theta), sp.cos(s.theta)]])
    eps_v = sp.Matrix([s.x_v, s.y_v])
    eps_p = eps_v + R * sp.Matrix([0, s.l_p])
    return eps_v, eps_p


def _time_derivative(expr):
    """d/dt of an expression in q and q' (chain rule, q'' as symbols)."""
    return sum(sp.diff(expr, qi) * dqi + sp.diff(expr, dqi) * ddqi for qi, dqi, ddqi in zip(s.q, s.dq, s.ddq))


def energies():
    """Kinetic and potential energies K_v, K_p, P_v, P_p of Section 2."""
    eps_v, eps_p = kinematics()
    v_v = sp.Matrix([_time_derivative(c) for c in eps_v])
    v_p = sp.Matrix([_time_derivative(c) for c in eps_p])
    K_v = s.m_v * (v_v.T * v_v)[0] / 2 + s.i_v * s.dalpha**2 / 2
    K_p = s.m_p * (v_p.T * v_p)[0] / 2 + s.i_p * s.dtheta**2 / 2
    P_v = s.m_v * s.g * s.y_v
    P_p = s.m_p * s.g * eps_p[1]
    return K_v, K_p, P_v, P_p


def derive(subs: dict) -> LagrangianModel:
    """Derive the dynamics (1)-(12).

    Parameters
    ----------
    subs : dict
        Fixed model symbols and their exact values, substituted first.
    """
    K_v, K_p, P_v, P_p = (sp.expand(e.subs(subs)) for e in energies())
    L = sp.expand(trig_normal(K_v + K_p - P_v - P_p))
    energy = sp.expand(trig_normal(K_v + K_p + P_v + P_p))

    # Euler-Lagrange equations (2): d/dt dL/dq' - dL/dq
    el = sp.Matrix([sp.expand(_time_derivative(sp.diff(L, dqi)) - sp.diff(L, qi)) for qi, dqi in zip(s.q, s.dq)])
    M = el.jacobian(s.ddq).applyfunc(trig_normal)
    h = sp.expand(el - M * sp.Matrix(s.ddq))
    G = h.subs({dqi: 0 for dqi in s.dq}).applyfunc(trig_normal)
    n = len(s.q)
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = trig_normal(
                sum(
                    (sp.diff(M[k, j], s.q[i]) + sp.diff(M[k, i], s.q[j]) - sp.diff(M[i, j], s.q[k])) * s.dq[i]
                    for i in range(n)
                )
                / 2
            )
    if not all(is_zero(r) for r in C * sp.Matrix(s.dq) + G - h):
        raise AssertionError("Christoffel form C q' + G does not reproduce the Euler-Lagrange terms")

    sa, ca = sp.sin(s.alpha), sp.cos(s.alpha)
    U = sp.Matrix([-s.u_1 * sa, s.u_1 * ca, s.u_2, 0])
    d = sp.Matrix([-s.d_x * sa, s.d_y * ca, s.d_alpha, 0])
    det = trig_normal(M.det())
    adj = M.adjugate().applyfunc(trig_normal)
    D = (adj * d).applyfunc(lambda e: trig_normal(e / det))
    qdd = (adj * (U - C * sp.Matrix(s.dq) - G)).applyfunc(lambda e: trig_normal(e / det)) + D
    return LagrangianModel(L=L, energy=energy, M=M, C=C, G=G, U=U, d=d, qdd=qdd, D=D, euler_lagrange=el)

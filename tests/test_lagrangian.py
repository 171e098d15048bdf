"""An independent derivation with sympy.physics.mechanics.LagrangesMethod.

The vehicle is a rigid body (mass m_v, inertia i_v) at (x_v, y_v) with
attitude alpha, the pendulum a rigid body (mass m_p, inertia i_p) at
eps_v + R_theta [0, l_p]^T with attitude theta. Thrust u_1 acts along the
body axis of the vehicle, u_2 is a torque on it; the wind enters as the
generalized forces of (2). The accelerations must equal the project's q''.
"""

import sympy as sp
from sympy.physics import mechanics as me

from derive.mechanics import symbols as s
from derive.mechanics.simplify import is_zero


def mechanics_qdd(fixed: dict):
    x, y, a, th = me.dynamicsymbols("x y alpha theta")
    xd, yd, ad, thd = me.dynamicsymbols("x y alpha theta", 1)
    N = me.ReferenceFrame("N")
    V = N.orientnew("V", "Axis", [a, N.z])
    P = N.orientnew("P", "Axis", [th, N.z])
    O = me.Point("O")
    O.set_vel(N, 0)
    cv = O.locatenew("cv", x * N.x + y * N.y)
    cv.set_vel(N, xd * N.x + yd * N.y)
    cp = cv.locatenew("cp", s.l_p * P.y)
    cp.v2pt_theory(cv, N, P)
    i_v = fixed.get(s.i_v, s.i_v)
    i_p = fixed.get(s.i_p, s.i_p)
    vehicle = me.RigidBody("vehicle", cv, V, s.m_v, (me.inertia(V, 0, 0, i_v), cv))
    pendulum = me.RigidBody("pendulum", cp, P, s.m_p, (me.inertia(P, 0, 0, i_p), cp))
    for body in (vehicle, pendulum):
        body.potential_energy = body.mass * s.g * body.masscenter.pos_from(O).dot(N.y)
    L = me.Lagrangian(N, vehicle, pendulum)
    wind = (-s.d_x * sp.sin(a)) * N.x + (s.d_y * sp.cos(a)) * N.y
    forces = [(cv, s.u_1 * V.y + wind), (V, (s.u_2 + s.d_alpha) * N.z)]
    lm = me.LagrangesMethod(L, [x, y, a, th], forcelist=forces, frame=N)
    lm.form_lagranges_equations()
    rhs = lm.rhs()[4:, 0]
    plain = {x: s.x_v, y: s.y_v, a: s.alpha, th: s.theta, xd: s.dx_v, yd: s.dy_v, ad: s.dalpha, thd: s.dtheta}
    ordered = sorted(plain.items(), key=lambda kv: -len(kv[0].args) if kv[0].args else 0)
    return rhs.subs({k: v for k, v in plain.items() if k in (xd, yd, ad, thd)}).subs(
        {k: v for k, v in ordered if k in (x, y, a, th)}
    )


def test_lagranges_method_agrees(case):
    other = mechanics_qdd(case.md.fixed)
    for mine, theirs in zip(case.md.lagrangian.qdd, other):
        assert is_zero(sp.together(mine - theirs.subs(case.md.fixed)))

"""The reduced model in the auxiliary inputs (r_1, r_2), (18)-(24).

With u_1 = sqrt(r_1^2 + r_2^2) and alpha = atan2(r_2, r_1) (18), the
thrust components become u_1 sin(alpha) = r_2 and u_1 cos(alpha) = r_1, and
the alpha dynamics drop out: alpha is replaced by its reference alpha_d,
which the alpha loop tracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import symbols as s
from .simplify import trig_normal

#: state of the reduced model, the order of (25): (x_1, x_2, y_1, y_2, theta_1, theta_2)
STATE = [s.x_v, s.dx_v, s.y_v, s.dy_v, s.theta, s.dtheta]


@dataclass
class ReducedModel:
    """Reduced model (19)-(21) with disturbance terms (22)-(24).

    Attributes
    ----------
    acc : sympy.Matrix
        (x_v'', y_v'', theta'') in terms of state, (r_1, r_2) and d.
    D : sympy.Matrix
        The wind part (D_x, D_y, D_theta) of ``acc``, (22)-(24).
    f : sympy.Matrix
        The first-order form in STATE order.
    """

    acc: sp.Matrix
    D: sp.Matrix
    f: sp.Matrix


def derive(lag) -> ReducedModel:
    """Substitute (18) into the Euler-Lagrange accelerations ``lag.qdd``."""
    rho = sp.Symbol("rho", positive=True)
    rows = [0, 1, 3]  # x_v, y_v, theta; alpha is the artificial control
    polar = {s.u_1: rho, sp.sin(s.alpha): s.r_2 / rho, sp.cos(s.alpha): s.r_1 / rho}
    norm = sp.sqrt(s.r_1**2 + s.r_2**2)

    def reduce(e):
        e = trig_normal(sp.expand(e).subs(polar))
        return sp.factor(e.subs(rho, norm))

    D = sp.Matrix([reduce(lag.D[i]) for i in rows])
    # the input part has no sqrt once u_1 sin(alpha) = r_2, u_1 cos(alpha) = r_1; keep it apart from D
    acc = sp.Matrix([reduce(lag.qdd[i] - lag.D[i]) + D[j] for j, i in enumerate(rows)])
    f = sp.Matrix([s.dx_v, acc[0], s.dy_v, acc[1], s.dtheta, acc[2]])
    return ReducedModel(acc=acc, D=D, f=f)

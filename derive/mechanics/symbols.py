"""The symbols of the model, named as in the paper.

Generalized coordinates q = (x_v, y_v, alpha, theta) of (2), their rates,
inputs u = (u_1, u_2), wind inputs d = (d_x, d_y, d_alpha), the model
parameters, and the auxiliary inputs (r_1, r_2) of (18).
"""

import sympy as sp

t = sp.Symbol("t", real=True)

x_v, y_v, alpha, theta = q = sp.symbols("x_v y_v alpha theta", real=True)
dx_v, dy_v, dalpha, dtheta = dq = sp.symbols(r"\dot{x}_v \dot{y}_v \dot{\alpha} \dot{\theta}", real=True)
ddx_v, ddy_v, ddalpha, ddtheta = ddq = sp.symbols(r"\ddot{x}_v \ddot{y}_v \ddot{\alpha} \ddot{\theta}", real=True)
u_1, u_2 = u = sp.symbols("u_1 u_2", real=True)
d_x, d_y, d_alpha = d = sp.symbols(r"d_x d_y d_\alpha", real=True)
r_1, r_2 = r = sp.symbols("r_1 r_2", real=True)

m_v = sp.Symbol("m_v", positive=True)
m_p = sp.Symbol("m_p", positive=True)
l_p = sp.Symbol("l_p", positive=True)
g = sp.Symbol("g", positive=True)
i_v = sp.Symbol("i_v", positive=True)
i_p = sp.Symbol("i_p", nonnegative=True)

#: model symbols by their name in derive/assumptions.toml
MODEL = {"m_v": m_v, "m_p": m_p, "l_p": l_p, "g": g, "i_v": i_v, "i_p": i_p}

#: the state vector of plant_ode: q then q-dot
state = list(q) + list(dq)

#: names used in generated code for the symbols above
CODE_NAMES = {
    x_v: "x_v",
    y_v: "y_v",
    alpha: "alpha",
    theta: "theta",
    dx_v: "dx_v",
    dy_v: "dy_v",
    dalpha: "dalpha",
    dtheta: "dtheta",
    u_1: "u_1",
    u_2: "u_2",
    d_x: "d_x",
    d_y: "d_y",
    d_alpha: "d_alpha",
    r_1: "r_1",
    r_2: "r_2",
    t: "t",
    m_v: "m_v",
    m_p: "m_p",
    l_p: "l_p",
    g: "g",
    i_v: "i_v",
    i_p: "i_p",
}

#: The controller's model of each parameter (issue: plant and model apart): the
#: controller computes everything from these (input ``p_model``), the plant from
#: the true ones (input ``p``). Same assumptions, name suffixed ``_model``.
MODEL_OF = {sym: sp.Symbol(f"{sym.name}_model", **sym.assumptions0) for sym in MODEL.values()}
CODE_NAMES.update({m: f"{CODE_NAMES[sym]}_model" for sym, m in MODEL_OF.items()})


def to_model(expr):
    """``expr`` with every model parameter replaced by the controller's model of it."""
    return expr.xreplace(MODEL_OF)

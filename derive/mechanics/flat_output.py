"""Controllability and the flat output of the horizontal-pendulum subsystem, (33)-(38).

C_k = [B, AB, A^2 B, A^3 B] (33); the flat output row
c_f = Gamma [0 0 0 1] C_k^-1 (34) with Gamma chosen so that the coefficient
of theta_1 in F is 1 (the paper's normalisation F = theta_1 - x_1/l_p of (36));
the derivatives (35) F^(i) = c_f A^i X_hp for i < 4; the differential
parametrization (37) X_hp = T^-1 (F, F', F'', F''') and
r_2delta = (F^(4) - c_f A^4 T^-1 (F..F''')) / (c_f A^3 B); and the
input-output model (38) F^(4) = a (F, F', F'', F''') + b_f r_2delta.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

#: flat output and its derivatives F, F', F'', F''', F^(4)
F_SYMS = sp.symbols(r"F \dot{F} \ddot{F} F^{(3)} F^{(4)}", real=True)
F_CODE = ["F", "dF", "ddF", "d3F", "d4F"]
r_2delta = sp.Symbol(r"r_{2\delta}", real=True)


@dataclass
class FlatOutput:
    C_k: sp.Matrix
    det_C_k: sp.Expr
    rank_C_k: int
    Gamma: sp.Expr
    c_f: sp.Matrix
    T: sp.Matrix
    T_inv: sp.Matrix
    a: sp.Matrix
    b_f: sp.Expr
    X_of_F: sp.Matrix
    r2_of_F: sp.Expr
    F4: sp.Expr


def derive(A: sp.Matrix, B: sp.Matrix, theta_index: int = 2) -> FlatOutput:
    """Flat output of the controllable pair (A, B) of (32).

    Parameters
    ----------
    A, B : sympy.Matrix
        A_hp (4x4) and B_hp (4x1) in the order (x_1, x_2, theta_1, theta_2).
    theta_index : int
        Position of theta_1, whose coefficient in F is normalised to 1.
    """
    n = A.shape[0]
    C_k = sp.Matrix.hstack(*[A**i * B for i in range(n)]).applyfunc(sp.factor)
    det_C_k = sp.factor(C_k.det())
    rank = C_k.rank(simplify=True)
    if det_C_k == 0 or rank != n:
        raise AssertionError("the horizontal-pendulum subsystem is not controllable")
    row = (sp.Matrix([[0] * (n - 1) + [1]]) * C_k.inv()).applyfunc(sp.factor)
    Gamma = sp.factor(1 / row[theta_index])
    c_f = (Gamma * row).applyfunc(sp.factor)
    T = sp.Matrix.vstack(*[c_f * A**i for i in range(n)]).applyfunc(sp.factor)
    T_inv = T.inv().applyfunc(sp.factor)
    b_f = sp.factor((c_f * A ** (n - 1) * B)[0])
    a = (c_f * A**n * T_inv).applyfunc(sp.factor)
    Fvec = sp.Matrix(F_SYMS[:n])
    X_of_F = (T_inv * Fvec).applyfunc(sp.factor)
    r2_of_F = sp.factor((F_SYMS[n] - (a * Fvec)[0]) / b_f)
    F4 = sp.expand((a * Fvec)[0] + b_f * r_2delta)
    return FlatOutput(
        C_k=C_k,
        det_C_k=det_C_k,
        rank_C_k=rank,
        Gamma=Gamma,
        c_f=c_f,
        T=T,
        T_inv=T_inv,
        a=a,
        b_f=b_f,
        X_of_F=X_of_F,
        r2_of_F=r2_of_F,
        F4=F4,
    )

"""Linear extended state observers (ESO) for integrator chains, (15), (30), (44).

A chain of ``n`` integrators whose last state is driven by a known input
and a lumped disturbance modelled as a time polynomial of ``m`` states:

    xi_1' = xi_2 + l_1 O
    ...
    xi_n' = known + l_n O + z_1
    z_j'  = z_(j+1) + l_(n+j) O
    z_m'  = l_(n+m) O,            O = y - xi_1 (the measured output error).

With m = 0 the last line is xi_n' = known + l_n O (the F_1 observer of (44)).
The estimation error obeys O^(n+m) + l_1 O^(n+m-1) + ... + l_(n+m) O = (disturbance
derivative), so Hurwitz gains make it converge.
"""

import sympy as sp


def eso_dynamics(state, measured, known, n: int, gains) -> sp.Matrix:
    """Right-hand side of the ESO above.

    Parameters
    ----------
    state : list of sympy.Symbol
        (xi_1 .. xi_n, z_1 .. z_m).
    measured : sympy.Expr
        The measured output y.
    known : sympy.Expr
        The known input of the last chain state (b u, or a measured signal).
    n : int
        Length of the chain.
    gains : list of sympy.Expr
        l_1 .. l_(n+m).
    """
    total = len(state)
    if len(gains) != total:
        raise ValueError("one gain per observer state")
    O = measured - state[0]
    rhs = []
    for j in range(total):
        nxt = state[j + 1] if j + 1 < total else 0
        term = nxt + gains[j] * O
        if j == n - 1:
            term = known + gains[j] * O + (state[n] if total > n else 0)
        rhs.append(term)
    return sp.Matrix(rhs)

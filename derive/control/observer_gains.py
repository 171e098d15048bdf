"""Observer gains by pole placement at repeated second-order factors, (48)-(51).

All observer gains of the paper are the coefficients of
(s^2 + 2 epsilon omega_n s + omega_n^2)^k: k = 2 gives (48) and (49), k = 1
gives (50), k = 3 gives (51).
"""

import sympy as sp

s_var = sp.Symbol("s")


def hurwitz_gains(omega_n, epsilon, k: int) -> list:
    """Coefficients lambda_1 .. lambda_2k of (s^2 + 2 epsilon omega_n s + omega_n^2)^k.

    Parameters
    ----------
    omega_n, epsilon : sympy.Expr or number
        Natural frequency and damping of each factor.
    k : int
        Number of repeated factors.

    Returns
    -------
    list of sympy.Expr
        lambda_j, the coefficient of s^(2k - j), j = 1 .. 2k.
    """
    poly = sp.Poly(sp.expand((s_var**2 + 2 * epsilon * omega_n * s_var + omega_n**2) ** k), s_var)
    coeffs = poly.all_coeffs()
    if coeffs[0] != 1 or len(coeffs) != 2 * k + 1:
        raise AssertionError("characteristic polynomial not monic of degree 2k")
    return [sp.expand(c) for c in coeffs[1:]]

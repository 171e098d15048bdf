"""Tangent linearization at an equilibrium and its split into decoupled subsystems."""

from __future__ import annotations

import sympy as sp


def linearize_split(f: sp.Matrix, state, inputs, point: dict, first, second, what: str):
    """Jacobians of x' = f(x, u) at ``point`` and the two decoupled blocks.

    Parameters
    ----------
    f : sympy.Matrix
        Right-hand side.
    state, inputs : list of sympy.Symbol
    point : dict
        The equilibrium (state, inputs and anything else substituted).
    first, second : (list of int, int)
        State indices of each subsystem and the index of the one input that drives it.
    what : str
        Name of the model, for the error messages.

    Returns
    -------
    A, B, (A_1, B_1), (A_2, B_2)

    Raises
    ------
    AssertionError
        If ``point`` is not an equilibrium, or the subsystems are coupled.
    """
    residual = sp.simplify(f.subs(point))
    if residual != sp.zeros(*residual.shape):
        raise AssertionError(f"hover is not an equilibrium of the {what}: {residual.T}")
    A = f.jacobian(state).subs(point).applyfunc(sp.factor)
    B = f.jacobian(inputs).subs(point).applyfunc(sp.factor)
    (i1, u1), (i2, u2) = first, second
    if A.extract(i1, i2) != sp.zeros(len(i1), len(i2)) or A.extract(i2, i1) != sp.zeros(len(i2), len(i1)):
        raise AssertionError(f"the subsystems of the {what} are coupled")
    if B.extract(i1, [u2]) != sp.zeros(len(i1), 1) or B.extract(i2, [u1]) != sp.zeros(len(i2), 1):
        raise AssertionError(f"an input of the {what} drives the other subsystem")
    return A, B, (A.extract(i1, i1), B.extract(i1, [u1])), (A.extract(i2, i2), B.extract(i2, [u2]))

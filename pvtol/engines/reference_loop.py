"""A plain numpy reference of the closed loop: RK4 in a Python loop over generated numpy code.

``generated/reference_numpy.py`` is printed by sympy's own NumPyPrinter from
the same expressions as the CasADi functions, so this path shares no code
with the CasADi one but the symbolic stage: the tests use it as an
independent check, the benchmarks as the numpy baseline.
"""

from __future__ import annotations

import numpy as np

from ..core.controllers import function_name


def trajectory(gen, controller, n_steps, xa0, t, d, p, p_model, k, dt) -> np.ndarray:
    """States after each of ``n_steps`` RK4 steps, (n_steps, n), as the other backends return them."""
    mod = gen.module("reference_numpy.py")
    name = function_name(gen, controller)
    f = getattr(mod, name)
    n = gen.load(name).size1_in("x")
    p, pm, k = (np.asarray(a, dtype=float) for a in (p, p_model, k))

    def rhs(z, tau, dk):
        xdot, _, L = f(z[:n], tau, dk, p, pm, k)
        return np.concatenate([xdot, L])

    out = np.empty((n_steps, xa0.size))
    x = np.asarray(xa0, dtype=float)
    for j in range(n_steps):
        tj, dj = t[j], d[j]
        k1 = rhs(x, tj, dj)
        k2 = rhs(x + dt / 2 * k1, tj + dt / 2, dj)
        k3 = rhs(x + dt / 2 * k2, tj + dt / 2, dj)
        k4 = rhs(x + dt * k3, tj + dt, dj)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[j] = x
    return out

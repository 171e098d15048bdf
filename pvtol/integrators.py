"""Fixed-step RK4 over a generated closed loop, as CasADi functions.

The step integrates the closed-loop state together with the integrals of
the index integrands L (so indices are RK4 quadratures, the same on every
evaluation path). The wind ``d`` is held over the step; the control laws are
evaluated inside every RK4 stage, as in a fixed-step block diagram.
"""

from __future__ import annotations

import casadi as ca


def rk4_step(closed_loop: ca.Function, name: str = "rk4_step") -> ca.Function:
    """One RK4 step of ``closed_loop`` (inputs x, t, d, p, k; outputs xdot, y, L).

    Returns
    -------
    casadi.Function
        ``name(xa, t, d, p, k, dt) -> xa_next`` with xa = (x, integrals of L).
    """
    n = closed_loop.size1_in("x")
    nq = closed_loop.size1_out("L")
    xa = ca.SX.sym("xa", n + nq)
    t = ca.SX.sym("t")
    d = ca.SX.sym("d", closed_loop.size1_in("d"))
    p = ca.SX.sym("p", closed_loop.size1_in("p"))
    k = ca.SX.sym("k", closed_loop.size1_in("k"))
    dt = ca.SX.sym("dt")

    def f(z, tau):
        out = closed_loop(x=z[:n], t=tau, d=d, p=p, k=k)
        return ca.vertcat(out["xdot"], out["L"])

    k1 = f(xa, t)
    k2 = f(xa + dt / 2 * k1, t + dt / 2)
    k3 = f(xa + dt / 2 * k2, t + dt / 2)
    k4 = f(xa + dt * k3, t + dt)
    nxt = xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(name, [xa, t, d, p, k, dt], [nxt], ["xa", "t", "d", "p", "k", "dt"], ["xa_next"])


def horizon(step: ca.Function, steps: int, name: str = "horizon") -> ca.Function:
    """``steps`` RK4 steps as one function (mapaccum): the whole trajectory.

    Returns
    -------
    casadi.Function
        ``name(xa, t, d, p, k, dt) -> xa_next`` with t (1 x steps), d (3 x steps) and
        xa_next (n x steps) the states after each step.
    """
    return step.mapaccum(name, steps, ["xa"], ["xa_next"])

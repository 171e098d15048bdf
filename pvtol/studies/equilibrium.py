"""The hover equilibrium of a closed loop whose controller's model differs from the plant.

With ``p_model = p`` the closed loop hovers at the zero state (plant at rest at
the origin, observers at zero) and ``closed_loop_<c>_linearization`` is its
Jacobian there. With ``p_model != p`` the controller's cancellation terms and
input gains are off, so at hover the extended states of the ESOs carry the
estimate of that mismatch and the plant may settle elsewhere: the equilibrium
is a root of the generated closed-loop right-hand side

    xdot(x, t, d = 0, p, p_model, k with A_ref = 0) = 0,

found by Newton's method (CasADi's ``rootfinder``, plugin ``newton``, on the
generated function and its exact Jacobian by automatic differentiation), and
the loop is linearized there by the same automatic differentiation. Nothing of
the model is retyped here: both come from the generated ``closed_loop_<c>``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..core.controllers import function_name

#: Newton's stopping rule on the residual (max norm of xdot) and its iteration cap
TOLERANCE = 1e-10
MAX_ITER = 50


@dataclass
class Equilibrium:
    """A hover equilibrium of a closed loop.

    Attributes
    ----------
    x : ndarray (n,) or None
        Closed-loop state at the equilibrium (plant, then observers); None if none was found.
    residual : float
        max |xdot(x)| there (inf if not found).
    found : bool
        Whether Newton's method converged to a residual below ``TOLERANCE``.
    method : str
        How it was obtained.
    reason : str
        Why no equilibrium was found ('' if one was).
    """

    x: np.ndarray | None
    residual: float
    found: bool
    method: str
    reason: str = ""


@lru_cache(maxsize=None)
def hover_rhs(gen, controller):
    """The hover problem in symbols: (x, params, xdot, n_p) with params = (p, p_model, k).

    xdot is the generated closed loop at t = 0 without wind (the reference is
    made zero through k, ``_params``); n_p is the size of (p, p_model) in params.
    """
    cl = gen.load(function_name(gen, controller))
    x = ca.SX.sym("x", cl.size1_in("x"))
    p = ca.SX.sym("p", cl.size1_in("p"))
    pm = ca.SX.sym("p_model", cl.size1_in("p_model"))
    k = ca.SX.sym("k", cl.size1_in("k"))
    f = cl(x=x, t=0, d=ca.DM.zeros(cl.size1_in("d")), p=p, p_model=pm, k=k)["xdot"]
    return x, ca.vertcat(p, pm, k), f, int(p.numel() + pm.numel())


@lru_cache(maxsize=None)
def _functions(gen, controller):
    """(residual F(x, p, p_model, k), Jacobian dF/dx, Newton solver) of the hover problem, built once."""
    x, params, f, _ = hover_rhs(gen, controller)
    F = ca.Function("hover_residual", [x, params], [f], ["x", "params"], ["xdot"])
    J = ca.Function("hover_jacobian", [x, params], [ca.jacobian(f, x)], ["x", "params"], ["A"])
    solver = ca.rootfinder("hover", "newton", F, {"abstol": TOLERANCE, "max_iter": MAX_ITER,
                                                  "error_on_fail": False})
    return F, J, solver


def _params(gen, controller, p, p_model, k):
    k = np.array(k, dtype=float)
    info = gen.controller(controller)
    amplitude = info["reference_amplitude"]  # the gain that scales y_d: zero for hover
    if amplitude in info["gain_names"]:
        k[info["gain_names"].index(amplitude)] = 0.0
    return np.concatenate([np.asarray(p, dtype=float), np.asarray(p_model, dtype=float), k])


def hover_equilibrium(gen, controller, p, p_model, k, x0=None) -> Equilibrium:
    """The hover equilibrium of ``controller``'s closed loop, no wind, zero reference.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
        An ADRC variant (a loop with a smooth right-hand side).
    p, p_model, k : array_like
        Plant parameters, the controller's model of them, gains.
    x0 : array_like, optional
        Newton's starting point; default: the zero state (the equilibrium when p_model = p).

    Returns
    -------
    Equilibrium
    """
    F, _, solver = _functions(gen, controller)
    par = _params(gen, controller, p, p_model, k)
    n = F.size1_in(0)
    start = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    r0 = float(np.max(np.abs(np.array(F(start, par)))))
    if r0 == 0.0:
        return Equilibrium(start, 0.0, True, "the zero state (p_model = p)")
    with np.errstate(all="ignore"):
        x = np.array(solver(start, par), dtype=float).ravel()
        res = np.array(F(x, par), dtype=float).ravel()
    residual = float(np.max(np.abs(res))) if np.all(np.isfinite(res)) else float("inf")
    method = f"Newton's method (casadi rootfinder 'newton') on closed_loop_{controller.replace('-', '_')}"
    if not np.all(np.isfinite(x)) or residual > TOLERANCE:
        return Equilibrium(None, residual, False, method,
                           f"Newton's method did not converge from the zero state (residual {residual:.3g} "
                           f"after at most {MAX_ITER} iterations): no hover equilibrium was found")
    return Equilibrium(x, residual, True, method)


def jacobian(gen, controller, x, p, p_model, k) -> np.ndarray:
    """d xdot / dx of the closed loop at state ``x`` (no wind, zero reference), by automatic differentiation.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    x : array_like
        Closed-loop state.
    p, p_model, k : array_like
        Plant parameters, the controller's model of them, gains.
    """
    _, J, _ = _functions(gen, controller)
    return np.array(J(np.asarray(x, dtype=float), _params(gen, controller, p, p_model, k)), dtype=float)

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

**When a root counts as found** (``converged``). An absolute bound on the
residual alone refuses roots that Newton's method has found to rounding: the
equations mix terms of very different size (the alpha observer's last state
has lambda_4 = omega_n^4 = 1.6e5 times the observation error), so the residual of the root computed
in floating point stalls at a level set by the largest terms it sums, about
1e-10 for adrc over the README's map, above any fixed absolute bound one could
defend for another plant. The test is instead the one of the equations' own
scale and conditioning: the root is accepted when the residual is below
``TOLERANCE`` or when the next Newton correction, J(x)^-1 xdot(x), is below
``STEP_TOLERANCE`` relative to the state, max |dx| <= STEP_TOLERANCE (1 + max |x|):
then the residual left is rounding that no further iteration removes, and x is
known to that relative accuracy (the correction is the residual mapped through
the inverse Jacobian, so an ill-conditioned root gets a large correction and is
refused). Where there is no root, Newton's method stalls at a point with a
residual of the size of the equations and a large (or, where J is singular,
undefined) correction: "no equilibrium" with that reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import casadi as ca
import numpy as np

from ..core.controllers import function_name

#: Newton's stopping rule on the residual (max norm of xdot) and its iteration cap
TOLERANCE = 1e-10
MAX_ITER = 50
#: a root whose residual stalls above TOLERANCE is accepted when the next Newton correction is below
#: STEP_TOLERANCE (1 + max |x|): converged to rounding (module docstring; ``converged``)
STEP_TOLERANCE = 1e-9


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
        Whether Newton's method converged (``converged``: a residual below ``TOLERANCE``, or a next
        correction below ``STEP_TOLERANCE`` relative to the state).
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


@cache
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


@cache
def _functions(gen, controller):
    """(residual F(x, p, p_model, k), Jacobian dF/dx, Newton solver) of the hover problem, built once."""
    x, params, f, _ = hover_rhs(gen, controller)
    F = ca.Function("hover_residual", [x, params], [f], ["x", "params"], ["xdot"])
    J = ca.Function("hover_jacobian", [x, params], [ca.jacobian(f, x)], ["x", "params"], ["A"])
    solver = ca.rootfinder("hover", "newton", F, {"abstol": TOLERANCE, "max_iter": MAX_ITER, "error_on_fail": False})
    return F, J, solver


def converged(X, R, A) -> tuple:
    """(ok, correction) of candidate roots: converged, and the size of the next Newton correction.

    Parameters
    ----------
    X : ndarray (points, n)
        The states Newton's method returned.
    R : ndarray (points, n)
        The residuals xdot there.
    A : ndarray (points, n, n)
        The Jacobians d xdot / dx there.

    Returns
    -------
    ok : ndarray of bool (points,)
        Finite, and max |R| <= TOLERANCE or max |A^-1 R| <= STEP_TOLERANCE (1 + max |X|) (the module
        docstring says why).
    correction : ndarray (points,)
        max |A^-1 R| (inf where A is singular or a value is not finite).
    """
    X, R, A = (np.asarray(v, dtype=float) for v in (X, R, A))
    finite = np.isfinite(X).all(axis=1) & np.isfinite(R).all(axis=1) & np.isfinite(A).all(axis=(1, 2))
    correction = np.full(X.shape[0], np.inf)
    idx = np.flatnonzero(finite)
    try:  # every point in one call (LAPACK's gesv on each matrix, as point by point)
        correction[idx] = np.abs(np.linalg.solve(A[idx], R[idx][..., None])[..., 0]).max(axis=1, initial=0.0)
    except np.linalg.LinAlgError:  # some Jacobian singular: point by point, those without a correction
        for j in idx:
            try:
                correction[j] = float(np.max(np.abs(np.linalg.solve(A[j], R[j]))))
            except np.linalg.LinAlgError:  # a singular Jacobian: no correction, no verdict of convergence
                pass
    with np.errstate(invalid="ignore"):
        residual = np.where(finite, np.abs(np.where(finite[:, None], R, 0.0)).max(axis=1, initial=0.0), np.inf)
        bound = STEP_TOLERANCE * (1.0 + np.abs(np.where(finite[:, None], X, 0.0)).max(axis=1, initial=0.0))
        ok = finite & ((residual <= TOLERANCE) | (correction <= bound))
    return ok, correction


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
    F, J, solver = _functions(gen, controller)
    par = _params(gen, controller, p, p_model, k)
    n = F.size1_in(0)
    start = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    r0 = float(np.max(np.abs(np.array(F(start, par)))))
    if r0 == 0.0:
        return Equilibrium(start, 0.0, True, "the zero state (p_model = p)")
    with np.errstate(all="ignore"):
        x = np.array(solver(start, par), dtype=float).ravel()
        res = np.array(F(x, par), dtype=float).ravel()
        A = np.array(J(x, par), dtype=float)
    residual = float(np.max(np.abs(res))) if np.all(np.isfinite(res)) else float("inf")
    method = f"Newton's method (casadi rootfinder 'newton') on closed_loop_{controller.replace('-', '_')}"
    ok, correction = converged(x[None], res[None], A[None])
    if not ok[0]:
        return Equilibrium(None, residual, False, method, no_equilibrium(residual, float(correction[0]), x))
    return Equilibrium(x, residual, True, method)


def no_equilibrium(residual: float, correction: float, x) -> str:
    """Why Newton's method found no hover equilibrium, from its residual and its next correction there."""
    size = float(np.max(np.abs(x))) if np.all(np.isfinite(x)) else float("inf")
    why = (
        "the state is not finite"
        if not np.isfinite(size)
        else "the Jacobian is singular there"
        if not np.isfinite(correction)
        else f"its next correction {correction:.3g} exceeds {STEP_TOLERANCE:g} (1 + max |x|) = "
        f"{STEP_TOLERANCE * (1 + size):.3g}"
    )
    return (
        f"no hover equilibrium: Newton's method did not converge from the zero state in {MAX_ITER} "
        f"iterations (residual {residual:.3g} > {TOLERANCE:g}, and {why})"
    )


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

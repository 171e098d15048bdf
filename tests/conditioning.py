"""Tolerances of computed eigenvalues from their conditioning (the tests' comparisons of LAPACK results).

A backward-stable eigensolver (LAPACK's QR algorithm, behind numpy.linalg.eigvals
and scipy.linalg.schur) returns the exact eigenvalues of A + E with
||E|| <= p(n) eps ||A||; how the result moves with the BLAS kernel, the CPU or
the compiler is how the eigenvalues move under such an E. Taken here with
p(n) = n on the balanced matrix B = D^-1 A D (LAPACK's eigvals balances; the
eigenvalues are those of A):

* a simple eigenvalue lambda_i moves by at most kappa_i ||E|| to first order,
  kappa_i = ||x_i|| ||y_i|| / |y_i^H x_i| (right and left eigenvectors of B);
  that holds while kappa_i ||E|| is well below the distance to the nearest
  other eigenvalue;
* otherwise lambda_i belongs to a cluster of m eigenvalues that behave as a
  defective one: each moves like (kappa_c ||E|| / ||B||)^(1/m) ||B||, with
  kappa_c = ||P_c|| the norm of the cluster's spectral projector, while their
  mean moves by at most kappa_c ||E|| (the mean of a cluster is an analytic,
  well-conditioned function of the matrix).

Two computations of the same quantity (another kernel, another algorithm,
another rounding of A's entries of the same size) are then at most twice the
bound apart.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

EPS = np.finfo(float).eps


def _projector(B, members):
    """Spectral projector of B onto the eigenvalues ``members`` (ordered complex Schur form, one Sylvester solve).

    As pvtol.studies.tuning.stability.projector, but the eigenvalues are selected by a disc about the cluster's
    centre reaching halfway to the nearest other eigenvalue, not by their values: LAPACK selects again
    after reordering, and the values of a defective cluster move by far more than eps (to eps^(1/m))
    between eigensolvers and on reordering.
    """
    n, m = B.shape[0], len(members)
    if m == n:
        return np.eye(n)
    centre = np.mean(members)
    ev = np.linalg.eigvals(B)
    dist = np.sort(np.abs(ev - centre))
    radius = 0.5 * (dist[m - 1] + dist[m])  # between the cluster's farthest member and the nearest other value
    T, Z, sdim = sla.schur(B.astype(complex), output="complex", sort=lambda z: bool(abs(z - centre) <= radius))
    if sdim != m:
        raise np.linalg.LinAlgError(f"Schur reordering selected {sdim} eigenvalues for a cluster of {m}")
    X = sla.solve_sylvester(T[:m, :m], -T[m:, m:], T[:m, m:])
    P = np.zeros_like(T)
    P[:m, :m] = np.eye(m)
    P[:m, m:] = X
    return Z @ P @ Z.conj().T


def backward_error(A) -> tuple:
    """(B, ||E||): A balanced, and the backward error n eps ||B||_2 of an eigensolver on it."""
    B = sla.matrix_balance(np.asarray(A, dtype=float), permute=False)[0]
    return B, B.shape[0] * EPS * np.linalg.norm(B, 2)


def eigenvalue_bound(A, index) -> dict:
    """How far the computed eigenvalue ``index`` of eig(A, sorted as numpy.linalg.eigvals) may move.

    Returns a dict: ``value`` (the eigenvalue), ``bound`` (on |delta lambda|), ``cluster`` (the indices,
    into scipy's eigenvalues ``ev``, of the eigenvalues it moves with, itself alone if simple), ``mean_bound``
    (on the move of the cluster's mean), ``kappa`` (of the eigenvalue, or of the cluster's projector) and
    ``regime`` ('simple' or 'cluster of m').
    """
    B, e = backward_error(A)
    ev, vl, vr = sla.eig(B, left=True, right=True)
    target = np.linalg.eigvals(np.asarray(A, dtype=float))[index]
    i = int(np.argmin(np.abs(ev - target)))
    kappa = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0) / np.abs(np.sum(vl.conj() * vr, axis=0))
    first = kappa * e
    gap = np.abs(ev[:, None] - ev[None, :]) + np.diag(np.full(ev.size, np.inf))
    if first[i] < 0.1 * gap[i].min():
        return {
            "value": ev[i],
            "bound": float(first[i]),
            "cluster": [i],
            "mean_bound": float(first[i]),
            "kappa": float(kappa[i]),
            "regime": "simple",
            "ev": ev,
        }
    # a cluster: the eigenvalues within reach of each other's first-order moves (transitively)
    members = {i}
    while True:
        reach = max(first[j] for j in members)
        grown = members | {j for j in range(ev.size) for k in members if gap[k, j] <= 10 * max(reach, first[j])}
        if grown == members:
            break
        members = grown
    cluster = sorted(members)
    m = len(cluster)
    kappa_c = np.linalg.norm(_projector(B, ev[cluster]), 2)
    scale = np.linalg.norm(B, 2)
    return {
        "value": ev[i],
        "bound": float((kappa_c * e / scale) ** (1.0 / m) * scale),
        "cluster": cluster,
        "mean_bound": float(kappa_c * e),
        "kappa": float(kappa_c),
        "regime": f"cluster of {m}",
        "ev": ev,
    }


def abscissa_bound(A) -> float:
    """How far a computed spectral abscissa max Re(eig(A)) may move: the largest bound of the eigenvalues
    whose real part may be the largest (within their bound of the computed maximum)."""
    ev = np.linalg.eigvals(np.asarray(A, dtype=float))
    top = ev.real.max()
    bounds = {}
    for idx in np.argsort(-ev.real):
        if idx in bounds:
            continue
        b = eigenvalue_bound(A, idx)
        bounds[idx] = b["bound"]
        if ev.real[idx] < top - 2 * max(bounds.values()):
            break
    return max(bounds.values())


def analyze_matrices(controller="adrc", parameters=None, model_parameters=None, gains_override=None) -> list:
    """The matrices whose eigenvalues ``pvtol.analyze`` reports, built as it builds them.

    ADRC variants: the closed loop's Jacobian at hover (the symbolic linearization with the model on the
    plant, else the AD Jacobian at Newton's equilibrium); sliding mode: the two equivalent-control matrices
    (their eigenvalues with the surface's own zero among them: a bound over all of them is the larger).
    """
    import pvtol
    from pvtol.core import gains
    from pvtol.core.controllers import function_name
    from pvtol.core.validation import resolve_model_parameters, resolve_parameters
    from pvtol.studies.equilibrium import hover_equilibrium, jacobian

    gen = pvtol.default_generated()
    p = resolve_parameters(gen, parameters)
    pm = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, pm, gains_override)
    name = f"{function_name(gen, controller)}_linearization"
    if name not in gen.manifest["functions"]:
        sd = gen.load("smc_sliding_dynamics")(p=p, k=k)
        return [np.array(sd[key]) for key in ("A_eq_h", "A_eq_theta")]
    if np.array_equal(p, pm):
        return [np.array(gen.load(name)(p=p, k=k)["A_cl"])]
    eq = hover_equilibrium(gen, controller, p, pm, k)
    return [jacobian(gen, controller, eq.x, p, pm, k)]


def analyze_abscissa_bound(controller="adrc", **kwargs) -> float:
    """``abscissa_bound`` of what ``pvtol.analyze(controller, **kwargs)`` reports as max_real."""
    return max(abscissa_bound(A) for A in analyze_matrices(controller, **kwargs))


def cluster_mean_bound(A, values) -> float:
    """How far the mean of the computed eigenvalues ``values`` (a cluster of eig(A)) may move: ||P|| ||E||.

    trace(P E) / m is the mean's first-order move, and |trace(P E)| <= m ||P E||_2 (P E has rank m).
    """
    B, e = backward_error(A)
    ev = np.diag(sla.schur(B.astype(complex), output="complex")[0])
    free, members = list(range(ev.size)), []
    for v in np.atleast_1d(values):  # the nearest Schur value not taken yet (a defective cluster's values
        j = min(free, key=lambda i: abs(ev[i] - v))  # move between the two computations)
        free.remove(j)
        members.append(ev[j])
    return float(np.linalg.norm(_projector(B, np.array(members)), 2) * e)

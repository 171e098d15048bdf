"""Stability at hover as a smooth constraint on the gains, with its exact gradient.

The constraint of ``pvtol tune`` is the closed loop's spectral abscissa at its
hover equilibrium, for every plant of the box (controller at its nominal
model): max Re(lambda) <= -sigma. The spectral abscissa is not smooth where
eigenvalues meet, and the ADRC loops meet there by construction: each observer
is designed on (s^2 + 2 eps w_n s + w_n^2)^k, so at the nominal plant its
error poles are a k-fold, defective eigenvalue (the slowest one of ``adrc`` is
the triple -0.134 of the F3 observer). There the sensitivity of one
eigenvalue, w^H dA v / (w^H v), is unbounded (w^H v -> 0), and numerically the
triple is three eigenvalues 1e-5 apart with useless derivatives.

Formulation used here:

* eigenvalues closer than ``CLUSTER_TOL`` (relative) are taken as one cluster,
  and the cluster is represented by its mean. The mean of a cluster is an
  analytic function of A (trace of A on its invariant subspace / size) even
  when the cluster is defective; its derivative is ``trace(P dA) / m`` with P
  the spectral projector of the cluster, computed stably from an ordered Schur
  form and one Sylvester equation (no eigenvectors);
* the largest real part is replaced by the smooth maximum
  ``s = log(sum_c m_c exp(beta Re mean_c)) / beta`` (``[tuning] softmax_beta``),
  which lies between the spectral abscissa and it plus log(n) / beta: the
  constraint s <= -sigma implies max Re(lambda) <= -sigma (up to the cluster
  spread, below CLUSTER_TOL), and it is smooth where eigenvalues cross;
* dA/dk is the total derivative through the equilibrium: with the
  controller's model off the plant the hover state x* moves with k, and
  dx*/dk = -(dF/dx)^-1 dF/dk (implicit function theorem; dF/dx is A itself).
  Everything is CasADi's automatic differentiation of the generated closed
  loop (no formula retyped).

The RK4 bound of the tuner uses the same clusters: the largest |mean_c| * dt,
a plain maximum (the fastest cluster is isolated in these loops).
"""

from __future__ import annotations

from functools import cache

import casadi as ca
import numpy as np
import scipy.linalg as sla
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ...contract.errors import InputError
from ..equilibrium import _params, hover_equilibrium, hover_rhs

#: eigenvalues within CLUSTER_TOL * (1 + |lambda|) of each other form one cluster
CLUSTER_TOL = 1e-3


@cache
def _functions(gen, controller):
    """CasADi functions of the hover problem: jac(x, par) -> (A, dF/dpar); sens(x, par, G) -> grad of <G, A>."""
    x, par, f, n_pp = hover_rhs(gen, controller)
    n = x.numel()
    A = ca.jacobian(f, x)
    G = ca.SX.sym("G", n, n)
    phi = ca.sum1(ca.sum2(G * A))
    jac = ca.Function("hover_jac", [x, par], [A, ca.jacobian(f, par)])
    sens = ca.Function("hover_sens", [x, par, G], [ca.gradient(phi, x), ca.gradient(phi, par)])
    return jac, sens, n_pp


def clusters(ev: np.ndarray) -> list:
    """Index lists of eigenvalues closer than CLUSTER_TOL * (1 + |lambda|) (transitively): the connected
    components of that closeness graph (scipy.sparse.csgraph), each sorted, in the order of their first index."""
    ev = np.asarray(ev)
    mag = np.abs(ev)
    close = np.abs(ev[:, None] - ev[None, :]) <= CLUSTER_TOL * (1 + np.minimum(mag[:, None], mag[None, :]))
    count, label = connected_components(csr_matrix(close), directed=False)
    groups = [np.flatnonzero(label == c).tolist() for c in range(count)]
    return sorted(groups, key=lambda g: g[0])


def projector(A: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Spectral projector onto the invariant subspace of the eigenvalues ``members`` (ordered Schur form).

    ``members`` are diagonal entries of ``A``'s complex Schur form (``schur_eigenvalues``): LAPACK's
    reordering selects them by the same computed values.
    """
    tol = 1e-9 * (1 + np.abs(members).max())
    T, Z, sdim = sla.schur(A.astype(complex), output="complex", sort=lambda z: bool(np.min(np.abs(members - z)) <= tol))
    m = members.size
    if sdim != m:
        raise np.linalg.LinAlgError(f"Schur reordering selected {sdim} eigenvalues for a cluster of {m}")
    X = sla.solve_sylvester(T[:m, :m], -T[m:, m:], T[:m, m:])
    P = np.zeros_like(T)
    P[:m, :m] = np.eye(m)
    P[:m, m:] = X
    return Z @ P @ Z.conj().T


def _smooth_max(values: np.ndarray, sizes: np.ndarray, beta: float) -> tuple:
    """(s, e): the log-sum-exp maximum of ``values`` (each counted ``sizes`` times) at sharpness ``beta``, and the
    terms e (their weights are e / e.sum())."""
    top = values.max()
    e = sizes * np.exp(beta * (values - top))
    return top + np.log(e.sum()) / beta, e


def _equilibrium(gen, controller, p, p_model, k, x0):
    """The hover equilibrium from ``x0`` (the last one: a warm start), else from the zero state."""
    eq = hover_equilibrium(gen, controller, p, p_model, k, x0=x0)
    if not eq.found and x0 is not None:
        eq = hover_equilibrium(gen, controller, p, p_model, k)
    return eq


def smooth_abscissa(A: np.ndarray, beta: float, dt: float):
    """(s, dS/dA, rho dt, d(rho dt)/dA, eigenvalues): smooth max of Re over clusters, largest |mean_c| dt."""
    ev = np.diag(sla.schur(A.astype(complex), output="complex")[0])
    groups = clusters(ev)
    means = np.array([ev[g].mean() for g in groups])
    sizes = np.array([len(g) for g in groups], dtype=float)
    re = means.real
    s, e = _smooth_max(re, sizes, beta)
    weights = e / e.sum()
    G = np.zeros(A.shape)
    fastest = int(np.argmax(np.abs(means)))
    G_rho = None
    for c, g in enumerate(groups):
        if weights[c] < 1e-14 and c != fastest:
            continue
        P = projector(A, ev[g])
        # d Re(mean_c) / dA = Re(P^T) / m_c; weight of mean_c in s is m_c exp(beta re_c) / sum
        if weights[c] >= 1e-14:
            G += weights[c] * np.real(P.T)
        if c == fastest:
            lam = means[c]
            G_rho = dt * np.real(np.conj(lam) / abs(lam) * P.T) / sizes[c]
    return s, G, dt * abs(means[fastest]), G_rho, ev


class HoverStability:
    """Smooth spectral abscissa and RK4 bound of one plant, and their gradients in the gains.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
        An ADRC variant.
    p, p_model : ndarray
        The plant and the controller's model of it.
    beta : float
        Sharpness of the smooth maximum (1/s).
    dt : float
        RK4 step of the scenario (s).
    """

    def __init__(self, gen, controller, p, p_model, beta, dt):
        self.gen, self.controller = gen, controller
        self.p, self.p_model = np.asarray(p, dtype=float), np.asarray(p_model, dtype=float)
        self.beta, self.dt = float(beta), float(dt)
        self._x = None  # last equilibrium: Newton's start for the next

    def evaluate(self, k) -> dict:
        """``s``, ``ds_dk``, ``rk4`` (= rho dt), ``drk4_dk``, ``eigenvalues``, ``max_real``; None if no hover."""
        jac, sens, n_p = _functions(self.gen, self.controller)
        eq = _equilibrium(self.gen, self.controller, self.p, self.p_model, k, self._x)
        if not eq.found:
            return None
        self._x = eq.x
        par = _params(self.gen, self.controller, self.p, self.p_model, k)
        A, F_par = (np.array(m, dtype=float) for m in jac(eq.x, par))
        s, G, rk, G_rho, ev = smooth_abscissa(A, self.beta, self.dt)
        out = {
            "s": float(s),
            "rk4": float(rk),
            "eigenvalues": ev,
            "max_real": float(ev.real.max()),
            "equilibrium": eq.x,
        }
        for key, Gm in (("ds_dk", G), ("drk4_dk", G_rho)):
            phi_x, phi_par = (np.array(v, dtype=float).ravel() for v in sens(eq.x, par, Gm))
            y = np.linalg.solve(A.T, phi_x)  # the equilibrium moves with k: dx*/dk = -A^-1 dF/dk
            total = phi_par - F_par.T @ y
            out[key] = total[n_p:]
        return out


#: the relative step of the central differences of the sampled loop's constraint gradient (in each gain)
FD_STEP = 1e-6


def smooth_equivalent_abscissa(M: np.ndarray, beta: float, T: float):
    """(s, equivalent abscissa, eigenvalues) of a sampled loop's matrix M: the smooth maximum over the clusters of its
    eigenvalues' continuous equivalents lambda = log(mu) / T (as ``smooth_abscissa`` over Re), and the true log(rho)
    / T.

    A continuous eigenvalue lambda appears as mu = exp(lambda T), Re(log(mu) / T) = log|mu| / T: the two constraints
    read alike, and clustering the equivalents (not the mu) keeps CLUSTER_TOL in the same units as the continuous
    constraint's (a spread of 1e-3 in mu is one of 1e-3 / T in rate). Eigenvalues at 0 (held states a loop may have)
    do not bound the decay and are left out.
    """
    ev = np.linalg.eigvals(M)
    keep = np.abs(ev) > 1e-300
    lam = np.log(ev[keep].astype(complex)) / T
    groups = clusters(lam)
    rates = np.array([lam[g].real.mean() for g in groups])
    sizes = np.array([len(g) for g in groups], dtype=float)
    s = _smooth_max(rates, sizes, beta)[0]
    rho = np.abs(ev).max()
    return float(s), float(np.log(rho) / T) if rho > 0 else -np.inf, ev


class SampledHoverStability:
    """The stability constraint of the loop a tune is for, when it is the sampled-data loop (or has actuator lags).

    The matrix is pvtol.studies.sampled_analysis's (the loop of ``implementation`` at its samples, the plant and
    lagged actuators held exactly, the delay split, the discrete observers) at the hover equilibrium of the
    gains, whose spectral radius ``pvtol.analyze`` reports: the constraint is its smooth equivalent abscissa
    (``smooth_equivalent_abscissa``) <= -sigma, the continuous rate that decays as fast. Its gradient in the gains
    is by central differences (``FD_STEP`` relative), the equilibrium solved afresh at each. The RK4 bound of the
    continuous constraint has no counterpart: the observers and the law run at the samples, RK4 integrates only the
    plant and its actuators, which the gains do not move (``rk4`` reports the plant's max |lambda| dt).

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
        An ADRC variant.
    p, p_model : ndarray
        The plant and the controller's model of it.
    beta : float
        Sharpness of the smooth maximum (1/s).
    implementation : pvtol.Implementation
        With a sample period.
    dt : float
        RK4 step of the scenario (s), for the plant's ``rk4`` figure.
    wrt : sequence of int, optional
        The entries of k whose derivative is wanted (the decision gains); default every entry.
    """

    def __init__(self, gen, controller, p, p_model, beta, implementation, dt, wrt=None):
        from .. import sampled_analysis

        if implementation.sample_period is None:
            raise InputError("SampledHoverStability needs an implementation with a sample period")
        self.gen, self.controller, self.impl = gen, controller, implementation
        self.p, self.p_model = np.asarray(p, dtype=float), np.asarray(p_model, dtype=float)
        self.beta, self.dt, self.wrt = float(beta), float(dt), wrt
        self._jac = sampled_analysis.jacobians(gen, controller)
        self._matrix = sampled_analysis.point_matrix
        from ...core.implementation import observer_blocks

        self._blocks = observer_blocks(gen, controller)
        self._x = None

    def _value(self, k, plant=True):
        """(s, equivalent abscissa, eigenvalues, x*, plant's max |lambda| dt or None without ``plant``) at gains k;
        None without a hover."""
        eq = _equilibrium(self.gen, self.controller, self.p, self.p_model, k, self._x)
        if not eq.found:
            return None
        out = self._jac(x=eq.x, params=_params(self.gen, self.controller, self.p, self.p_model, k))
        J = {key: np.array(v, dtype=float) for key, v in out.items()}
        M = self._matrix(J, self.impl, self._blocks)
        s, eq_abscissa, ev = smooth_equivalent_abscissa(M, self.beta, self.impl.sample_period)
        rk4 = float(np.abs(np.linalg.eigvals(J["A_x"])).max()) * self.dt if plant else None
        return s, eq_abscissa, ev, eq.x, rk4

    def evaluate(self, k) -> dict:
        """``s``, ``ds_dk``, ``rk4`` (the plant's max |lambda| dt), ``drk4_dk`` (0), ``eigenvalues`` (of the discrete
        loop), ``max_real`` (its equivalent abscissa log(rho) / T_s); None if no hover equilibrium."""
        k = np.asarray(k, dtype=float)
        base = self._value(k)
        if base is None:
            return None
        s, eq_abscissa, ev, x, plant = base
        self._x = x
        grad = np.zeros(k.size)
        for i in range(k.size) if self.wrt is None else self.wrt:
            h = FD_STEP * max(abs(k[i]), 1e-12)
            hi, lo = k.copy(), k.copy()
            hi[i] += h
            lo[i] -= h
            up, down = self._value(hi, plant=False), self._value(lo, plant=False)  # both from the base's x
            if up is None or down is None:
                return None
            grad[i] = (up[0] - down[0]) / (2 * h)
        return {
            "s": s,
            "ds_dk": grad,
            "rk4": plant,
            "drk4_dk": np.zeros(k.size),
            "eigenvalues": ev,
            "max_real": eq_abscissa,
            "equilibrium": x,
        }

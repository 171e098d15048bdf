"""The linear analysis of the implementation model at hover: sampled-data loop, computation delay, actuator lags.

The closed loop of pvtol/contract/sampled.py linearized at the hover equilibrium,
from the generated pieces alone (nothing retyped):

* the plant ``plant_ode`` (the Lagrangian model (1)-(4)) and its Jacobians
  A_x = df/dx, B_u = df/du at the equilibrium, by CasADi's automatic
  differentiation; a channel with a first-order lag tau_i adds the actuator state
  a_i' = (u_i - a_i) / tau_i, whose output the plant receives; a channel without
  lag feeds the plant directly. Together: w' = A_w w + B_w u, w = (x, a_lagged);
* the controller ``sampled_law_<c>``: the command u, the observers' measured
  outputs m and known inputs nu as functions of the measured positions z and the
  observer state xo, differentiated at the equilibrium;
* the observers' linear form xo' = A_o xo + B_m m + B_nu nu of
  ``observer_matrices_<c>`` (the ESOs (15), (30), (44); derive/control/sampled.py).

**Discrete time** (a sample period T_s): at the sample instants t_k the loop is
s_{k+1} = M s_k with s = (w, xo) and, when delay > 0, (nu_{k-1}, u_{k-1}) as well:

    u_k = G_ux x_k + G_uo xo_k,  m_k = G_mx x_k + G_mo xo_k,  nu_k = G_nx x_k + G_no xo_k,
    w_{k+1} = E_T w_k + E_{T-delay} Psi_delay B_w u_{k-1} + Psi_{T-delay} B_w u_k,
    xo_{k+1} = Phi xo_k + Gamma_m m_k + Gamma_0 nu_k + Gamma_1 nu_{k-1},

E_tau = exp(A_w tau) and Psi_tau = int_0^tau exp(A_w s) ds (the plant's exact
zero-order hold with the delay split: u_{k-1} over [0, delay), u_k after), and
Phi, Gamma_m, Gamma_0, Gamma_1 of ``pvtol.core.implementation.discrete_observer``,
the very matrices the simulation runs. Its eigenvalues mu, the spectral radius
rho = max |mu| (stable: rho < 1) and the equivalent abscissa log(rho) / T_s, the
continuous-time rate that decays as fast per second (a continuous eigenvalue
lambda appears as mu = exp(lambda T_s)), so that discrete and continuous maps
compare.

**Continuous time with actuator lags** (no sample period): the same pieces with
the observers continuous, (w, xo)' = A_cl (w, xo), and its spectral abscissa.
Without lag it is the Jacobian of the continuous closed loop
(``closed_loop_<c>``), built here from other generated functions.

The equilibrium is the continuous loop's hover equilibrium
(pvtol.studies.equilibrium; the zero state when p_model = p), with the reference
amplitude 0. It is a fixed point of the sampled loop too: there xdot = f(x, u) = 0
with u constant and A_o xo + B_m m + B_nu nu = 0 with m, nu constant, so the plant,
held at that u over any interval, stays; the lag states sit at a = u; and every
discretization of the observers (forward Euler xo + T f, the exact flow of a
constant input) maps xo to itself, whatever the delay, since nu_{k-1} = nu_k.

The sliding-mode laws have no linearization (their switching term is a sign
function of the surfaces): they are refused here, to be studied by simulation.
"""

from __future__ import annotations

import contextlib
import math
import os
from concurrent.futures import ThreadPoolExecutor
from functools import cache

import casadi as ca
import numpy as np

from ..contract.errors import InputError
from ..core import implementation
from ..core.implementation import Implementation

#: points per chunk of a threaded evaluation (each chunk's eigenvalues are one batched LAPACK call)
CHUNK = 256


def threads() -> int:
    """Threads of a linear map's evaluation: every core (``os.sched_getaffinity`` where available)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def in_chunks(fn, n: int, *arrays):
    """``fn(*chunk)`` over chunks of the leading axis of ``arrays`` on ``threads()`` threads, concatenated.

    Each point is computed by the same calls whatever the chunking (numpy's LAPACK per matrix of a
    stack), so the result is the serial evaluation's, bit for bit; LAPACK releases the GIL. OpenBLAS
    runs on one thread meanwhile (``one_blas_thread``).
    """
    if n <= CHUNK or threads() == 1:
        with one_blas_thread():
            return fn(*arrays)
    bounds = list(range(0, n, CHUNK)) + [n]
    with one_blas_thread(), ThreadPoolExecutor(threads()) as pool:
        parts = list(pool.map(lambda ab: fn(*(a[ab[0] : ab[1]] for a in arrays)), zip(bounds[:-1], bounds[1:])))
    return np.concatenate(parts)


def one_blas_thread():
    """A context with OpenBLAS on one thread (threadpoolctl): the threads of ``in_chunks`` are the parallelism.

    OpenBLAS's own threads on matrices of this size only wait for each other, and on a busy machine
    they cost far more than they compute (a 32 x 32 expm: 0.1 ms on one thread, 18 ms on two
    measured with the machine's other cores busy).
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency; without it OpenBLAS keeps its threads
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def linearizable(gen, controller) -> None:
    """Raise ValueError unless ``controller`` has observers in linear form (the ADRC variants)."""
    entry = gen.controller(controller)["sampled"]
    if entry["observer_matrices_function"] is None:
        raise InputError(
            f"controller {controller!r}: the sliding-mode law has no linearization (its switching term is a sign "
            "function of the sliding surfaces), so its sampled-data loop, delay and actuator lags have no "
            "eigenvalues; study them by simulation instead: pvtol.simulate(controller, sample_period=..., "
            "actuator_lag=...)"
        )


@cache
def jacobians(gen, controller) -> ca.Function:
    """The loop's Jacobians at a state, by AD of the generated plant_ode, sampled_law_<c>, observer_matrices_<c>.

    ``f(x, params) -> (A_x, B_u, G_ux, G_uo, G_mx, G_mo, G_nx, G_no, A_o, B_m, B_nu, G_ax, G_ao, G_au,
    A_model, B_known, C, nu_inputs)``, x the continuous closed loop's state (plant, observers), params = (p, p_model, k)
    as pvtol.studies.equilibrium builds them (the reference amplitude 0), the law at t = 0 without wind.
    G_a* are the applied input's nu (``sampled_applied_<c>``) in x, xo and the applied input, at the
    command; A_model, B_known and C the observers' model and what each estimates (the current estimator).
    """
    linearizable(gen, controller)
    info = gen.controller(controller)
    entry = info["sampled"]
    plant = gen.load("plant_ode")
    law = gen.load(entry["law_function"])
    obs = gen.load(entry["observer_matrices_function"])
    n_p = gen.plant_states(controller)
    names = info["state_names"][:n_p]
    x = ca.SX.sym("x", len(info["state_names"]))
    p = ca.SX.sym("p", plant.size1_in("p"))
    pm = ca.SX.sym("p_model", law.size1_in("p_model"))
    k = ca.SX.sym("k", law.size1_in("k"))
    xp, xo = x[:n_p], x[n_p:]
    z = ca.vertcat(*[xp[names.index(r)] for r in entry["reads"]])
    lw = law(z=z, xo=xo, t=0, p_model=pm, k=k)
    u, m, nu = lw["u"], lw["m"], lw["nu"]
    # the plant's Jacobians in x and u at its own input, then evaluated at the law's command
    uu = ca.SX.sym("u", plant.size1_in("u"))
    fu = plant(x=xp, u=uu, d=ca.DM.zeros(plant.size1_in("d")), p=p)["xdot"]
    B_u = ca.substitute(ca.jacobian(fu, uu), uu, u)
    A_x = ca.substitute(ca.jacobian(fu, xp), uu, u)
    mats = obs(p_model=pm, k=k)
    # the applied input's nu (sampled_applied_<c>) at the command: the lag model's channel into the observers
    ua = ca.SX.sym("u_applied", 2)
    r_2 = lw["y"][entry["output_names"].index("r_2")]
    nu_a = gen.load(entry["applied_function"])(nu=nu, u=u, r_2delta=r_2, p_model=pm, u_applied=ua)["nu_applied"]
    model = gen.load(entry["observer_model_function"])(p_model=pm, k=k)
    C = implementation.estimate_matrix(gen, controller)
    outs = (
        [A_x, B_u]
        + [ca.jacobian(v, w) for v in (u, m, nu) for w in (xp, xo)]
        + [mats["A_o"], mats["B_m"], mats["B_nu"]]
        + [ca.substitute(ca.jacobian(nu_a, w), ua, u) for w in (xp, xo, ua)]
        + [model["A_model"], model["B_known"], ca.DM(C), ca.DM(entry["nu_inputs"])]
    )
    names_out = ["A_x", "B_u", "G_ux", "G_uo", "G_mx", "G_mo", "G_nx", "G_no", "A_o", "B_m", "B_nu"]
    names_out += ["G_ax", "G_ao", "G_au", "A_model", "B_known", "C", "nu_inputs"]
    return ca.Function(
        f"sampled_jacobians_{controller.replace('-', '_')}",
        [x, ca.vertcat(p, pm, k)],
        [ca.densify(o) for o in outs],
        ["x", "params"],
        names_out,
    )


def _plant_blocks(A_x, B_u, lags):
    """(A_w, B_w) of the plant with its lagged actuators at m points of one lag pattern.

    A_x (m, n_p, n_p), B_u (m, n_p, 2); ``lags`` (m, 2) of the points (tau_1, tau_2; 0: no lag), every
    point lagged on the same channels.
    """
    m, n_p = A_x.shape[0], A_x.shape[1]
    on = [i for i in range(2) if lags[0, i] > 0]
    n_w = n_p + len(on)
    A_w = np.zeros((m, n_w, n_w))
    B_w = np.zeros((m, n_w, 2))
    A_w[:, :n_p, :n_p] = A_x
    for i in range(2):
        if i in on:
            j = n_p + on.index(i)
            A_w[:, :n_p, j] = B_u[:, :, i]
            A_w[:, j, j] = -1.0 / lags[:, i]
            B_w[:, j, i] = 1.0 / lags[:, i]
        else:
            B_w[:, :n_p, i] = B_u[:, :, i]
    return A_w, B_w


def _continuous_matrices(J: dict, lags) -> np.ndarray:
    """A_cl of (w, xo)' at m points of one lag pattern: J the ``jacobians`` outputs there (m, rows, cols)."""
    A_w, B_w = _plant_blocks(J["A_x"], J["B_u"], lags)
    m, n_p, n_w, n_o = A_w.shape[0], J["A_x"].shape[1], A_w.shape[1], J["A_o"].shape[1]
    A = np.zeros((m, n_w + n_o, n_w + n_o))
    A[:, :n_w, :n_w] = A_w
    A[:, :n_w, :n_p] += B_w @ J["G_ux"]
    A[:, :n_w, n_w:] = B_w @ J["G_uo"]
    A[:, n_w:, :n_p] = J["B_m"] @ J["G_mx"] + J["B_nu"] @ J["G_nx"]
    A[:, n_w:, n_w:] = J["A_o"] + J["B_m"] @ J["G_mo"] + J["B_nu"] @ J["G_no"]
    return A


def _unique(*arrays) -> tuple:
    """(first, inverse): the first point of each distinct system of the stacks ``arrays`` (m, ...), by the
    bytes of its rows, and each point's, so that a stack's discretizations are computed once a system."""
    key = np.concatenate([np.ascontiguousarray(a, dtype=float).reshape(a.shape[0], -1) for a in arrays], axis=1)
    seen, first = {}, []
    inverse = np.empty(key.shape[0], dtype=int)
    for j, row in enumerate(key):
        inverse[j] = seen.setdefault(row.tobytes(), len(first))
        if inverse[j] == len(first):
            first.append(j)
    return np.array(first, dtype=int), inverse


def _discrete_matrices(J: dict, impls, lags, blocks) -> np.ndarray:
    """M of s_{k+1} = M s_k at m points of one structure (see the module docstring): J the ``jacobians``
    outputs there (m, rows, cols), ``impls`` theirs (one ``_structure``), ``blocks`` the observers'
    (``implementation.observer_blocks``).

    s = (w, xo, [nu_{k-1}, u_{k-1} with a delay], [a: the controller's lag model, inputs it models lagged]).
    The law reads x_hat = P xo + Q x: xo itself (predictive), or xo corrected with the sample,
    x_hat = xo + L_d (m(x_hat) - C xo) solved for x_hat (current; ``implementation.current_gain``). The
    observers take nu of the law, or with the applied input through the lag model the applied nu of the
    model's mean output (limits inactive at hover: clipping is the identity there). The plant's and the
    observers' discretizations are ``implementation.discrete_observer`` on the stacks, once per distinct system.
    """
    A_w, B_w = _plant_blocks(J["A_x"], J["B_u"], lags)
    m, n_p, n_w, n_o = A_w.shape[0], J["A_x"].shape[1], A_w.shape[1], J["A_o"].shape[1]
    n_nu = J["B_nu"].shape[2]
    T = np.array([s.sample_period for s in impls], dtype=float)
    delay = np.array([s.delay for s in impls], dtype=float)
    # the plant's exact hold with the split: the zero-order hold of discrete_observer with no held m
    first, inv = _unique(A_w, B_w, T, delay)
    plant = implementation.discrete_observer(
        A_w[first], np.zeros((first.size, n_w, 0)), B_w[first], T[first], delay[first], "zoh"
    )
    E, G0w, G1w = (plant[i][inv] for i in (0, 2, 3))
    method = impls[0].discretization
    current = impls[0].estimator == "current"
    A, B_m, B_nu = (J["A_model"], J["B_known"], J["B_nu"]) if current else (J["A_o"], J["B_m"], J["B_nu"])
    if method == "forward-euler":  # elementwise: cheaper than finding the distinct ones
        Phi, Gm, G0, G1 = implementation.discrete_observer(A, B_m, B_nu, T, delay, method)
    else:
        first, inv = _unique(A, B_m, B_nu, T, delay)
        obs = implementation.discrete_observer(
            A[first], B_m[first], B_nu[first], T[first], delay[first], method, blocks
        )
        Phi, Gm, G0, G1 = (o[inv] for o in obs)
    eye_o = np.broadcast_to(np.eye(n_o), (m, n_o, n_o))
    if current:
        if not blocks:
            raise InputError(
                "estimator = 'current': the analysis places the current estimator's poles block by block; give "
                "the observers' blocks (pvtol.core.implementation.observer_blocks(gen, controller))"
            )
        Lg = np.stack(
            [implementation.current_gain(J["A_o"][j], Phi[j], J["C"][j], blocks, T[j], method) for j in range(m)]
        )
        R = np.linalg.inv(eye_o - Lg @ J["G_mo"])
        P, Q = R @ (eye_o - Lg @ J["C"]), R @ Lg @ J["G_mx"]
    else:
        P, Q = eye_o, np.zeros((m, n_o, n_p))
    late = impls[0].delay > 0
    model_lag = [i for i in range(2) if impls[0].controller_actuator_lag[i] > 0]
    modelled = impls[0].observer_input == "applied" and bool(model_lag)
    i_o = n_w
    i_nu, i_u = n_w + n_o, n_w + n_o + n_nu
    i_a = n_w + n_o + (n_nu + 2 if late else 0)
    n = i_a + (len(model_lag) if modelled else 0)
    # the law's reads as rows over s: x = w[:n_p], x_hat = P xo + Q x
    X = np.zeros((m, n_p, n))
    X[:, :, :n_p] = np.eye(n_p)
    Xh = np.zeros((m, n_o, n))
    Xh[:, :, :n_p] = Q
    Xh[:, :, i_o : i_o + n_o] = P
    U = J["G_ux"] @ X + J["G_uo"] @ Xh
    Mk = J["G_mx"] @ X + J["G_mo"] @ Xh
    U_prev = np.zeros((m, 2, n))
    if late:
        U_prev[:, :, i_u : i_u + 2] = np.eye(2)
    if modelled:
        coeffs = [
            np.array([implementation.lag_model(s.controller_actuator_lag[i], s.sample_period, s.delay) for s in impls])
            for i in range(2)
        ]
        Ua = U.copy()  # the applied input the model says: its mean output where it models a lag
        Anext = np.zeros((m, len(model_lag), n))
        for r, i in enumerate(model_lag):
            phi, g0, g1, s_a, s0, s1 = (coeffs[i][:, c][:, None] for c in range(6))
            a_row = np.zeros((m, n))
            a_row[:, i_a + r] = 1.0
            Ua[:, i] = s_a * a_row + s0 * U[:, i] + s1 * U_prev[:, i]
            Anext[:, r] = phi * a_row + g0 * U[:, i] + g1 * U_prev[:, i]
        Nu = J["G_ax"] @ X + J["G_ao"] @ Xh + J["G_au"] @ Ua
    else:
        Nu = J["G_nx"] @ X + J["G_no"] @ Xh
    # nu_{k-1}: the state with a delay, nu_k where the lag model holds the delay (or without a delay: G1 = 0)
    Nu_prev = np.zeros((m, n_nu, n))
    if late:
        Nu_prev[:, :, i_nu:i_u] = np.eye(n_nu)
    if modelled:
        for j, i in enumerate(np.asarray(J["nu_inputs"][0]).reshape(-1).astype(int).tolist()):
            if i in model_lag:
                Nu_prev[:, j] = Nu[:, j]
    M = np.zeros((m, n, n))
    M[:, :n_w, :n_w] = E
    M[:, :n_w] += G0w @ U + G1w @ U_prev
    M[:, i_o : i_o + n_o] = Phi @ Xh + Gm @ Mk + G0 @ Nu + G1 @ Nu_prev
    if late:
        M[:, i_nu:i_u] = Nu
        M[:, i_u : i_u + 2] = U
    if modelled:
        M[:, i_a:] = Anext
    return M


def _structure(impl: Implementation) -> tuple:
    """What fixes the shape of a point's matrix: sampled or not, the lagged channels, a delay or none, the
    estimator, and the inputs the controller's actuator model lags."""
    return (
        impl.sample_period is None,
        impl.lagged,
        impl.sample_period is not None and impl.delay > 0,
        impl.estimator,
        impl.observer_input == "applied" and tuple(v > 0 for v in impl.controller_actuator_lag),
    )


def point_matrices(J: dict, impls, blocks=None) -> np.ndarray:
    """The matrices whose eigenvalues decide m points of one ``_structure``: J the ``jacobians`` outputs
    there (m, rows, cols), ``blocks`` the observers' (``implementation.observer_blocks``). Each point's
    matrix is the same whatever the other points (stacked products are computed matrix by matrix, as for
    one)."""
    lags = np.array([s.actuator_lag for s in impls], dtype=float).reshape(len(impls), 2)
    rotors = [s for s in impls if s.actuators == "rotors"]
    if any(s.actuator_lag[0] != s.actuator_lag[1] for s in rotors):
        raise InputError(
            "actuators = 'rotors' with unequal lags "
            f"{next(s.actuator_lag for s in rotors if s.actuator_lag[0] != s.actuator_lag[1])!r}: the analysis "
            "linearizes the rotors within their limits, where equal lags of f_1, f_2 are the same lags of u_1, "
            "u_2; unequal ones are not linearized (study them by simulation)"
        )
    if impls[0].sample_period is None:
        for s in impls:
            s.check_sampled("the linear analysis")
        return _continuous_matrices(J, lags)
    return _discrete_matrices(J, impls, lags, blocks)


def point_matrix(J: dict, impl: Implementation, blocks=None) -> np.ndarray:
    """The matrix of one point (``point_matrices``): J the ``jacobians`` outputs there (2-D arrays)."""
    return point_matrices({key: np.asarray(v)[None] for key, v in J.items()}, [impl], blocks)[0]


def discrete_matrix(J: dict, impl: Implementation, blocks=None) -> np.ndarray:
    """M of s_{k+1} = M s_k at one point with a sample period (``point_matrices``)."""
    if impl.sample_period is None:
        raise InputError("discrete_matrix needs an implementation with a sample period")
    return point_matrix(J, impl, blocks)


def values(eigenvalues: np.ndarray, impls) -> np.ndarray:
    """Per point: the spectral abscissa (continuous) or the equivalent abscissa log(rho) / T_s (discrete).

    ``eigenvalues``: (n, size) per point, ``impls``: n Implementations.
    """
    real_max = eigenvalues.real.max(axis=1)
    rho = np.abs(eigenvalues).max(axis=1)
    out = np.empty(len(impls))
    for j, s in enumerate(impls):
        if s.sample_period is None:
            out[j] = real_max[j]
        else:
            out[j] = math.log(rho[j]) / s.sample_period if rho[j] > 0 else -np.inf
    return out


def evaluate(jac: dict, impls, blocks=None) -> np.ndarray:
    """The value (``values``) of n points: ``jac`` {output: (n, rows, cols)}, ``impls`` n Implementations.

    Points of one structure (size of the matrix) are stacked; matrices and eigenvalues are computed
    in chunks on every core (``in_chunks``), each point by the same calls as alone.
    """
    n = len(impls)
    keys = list(jac)
    jac = {key: np.ascontiguousarray(jac[key]) for key in keys}  # C order, as one point alone: the same products

    def chunk(idx):
        out = np.empty(idx.size)
        groups = {}
        for i, j in enumerate(idx):
            groups.setdefault(_structure(impls[j]), []).append(i)
        for sel in groups.values():
            sel = np.array(sel)
            pts = [impls[j] for j in idx[sel]]
            mats = point_matrices({key: jac[key][idx[sel]] for key in keys}, pts, blocks)
            out[sel] = values(np.linalg.eigvals(mats), pts)
        return out

    return in_chunks(chunk, n, np.arange(n))


def eigen(gen, controller, x_eq, p, pm, k, impl: Implementation) -> tuple:
    """(eigenvalues, matrix) of one point at the equilibrium ``x_eq`` (``pvtol.analyze``'s evaluation)."""
    from .equilibrium import _params

    fn = jacobians(gen, controller)
    out = fn(x=np.asarray(x_eq, dtype=float), params=_params(gen, controller, p, pm, k))
    J = {key: np.array(out[key], dtype=float) for key in fn.name_out()}
    M = point_matrix(J, impl, implementation.observer_blocks(gen, controller))
    return np.linalg.eigvals(M), M

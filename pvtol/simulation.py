"""The paper's Section 4 scenario: a closed loop integrated with fixed-step RK4.

Take-off to y_d = 1 m around t = 10 s and landing around t = 20 s, from rest on
the ground with the pendulum at theta0, observers at zero, with or without the
random crosswind of Section 4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .derive import rk4

from . import gains, wind
from .backend import default_backend
from .validation import finite_scalar, resolve_parameters, step_count

METRIC_KEYS = ("ise_alpha", "int_u1_sq", "int_u2_sq", "ise_ey", "max_abs_x", "max_abs_theta", "diverged", "t_end")


@dataclass
class SimulationResult:
    """Trajectories and indices of one run.

    Attributes
    ----------
    controller : str
    t : ndarray (N+1,)
        Sample times.
    x : ndarray (N+1, 8)
        Plant states in the order of ``plant_ode`` (x_v, y_v, alpha, theta, rates).
    u : ndarray (N+1, 2)
        (u_1, u_2) at the samples.
    observer : ndarray (N+1, n_o)
        Observer states (empty for smc), named by ``observer_names``.
    signals : dict of str to ndarray (N+1,)
        Every output of the closed loop (alpha_d, y_d, e_y, observation errors O_*, ...).
    integrals : dict of str to ndarray (N+1,)
        Running RK4 integrals of the index integrands.
    wind : ndarray (N, 3)
        The wind d held over each step.
    metrics : dict
        Keys of ``METRIC_KEYS``: what ``metrics.json`` holds.
    divergence : str or None
        Why the run stopped early, if it did.
    """

    controller: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    observer: np.ndarray
    observer_names: list
    signals: dict
    integrals: dict
    wind: np.ndarray
    metrics: dict
    divergence: str | None = None
    parameters: np.ndarray = field(default=None)


def initial_state(gen, controller, theta0) -> np.ndarray:
    """At rest on the ground, pendulum at theta0, observers at zero."""
    info = gen.controller(controller)
    theta0 = finite_scalar("theta0", theta0)
    if abs(theta0) >= math.pi / 2:
        raise ValueError(f"theta0 = {theta0!r}: the pendulum must start above the horizontal (|theta0| < pi/2)")
    x0 = np.zeros(len(info["state_names"]) + len(info["index_names"]))
    x0[3] = theta0
    return x0


def health(gen, X: np.ndarray):
    """Index of the first sample that counts as diverged, and why (None, None if none).

    The criteria are derive.rk4.admissible_limits, the ones the monitored step of
    the Monte Carlo folds applies.
    """
    sim = gen.design["simulation"]
    checks = [(~np.isfinite(X).all(axis=1), rk4.NOT_FINITE)]
    for reason, indices, bound in rk4.admissible_limits(sim["position_bound"], sim["rate_bound"]):
        with np.errstate(invalid="ignore"):
            checks.append(((np.abs(X[:, list(indices)]) >= bound).any(axis=1), reason))
    first, why = None, None
    for mask, reason in checks:
        idx = np.flatnonzero(mask)
        if idx.size and (first is None or idx[0] < first):
            first, why = int(idx[0]), reason
    return first, why


def simulate(controller="adrc", wind_seed=None, theta0=None, dt=None, horizon=None, parameters=None,
             gains_override=None, generated=None, backend=None) -> SimulationResult:
    """Run the Section 4 scenario with one controller.

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed', 'smc'}
    wind_seed : int or None
        Seed of the crosswind; None means no wind.
    theta0 : float, optional
        Initial pendulum angle (rad); default from design.toml (0.1).
    dt, horizon : float, optional
        RK4 step and final time (s); defaults 0.01 and 30. horizon must be a multiple of dt.
    parameters : dict or sequence, optional
        Model parameters (see ``parameter_names``); defaults from assumptions.toml.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``.
    generated : pvtol.Generated, optional
        Another generated/ directory (e.g. derived from other assumptions).
    backend : pvtol.backend.Backend, optional
        Evaluation path; default: compiled C if a compiler works, else the CasADi VM.

    Returns
    -------
    SimulationResult
    """
    gen = generated or _generated_default()
    info = gen.controller(controller)
    sim = gen.design["simulation"]
    theta0 = sim["theta0"] if theta0 is None else theta0
    dt = sim["dt"] if dt is None else dt
    horizon = sim["horizon"] if horizon is None else horizon
    n_steps = step_count(dt, horizon)
    dt = float(dt)
    p = resolve_parameters(gen, parameters)
    k = gains.gain_vector(gen, controller, p, gains_override)
    xa0 = initial_state(gen, controller, theta0)
    be = backend or default_backend(gen)
    d = wind.wind_sequence(wind_seed, n_steps, gen.design["wind"]["scale"], generated=gen, backend=be)
    t = dt * np.arange(n_steps + 1)

    with np.errstate(all="ignore"):
        X = be.trajectory(controller, n_steps, xa0, t[:-1], d, p, k, dt)
    X = np.vstack([xa0, X])
    first, why = health(gen, X)
    last = X.shape[0] if first is None else first  # samples kept: 0 .. last-1
    if first is not None and first == 0:
        raise ValueError(f"the initial state is already outside the admissible region: {why}")
    X = X[:last]
    d_samples = np.vstack([d, d[-1:]])[:last]
    Y = be.outputs(controller, X[:, : len(info["state_names"])], t[:last], d_samples, p, k)
    n_x = len(info["state_names"])
    out_names = info["output_names"]
    signals = {name: Y[:, i] for i, name in enumerate(out_names)}
    integrals = {name: X[:, n_x + i] for i, name in enumerate(info["index_names"])}
    metrics = {name: float(integrals[name][-1]) for name in info["index_names"]}
    metrics["max_abs_x"] = float(np.abs(X[:, 0]).max())
    metrics["max_abs_theta"] = float(np.abs(X[:, 3]).max())
    metrics["diverged"] = first is not None
    metrics["t_end"] = float(t[last - 1])
    divergence = None if first is None else f"diverged at t = {t[first]:.2f} s: {why}"
    return SimulationResult(
        controller=controller, t=t[:last], x=X[:, :8],
        u=np.column_stack([signals["u_1"], signals["u_2"]]),
        observer=X[:, 8:n_x], observer_names=info["state_names"][8:],
        signals=signals, integrals=integrals, wind=d[: max(last - 1, 0)], metrics=metrics,
        divergence=divergence, parameters=p,
    )


def _generated_default():
    from . import default_generated

    return default_generated()

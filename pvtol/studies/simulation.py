"""The paper's Section 4 scenario: a closed loop integrated with fixed-step RK4.

Take-off to y_d = 1 m around t = 10 s and landing around t = 20 s, from rest on
the ground with the pendulum at theta0, observers at zero, with or without the
random crosswind of Section 4.
"""

from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..contract import rk4

from ..core import gains, implementation
from ..engines import wind
from ..engines.select import default_backend
from ..engines.backend import check_backend, sampled_state_names
from ..core.validation import (check_generated, check_memory, finite_scalar, resolve_model_parameters,
                               resolve_parameters, step_count, wind_seed as check_wind_seed)

#: What every run reports besides its controller's indices (``index_names`` in the manifest):
#: largest |x_v| and |theta|, lowest y_v, whether y_v went below the ground (y_v < 0: the
#: model has no ground contact, so such a run flies on through the ground), whether and
#: when the run diverged.
RUN_KEYS = ("max_abs_x", "max_abs_theta", "min_y", "below_ground", "diverged", "t_end")

_ALIVE = rk4.SIGNALS_MONITOR.index("alive")  # the column of the running admissibility in trajectory_signals' M


def metric_keys(gen, controller) -> list:
    """The keys of a run's ``metrics`` (and of ``metrics.json``): the indices, then RUN_KEYS.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    """
    return list(gen.controller(controller)["index_names"]) + list(RUN_KEYS)


def common_index_names(gen) -> list:
    """The indices defined the same for every controller: the only ones to compare controllers on.

    Parameters
    ----------
    gen : pvtol.Generated
    """
    lists = [gen.controller(c)["common_indices"] for c in gen.controller_names()]
    return [n for n in lists[0] if all(n in other for other in lists)]


@dataclass
class SimulationResult:
    """Trajectories and indices of one run.

    Attributes
    ----------
    controller : str
    t : ndarray (N+1,)
        Sample times.
    x : ndarray (N+1, 8)
        Plant states in the order of ``plant_ode`` (x_v, y_v, alpha, theta, rates), named by ``state_names``.
    u : ndarray (N+1, 2)
        (u_1, u_2) at the samples.
    observer : ndarray (N+1, n_o)
        Observer states (empty for smc), named by ``observer_names``.
    observer_names : list of str
        Names of the columns of ``observer`` (the controller's observer states).
    signals : dict of str to ndarray (N+1,)
        Every output of the closed loop (alpha_d, y_d, e_y, observation errors O_*, ...).
    integrals : dict of str to ndarray (N+1,)
        Running RK4 integrals of the index integrands.
    wind : ndarray (N, 3)
        The wind d over each step (a zero-order hold at the wind period of design.toml).
    metrics : dict
        Keys of ``metric_keys(gen, controller)``: what ``metrics.json`` holds.
    divergence : str or None
        Why the run stopped early, if it did.
    parameters, model_parameters : ndarray
        The plant's parameters and the controller's model of them.
    state_names : list of str
        Names of the columns of ``x`` (``x[:, r.state_names.index("theta")]`` is theta).
    implementation : dict or None
        The implementation model of a sampled-data run (``Implementation.as_dict``); None for the
        continuous loop.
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
    model_parameters: np.ndarray = field(default=None)
    state_names: list = field(default=None)
    implementation: dict = field(default=None)


def initial_state(gen, controller, theta0) -> np.ndarray:
    """At rest on the ground, pendulum at theta0, observers at zero."""
    gen.controller(controller)  # a ValueError naming the allowed ones if unknown
    lay = _layout(gen, controller)
    theta0 = finite_scalar("theta0", theta0)
    if abs(theta0) >= math.pi / 2:
        raise ValueError(f"theta0 = {theta0!r}: the pendulum must start above the horizontal (|theta0| < pi/2)")
    x0 = np.zeros(lay.n_xa)
    x0[lay.i_theta] = theta0
    return x0


@dataclass(frozen=True)
class _Layout:
    """Where simulate finds what in the state, outputs and indices of one controller (from the manifest)."""

    state_names: tuple
    n_x: int  # closed-loop states
    n_xa: int  # with the index integrals
    n_plant: int
    n_y: int
    i_theta: int
    u: object  # the columns (u_1, u_2) of the outputs: a slice if adjacent and in order, else their indices


@functools.lru_cache(maxsize=16)  # each holds its Generated alive
def _layout(gen, controller) -> _Layout:
    """The _Layout of ``controller`` in ``gen`` (known to the manifest): made once, not on every simulate."""
    info = gen.controller(controller)
    names, out = tuple(info["state_names"]), list(info["output_names"])
    idx = [out.index(w) for w in ("u_1", "u_2")]
    adjacent = idx == list(range(idx[0], idx[0] + len(idx)))
    return _Layout(state_names=names, n_x=len(names), n_xa=len(names) + len(info["index_names"]),
                   n_plant=gen.plant_states(controller), n_y=len(out), i_theta=rk4.state_index(names, "theta"),
                   u=slice(idx[0], idx[0] + len(idx)) if adjacent else idx)


@dataclass(frozen=True)
class _Run:
    """What simulate makes of (controller, theta0, dt, horizon, with wind or not): checked, then kept."""

    n_steps: int
    dt: float
    hold: int  # RK4 steps per wind sample (1 without wind: then any dt will do)
    xa0: np.ndarray  # read-only: the initial state, admissible


def _run_inputs(gen, controller, theta0, dt, horizon, windy: bool) -> _Run:
    """The _Run of simulate's arguments (None: design.toml's); made once for plain numbers (``_run_cache``)."""
    if all(v is None or type(v) is float or type(v) is int for v in (theta0, dt, horizon)):
        return _run_cache(gen, controller, theta0, dt, horizon, windy)  # typed: 1 and 1.0 apart, no bools
    return _make_run(gen, controller, theta0, dt, horizon, windy)


def _make_run(gen, controller, theta0, dt, horizon, windy: bool) -> _Run:
    """Check simulate's scenario arguments (ValueError naming the one at fault) and make its _Run."""
    sim = gen.design["simulation"]
    lay = _layout(gen, controller)
    theta0 = sim["theta0"] if theta0 is None else theta0
    dt = sim["dt"] if dt is None else dt
    horizon = sim["horizon"] if horizon is None else horizon
    n_steps = step_count(dt, horizon)
    # trajectory (with the states as returned and stacked), padded t and d, wind, outputs, signals
    check_memory(lambda: f"a run of {controller} over {n_steps} steps (dt = {dt!r}, horizon = {horizon!r})",
                 8 * (n_steps + 2 * gen.manifest["compiled"]["chunk"]) * (3 * lay.n_xa + lay.n_x + lay.n_y + 16),
                 "use a larger dt or a shorter horizon")
    dt = float(dt)
    xa0 = initial_state(gen, controller, theta0)
    first, why = health(gen, xa0[None, :], lay.state_names)
    if first is not None:
        raise ValueError(f"the initial state is already outside the admissible region: {why}")
    hold = wind.hold(gen, dt) if windy else 1
    xa0.flags.writeable = False
    return _Run(n_steps=n_steps, dt=dt, hold=hold, xa0=xa0)


_run_cache = functools.lru_cache(maxsize=32, typed=True)(_make_run)  # each holds its Generated alive


@functools.lru_cache(maxsize=16)
def _default_inputs(gen, controller) -> tuple:
    """(p, k) of a simulate with neither parameters, model parameters nor gains given: read-only, checked once."""
    p = resolve_parameters(gen, None)
    k = gains.gain_vector(gen, controller, p)
    p.flags.writeable = k.flags.writeable = False
    return p, k


@functools.lru_cache(maxsize=64)
def _limits(position_bound: float, rate_bound: float, state_names: tuple) -> tuple:
    """pvtol.contract.rk4.admissible_limits by state index, as (columns, bounds) of every limited state, and as their pairs."""
    limits = [(reason, [rk4.state_index(state_names, n) for n in names], bound)
              for reason, names, bound in rk4.admissible_limits(position_bound, rate_bound)]
    columns = np.array([i for _, idx, _ in limits for i in idx])
    bounds = np.array([bound for _, idx, bound in limits for _ in idx])
    return limits, columns, bounds, tuple(zip(columns.tolist(), bounds.tolist()))


def health(gen, X: np.ndarray, state_names, admissible=None):
    """Index of the first sample that counts as diverged, and why (None, None if none).

    The criteria are pvtol.contract.rk4.admissible_limits, the ones the monitored step of
    the Monte Carlo folds applies. ``admissible`` (optional, one entry per row of
    X) is 1.0 while every state up to that row was admissible, else 0.0, as the
    generated ``trajectory_signals`` computes it (its ``alive``): then only the
    first row and the first inadmissible one are examined here, for the reason.
    """
    sim = gen.design["simulation"]
    limits, columns, bounds, pairs = _limits(sim["position_bound"], sim["rate_bound"], tuple(state_names))
    if admissible is not None:
        # row 0 in Python floats: a few values, where numpy's per-call cost is most of the time
        x0 = X[0].tolist()
        if not (all(map(math.isfinite, x0)) and all(abs(x0[i]) < b for i, b in pairs)):
            return health(gen, X[:1], state_names)
        if admissible[-1] > 0:
            return None, None
        row = int(np.argmin(admissible))  # the first 0
        _, why = health(gen, X[row:row + 1], state_names)
        return row, why or rk4.NOT_FINITE  # (healthy tests finiteness on the sum of the states)
    with np.errstate(all="ignore"):
        # the common case in one pass: a finite sum (no state inf or NaN; finite states overflow it only far past
        # every limit, and then the rows are searched below) and every limit met by the largest |state|
        if np.isfinite(X.sum()) and (np.abs(X[:, columns]).max(axis=0, initial=0.0) < bounds).all():
            return None, None
    checks = [(~np.isfinite(X).all(axis=1), rk4.NOT_FINITE)]
    for reason, indices, bound in limits:
        with np.errstate(invalid="ignore"):
            checks.append(((np.abs(X[:, list(indices)]) >= bound).any(axis=1), reason))
    first, why = None, None
    for mask, reason in checks:
        idx = np.flatnonzero(mask)
        if idx.size and (first is None or idx[0] < first):
            first, why = int(idx[0]), reason
    return first, why


def rk4_amplification(z) -> np.ndarray:
    """|R(z)| of RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: a mode exp(lambda t) is stable under RK4 at step dt iff
    |R(lambda dt)| <= 1 (on the real axis for -2.785 <= z <= 0, on the imaginary axis for |z| <= 2.83)."""
    z = np.asarray(z, dtype=complex)
    return np.abs(1 + z * (1 + z * (1 / 2 + z * (1 / 6 + z / 24))))


@functools.lru_cache(maxsize=64)  # each holds its Generated alive
def _hover_spectrum(gen, controller, p: bytes, pm: bytes, k: bytes):
    """The closed loop's eigenvalues at hover (pvtol.analysis.hover_eigenvalues), None without an equilibrium."""
    from .analysis import hover_eigenvalues

    ev, _, _ = hover_eigenvalues(gen, controller, *(np.frombuffer(b) for b in (p, pm, k)))
    if ev is not None:
        ev.flags.writeable = False
    return ev


@functools.lru_cache(maxsize=256)
def _step_verdict(gen, controller, p: bytes, pm: bytes, k: bytes, dt: float) -> tuple:
    """(error, warning) of RK4 at step ``dt`` for the hover spectrum of (controller, p, pm, k): each a message or None.

    An error where some stable eigenvalue lambda has lambda dt outside RK4's stability region (the run would blow
    up by the integrator alone), a warning where max |lambda| dt exceeds ``[tuning] rk4_bound`` (stable, inaccurate).
    Unstable eigenvalues (Re >= 0) are the loop's own and are not judged here; no equilibrium: no verdict.
    """
    ev = _hover_spectrum(gen, controller, p, pm, k)
    if ev is None or ev.size == 0:
        return None, None
    stable = ev[ev.real < 0]
    where = f"the closed loop of {controller} at hover"
    if stable.size and (rk4_amplification(stable * dt) > 1.0).any():
        bad = stable[np.argmax(rk4_amplification(stable * dt))]
        lo, hi = 0.0, dt  # the largest step at which every stable lambda dt is inside the region (bisection)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if (rk4_amplification(stable * mid) <= 1.0).all() else (lo, mid)
        return (f"dt = {dt!r}: RK4 is unstable for {where}: its eigenvalue {bad.real:.4g}{bad.imag:+.4g}j gives "
                f"lambda dt = {bad.real * dt:.3g}{bad.imag * dt:+.3g}j, outside RK4's stability region "
                f"|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 (|R| = {rk4_amplification(bad * dt):.3g}; on the real "
                f"axis z >= -2.785); the run would diverge by the integrator alone: use dt < {lo:.4g}"), None
    bound = float(gen.design["tuning"]["rk4_bound"])
    top = float(np.abs(ev).max()) * dt
    if top > bound:
        return None, (f"dt = {dt!r}: max |lambda| dt = {top:.3g} for {where}, above [tuning] rk4_bound = {bound:g} of "
                      f"design.toml: RK4 is stable but inaccurate (use dt <= {bound / np.abs(ev).max():.3g})")
    return None, None


def check_step(gen, controller, p, pm, k, dt) -> None:
    """Refuse (ValueError) a dt at which RK4 is unstable for the loop's hover eigenvalues; warn where inaccurate.

    Cached per (controller, parameters, model parameters, gains, dt): a dictionary look-up after the first call.
    """
    error, warning = _step_verdict(gen, controller, p.tobytes(), pm.tobytes(), k.tobytes(), float(dt))
    if error:
        raise ValueError(error)
    if warning:
        warnings.warn(warning, RuntimeWarning, stacklevel=3)


def simulate(controller="adrc", wind_seed=None, theta0=None, dt=None, horizon=None, parameters=None,
             gains_override=None, generated=None, backend=None, model_parameters=None, sample_period=None,
             discretization=None, delay=None, noise=None, quantization=None, actuator_lag=None, limits=None,
             noise_seed=None) -> SimulationResult:
    """Run the Section 4 scenario with one controller.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``: 'adrc', 'adrc-printed', 'smc', ...).
    wind_seed : int, numpy.random.SeedSequence or None
        Seed of the crosswind (an integer >= 0); None means no wind.
    theta0 : float, optional
        Initial pendulum angle (rad); default from design.toml (0.1).
    dt, horizon : float, optional
        RK4 step and final time (s); defaults from design.toml ``[simulation]``. horizon
        must be a multiple of dt, and with wind dt must divide the wind period
        (``[wind] period``: the wind is a zero-order hold at that period).
    parameters : dict or sequence, optional
        The true plant's parameters (see ``parameter_names``): a dict of some
        names (the others from assumptions.toml) or a full vector; default:
        assumptions.toml.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``; each must
        satisfy its rule (``gain_rules`` of the manifest, e.g. sigma_1 > 0).
    generated : pvtol.Generated, optional
        Another generated/ directory (e.g. derived from other assumptions);
        default ``pvtol.default_generated()``.
    backend : pvtol.engines.backend.Backend, optional
        Evaluation path, built for ``generated``; default: compiled C if a
        compiler works, else the CasADi VM.
    model_parameters : dict or sequence, optional
        The parameters the controller was designed with (its cancellation
        terms, input gains, flat output, hover thrust, LQR surfaces); a dict of
        some names (the others from assumptions.toml) or a full vector;
        default: the same as ``parameters``.
    sample_period, discretization, delay, noise, quantization, actuator_lag, limits : optional
        The implementation model (pvtol.core.implementation; defaults: ``[implementation]`` of
        design.toml, the continuous loop). With a sample period the sampled-data loop runs
        (pvtol/contract/sampled.py): ``u`` is then the input the plant receives, ``signals``
        the controller's signals held from its last sample, ``observer`` its discrete observers.
    noise_seed : int or numpy.random.SeedSequence, optional
        Seed of the measurement noise (its own stream, ``implementation.noise_stream``);
        default: ``wind_seed``, or 0 without wind.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        For bad input (the message names the argument), for a run larger
        than ``pvtol.core.validation.MAX_STEPS`` steps or ``MAX_RUN_BYTES`` of memory,
        and for a dt at which RK4 is unstable for the closed loop's eigenvalues
        at hover (lambda dt outside ``|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1``).

    Warns
    -----
    RuntimeWarning
        Where ``max |lambda| dt`` at hover exceeds ``[tuning] rk4_bound`` of
        design.toml (stable, but RK4 inaccurate).
    """
    gen = _generated_default() if generated is None else check_generated(generated)
    info = gen.controller(controller)
    lay = _layout(gen, controller)
    wind_seed = check_wind_seed(wind_seed)
    check_backend(backend, gen)
    run = _run_inputs(gen, controller, theta0, dt, horizon, wind_seed is not None)
    n_steps, dt = run.n_steps, run.dt
    if parameters is None and model_parameters is None and gains_override is None:
        p, k = _default_inputs(gen, controller)  # checked once; k read by the kernel only
        p, pm = p.copy(), p.copy()
    else:
        p = resolve_parameters(gen, parameters)
        pm = resolve_model_parameters(gen, model_parameters, p)
        k = gains.gain_vector(gen, controller, pm, gains_override)
    impl = implementation.resolve(gen.design, dt, sample_period, discretization, delay, noise, quantization,
                                  actuator_lag, limits)
    if not impl.ideal:
        return _simulate_sampled(gen, controller, impl, run, wind_seed, noise_seed, p, pm, k, backend)
    check_step(gen, controller, p, pm, k, dt)
    be = backend or default_backend(gen)
    d = wind.wind_sequence(wind_seed, n_steps, gen.design["wind"]["scale"], hold=run.hold, generated=gen, backend=be)
    t = np.arange(n_steps + 1, dtype=float)
    t *= dt  # j * dt, as dt * np.arange(n_steps + 1), in place

    n_x = lay.n_x
    X, Y, M = be.trajectory_signals(controller, n_steps, run.xa0, t, d, p, pm, k, dt)  # samples 0 .. n_steps
    monitor = dict(zip(rk4.SIGNALS_MONITOR, M[-1].tolist()))  # over the admissible samples: the ones kept
    # row 0 (the initial state) was checked by _run_inputs: every row is admissible while alive is still 1
    first, why = (None, None) if monitor["alive"] > 0 else health(gen, X, lay.state_names, M[:, _ALIVE])
    last = X.shape[0] if first is None else first  # samples kept: 0 .. last-1
    X, Y = X[:last], Y[:last]
    out_names = info["output_names"]
    signals = dict(zip(out_names, Y.T))  # Y[:, i] by name (the rows of Y.T are those views)
    integrals = dict(zip(info["index_names"], X[:, n_x:].T))
    metrics = _metrics(info["index_names"], X[-1, n_x:], monitor, first, float(t[last - 1]))
    divergence = None if first is None else f"diverged at t = {t[first]:.2f} s: {why}"
    n_plant = lay.n_plant
    return SimulationResult(
        controller=controller, t=t[:last], x=X[:, :n_plant], u=Y[:, lay.u],
        observer=X[:, n_plant:n_x], observer_names=info["state_names"][n_plant:],
        signals=signals, integrals=integrals, wind=d[: max(last - 1, 0)], metrics=metrics,
        divergence=divergence, parameters=p, model_parameters=pm, state_names=info["state_names"][:n_plant],
    )


def _metrics(index_names, integrals, monitor, first, t_end) -> dict:
    """A run's ``metrics``: its indices (the final ``integrals``), the extremes of ``monitor``, divergence."""
    metrics = dict(zip(index_names, integrals.tolist()))
    for key in ("max_abs_x", "max_abs_theta", "min_y"):
        metrics[key] = monitor[key]
    metrics["below_ground"] = bool(metrics["min_y"] < 0)
    metrics["diverged"] = first is not None
    metrics["t_end"] = t_end
    return metrics


def check_lag(impl, dt) -> None:
    """Refuse an actuator lag that RK4 at step ``dt`` cannot integrate: -dt/tau outside its region (z >= -2.785)."""
    for i, tau in enumerate(impl.actuator_lag):
        if tau > 0 and dt / tau > 2.785:
            raise ValueError(f"actuator_lag[{i}] = {tau!r} s is too fast for RK4 at dt = {dt!r}: -dt/tau = "
                             f"{-dt / tau:.3g} is outside RK4's stability region (z >= -2.785); use dt < {2.785 * tau:.4g} "
                             "or a slower lag")


def sampled_initial_state(gen, controller, xa0) -> np.ndarray:
    """The sampled loop's state at t = 0 from the continuous one's ``xa0``: the same plant, everything else 0."""
    info = gen.controller(controller)
    n_plant = gen.plant_states(controller)
    n_x = len(sampled_state_names(info))
    out = np.zeros(n_x + len(info["index_names"]))
    out[:n_plant] = xa0[:n_plant]
    return out


def _simulate_sampled(gen, controller, impl, run, wind_seed, noise_seed, p, pm, k, backend) -> SimulationResult:
    """simulate() of the sampled-data loop (pvtol/contract/sampled.py)."""
    info = gen.controller(controller)
    n_steps, dt = run.n_steps, run.dt
    check_lag(impl, dt)
    be = backend or default_backend(gen)
    d = wind.wind_sequence(wind_seed, n_steps, gen.design["wind"]["scale"], hold=run.hold, generated=gen, backend=be)
    noise_seed = (wind_seed if wind_seed is not None else 0) if noise_seed is None else check_wind_seed(noise_seed)
    ds = implementation.step_inputs(impl, d, n_steps, dt, noise_seed, gen)
    kq = np.concatenate([k, implementation.q_vector(gen, controller, pm, k, impl)])
    t = np.arange(n_steps + 1, dtype=float)
    t *= dt
    xa0 = sampled_initial_state(gen, controller, run.xa0)
    names = sampled_state_names(info)
    n_x, n_plant, n_o = len(names), gen.plant_states(controller), info["observer_states"]
    X, Y, M = be.trajectory_signals(controller, n_steps, xa0, t, ds, p, pm, kq, dt, sampled=True)
    monitor = dict(zip(rk4.SIGNALS_MONITOR, M[-1].tolist()))
    first, why = (None, None) if monitor["alive"] > 0 else health(gen, X, names, M[:, _ALIVE])
    last = X.shape[0] if first is None else first
    X, Y = X[:last], Y[:last]
    out_names = info["sampled"]["output_names"]
    signals = dict(zip(out_names, Y[:, :len(out_names)].T))
    integrals = dict(zip(info["index_names"], X[:, n_x:].T))
    metrics = _metrics(info["index_names"], X[-1, n_x:], monitor, first, float(t[last - 1]))
    divergence = None if first is None else f"diverged at t = {t[first]:.2f} s: {why}"
    return SimulationResult(
        controller=controller, t=t[:last], x=X[:, :n_plant], u=Y[:, len(out_names):],
        observer=X[:, n_plant:n_plant + n_o], observer_names=info["state_names"][n_plant:],
        signals=signals, integrals=integrals, wind=d[: max(last - 1, 0)], metrics=metrics,
        divergence=divergence, parameters=p, model_parameters=pm, state_names=info["state_names"][:n_plant],
        implementation=impl.as_dict(),
    )


def _generated_default():
    global _default_generated
    if _default_generated is None:
        from ..core.generated import default_generated as _default_generated
    return _default_generated()


_default_generated = None  # pvtol.default_generated, imported on first use (pvtol imports this module)

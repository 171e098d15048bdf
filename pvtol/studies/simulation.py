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
from ..contract.errors import InputError
from ..core import gains
from ..core import implementation as impl_model
from ..core.implementation import Implementation
from ..core.options import options
from ..core.scenario import Scenario, reference_gains
from ..core.validation import check_generated, check_memory, initial_angle, resolve_model_parameters, resolve_parameters
from ..core.validation import wind_seed as check_wind_seed
from ..engines import wind
from ..engines.backend import check_backend, sampled_state_names
from ..engines.select import default_backend
from .analysis import hover_eigenvalues, largest_stable_dt, rk4_amplification, rk4_stable

#: What every run reports besides its controller's indices (``index_names`` in the manifest):
#: largest |x_v| and |theta|, lowest y_v, whether y_v went below the ground (y_v < 0: the
#: model has no ground contact, so such a run flies on through the ground), whether and
#: when the run diverged, whether it settled (``SETTLED``).
RUN_KEYS = ("max_abs_x", "max_abs_theta", "min_y", "below_ground", "diverged", "settled", "t_end")

#: The settled index. A run has settled when it did not diverge and, over the hover window (the second half of
#: y_d's plateau, [(c_1 + c_2)/2, c_2]: [15, 20] s in Section 4), the RMS of alpha and of theta are both below
#: ``[simulation] settle_band`` of design.toml (0.05 rad): a loop at rest at hover there, or moved by the wind
#: only as much as a damped loop is (the ideal loop's own no-wind response: 0.002 rad; with the crosswind of
#: Section 4: 0.005 rad), not one in a sustained oscillation (the sampled loop at T_s = 29 ms, zoh: 0.12 rad,
#: though it never diverges). The RMS comes from the generated indices ``hover_alpha_sq`` and ``hover_theta_sq``
#: (the integrals of alpha^2 and theta^2 over the window: derive/control/closed_loop.py ``hover_window``), so
#: every path (simulate, the Monte Carlo kernels, sweeps) computes it the same. None (NaN in a Monte Carlo)
#: where the horizon ends before the window does.
SETTLED = "settled"
#: the indices of the settled check: (index, state) pairs
SETTLE_INDICES = ("hover_alpha_sq", "hover_theta_sq")


def hover_window(gen, controller, k) -> tuple:
    """(start, end) of the hover window of the gains ``k`` (a row, or a row a run): [(c_1 + c_2)/2, c_2]."""
    names = gen.controller(controller)["gain_names"]
    k = np.atleast_2d(np.asarray(k, dtype=float))
    c_1, c_2 = k[:, names.index("c_1")], k[:, names.index("c_2")]
    return (c_1 + c_2) / 2, c_2


def settled_verdict(gen, controller, integrals: dict, k, t_end, diverged) -> np.ndarray:
    """``SETTLED`` of runs: 1.0, 0.0, or NaN where a run's horizon ends before its hover window ends.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    integrals : dict
        ``hover_alpha_sq`` and ``hover_theta_sq`` of the runs (arrays).
    k : ndarray
        The runs' gains: one row for all, or a row a run.
    t_end, diverged : ndarray
        The runs' end times (s) and divergence flags.
    """
    start, end = hover_window(gen, controller, k)
    length = np.maximum(end - start, 0.0)
    band = float(gen.design["simulation"]["settle_band"])
    diverged = np.asarray(diverged, dtype=bool)
    t_end = np.asarray(t_end, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = [np.sqrt(np.asarray(integrals[key], dtype=float) / length) for key in SETTLE_INDICES]
        still = np.logical_and.reduce([r <= band for r in rms]) & (length > 0)
    out = np.where(still & ~diverged, 1.0, 0.0)
    return np.where(~diverged & (t_end < end * (1 - 1e-12)), np.nan, out)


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
    implementation : pvtol.Implementation
        How the controller ran (``implementation.ideal``: the continuous loop).
    scenario : pvtol.Scenario
        What it flew through (resolved: every field given).

    ``to_dataframe()`` gives the run as a table, ``plot()`` as a figure, ``repr`` as one line.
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
    implementation: Implementation = field(default=None)
    scenario: Scenario = field(default=None)

    def __repr__(self) -> str:
        m = self.metrics
        end = self.divergence or f"completed {m['t_end']:g} s"
        impl = "" if self.implementation is None or self.implementation.ideal else f"; {self.implementation.describe()}"
        keys = [k for k in ("ise_ey", "int_alpha_sq") if k in m]
        return (
            f"SimulationResult({self.controller}, {self.t.size} samples, {end}"
            + "".join(f", {k}={m[k]:.4g}" for k in keys)
            + f", settled={m.get('settled')}{impl})"
        )

    def to_dataframe(self):
        """The run as a pandas DataFrame: a row per sample (indexed by t), a column per plant state (``x``),
        applied input (``u_1``, ``u_2``: what the plant received), controller signal (``signal.<name>``: the
        commanded u among them in the sampled loop) and running integral (``integral.<name>``). The unit of
        every column is in ``DataFrame.attrs["units"]`` ({column: unit}; pvtol.core.units)."""
        import pandas as pd

        from ..core.units import unit

        cols = {n: self.x[:, i] for i, n in enumerate(self.state_names)}
        cols.update({f"u_{i + 1}": self.u[:, i] for i in range(self.u.shape[1])})
        cols.update({f"signal.{n}": v for n, v in self.signals.items()})
        cols.update({f"integral.{n}": v for n, v in self.integrals.items()})
        df = pd.DataFrame(cols, index=pd.Index(self.t, name="t"))
        df.attrs["units"] = {c: u for c in ["t", *df.columns] if (u := unit(c.split(".", 1)[-1]))}
        df.attrs["controller"] = self.controller
        return df

    def plot(self, path=None, panels=None):
        """The run's states and inputs against t, with units (pvtol.interface.figures.plot_run): the commanded and
        the applied input where limits or lags act. Saved as a PNG at ``path`` if given; returns the Figure."""
        from ..interface.figures.scenario import RUN_PANELS, plot_run  # the hand-off to the interface

        return plot_run(self, path, RUN_PANELS if panels is None else panels)


def initial_state(gen, controller, theta0) -> np.ndarray:
    """At rest on the ground, pendulum at theta0, observers at zero."""
    gen.controller(controller)  # a ValueError naming the allowed ones if unknown
    lay = _layout(gen, controller)
    x0 = np.zeros(lay.n_xa)
    x0[lay.i_theta] = initial_angle(theta0)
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
    return _Layout(
        state_names=names,
        n_x=len(names),
        n_xa=len(names) + len(info["index_names"]),
        n_plant=gen.plant_states(controller),
        n_y=len(out),
        i_theta=rk4.state_index(names, "theta"),
        u=slice(idx[0], idx[0] + len(idx)) if adjacent else idx,
    )


@dataclass(frozen=True)
class _Run:
    """What simulate makes of (controller, scenario, with wind or not): checked, then kept."""

    n_steps: int
    dt: float
    hold: int  # RK4 steps per wind sample (1 without wind: then any dt will do)
    xa0: np.ndarray  # read-only: the initial state, admissible


@functools.lru_cache(maxsize=32)  # each holds its Generated alive
def _run_inputs(gen, controller, scn, windy: bool) -> _Run:
    """Check the resolved scenario ``scn`` for a run of ``controller`` (ValueError naming the field) and make
    its _Run, once per (controller, scenario, wind or not)."""
    lay = _layout(gen, controller)
    n_steps, dt = scn.steps, scn.dt
    # trajectory (with the states as returned and stacked), padded t and d, wind, outputs, signals
    check_memory(
        lambda: f"a run of {controller} over {n_steps} steps (dt = {dt!r}, horizon = {scn.horizon!r})",
        8 * (n_steps + 2 * gen.manifest["compiled"]["chunk"]) * (3 * lay.n_xa + lay.n_x + lay.n_y + 16),
        "use a larger dt or a shorter horizon",
    )
    xa0 = initial_state(gen, controller, scn.theta0)
    first, why = health(gen, xa0[None, :], lay.state_names)
    if first is not None:
        raise InputError(f"the initial state is already outside the admissible region: {why}")
    hold = scn.wind_hold() if windy else 1
    xa0.flags.writeable = False
    return _Run(n_steps=n_steps, dt=dt, hold=hold, xa0=xa0)


@functools.lru_cache(maxsize=16)
def _default_inputs(gen, controller) -> tuple:
    """(p, k) of a simulate with neither parameters, model parameters nor gains given: read-only, checked once."""
    p = resolve_parameters(gen, None)
    k = gains.gain_vector(gen, controller, p)
    p.flags.writeable = k.flags.writeable = False
    return p, k


@functools.lru_cache(maxsize=64)
def _limits(position_bound: float, rate_bound: float, state_names: tuple) -> tuple:
    """pvtol.contract.rk4.admissible_limits by state index, as (columns, bounds) of every limited state, and as
    their pairs."""
    limits = [
        (reason, [rk4.state_index(state_names, n) for n in names], bound)
        for reason, names, bound in rk4.admissible_limits(position_bound, rate_bound)
    ]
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
        _, why = health(gen, X[row : row + 1], state_names)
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


@functools.lru_cache(maxsize=64)  # each holds its Generated alive
def _hover_spectrum(gen, controller, p: bytes, pm: bytes, k: bytes):
    """The closed loop's eigenvalues at hover (pvtol.analysis.hover_eigenvalues), None without an equilibrium."""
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
    bound = float(gen.design["tuning"]["rk4_bound"])
    if not rk4_stable(ev, dt):  # the bisection of the largest stable dt only for the message
        bad = stable[np.argmax(rk4_amplification(stable * dt))]
        return (
            f"dt = {dt!r}: RK4 is unstable for {where}: its eigenvalue {bad.real:.4g}{bad.imag:+.4g}j gives "
            f"lambda dt = {bad.real * dt:.3g}{bad.imag * dt:+.3g}j, outside RK4's stability region "
            f"|1 + z + z^2/2 + z^3/6 + z^4/24| <= 1 (|R| = {rk4_amplification(bad * dt):.3g}; on the real "
            f"axis z >= -2.785); the run would diverge by the integrator alone: use dt < "
            f"{largest_stable_dt(ev, dt):.4g}"
        ), None
    top = float(np.abs(ev).max()) * dt
    if top > bound:
        return None, (
            f"dt = {dt!r}: max |lambda| dt = {top:.3g} for {where}, above [tuning] rk4_bound = {bound:g} of "
            f"design.toml: RK4 is stable but inaccurate (use dt <= {bound / np.abs(ev).max():.3g})"
        )
    return None, None


def check_step(gen, controller, p, pm, k, dt) -> None:
    """Refuse (ValueError) a dt at which RK4 is unstable for the loop's hover eigenvalues; warn where inaccurate.

    Cached per (controller, parameters, model parameters, gains, dt): a dictionary look-up after the first call.
    """
    error, warning = _step_verdict(gen, controller, p.tobytes(), pm.tobytes(), k.tobytes(), float(dt))
    if error:
        raise InputError(error)
    if warning:
        warnings.warn(warning, RuntimeWarning, stacklevel=3)


def simulate(
    controller="adrc",
    wind_seed=None,
    *,
    scenario=None,
    implementation=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    backend=None,
    noise_seed=None,
    **shorthand,
) -> SimulationResult:
    """Run the Section 4 scenario with one controller.

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``: 'adrc', 'adrc-printed', 'smc', ...).
    wind_seed : int, numpy.random.SeedSequence or None
        Seed of the crosswind (an integer >= 0); None means no wind.
    scenario : pvtol.Scenario, optional
        What the vehicle flies through: horizon, RK4 step dt, theta0, the reference y_d, the crosswind
        model (pvtol.core.scenario); default design.toml's (the paper's Section 4). The horizon must be a
        multiple of dt, and with wind dt must divide the wind period (the wind is a zero-order hold there).
    implementation : pvtol.Implementation, optional
        How the controller runs (pvtol.core.implementation): sample period, discretization, delay, noise,
        quantization, actuator lags and limits; default ``[implementation]`` of design.toml, the
        continuous loop. With a sample period the sampled-data loop runs (pvtol/contract/sampled.py):
        ``u`` is then the input the plant receives, ``signals`` the controller's signals held from its
        last sample (``u_cmd`` among them where limits or lags act), ``observer`` its discrete observers.
    parameters : dict or sequence, optional
        The true plant's parameters (see ``parameter_names``): a dict of some
        names (the others from assumptions.toml) or a full vector; default:
        assumptions.toml.
    model_parameters : dict or sequence, optional
        The parameters the controller was designed with (its cancellation
        terms, input gains, flat output, hover thrust, LQR surfaces); a dict of
        some names (the others from assumptions.toml) or a full vector;
        default: the same as ``parameters``.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``; each must
        satisfy its rule (``gain_rules`` of the manifest, e.g. sigma_1 > 0).
    generated : pvtol.Generated, optional
        Another generated/ directory (e.g. derived from other assumptions);
        default ``pvtol.default_generated()``.
    backend : pvtol.engines.backend.Backend, optional
        Evaluation path, built for ``generated``; default: compiled C if a
        compiler works, else the CasADi VM.
    noise_seed : int or numpy.random.SeedSequence, optional
        Seed of the measurement noise (its own stream, ``implementation.noise_stream``);
        default: ``wind_seed``, or 0 without wind.
    **shorthand
        The fields of ``scenario`` (``dt``, ``horizon``, ``theta0``) and of ``implementation``
        (``sample_period``, ``discretization``, ``delay``, ``noise``, ``quantization``,
        ``actuator_lag``, ``limits``) given loose: each replaces that field (pvtol.core.options).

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
    TypeError
        For a keyword that is neither an argument nor of the shorthand.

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
    scn, impl = options(gen, scenario, implementation, shorthand, "simulate")
    run = _run_inputs(gen, controller, scn, wind_seed is not None)
    n_steps, dt = run.n_steps, run.dt
    override = reference_gains(scenario, gains_override)
    if parameters is None and model_parameters is None and override is None:
        p, k = _default_inputs(gen, controller)  # checked once; k read by the kernel only
        p, pm = p.copy(), p.copy()
    else:
        p = resolve_parameters(gen, parameters)
        pm = resolve_model_parameters(gen, model_parameters, p)
        k = gains.gain_vector(gen, controller, pm, override)
    if not impl.ideal:
        return _simulate_sampled(gen, controller, scn, impl, run, wind_seed, noise_seed, p, pm, k, backend)
    check_step(gen, controller, p, pm, k, dt)
    be = backend or default_backend(gen)
    d = wind.wind_sequence(wind_seed, n_steps, scn.wind.scale, hold=run.hold, generated=gen, backend=be)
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
    metrics = _metrics(gen, controller, k, info["index_names"], X[-1, n_x:], monitor, first, float(t[last - 1]))
    divergence = None if first is None else f"diverged at t = {t[first]:.2f} s: {why}"
    n_plant = lay.n_plant
    return SimulationResult(
        controller=controller,
        t=t[:last],
        x=X[:, :n_plant],
        u=Y[:, lay.u],
        observer=X[:, n_plant:n_x],
        observer_names=info["state_names"][n_plant:],
        signals=signals,
        integrals=integrals,
        wind=d[: max(last - 1, 0)],
        metrics=metrics,
        divergence=divergence,
        parameters=p,
        model_parameters=pm,
        state_names=info["state_names"][:n_plant],
        implementation=impl,
        scenario=scn,
    )


def _metrics(gen, controller, k, index_names, integrals, monitor, first, t_end) -> dict:
    """A run's ``metrics``: its indices (the final ``integrals``), the extremes of ``monitor``, divergence, settled."""
    metrics = dict(zip(index_names, integrals.tolist()))
    for key in ("max_abs_x", "max_abs_theta", "min_y"):
        metrics[key] = monitor[key]
    metrics["below_ground"] = bool(metrics["min_y"] < 0)
    metrics["diverged"] = first is not None
    verdict = float(
        settled_verdict(
            gen, controller, {key: [metrics[key]] for key in SETTLE_INDICES}, k, [t_end], [first is not None]
        )[0]
    )
    metrics["settled"] = None if np.isnan(verdict) else bool(verdict)
    metrics["t_end"] = t_end
    return metrics


def sampled_initial_state(gen, controller, xa0) -> np.ndarray:
    """The sampled loop's state at t = 0 from the continuous one's ``xa0``: the same plant, everything else 0."""
    info = gen.controller(controller)
    n_plant = gen.plant_states(controller)
    n_x = len(sampled_state_names(info))
    out = np.zeros(n_x + len(info["index_names"]))
    out[:n_plant] = xa0[:n_plant]
    return out


def _simulate_sampled(gen, controller, scn, impl, run, wind_seed, noise_seed, p, pm, k, backend) -> SimulationResult:
    """simulate() of the sampled-data loop (pvtol/contract/sampled.py)."""
    info = gen.controller(controller)
    n_steps, dt = run.n_steps, run.dt
    be = backend or default_backend(gen)
    d = wind.wind_sequence(wind_seed, n_steps, scn.wind.scale, hold=run.hold, generated=gen, backend=be)
    noise_seed = (wind_seed if wind_seed is not None else 0) if noise_seed is None else check_wind_seed(noise_seed)
    ds = impl_model.step_inputs(impl, d, n_steps, dt, noise_seed, gen)
    kq = np.concatenate([k, impl_model.q_vector(gen, controller, pm, k, impl)])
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
    signals = dict(zip(out_names, Y[:, : len(out_names)].T))
    integrals = dict(zip(info["index_names"], X[:, n_x:].T))
    metrics = _metrics(gen, controller, k, info["index_names"], X[-1, n_x:], monitor, first, float(t[last - 1]))
    divergence = None if first is None else f"diverged at t = {t[first]:.2f} s: {why}"
    return SimulationResult(
        controller=controller,
        t=t[:last],
        x=X[:, :n_plant],
        u=Y[:, len(out_names) :],
        observer=X[:, n_plant : n_plant + n_o],
        observer_names=info["state_names"][n_plant:],
        signals=signals,
        integrals=integrals,
        wind=d[: max(last - 1, 0)],
        metrics=metrics,
        divergence=divergence,
        parameters=p,
        model_parameters=pm,
        state_names=info["state_names"][:n_plant],
        implementation=impl,
        scenario=scn,
    )


def _generated_default():
    global _default_generated
    if _default_generated is None:
        from ..core.generated import default_generated as _default_generated
    return _default_generated()


_default_generated = None  # pvtol.default_generated, imported on first use (pvtol imports this module)

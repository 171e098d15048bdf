"""The implementation model: how the controller runs on the vehicle (sampling, delay, noise, actuators).

One value object, ``Implementation``, that every study takes as ``implementation=``
(``simulate``, ``montecarlo``, ``evaluate_runs``, ``analyze``, ``margins``,
``stability_map``, ``stability_boundary``, ``tune``, ``export``, ``sweep``,
``vehicle``) and the command line builds from its flags. ``Implementation()`` is the
ideal loop of the paper (continuous, perfect sensors, instantaneous actuators);
where a study is given none it uses ``[implementation]`` of design.toml
(``Implementation.from_design``). The keywords below may also be given to a study
loose, as a shorthand: they replace those fields of its implementation
(``Implementation.replace``), through the same checks (``resolve``).

sample_period : float or None
    T_s (s); None: the continuous loop. At t_k = k T_s the controller reads its
    measurements, computes u_k and advances its observers by one step of
    ``discretization``; u_k is held until the next sample.
discretization : {'forward-euler', 'zoh'}
    'forward-euler': xo_{k+1} = xo_k + T_s f(xo_k, m_k, nu_k), the classical
    discrete ESO. 'zoh': the exact discretization of the observers' linear
    dynamics (derive/control/sampled.py) with m held over the period and nu as the
    plant receives it.
delay : float
    Computation delay in [0, T_s] (s): u_k reaches the actuators at t_k + delay,
    u_{k-1} acting until then. The observers are fed the input as it acts: forward
    Euler with its mean over the period, (1 - delay/T_s) nu_k + (delay/T_s) nu_{k-1};
    the zero-order hold with the exact split.
noise : dict
    {channel: std} of white Gaussian noise on the measured channels x_v, y_v,
    alpha, theta (m, m, rad, rad), drawn once per sample from the run's own
    stream (``noise_stream``), apart from the wind's.
quantization : dict
    {channel: step} of the measurements (after the noise); 0: none.
actuator_lag : float or (float, float)
    First-order lag tau (s) of (u_1, u_2), one value for both; 0: none. Without a
    sample period only the linear analysis takes it (the continuous loop with its
    actuator states): a simulation runs lags in the sampled loop only.
limits : dict
    u1_min, u1_max (N), u2_max (N m, |u_2| <= u2_max), u1_rate, u2_rate (N/s, N m/s:
    rate limits of a lagged actuator). The controller knows neither the lags nor
    the limits, as it does not know the true plant.

What can be checked without an RK4 step is checked when the object is made
(``__post_init__``: a ValueError naming the field, the value and what is allowed);
what depends on the step, by ``at_step(dt)``: T_s and the delay multiples of dt, each
lag integrable by RK4 at dt.

The discrete observer of a period is xo_{k+1} = Phi xo_k + Gamma_m m_k + Gamma_0 nu_k
+ Gamma_1 nu_{k-1}; ``discrete_observer`` computes the four matrices from the
generated ``observer_matrices_<c>``, so that every discretization is a function of
the one symbolic observer.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from ..contract import sampled
from ..contract.assumptions import DISCRETIZATIONS
from ..contract.errors import InputError
from . import exponential, ziggurat
from .frozen import FrozenDict

#: the measured channels (noise and quantization keys)
CHANNELS = sampled.CHANNELS
#: the keys of ``limits``
LIMIT_KEYS = ("u1_min", "u1_max", "u2_max", "u1_rate", "u2_rate")
#: the fields of ``Implementation``: the keywords of its shorthand on every entry point
KEYWORDS = ("sample_period", "discretization", "delay", "noise", "quantization", "actuator_lag", "limits")
#: the prefix of a noise std axis of a study (sweeps, nonlinear maps): noise_std_<channel>, one of CHANNELS
NOISE_AXIS = "noise_std_"
#: the implementation keywords a study can take as axes, each a number (actuator_lag: the lag of both inputs;
#: a noise axis: the std of one channel)
AXES = ("sample_period", "delay", "actuator_lag") + tuple(NOISE_AXIS + c for c in CHANNELS)
#: the spawn key of a run's measurement-noise stream under its seed (the wind uses the seed itself)
NOISE_STREAM = 0x6E6F697365  # "noise"
#: the largest -dt / tau on RK4's real stability interval [-2.785, 0]
RK4_REAL_LIMIT = 2.785


def _zeros() -> dict:
    return dict.fromkeys(CHANNELS, 0.0)


def _no_limits() -> dict:
    return {"u1_min": -math.inf, "u1_max": math.inf, "u2_max": math.inf, "u1_rate": math.inf, "u2_rate": math.inf}


def _number(name, value, low=None, allow_inf=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(f"{name} = {value!r}; allowed: a number" + (f" >= {low}" if low is not None else ""))
    value = float(value)
    if math.isnan(value) or (not allow_inf and math.isinf(value)):
        raise InputError(f"{name} = {value!r}; allowed: a finite number" + (f" >= {low}" if low is not None else ""))
    if low is not None and value < low:
        raise InputError(f"{name} = {value!r}; allowed: a number >= {low}")
    return value


def _channels(name, given) -> FrozenDict:
    if not isinstance(given, dict):
        raise InputError(
            f"{name} = {given!r}; allowed: a dict {{channel: value}} of the channels {', '.join(CHANNELS)}"
        )
    out = _zeros()
    for ch, v in given.items():
        if ch not in CHANNELS:
            raise InputError(f"{name}: unknown channel {ch!r}; allowed: {', '.join(CHANNELS)}")
        out[ch] = _number(f"{name}[{ch!r}]", v, low=0)
    return FrozenDict(out)


def _lag(value) -> tuple:
    lag = value
    if isinstance(lag, (int, float, np.integer, np.floating)) and not isinstance(lag, bool):
        lag = (lag, lag)
    if not isinstance(lag, (tuple, list)) or len(lag) != 2:
        raise InputError(f"actuator_lag = {value!r}; allowed: one tau >= 0 (s) for both inputs, or (tau_u1, tau_u2)")
    return tuple(_number(f"actuator_lag[{i}]", v, low=0) for i, v in enumerate(lag))


def _limits(given) -> FrozenDict:
    if not isinstance(given, dict):
        raise InputError(f"limits = {given!r}; allowed: a dict of {', '.join(LIMIT_KEYS)}")
    lim = _no_limits()
    for key, v in given.items():
        if key not in LIMIT_KEYS:
            raise InputError(f"limits: unknown key {key!r}; allowed: {', '.join(LIMIT_KEYS)}")
        lim[key] = _number(f"limits[{key!r}]", v, allow_inf=True)
    for key in ("u2_max", "u1_rate", "u2_rate"):
        if not lim[key] > 0:
            raise InputError(f"limits[{key!r}] = {lim[key]!r}; allowed: a number > 0, or inf (no limit)")
    if lim["u1_min"] > lim["u1_max"]:
        raise InputError(f"limits: u1_min = {lim['u1_min']!r} > u1_max = {lim['u1_max']!r}")
    return FrozenDict(lim)


@dataclass(frozen=True)
class Implementation:
    """How the controller runs on the vehicle; checked when made.

    ``Implementation()`` is the ideal loop of the paper. The dict fields may be given in part: the
    channels or limits left out are the ideal ones (no noise, no quantization, no limit). The object
    is immutable and hashable; ``replace`` gives a changed copy.

    Parameters
    ----------
    sample_period : float or None
        T_s (s); None: the continuous loop.
    discretization : {'forward-euler', 'zoh'}
        Of the discrete observers.
    delay : float
        Computation delay in [0, T_s] (s).
    noise : dict
        {channel: std} on x_v, y_v, alpha, theta (m, m, rad, rad), per sample.
    quantization : dict
        {channel: step} of the measurements (m or rad); 0: none.
    actuator_lag : float or (float, float)
        First-order lag tau (s) of (u_1, u_2), one value for both; 0: none.
    limits : dict
        u1_min, u1_max (N), u2_max (N m), u1_rate, u2_rate (N/s, N m/s); inf: none.

    The module docstring says what each does in the loop.

    Examples
    --------
    >>> impl = pvtol.Implementation(sample_period=0.005, noise={"alpha": 3.5e-3}, actuator_lag=0.02)
    >>> r = pvtol.simulate("adrc", implementation=impl, dt=0.001)  # doctest: +SKIP
    >>> impl.replace(delay=0.005).describe()
    'T_s = 0.005 s (200 Hz), forward-euler; delay 0.005 s; lag tau = 0.02, 0.02 s; noise std alpha=0.0035'
    """

    sample_period: float | None = None
    discretization: str = "forward-euler"
    delay: float = 0.0
    noise: dict = field(default_factory=_zeros)
    quantization: dict = field(default_factory=_zeros)
    actuator_lag: tuple = (0.0, 0.0)
    limits: dict = field(default_factory=_no_limits)

    def __post_init__(self):
        T = self.sample_period
        if T is not None:
            T = _number("sample_period", T)
            if T <= 0:
                raise InputError(
                    f"sample_period = {self.sample_period!r}; allowed: a number > 0 (s), or None for "
                    "the continuous loop"
                )
        if self.discretization not in DISCRETIZATIONS:
            raise InputError(
                f"discretization = {self.discretization!r}; allowed: {', '.join(map(repr, DISCRETIZATIONS))}"
            )
        delay = _number("delay", self.delay, low=0)
        noise, quant = _channels("noise", self.noise), _channels("quantization", self.quantization)
        lag, lim = _lag(self.actuator_lag), _limits(self.limits)
        for i, key in enumerate(("u1_rate", "u2_rate")):
            if math.isfinite(lim[key]) and lag[i] == 0:
                raise InputError(
                    f"limits[{key!r}] = {lim[key]!r} needs a lag on that input (actuator_lag[{i}] > 0): "
                    "the rate limit acts on the lagged actuator's output"
                )
        for name, v in (
            ("sample_period", T),
            ("delay", delay),
            ("noise", noise),
            ("quantization", quant),
            ("actuator_lag", lag),
            ("limits", lim),
        ):
            object.__setattr__(self, name, v)
        if T is None:
            extras = [
                name
                for name, on in (
                    ("delay", delay > 0),
                    ("noise", self.noisy),
                    ("quantization", self.quantized),
                    ("limits", self.limited),
                )
                if on
            ]
            if extras:
                raise InputError(
                    f"{', '.join(extras)} given without a sample_period: the continuous loop is the "
                    "ideal one; give sample_period (e.g. sample_period = dt, a controller sampled at "
                    "every RK4 step)"
                )
        elif delay > T * (1 + 1e-9):
            raise InputError(f"delay = {delay!r} is outside [0, sample_period] = [0, {T!r}]")

    @property
    def ideal(self) -> bool:
        """No sample period: the continuous loop (the generated closed loops run; lags in the analysis only)."""
        return self.sample_period is None

    @property
    def noisy(self) -> bool:
        return any(v > 0 for v in self.noise.values())

    @property
    def lagged(self) -> tuple:
        """(u_1 lagged, u_2 lagged)."""
        return tuple(v > 0 for v in self.actuator_lag)

    @property
    def limited(self) -> bool:
        """Whether any limit is finite."""
        return any(math.isfinite(v) for v in self.limits.values())

    @property
    def quantized(self) -> bool:
        """Whether some channel is quantized."""
        return any(v > 0 for v in self.quantization.values())

    @property
    def nonlinear_only(self) -> bool:
        """Whether it sets noise, quantization or a limit: what the loop linearized at hover does not see."""
        return self.noisy or self.quantized or self.limited

    def describe(self) -> str:
        """One line for tables and figure titles."""
        if self.ideal:
            if any(self.actuator_lag):
                return "continuous loop, lag tau = " + ", ".join(f"{v:g}" for v in self.actuator_lag) + " s"
            return "continuous (ideal) loop"
        T = self.sample_period
        assert T is not None  # not ideal: a period
        parts = [f"T_s = {T:g} s ({1 / T:g} Hz), {self.discretization}"]
        if self.delay:
            parts.append(f"delay {self.delay:g} s")
        if any(self.actuator_lag):
            parts.append("lag tau = " + ", ".join(f"{v:g}" for v in self.actuator_lag) + " s")
        finite = {k: v for k, v in self.limits.items() if math.isfinite(v)}
        if finite:
            parts.append("limits " + ", ".join(f"{k}={v:g}" for k, v in finite.items()))
        if self.noisy:
            parts.append("noise std " + ", ".join(f"{k}={v:g}" for k, v in self.noise.items() if v > 0))
        if self.quantized:
            parts.append("quantization " + ", ".join(f"{k}={v:g}" for k, v in self.quantization.items() if v > 0))
        return "; ".join(parts)

    def __repr__(self) -> str:
        return f"Implementation({self.describe()})"

    def as_dict(self) -> dict:
        """The fields as plain data (JSON-friendly): ``Implementation(**d)`` gives the object back."""
        return {
            "sample_period": self.sample_period,
            "discretization": self.discretization,
            "delay": self.delay,
            "noise": dict(self.noise),
            "quantization": dict(self.quantization),
            "actuator_lag": list(self.actuator_lag),
            "limits": dict(self.limits),
        }

    def replace(self, **keywords) -> Implementation:
        """A copy with the given fields changed (None: unchanged), checked as a new object.

        ``noise``, ``quantization`` and ``limits`` change the channels or keys they name and keep the
        others; ``actuator_lag`` may be one tau for both inputs.

        Raises
        ------
        ValueError
            For a keyword that is no field (naming the allowed ones), or a value a new object refuses.
        """
        unknown = [k for k in keywords if k not in KEYWORDS]
        if unknown:
            raise InputError(
                f"unknown implementation keyword(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(KEYWORDS)}"
            )
        changes = {}
        for key, v in keywords.items():
            if v is None:
                continue
            if key in ("noise", "quantization", "limits"):
                if not isinstance(v, dict):
                    raise InputError(
                        f"{key} = {v!r}; allowed: a dict of {', '.join(LIMIT_KEYS if key == 'limits' else CHANNELS)}"
                    )
                v = {**getattr(self, key), **v}
            changes[key] = v
        return dataclasses.replace(self, **changes) if changes else self

    def at_step(self, dt: float) -> Implementation:
        """This implementation checked for a simulation with RK4 at step ``dt`` (returned for chaining).

        Raises
        ------
        ValueError
            T_s or the delay not a multiple of dt, a lag without a sample period (the simulated continuous
            loop is the generated one, without actuators), or a lag too fast for RK4 at dt (-dt / tau
            outside RK4's stability region, z >= -2.785).
        """
        dt = float(dt)
        T = self.sample_period
        if T is None:
            if any(self.actuator_lag):
                raise InputError(
                    f"actuator_lag = {self.actuator_lag!r} given without a sample_period: a simulated "
                    "continuous loop is the generated one, which has no actuator states; give "
                    "sample_period (e.g. sample_period = dt, a controller sampled at every RK4 step)"
                )
            return self
        n = round(T / dt)
        if n < 1 or abs(n * dt - T) > 1e-9 * T:
            raise InputError(
                f"sample_period = {T!r} is not a multiple of dt = {dt!r}; allowed: n * dt, n = 1, 2, ... "
                "(choose dt with the scenario's dt, e.g. dt = T_s / n)"
            )
        nd = round(self.delay / dt)
        if abs(nd * dt - self.delay) > 1e-9 * max(T, dt):
            raise InputError(f"delay = {self.delay!r} is not a multiple of dt = {dt!r}; allowed: n * dt, n = 0 .. {n}")
        for i, tau in enumerate(self.actuator_lag):
            if tau > 0 and dt / tau > RK4_REAL_LIMIT:
                raise InputError(
                    f"actuator_lag[{i}] = {tau!r} s is too fast for RK4 at dt = {dt!r}: -dt/tau = "
                    f"{-dt / tau:.3g} is outside RK4's stability region (z >= -{RK4_REAL_LIMIT}); use "
                    f"dt < {RK4_REAL_LIMIT * tau:.4g} or a slower lag"
                )
        return self

    @classmethod
    def from_design(cls, design: dict) -> Implementation:
        """The implementation of design.toml's ``[implementation]`` table (the studies' default)."""
        return cls(**defaults(design))


def defaults(design: dict) -> dict:
    """The fields of design.toml's ``[implementation]`` table, as ``Implementation`` takes them."""
    d = design["implementation"]
    return {
        "sample_period": d["sample_period"] or None,
        "discretization": d["discretization"],
        "delay": d["delay"],
        "noise": dict(zip(CHANNELS, d["noise_std"])),
        "quantization": dict(zip(CHANNELS, d["quantization"])),
        "actuator_lag": tuple(d["actuator_lag"]),
        "limits": {
            "u1_min": d["u1_min"],
            "u1_max": d["u1_max"],
            "u2_max": d["u2_max"],
            "u1_rate": d["rate_max"][0],
            "u2_rate": d["rate_max"][1],
        },
    }


def resolve(
    design: dict, implementation: Implementation | None = None, keywords: dict | None = None, dt: float | None = None
) -> Implementation:
    """The one path from a study's arguments to its checked Implementation.

    Parameters
    ----------
    design : dict
        The design (``gen.design``): its ``[implementation]`` is the default.
    implementation : Implementation, optional
        The study's ``implementation=``; default ``Implementation.from_design(design)``.
    keywords : dict, optional
        The loose shorthand ({field: value}, None: not given), applied by ``Implementation.replace``.
    dt : float, optional
        The RK4 step of a simulation (``at_step``); None for the linear analysis.

    Raises
    ------
    ValueError
        For an ``implementation`` that is not an Implementation, and whatever ``replace`` and ``at_step``
        refuse (naming the field).
    """
    if implementation is None:
        implementation = Implementation.from_design(design)
    elif isinstance(implementation, dict):
        implementation = Implementation(**_known(implementation))
    elif not isinstance(implementation, Implementation):
        raise InputError(
            f"implementation = {implementation!r}; allowed: a pvtol.Implementation (or a dict of its "
            f"fields {', '.join(KEYWORDS)}), or None for design.toml's [implementation]"
        )
    if keywords:
        implementation = implementation.replace(**keywords)
    return implementation if dt is None else implementation.at_step(dt)


def _known(d: dict) -> dict:
    unknown = [k for k in d if k not in KEYWORDS]
    if unknown:
        raise InputError(
            f"implementation: unknown field(s) {', '.join(map(repr, unknown))}; allowed: {', '.join(KEYWORDS)}"
        )
    return d


def axis_value(impl: Implementation, name: str):
    """The value of the implementation axis ``name`` (one of AXES) in ``impl``: a lag axis is u_1's lag."""
    if name.startswith(NOISE_AXIS):
        return impl.noise[name[len(NOISE_AXIS) :]]
    if name == "actuator_lag":
        return impl.actuator_lag[0]
    if name in AXES:
        return getattr(impl, name)
    raise InputError(f"{name!r} is not an implementation axis; allowed: {', '.join(AXES)}")


def at_axes(impl: Implementation, coords: dict, keywords: dict | None = None) -> Implementation:
    """``impl`` with the shorthand ``keywords`` and the implementation axes ``coords`` ({name in AXES: value}) set in
    one ``Implementation.replace``, so that a keyword may rest on an axis (noise over a sample_period axis): a
    noise axis sets one channel over the keyword's ``noise``, a lag axis the lag of both inputs."""
    kw = {k: dict(v) if isinstance(v, dict) else v for k, v in (keywords or {}).items()}
    for name, v in coords.items():
        if name.startswith(NOISE_AXIS) and name in AXES:
            kw["noise"] = {**kw.get("noise", {}), name[len(NOISE_AXIS) :]: v}
        elif name in AXES:
            kw[name] = v
        else:
            raise InputError(f"{name!r} is not an implementation axis; allowed: {', '.join(AXES)}")
    return impl.replace(**kw)


# -- the discrete observer -------------------------------------------------------------------------
def discrete_observer(A: np.ndarray, B_m: np.ndarray, B_nu: np.ndarray, T, delay, method: str, blocks=None) -> tuple:
    """(Phi, Gamma_m, Gamma_0, Gamma_1) of one period of xo' = A xo + B_m m + B_nu nu (see the module docstring).

    m is held over the period; nu is nu_{k-1} over [0, delay) and nu_k over [delay, T). A, B_m, B_nu are
    one system's matrices with scalars T and delay, or stacks (points, rows, cols) with T and delay (points,):
    each point's matrices are the ones it has alone (the same operations). The zero-order hold takes its
    exponentials from ``exponential.flows`` on A with [B_m, B_nu] beside it, ``blocks`` (``observer_blocks``)
    the observer's separate diagonal blocks, or None.
    """
    if isinstance(A, (ca.SX, ca.MX)):  # CasADi expressions of (p_model, k): the tuner's gradient (forward Euler)
        if method != "forward-euler":
            raise InputError(f"discretization = {method!r}: only 'forward-euler' is built as an expression")
        return ca.DM.eye(A.shape[0]) + T * A, T * B_m, (T - delay) * B_nu, delay * B_nu
    single = np.ndim(A) == 2
    A, B_m, B_nu = (np.asarray(M, dtype=float)[None] if single else np.asarray(M, dtype=float) for M in (A, B_m, B_nu))
    m, n = A.shape[0], A.shape[-1]
    T, delay = (np.broadcast_to(np.asarray(v, dtype=float), (m,)) for v in (T, delay))
    if method == "forward-euler":
        t, d = T[:, None, None], delay[:, None, None]
        out = (np.eye(n) + t * A, t * B_m, (t - d) * B_nu, d * B_nu)
    elif method == "zoh":
        B, n_m = np.concatenate([B_m, B_nu], axis=-1), B_m.shape[-1]
        phi, psi_b = exponential.flows(A, B, T, blocks)
        if np.all(delay == 0):  # nu_k over the whole period; Psi(0) = 0
            phi_late, psi_b_late, psi_b_early = phi, psi_b, np.zeros_like(psi_b)
        elif np.all(delay == T):  # nu_{k-1} over the whole period
            phi_late, psi_b_late, psi_b_early = np.broadcast_to(np.eye(n), A.shape), np.zeros_like(psi_b), psi_b
        else:
            phi_late, psi_b_late = exponential.flows(A, B, T - delay, blocks)
            psi_b_early = exponential.flows(A, B, delay, blocks)[1]
        out = (phi, psi_b[..., :n_m], psi_b_late[..., n_m:], phi_late @ psi_b_early[..., n_m:])
    else:
        raise InputError(f"discretization = {method!r}; allowed: {', '.join(map(repr, DISCRETIZATIONS))}")
    return tuple(M[0] for M in out) if single else out


@functools.cache
def observer_blocks(gen, controller: str) -> tuple:
    """The diagonal blocks of a controller's observers, as ``exponential.flows`` takes them: the connected parts
    of the structural pattern of Phi (the manifest's; for adrc 4, 4, 2 and 6 states, one a loop's ESO), in the
    order of their first state, each with the columns of [B_m, B_nu] that its rows read (those of Gamma_m,
    Gamma_0 and Gamma_1 there). Empty without observer."""
    entry = gen.controller(controller)["sampled"]
    pat, n_m = entry["patterns"], len(entry["m_names"])
    if not pat["Phi"]:
        return ()
    rows, cols = zip(*pat["Phi"])
    n = 1 + max(max(rows), max(cols))
    _, label = scipy.sparse.csgraph.connected_components(
        scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False
    )
    out = []
    for members in sorted((np.flatnonzero(label == b) for b in np.unique(label)), key=lambda g: g[0]):
        inside = set(members.tolist())
        c_m = sorted({c for r, c in pat["Gamma_m"] if r in inside})
        c_nu = sorted({n_m + c for key in ("Gamma_0", "Gamma_1") for r, c in pat[key] if r in inside})
        out.append((members, np.array(c_m + c_nu, dtype=int)))
    return tuple(out)


def observer_matrices(gen, controller: str, pm, k) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_o, B_m, B_nu) of the generated ``observer_matrices_<c>`` at (p_model, k); empty for the sliding mode."""
    entry = gen.controller(controller)["sampled"]
    name = entry["observer_matrices_function"]
    if name is None:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0))
    out = gen.load(name)(p_model=pm, k=k)
    A_o, B_m, B_nu = (np.array(out[key], dtype=float) for key in ("A_o", "B_m", "B_nu"))
    return A_o, B_m, B_nu


def q_vector(gen, controller: str, pm, k, impl: Implementation) -> np.ndarray:
    """The implementation's numbers q of the sampled step (pvtol/contract/sampled.py ``q_layout``)."""
    entry = gen.controller(controller)["sampled"]
    pat = entry["patterns"]
    out: list[float] = []
    if pat["Phi"]:
        mats = discrete_observer(
            *observer_matrices(gen, controller, pm, k),
            impl.sample_period,
            impl.delay,
            impl.discretization,
            observer_blocks(gen, controller),
        )
        for key, M in zip(("Phi", "Gamma_m", "Gamma_0", "Gamma_1"), mats):
            on = np.zeros(M.shape, dtype=bool)
            for r, c in pat[key]:
                on[r, c] = True
            if np.any(M[~on] != 0):
                raise AssertionError(f"{key} of {controller} has entries off its pattern in the manifest")
            out.extend(M[r, c] for r, c in pat[key])
    lag = impl.actuator_lag
    lim = impl.limits
    out += [1 / v if v > 0 else 0.0 for v in lag] + [1.0 if v > 0 else 0.0 for v in lag]
    out += [lim["u1_min"], lim["u1_max"], lim["u2_max"], lim["u1_rate"], lim["u2_rate"]]
    out += [impl.quantization[c] for c in CHANNELS]
    q = np.array(out, dtype=float)
    if q.size != sampled.q_size(entry):
        raise AssertionError(f"q of {controller} has {q.size} entries, the step reads {sampled.q_size(entry)}")
    return q


def noise_stream(seed) -> np.random.SeedSequence:
    """The SeedSequence of a run's measurement noise: spawned from its seed, apart from the wind's stream."""
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=tuple(seed.spawn_key) + (NOISE_STREAM,))
    return np.random.SeedSequence(int(seed), spawn_key=(NOISE_STREAM,))


def noise_normals(gen, noise_seed, n_samples: int) -> np.ndarray:
    """The standard normals (n_samples x 4) behind a run's measurement noise, a row a sample: the ziggurat
    (pvtol/core/ziggurat.py, its tables from ``gen``) on the run's own stream (``noise_stream``), in order."""
    z = ziggurat.standard_normals(np.random.PCG64(noise_stream(noise_seed)), n_samples * len(CHANNELS), gen.ziggurat())
    return z.reshape(n_samples, len(CHANNELS))


def step_inputs(impl: Implementation, wind: np.ndarray, n_steps: int, dt: float, noise_seed, gen) -> np.ndarray:
    """The per-step input d of the sampled step (``sampled.D_ROWS``): wind, noise at the samples, the schedule.

    Sample j (at step j N, N = T_s / dt) adds row j of ``noise_normals`` (of ``gen``'s
    ziggurat) times the std of each channel: every channel is drawn whether its std is
    0 or not, so one run's noise does not depend on which channels are noisy, on
    chunks or on threads.
    """
    if impl.sample_period is None:
        raise InputError("step_inputs: the implementation has no sample period (the continuous loop has no schedule)")
    N = round(impl.sample_period / dt)
    D = round(impl.delay / dt)
    d = np.zeros((n_steps, len(sampled.D_ROWS)))
    d[:, :3] = wind[:n_steps]
    j = np.arange(n_steps)
    on = j % N == 0
    d[:, 7] = on
    if D == 0:
        d[:, 9] = on
    elif D == N:
        d[:, 8] = on & (j > 0)
    else:
        d[:, 8] = j % N == D
    d[0, 9] = 1.0  # the first command acts at once (there is no earlier one)
    d[0, 10] = 1.0
    if impl.noisy:
        n_samples = int(on.sum())
        std = np.array([impl.noise[c] for c in CHANNELS])
        d[on, 3:7] = noise_normals(gen, noise_seed, n_samples) * std
    return d

"""The implementation model: how the controller runs on the vehicle (sampling, delay, noise, actuators).

One description, with defaults in ``[implementation]`` of design.toml (the ideal
loop of the paper: continuous, perfect sensors, instantaneous actuators) and the
same keywords on every entry point (``simulate``, ``montecarlo``, ``analyze``,
``stability_map``, ``sweep``, the CLI):

sample_period : float or None
    T_s (s); None (or 0 in design.toml): the continuous loop. At t_k = k T_s the
    controller reads its measurements, computes u_k and advances its observers
    by one step of ``discretization``; u_k is held until the next sample.
discretization : {'forward-euler', 'zoh'}
    'forward-euler': xo_{k+1} = xo_k + T_s f(xo_k, m_k, nu_k), the classical
    discrete ESO. 'zoh': the exact discretization of the observers' linear
    dynamics (derive/control/sampled.py) with m held over the period and nu as the
    plant receives it.
delay : float
    Computation delay in [0, T_s] (a multiple of dt): u_k reaches the actuators at
    t_k + delay, u_{k-1} acting until then. The observers are fed the input as it
    acts: forward Euler with its mean over the period, (1 - delay/T_s) nu_k +
    (delay/T_s) nu_{k-1}; the zero-order hold with the exact split.
noise : dict
    {channel: std} of white Gaussian noise on the measured channels x_v, y_v,
    alpha, theta (m, m, rad, rad), drawn once per sample from the run's own
    stream (``noise_stream``), apart from the wind's.
quantization : dict
    {channel: step} of the measurements (after the noise); 0: none.
actuator_lag : float or (float, float)
    First-order lag tau (s) of (u_1, u_2), one value for both; 0: none.
limits : dict
    u1_min, u1_max (N), u2_max (N m, |u_2| <= u2_max), u1_rate, u2_rate (N/s, N m/s:
    rate limits of a lagged actuator). The controller knows neither the lags nor
    the limits, as it does not know the true plant.

The discrete observer of a period is xo_{k+1} = Phi xo_k + Gamma_m m_k + Gamma_0 nu_k
+ Gamma_1 nu_{k-1}; ``discrete_observer`` computes the four matrices from the
generated ``observer_matrices_<c>``, so that every discretization is a function of
the one symbolic observer.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from ..contract import sampled
from ..contract.assumptions import DISCRETIZATIONS
from . import exponential, ziggurat

#: the measured channels (noise and quantization keys)
CHANNELS = sampled.CHANNELS
#: the keys of ``limits``
LIMIT_KEYS = ("u1_min", "u1_max", "u2_max", "u1_rate", "u2_rate")
#: the keyword arguments of the implementation model, as every entry point takes them
KEYWORDS = ("sample_period", "discretization", "delay", "noise", "quantization", "actuator_lag", "limits")
#: the prefix of a noise std axis of a study (sweeps, nonlinear maps): noise_std_<channel>, one of CHANNELS
NOISE_AXIS = "noise_std_"
#: the implementation keywords a study can take as axes, each a number (actuator_lag: the lag of both inputs;
#: a noise axis: the std of one channel)
AXES = ("sample_period", "delay", "actuator_lag") + tuple(NOISE_AXIS + c for c in CHANNELS)
#: the spawn key of a run's measurement-noise stream under its seed (the wind uses the seed itself)
NOISE_STREAM = 0x6E6F697365  # "noise"


def _zeros() -> dict:
    return dict.fromkeys(CHANNELS, 0.0)


def _no_limits() -> dict:
    return {"u1_min": -math.inf, "u1_max": math.inf, "u2_max": math.inf, "u1_rate": math.inf, "u2_rate": math.inf}


@dataclass(frozen=True)
class Implementation:
    """A checked implementation model (``resolve``); ``ideal`` when it is the continuous loop of the paper."""

    sample_period: float | None = None
    discretization: str = "forward-euler"
    delay: float = 0.0
    noise: dict = field(default_factory=_zeros)
    quantization: dict = field(default_factory=_zeros)
    actuator_lag: tuple = (0.0, 0.0)
    limits: dict = field(default_factory=_no_limits)

    def __post_init__(self):
        # a partial dict (built by hand, not by ``resolve``) is completed with the ideal values
        object.__setattr__(self, "noise", {**_zeros(), **self.noise})
        object.__setattr__(self, "quantization", {**_zeros(), **self.quantization})
        object.__setattr__(self, "limits", {**_no_limits(), **self.limits})

    @property
    def ideal(self) -> bool:
        """The continuous loop with perfect sensors and actuators (the generated closed loops run)."""
        return self.sample_period is None

    @property
    def noisy(self) -> bool:
        return any(v > 0 for v in self.noise.values())

    def describe(self) -> str:
        """One line for tables and figure titles."""
        if self.ideal:
            return "continuous (ideal) loop"
        parts = [f"T_s = {self.sample_period:g} s ({1 / self.sample_period:g} Hz), {self.discretization}"]
        if self.delay:
            parts.append(f"delay {self.delay:g} s")
        if any(self.actuator_lag):
            parts.append("lag tau = " + ", ".join(f"{v:g}" for v in self.actuator_lag) + " s")
        finite = {k: v for k, v in self.limits.items() if math.isfinite(v)}
        if finite:
            parts.append("limits " + ", ".join(f"{k}={v:g}" for k, v in finite.items()))
        if self.noisy:
            parts.append("noise std " + ", ".join(f"{k}={v:g}" for k, v in self.noise.items() if v > 0))
        if any(v > 0 for v in self.quantization.values()):
            parts.append("quantization " + ", ".join(f"{k}={v:g}" for k, v in self.quantization.items() if v > 0))
        return "; ".join(parts)

    def as_dict(self) -> dict:
        """The keywords that give this model back (JSON-friendly)."""
        return {"sample_period": self.sample_period, "discretization": self.discretization, "delay": self.delay,
                "noise": dict(self.noise), "quantization": dict(self.quantization),
                "actuator_lag": list(self.actuator_lag), "limits": dict(self.limits)}


def defaults(design: dict) -> dict:
    """The keywords of design.toml's ``[implementation]`` table."""
    d = design["implementation"]
    return {
        "sample_period": d["sample_period"] or None,
        "discretization": d["discretization"],
        "delay": d["delay"],
        "noise": dict(zip(CHANNELS, d["noise_std"])),
        "quantization": dict(zip(CHANNELS, d["quantization"])),
        "actuator_lag": tuple(d["actuator_lag"]),
        "limits": {"u1_min": d["u1_min"], "u1_max": d["u1_max"], "u2_max": d["u2_max"],
                   "u1_rate": d["rate_max"][0], "u2_rate": d["rate_max"][1]},
    }


def _number(name, value, low=None, allow_inf=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} = {value!r}; allowed: a number" + (f" >= {low}" if low is not None else ""))
    value = float(value)
    if math.isnan(value) or (not allow_inf and math.isinf(value)):
        raise ValueError(f"{name} = {value!r}; allowed: a finite number" + (f" >= {low}" if low is not None else ""))
    if low is not None and value < low:
        raise ValueError(f"{name} = {value!r}; allowed: a number >= {low}")
    return value


def _channels(name, given, base) -> dict:
    if given is None:
        return dict(base)
    if not isinstance(given, dict):
        raise ValueError(f"{name} = {given!r}; allowed: a dict {{channel: value}} of the channels {', '.join(CHANNELS)}")
    out = dict(base)
    for ch, v in given.items():
        if ch not in CHANNELS:
            raise ValueError(f"{name}: unknown channel {ch!r}; allowed: {', '.join(CHANNELS)}")
        out[ch] = _number(f"{name}[{ch!r}]", v, low=0)
    return out


def axis_keywords(base: dict, coords: dict) -> dict:
    """The implementation keywords of a study's point: ``base`` (keywords) with its implementation axes
    ``coords`` ({name in AXES: value}) set, a noise axis setting one channel of ``noise``."""
    kw = {key: dict(v) if isinstance(v, dict) else v for key, v in base.items()}
    for name, v in coords.items():
        if name.startswith(NOISE_AXIS):
            kw["noise"] = {**(kw.get("noise") or {}), name[len(NOISE_AXIS):]: v}
        elif name in AXES:
            kw[name] = v
        else:
            raise ValueError(f"{name!r} is not an implementation axis; allowed: {', '.join(AXES)}")
    return kw


def resolve(design: dict, dt: float, sample_period=None, discretization=None, delay=None, noise=None,
            quantization=None, actuator_lag=None, limits=None) -> Implementation:
    """The Implementation of the keywords (None: design.toml's), checked against the RK4 step ``dt``.

    ``dt`` None: no RK4 grid (the exact linear analysis, pvtol.studies.sampled_analysis): T_s and
    the delay need not be multiples of a step.

    Raises
    ------
    ValueError
        Naming the keyword at fault: T_s not a multiple of dt, delay outside [0, T_s] or not a
        multiple of dt, an unknown discretization, channel or limit, a negative std, lag or step, a
        rate limit without a lag, u1_min > u1_max, or any of these without a sample period.
    """
    base = defaults(design)
    T = base["sample_period"] if sample_period is None else sample_period
    if T is not None:
        T = _number("sample_period", T)
        if T <= 0:
            raise ValueError(f"sample_period = {sample_period!r}; allowed: a number > 0 (s), or None for the "
                             "continuous loop")
    method = base["discretization"] if discretization is None else discretization
    if method not in DISCRETIZATIONS:
        raise ValueError(f"discretization = {method!r}; allowed: {', '.join(map(repr, DISCRETIZATIONS))}")
    delay = _number("delay", base["delay"] if delay is None else delay, low=0)
    noise = _channels("noise", noise, base["noise"])
    quant = _channels("quantization", quantization, base["quantization"])
    lag = base["actuator_lag"] if actuator_lag is None else actuator_lag
    if isinstance(lag, (int, float, np.integer, np.floating)) and not isinstance(lag, bool):
        lag = (lag, lag)
    if not isinstance(lag, (tuple, list)) or len(lag) != 2:
        raise ValueError(f"actuator_lag = {actuator_lag!r}; allowed: one tau >= 0 (s) for both inputs, or (tau_u1, "
                         "tau_u2)")
    lag = tuple(_number(f"actuator_lag[{i}]", v, low=0) for i, v in enumerate(lag))
    lim = dict(base["limits"])
    if limits is not None:
        if not isinstance(limits, dict):
            raise ValueError(f"limits = {limits!r}; allowed: a dict of {', '.join(LIMIT_KEYS)}")
        for key, v in limits.items():
            if key not in LIMIT_KEYS:
                raise ValueError(f"limits: unknown key {key!r}; allowed: {', '.join(LIMIT_KEYS)}")
            lim[key] = _number(f"limits[{key!r}]", v, allow_inf=True)
    for key in ("u2_max", "u1_rate", "u2_rate"):
        if not lim[key] > 0:
            raise ValueError(f"limits[{key!r}] = {lim[key]!r}; allowed: a number > 0, or inf (no limit)")
    if lim["u1_min"] > lim["u1_max"]:
        raise ValueError(f"limits: u1_min = {lim['u1_min']!r} > u1_max = {lim['u1_max']!r}")
    for i, key in enumerate(("u1_rate", "u2_rate")):
        if math.isfinite(lim[key]) and lag[i] == 0:
            raise ValueError(f"limits[{key!r}] = {lim[key]!r} needs a lag on that input (actuator_lag[{i}] > 0): the "
                             "rate limit acts on the lagged actuator's output")
    if T is None:
        extras = [name for name, on in (
            ("delay", delay > 0), ("noise", any(v > 0 for v in noise.values())),
            ("quantization", any(v > 0 for v in quant.values())), ("actuator_lag", any(lag)),
            ("limits", any(math.isfinite(lim[k]) for k in LIMIT_KEYS))) if on]
        if extras:
            raise ValueError(f"{', '.join(extras)} given without a sample_period: the continuous loop is the ideal "
                             "one; give sample_period (e.g. sample_period = dt, a controller sampled at every RK4 step)")
        return Implementation(discretization=method, noise=noise, quantization=quant, limits=lim)
    if dt is not None:
        dt = float(dt)
        n = round(T / dt)
        if n < 1 or abs(n * dt - T) > 1e-9 * T:
            raise ValueError(f"sample_period = {T!r} is not a multiple of dt = {dt!r}; allowed: n * dt, n = 1, 2, ...")
    if delay > T * (1 + 1e-9):
        raise ValueError(f"delay = {delay!r} is outside [0, sample_period] = [0, {T!r}]")
    if dt is not None:
        nd = round(delay / dt)
        if abs(nd * dt - delay) > 1e-9 * max(T, dt):
            raise ValueError(f"delay = {delay!r} is not a multiple of dt = {dt!r}; allowed: n * dt, n = 0 .. {n}")
    return Implementation(sample_period=T, discretization=method, delay=delay, noise=noise, quantization=quant,
                          actuator_lag=lag, limits=lim)


def split_keywords(kwargs: dict) -> dict:
    """The implementation keywords of ``kwargs`` (removed from it)."""
    return {k: kwargs.pop(k) for k in KEYWORDS if k in kwargs}


# -- the discrete observer -------------------------------------------------------------------------
def discrete_observer(A: np.ndarray, B_m: np.ndarray, B_nu: np.ndarray, T, delay, method: str,
                      blocks=None) -> tuple:
    """(Phi, Gamma_m, Gamma_0, Gamma_1) of one period of xo' = A xo + B_m m + B_nu nu (see the module docstring).

    m is held over the period; nu is nu_{k-1} over [0, delay) and nu_k over [delay, T). A, B_m, B_nu are
    one system's matrices with scalars T and delay, or stacks (points, rows, cols) with T and delay (points,):
    each point's matrices are the ones it has alone (the same operations). The zero-order hold takes its
    exponentials from ``exponential.flows`` on A with [B_m, B_nu] beside it, ``blocks`` (``observer_blocks``)
    the observer's separate diagonal blocks, or None.
    """
    if isinstance(A, (ca.SX, ca.MX)):  # CasADi expressions of (p_model, k): the tuner's gradient (forward Euler)
        if method != "forward-euler":
            raise ValueError(f"discretization = {method!r}: only 'forward-euler' is built as an expression")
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
        raise ValueError(f"discretization = {method!r}; allowed: {', '.join(map(repr, DISCRETIZATIONS))}")
    return tuple(M[0] for M in out) if single else out


@functools.lru_cache(maxsize=None)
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
        scipy.sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)), directed=False)
    out = []
    for members in sorted((np.flatnonzero(label == b) for b in np.unique(label)), key=lambda g: g[0]):
        inside = set(members.tolist())
        c_m = sorted({c for r, c in pat["Gamma_m"] if r in inside})
        c_nu = sorted({n_m + c for key in ("Gamma_0", "Gamma_1") for r, c in pat[key] if r in inside})
        out.append((members, np.array(c_m + c_nu, dtype=int)))
    return tuple(out)


def observer_matrices(gen, controller: str, pm, k) -> tuple:
    """(A_o, B_m, B_nu) of the generated ``observer_matrices_<c>`` at (p_model, k); empty for the sliding mode."""
    entry = gen.controller(controller)["sampled"]
    name = entry["observer_matrices_function"]
    if name is None:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0))
    out = gen.load(name)(p_model=pm, k=k)
    return tuple(np.array(out[key], dtype=float) for key in ("A_o", "B_m", "B_nu"))


def q_vector(gen, controller: str, pm, k, impl: Implementation) -> np.ndarray:
    """The implementation's numbers q of the sampled step (pvtol/contract/sampled.py ``q_layout``)."""
    entry = gen.controller(controller)["sampled"]
    pat = entry["patterns"]
    out = []
    if pat["Phi"]:
        mats = discrete_observer(*observer_matrices(gen, controller, pm, k), impl.sample_period, impl.delay,
                                 impl.discretization, observer_blocks(gen, controller))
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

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
    rate limits of a lagged actuator): the plant's actuators. The controller knows
    them only through its own actuator model (below), as it knows the plant only
    through p_model.

actuators : {'box', 'rotors'}
    'box' (the paper's): u_1, u_2 clipped to ``limits``' u1_min, u1_max, u2_max,
    each lagged. 'rotors': two rotors f_1, f_2 in [0, f_max] (``limits['f_max']``),
    u_1 = f_1 + f_2, u_2 = a (f_2 - f_1), a the ``[rotors] moment_arm`` of
    assumptions.toml (the paper's u_2 = f_2 - f_1: a = 1 m), a first-order lag
    per rotor (``actuator_lag`` of f_1, f_2); a command the rotors cannot give is
    given up by ``mixer``.
mixer : {'attitude', 'thrust', 'clip'}
    With rotors: 'attitude' keeps u_2 (within what the rotors can give at all)
    and gives up u_1, as flight stacks do; 'thrust' keeps u_1 and gives up u_2;
    'clip' clips each rotor alone (u_1 and u_2 both change)
    (pvtol/contract/sampled.py ``mix``). The controller's actuator model mixes
    as the plant does, with its own f_max (``controller_limits``).

The controller's own choices, the paper's by default (each needs a sample period):

observer_input : {'commanded', 'applied'}
    What the observers (15), (30), (44) take as the input the plant receives.
    'commanded': the command (the paper; the height loop's r_1 after its thrust
    floor, a limit the controller puts on itself). 'applied': the input its
    actuator model says reaches the plant (``sampled_applied_<c>`` of
    derive/control/sampled.py: the torque itself, the thrust along alpha_d): the
    command clipped to ``controller_limits``, through the lag model
    ``controller_actuator_lag`` where it has one, delayed by ``delay``. The floor
    is then one case of one rule: every limit the controller knows acts on what
    its observers are told.
controller_limits : dict or None
    u1_min, u1_max (N), u2_max (N m) of the controller's actuator model; None: the
    plant's ``limits`` (a controller told its actuators' limits). Only with 'applied'.
controller_actuator_lag : float or (float, float)
    The controller's model of the lags tau of (u_1, u_2) (s); 0: none (default).
    Apart from ``actuator_lag``, as p_model is apart from p: a controller that
    assumes 20 ms while the motor has 35 ms is (0.02, 0.02) here and 0.035 there.
    Its model runs exactly over a period (``lag_model``), and the observers take
    its mean output over the period. Only with 'applied'.
observer_start : {'zero', 'measured'}
    'zero': every observer state starts at 0 (the paper). 'measured': the states
    that estimate a measured output (the manifest's ``estimates``: e_1alpha, e_1y,
    F_1, F_3) start at the first measurement, the others at 0: a bumpless start.
estimator : {'predictive', 'current'}
    'predictive': u_k from xo_k, the observers' prediction, which has not seen
    y_k (the loop sampled as the paper's continuous ESO runs). 'current': the
    observers are first corrected with y_k, xo_k + L_d (m_k - C xo_k), u_k is
    computed from the corrected state, which is then predicted to k + 1 by the
    observers' model (Franklin, Powell & Workman's current estimator; the discrete
    LADRC of Miklosovic, Radke & Gao 2006 and Herbst 2013): L_d puts the poles of
    (I - L_d C) Phi at exp(lambda T_s) of the continuous design's poles lambda
    ('zoh'), at 1 + lambda T_s ('forward-euler') (``current_gain``).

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
from ..contract.assumptions import ACTUATORS, DISCRETIZATIONS, ESTIMATORS, MIXERS, OBSERVER_INPUTS, OBSERVER_STARTS
from ..contract.errors import InputError
from . import exponential, ziggurat
from .frozen import FrozenDict

#: the measured channels (noise and quantization keys)
CHANNELS = sampled.CHANNELS
#: the keys of ``limits``: the box's (u1_min .. u2_rate) and the rotors' f_max
LIMIT_KEYS = ("u1_min", "u1_max", "u2_max", "u1_rate", "u2_rate", "f_max")
#: the keys of the box and of the rotors
BOX_KEYS, ROTOR_KEYS = LIMIT_KEYS[:5], ("f_max",)
#: the keys of ``controller_limits``: the box (or the rotors' f_max) the controller's actuator model clips to
CONTROLLER_LIMIT_KEYS = ("u1_min", "u1_max", "u2_max", "f_max")
#: the fields of ``Implementation``: the keywords of its shorthand on every entry point
KEYWORDS = (
    "sample_period",
    "discretization",
    "delay",
    "noise",
    "quantization",
    "actuator_lag",
    "limits",
    "observer_input",
    "observer_start",
    "estimator",
    "controller_limits",
    "controller_actuator_lag",
    "actuators",
    "mixer",
)
#: what drives the vehicle, and its defaults (the paper's box): {field: (allowed, default)}
PLANT_CHOICES = {"actuators": (ACTUATORS, "box"), "mixer": (MIXERS, "attitude")}
#: the controller's choices and their defaults (the paper's): {field: (allowed, default)}
CHOICES = {
    "observer_input": (OBSERVER_INPUTS, "commanded"),
    "observer_start": (OBSERVER_STARTS, "zero"),
    "estimator": (ESTIMATORS, "predictive"),
}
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
    return {
        "u1_min": -math.inf,
        "u1_max": math.inf,
        "u2_max": math.inf,
        "u1_rate": math.inf,
        "u2_rate": math.inf,
        "f_max": math.inf,
    }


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


def _lag(value, name="actuator_lag") -> tuple:
    lag = value
    if isinstance(lag, (int, float, np.integer, np.floating)) and not isinstance(lag, bool):
        lag = (lag, lag)
    if not isinstance(lag, (tuple, list)) or len(lag) != 2:
        raise InputError(f"{name} = {value!r}; allowed: one tau >= 0 (s) for both inputs, or (tau_u1, tau_u2)")
    return tuple(_number(f"{name}[{i}]", v, low=0) for i, v in enumerate(lag))


def _controller_limits(given):
    if given is None:
        return None
    if not isinstance(given, dict):
        raise InputError(
            f"controller_limits = {given!r}; allowed: a dict of {', '.join(CONTROLLER_LIMIT_KEYS)}, or None "
            "for the plant's limits"
        )
    unknown = [k for k in given if k not in CONTROLLER_LIMIT_KEYS]
    if unknown:
        raise InputError(
            f"controller_limits: unknown key {unknown[0]!r}; allowed: {', '.join(CONTROLLER_LIMIT_KEYS)} (the "
            "controller's actuator model clips, it does not model rate limits)"
        )
    lim = _limits(dict(given))
    return FrozenDict({k: lim[k] for k in CONTROLLER_LIMIT_KEYS})


def _limits(given) -> FrozenDict:
    if not isinstance(given, dict):
        raise InputError(f"limits = {given!r}; allowed: a dict of {', '.join(LIMIT_KEYS)}")
    lim = _no_limits()
    for key, v in given.items():
        if key not in LIMIT_KEYS:
            raise InputError(f"limits: unknown key {key!r}; allowed: {', '.join(LIMIT_KEYS)}")
        lim[key] = _number(f"limits[{key!r}]", v, allow_inf=True)
    for key in ("u2_max", "u1_rate", "u2_rate", "f_max"):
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
    observer_input : {'commanded', 'applied'}
        What the observers take as the plant's input.
    observer_start : {'zero', 'measured'}
        Where the observers start.
    estimator : {'predictive', 'current'}
        The discrete observers' form.
    controller_limits : dict or None
        u1_min, u1_max, u2_max of the controller's actuator model; None: the plant's.
    controller_actuator_lag : float or (float, float)
        The controller's model of the lags (s); 0: none.
    actuators : {'box', 'rotors'}
        What drives the vehicle: the paper's inputs in a box of limits, or two rotors in [0, f_max].
    mixer : {'attitude', 'thrust', 'clip'}
        With rotors: what a command they cannot give gives up.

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
    observer_input: str = CHOICES["observer_input"][1]
    observer_start: str = CHOICES["observer_start"][1]
    estimator: str = CHOICES["estimator"][1]
    controller_limits: dict | None = None
    controller_actuator_lag: tuple = (0.0, 0.0)
    actuators: str = PLANT_CHOICES["actuators"][1]
    mixer: str = PLANT_CHOICES["mixer"][1]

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
        rotors = self.actuators == "rotors"
        wrong = [k for k in (BOX_KEYS if rotors else ROTOR_KEYS) if math.isfinite(lim[k])]
        if wrong:
            raise InputError(
                f"limits[{wrong[0]!r}] = {lim[wrong[0]]!r} with actuators = {self.actuators!r}: "
                + (
                    "the rotors' limit is f_max (each rotor in [0, f_max]; rate limits of rotors are not modelled)"
                    if rotors
                    else "f_max is a rotor's limit; give actuators='rotors'"
                )
            )
        if not rotors and self.mixer != PLANT_CHOICES["mixer"][1]:
            raise InputError(
                f"mixer = {self.mixer!r} with actuators = 'box': a mixer mixes rotors; give actuators='rotors'"
            )
        for i, key in enumerate(("u1_rate", "u2_rate")):
            if math.isfinite(lim[key]) and lag[i] == 0:
                raise InputError(
                    f"limits[{key!r}] = {lim[key]!r} needs a lag on that input (actuator_lag[{i}] > 0): "
                    "the rate limit acts on the lagged actuator's output"
                )
        for name, (allowed, _) in (PLANT_CHOICES | CHOICES).items():
            if getattr(self, name) not in allowed:
                raise InputError(f"{name} = {getattr(self, name)!r}; allowed: {', '.join(map(repr, allowed))}")
        model_lim = _controller_limits(self.controller_limits)
        model_lag = _lag(self.controller_actuator_lag, "controller_actuator_lag")
        if model_lim is not None:
            off = [k for k in (BOX_KEYS[:3] if rotors else ROTOR_KEYS) if math.isfinite(model_lim[k])]
            if off:
                raise InputError(
                    f"controller_limits[{off[0]!r}] = {model_lim[off[0]]!r} with actuators = {self.actuators!r}: the "
                    "controller's actuator model is of the plant's kind (rotors: f_max; the box: u1_min, u1_max, "
                    "u2_max)"
                )
        if self.observer_input != "applied":
            for name, on in (("controller_limits", model_lim is not None), ("controller_actuator_lag", any(model_lag))):
                if on:
                    raise InputError(
                        f"{name} given with observer_input = {self.observer_input!r}: the controller's actuator "
                        "model acts only on what its observers are told; give observer_input='applied'"
                    )
        for name, v in (
            ("sample_period", T),
            ("delay", delay),
            ("noise", noise),
            ("quantization", quant),
            ("actuator_lag", lag),
            ("limits", lim),
            ("controller_limits", model_lim),
            ("controller_actuator_lag", model_lag),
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

    def check_sampled(self, where: str) -> None:
        """Raise InputError where the implementation has no sample period but sets a choice of the sampled loop
        (the actuators, the controller's choices): ``where`` says what was asked. A continuous Implementation may
        carry them (a map's sample_period axis gives each point its period); a study of the continuous loop may
        not."""
        if self.sample_period is not None:
            return
        given = [n for n, (_, default) in (PLANT_CHOICES | CHOICES).items() if getattr(self, n) != default]
        if given:
            raise InputError(
                f"{', '.join(given)} given without a sample_period ({where}): the continuous loop is the paper's "
                "controller evaluated in every RK4 stage, without these; give sample_period (e.g. sample_period = "
                "dt, a controller sampled at every RK4 step)"
            )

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
    def model_limits(self) -> dict:
        """The limits of the controller's actuator model: ``controller_limits``, or the plant's u1_min, u1_max,
        u2_max and f_max."""
        if self.controller_limits is not None:
            return dict(self.controller_limits)
        return {k: self.limits[k] for k in CONTROLLER_LIMIT_KEYS}

    @property
    def paper_controller(self) -> bool:
        """Whether the controller's choices are the paper's: commanded input, zero start, predictive form."""
        return all(getattr(self, name) == default for name, (_, default) in CHOICES.items())

    @property
    def nonlinear_only(self) -> bool:
        """Whether it sets noise, quantization, a limit (the plant's or the controller's model's) or a measured
        start: what the loop linearized at hover does not see."""
        model_limited = self.controller_limits is not None and any(
            math.isfinite(v) for v in self.controller_limits.values()
        )
        return (
            self.noisy
            or self.quantized
            or self.limited
            or model_limited
            or self.observer_start != CHOICES["observer_start"][1]
        )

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
        if self.actuators == "rotors":
            parts.append(f"rotors, {self.mixer} priority")
        for name, (_, default) in CHOICES.items():
            if getattr(self, name) != default:
                parts.append(f"{name} {getattr(self, name)}")
        if self.controller_limits is not None:
            finite = {k: v for k, v in self.controller_limits.items() if math.isfinite(v)}
            parts.append("controller limits " + (", ".join(f"{k}={v:g}" for k, v in finite.items()) or "none"))
        if any(self.controller_actuator_lag):
            parts.append("controller lag model " + ", ".join(f"{v:g}" for v in self.controller_actuator_lag) + " s")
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
            "observer_input": self.observer_input,
            "observer_start": self.observer_start,
            "estimator": self.estimator,
            "controller_limits": None if self.controller_limits is None else dict(self.controller_limits),
            "controller_actuator_lag": list(self.controller_actuator_lag),
            "actuators": self.actuators,
            "mixer": self.mixer,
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
            if key in ("noise", "quantization", "limits", "controller_limits"):
                if not isinstance(v, dict):
                    allowed = {"limits": LIMIT_KEYS, "controller_limits": CONTROLLER_LIMIT_KEYS}.get(key, CHANNELS)
                    raise InputError(f"{key} = {v!r}; allowed: a dict of {', '.join(allowed)}")
                # the controller's limits start from the box it knows: its own, else the plant's
                v = {**(self.model_limits if key == "controller_limits" else getattr(self, key)), **v}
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
            self.check_sampled("a simulation")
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
            "f_max": d["f_max"],
        },
        "actuators": d["actuators"],
        "mixer": d["mixer"],
        "observer_input": d["observer_input"],
        "observer_start": d["observer_start"],
        "estimator": d["estimator"],
        "controller_actuator_lag": tuple(d["controller_actuator_lag"]),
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


def observer_model(gen, controller: str, pm, k) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_model, B_known, L) of the generated ``observer_model_<c>`` at (p_model, k): the observers as model and
    correction, A_o = A_model - L C, B_m = B_known + L (derive/control/sampled.py ``innovations``)."""
    out = gen.load(gen.controller(controller)["sampled"]["observer_model_function"])(p_model=pm, k=k)
    A_model, B_known, L = (np.array(out[key], dtype=float) for key in ("A_model", "B_known", "L"))
    return A_model, B_known, L


def _estimating_blocks(C: np.ndarray, blocks):
    """(rows, j, i) of each observer block: its observer rows, the measured output m_j it estimates and the row
    (within the block) of its estimate, from C (n_m, n_o); AssertionError unless a block estimates one output."""
    for members, _ in blocks:
        rows = members.tolist()
        mine = [(j, rows.index(i)) for j, i in zip(*np.nonzero(C)) if i in rows]
        if len(mine) != 1:
            raise AssertionError(f"observer block {rows} estimates {len(mine)} measured outputs, not one")
        yield rows, mine[0][0], mine[0][1]


def current_gain(A_o: np.ndarray, Phi: np.ndarray, C: np.ndarray, blocks, T: float, method: str) -> np.ndarray:
    """L_d of the current estimator (n_o, n_m): each observer block's poles of (I - L_d C) Phi at the continuous
    design's, exp(lambda T) ('zoh') or 1 + lambda T ('forward-euler'), lambda the eigenvalues of A_o's block.

    ``Phi`` is the period's transition of the observers' model, ``C`` (n_m, n_o) what each measured output's
    estimate is (the manifest's ``estimates``), ``blocks`` the observers' (``observer_blocks``), each
    estimating one measured output. The poles are placed in the delta form, the error matrix being
    I + T (A_delta - (L_d / T) C Phi) with A_delta = (Phi - I) / T and poles (z - 1) / T, which are close to
    lambda: Ackermann's formula (python-control's ``acker``) on the dual pair is as well conditioned there as
    for the continuous design, not as for z clustered at 1 (a 6-state block at T_s = 1 ms would lose 15 digits).
    The poles' polynomial is formed from the block's eigenvalues, exact for repeated ones to rounding.
    """
    import control

    n_o, n_m = A_o.shape[0], C.shape[0]
    gain = np.zeros((n_o, n_m))
    for rows, j, i in _estimating_blocks(C, blocks):
        lam = np.linalg.eigvals(A_o[np.ix_(rows, rows)])
        delta = np.expm1(lam * T) / T if method == "zoh" else lam.astype(complex)
        P = Phi[np.ix_(rows, rows)]
        A_delta = (P - np.eye(len(rows))) / T
        c = np.zeros((1, len(rows)))
        c[0, i] = 1.0
        l_delta = np.asarray(control.acker(A_delta.T, (c @ P).T, delta), dtype=float).reshape(-1)
        gain[rows, j] = T * l_delta
    return gain


def current_gain_forward_euler(A_o, A_model, C: np.ndarray, blocks, T: float):
    """``current_gain`` of forward Euler as a CasADi expression of A_o (the tuner's gradient): the same poles,
    1 + lambda T, placed by the same Ackermann formula, L_d = T p(A_model) O^-1 e_n per block, with p the
    characteristic polynomial of A_o's block (Faddeev-LeVerrier: products and traces only, so differentiable)
    and O = [C Phi; C Phi A_model; ...] of the model, Phi = I + T A_model (A_model holds no gain: O is a
    number). ``A_o``, ``A_model``: CasADi matrices (A_model's values numeric)."""
    A_num = np.array(ca.DM(ca.evalf(A_model)) if isinstance(A_model, (ca.SX, ca.MX)) else A_model, dtype=float)
    entries = {}
    for rows, j, i in _estimating_blocks(C, blocks):
        n = len(rows)
        Ab = A_num[np.ix_(rows, rows)]
        c = np.zeros((1, n))
        c[0, i] = 1.0
        cP = c @ (np.eye(n) + T * Ab)
        O = np.vstack([cP @ np.linalg.matrix_power(Ab, r) for r in range(n)])
        w = np.linalg.solve(O, np.eye(n)[:, -1])
        block = A_o[rows, :][:, rows]
        # Faddeev-LeVerrier: M_k = A M_{k-1} + c_{n-k+1} I, c_{n-k} = -tr(A M_k) / k (c_n = 1)
        coeffs: list = [ca.DM(0.0)] * (n + 1)
        coeffs[n] = ca.DM(1.0)
        M = ca.DM.zeros(n, n)
        for kk in range(1, n + 1):
            M = ca.mtimes(block, M) + coeffs[n - kk + 1] * ca.DM.eye(n)
            coeffs[n - kk] = -ca.trace(ca.mtimes(block, M)) / kk
        p_of_A = ca.DM.zeros(n, n)
        for r in range(n + 1):
            p_of_A = p_of_A + coeffs[r] * ca.DM(np.linalg.matrix_power(Ab, r))
        col = T * ca.mtimes(p_of_A, ca.DM(w))
        for r, row in enumerate(rows):
            entries[(row, j)] = col[r]
    return entries


@functools.cache
def constant_observer_model(gen, controller: str) -> np.ndarray:
    """A_model of ``observer_model_<c>`` as a number: the chains of the ESOs, the same at every gain and model
    parameter (checked at the defaults and at doubled ones; AssertionError otherwise)."""
    from .gains import default_gains

    pm = gen.default_parameters()
    k = default_gains(gen, controller, pm)
    A = observer_model(gen, controller, pm, k)[0]
    if not np.array_equal(A, observer_model(gen, controller, 2 * pm, 2 * k + 1)[0]):
        raise AssertionError(f"the observers' model of {controller} depends on the gains or the model parameters")
    return A


def estimate_matrix(gen, controller: str) -> np.ndarray:
    """C (n_m, n_o): C[j, i] = 1 where observer state i estimates the measured output m_j (the manifest's
    ``estimates``, derive/control/sampled.py ``innovations``)."""
    entry = gen.controller(controller)["sampled"]
    C = np.zeros((len(entry["m_names"]), len(entry["observer_names"])))
    for j, i in entry["estimates"]:
        C[j, i] = 1.0
    return C


def lag_model(tau: float, T: float, delay: float) -> tuple:
    """MODEL_LAG (pvtol/contract/sampled.py) of the controller's lag model a' = (c - a) / tau over a period:
    (phi, g_0, g_1) of a_{k+1} and (s, s_0, s_1) of the period's mean output, c_{k-1} acting over [0, delay),
    c_k after: the exact hold of ``discrete_observer`` on (a, int a) (the mean is int a / T). tau = 0: no model
    (zeros: the entries are not read)."""
    if tau == 0:
        return (0.0,) * 6
    A = np.array([[-1.0 / tau, 0.0], [1.0, 0.0]])
    Phi, _, G0, G1 = discrete_observer(A, np.zeros((2, 0)), np.array([[1.0 / tau], [0.0]]), T, delay, "zoh")
    return (Phi[0, 0], G0[0, 0], G1[0, 0], Phi[1, 0] / T, G0[1, 0] / T, G1[1, 0] / T)


def discrete_matrices(gen, controller: str, pm, k, impl: Implementation) -> dict:
    """The observers' discrete matrices of ``impl`` on one period, by name (pvtol/contract/sampled.py PATTERNS).

    Predictive: Phi, Gamma_m, Gamma_0, Gamma_1 of the observers A_o, B_m, B_nu (``discrete_observer``), L = 0.
    Current: those of the observers' model A_model, B_known, B_nu, and L the current estimator's gain
    (``current_gain``)."""
    A_o, B_m, B_nu = observer_matrices(gen, controller, pm, k)
    blocks = observer_blocks(gen, controller)
    T, method = impl.sample_period, impl.discretization
    if T is None:
        raise InputError("discrete_matrices: the implementation has no sample period (the continuous loop)")
    if impl.estimator == "current":
        A_model, B_known, _ = observer_model(gen, controller, pm, k)
        mats = discrete_observer(A_model, B_known, B_nu, T, impl.delay, method, blocks)
        gain = current_gain(A_o, mats[0], estimate_matrix(gen, controller), blocks, T, method)
    else:
        mats = discrete_observer(A_o, B_m, B_nu, T, impl.delay, method, blocks)
        gain = np.zeros(B_m.shape)
    return dict(zip(sampled.PATTERNS, (*mats, gain)))


def moment_arm(gen) -> float:
    """The rotors' moment arm a (m) of ``gen``'s assumptions ([rotors] moment_arm: u_2 = a (f_2 - f_1))."""
    return float(gen.manifest["rotors"]["moment_arm"])


def q_vector(gen, controller: str, pm, k, impl: Implementation) -> np.ndarray:
    """The implementation's numbers q of the sampled step (pvtol/contract/sampled.py ``q_layout``)."""
    entry = gen.controller(controller)["sampled"]
    pat = entry["patterns"]
    out: list[float] = []
    if pat["Phi"]:
        mats = discrete_matrices(gen, controller, pm, k, impl)
        for key in sampled.PATTERNS:
            M = mats[key]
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
    rotors = [float(impl.actuators == "rotors"), *sampled.MIXER_FLAGS[impl.mixer], moment_arm(gen)]
    out += rotors + [lim["f_max"]]
    out += [impl.quantization[c] for c in CHANNELS]
    # the controller's own: its choices, the box its actuator model clips to, its lag model
    out += [float(impl.observer_input == "applied"), float(impl.observer_start == "measured")]
    box = impl.model_limits
    out += [box["u1_min"], box["u1_max"], box["u2_max"]] + rotors + [box["f_max"]]
    model_lag = impl.controller_actuator_lag
    out += [1.0 if v > 0 else 0.0 for v in model_lag]
    for v in model_lag:
        out += list(lag_model(v, impl.sample_period, impl.delay)) if impl.sample_period else [0.0] * 6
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

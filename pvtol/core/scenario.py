"""The scenario: what the vehicle flies through (horizon, RK4 step, initial angle, reference, crosswind).

One value object, ``Scenario``, that every time-domain study takes as ``scenario=``
(``simulate``, ``montecarlo``, ``evaluate_runs``, ``tune``, nonlinear maps, ``sweep``,
``vehicle``), beside the ``Implementation`` of how the controller runs. Its fields
default to design.toml (``None``: the value there), so ``Scenario()`` is the paper's
Section 4: take-off to a height of 1 m, hover from t = 10 to 20 s, landing, 30 s of
RK4 at dt = 0.01 s, the pendulum starting at theta0 = 0.1 rad, the random crosswind
of Section 4. ``dt``, ``horizon`` and ``theta0`` may also be given to a study loose,
as a shorthand (``Scenario.replace``).

dt : float
    The RK4 step (s), ``[simulation] dt``.
horizon : float
    The final time (s), a multiple of dt, ``[simulation] horizon``.
theta0 : float
    The pendulum's initial angle (rad), |theta0| < pi/2; every other state starts at 0.
reference : HeightProfile
    The height reference y_d: MATLAB's gauss2mf with (sigma_1, c_1, sigma_2, c_2) times A_ref
    (``[reference]``; these are entries of the gains k of every controller, so the scenario
    sets them there, ``reference_gains``).
wind : Crosswind
    The crosswind d = scale * w, w a standard normal truncated to (-1, 1), held at ``period``
    (``[wind]``); a run draws it from its seed (``wind_seed`` of ``simulate``, the batch seed of
    ``montecarlo``), none without a seed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..contract.assumptions import wind_hold
from ..contract.errors import InputError
from .validation import finite_scalar, initial_angle, positive_time, step_count

#: the fields a study takes loose, as a shorthand of its scenario
KEYWORDS = ("dt", "horizon", "theta0")
#: the reference's fields: the gains (``gain_names``) of y_d that every controller has
REFERENCE_GAINS = ("sigma_1", "c_1", "sigma_2", "c_2", "A_ref")


@dataclass(frozen=True)
class HeightProfile:
    """The height reference y_d of Section 4 (gauss2mf times A_ref): None fields are design.toml's ``[reference]``.

    Parameters
    ----------
    sigma_1, c_1 : float, optional
        The take-off shoulder's width and its end (s): y_d reaches A_ref at t = c_1.
    sigma_2, c_2 : float, optional
        The landing shoulder's width and its start (s): y_d leaves A_ref at t = c_2.
    A_ref : float, optional
        The plateau (m).
    """

    sigma_1: float | None = None
    c_1: float | None = None
    sigma_2: float | None = None
    c_2: float | None = None
    A_ref: float | None = None

    def __post_init__(self):
        for name in REFERENCE_GAINS:
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, finite_scalar(f"reference.{name}", v))

    def given(self) -> dict:
        """{gain name: value} of the fields given (not None)."""
        return {n: getattr(self, n) for n in REFERENCE_GAINS if getattr(self, n) is not None}

    def resolve(self, design: dict) -> HeightProfile:
        """Every field given: design.toml's ``[reference]`` for the None ones."""
        return HeightProfile(
            **{
                n: float(design["reference"][n]) if getattr(self, n) is None else getattr(self, n)
                for n in REFERENCE_GAINS
            }
        )


@dataclass(frozen=True)
class Crosswind:
    """The crosswind of Section 4 (None fields: design.toml's ``[wind]``).

    Parameters
    ----------
    scale : (float, float, float), optional
        The amplitudes of (d_x, d_y, d_alpha) (N, N, N m): each d_i stays below scale_i in magnitude.
    period : float, optional
        Its zero-order hold (s); the RK4 step must divide it.
    """

    scale: tuple | None = None
    period: float | None = None

    def __post_init__(self):
        if self.scale is not None:
            try:
                scale = tuple(float(v) for v in self.scale)
            except (TypeError, ValueError):
                raise InputError(f"wind.scale = {self.scale!r}; allowed: three amplitudes >= 0 (N, N, N m)") from None
            if len(scale) != 3 or not all(math.isfinite(v) and v >= 0 for v in scale):
                raise InputError(
                    f"wind.scale = {self.scale!r}; allowed: three finite amplitudes >= 0 (d_x, d_y, "
                    "d_alpha in N, N, N m)"
                )
            object.__setattr__(self, "scale", scale)
        if self.period is not None:
            period = finite_scalar("wind.period", self.period)
            if period <= 0:
                raise InputError(f"wind.period = {self.period!r}; allowed: a hold > 0 (s)")
            object.__setattr__(self, "period", period)

    def resolve(self, design: dict) -> Crosswind:
        w = design["wind"]
        return Crosswind(
            tuple(w["scale"]) if self.scale is None else self.scale,
            float(w["period"]) if self.period is None else self.period,
        )


@dataclass(frozen=True)
class Scenario:
    """What the vehicle flies through; None fields: design.toml's.

    Parameters
    ----------
    dt : float, optional
        The RK4 step (s).
    horizon : float, optional
        The final time (s), a multiple of dt.
    theta0 : float, optional
        The pendulum's initial angle (rad), below pi/2 in magnitude.
    reference : HeightProfile
        The height reference y_d.
    wind : Crosswind
        The crosswind model (a run draws it from its seed).

    Examples
    --------
    >>> s = pvtol.Scenario(dt=0.001, horizon=12.0, reference=pvtol.HeightProfile(A_ref=2.0))
    >>> r = pvtol.simulate("adrc", scenario=s)  # doctest: +SKIP
    """

    dt: float | None = None
    horizon: float | None = None
    theta0: float | None = None
    reference: HeightProfile = field(default_factory=HeightProfile)
    wind: Crosswind = field(default_factory=Crosswind)

    def __post_init__(self):
        for name in KEYWORDS:
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, initial_angle(v) if name == "theta0" else positive_time(name, v))
        if not isinstance(self.reference, HeightProfile):
            raise InputError(f"reference = {self.reference!r}; allowed: a pvtol.HeightProfile")
        if not isinstance(self.wind, Crosswind):
            raise InputError(f"wind = {self.wind!r}; allowed: a pvtol.Crosswind")

    def replace(self, **keywords) -> Scenario:
        """A copy with the given fields changed (None: unchanged)."""
        unknown = [k for k in keywords if k not in KEYWORDS + ("reference", "wind")]
        if unknown:
            raise InputError(
                f"unknown scenario keyword(s) {', '.join(map(repr, unknown))}; allowed: "
                f"{', '.join(KEYWORDS + ('reference', 'wind'))}"
            )
        changes = {k: v for k, v in keywords.items() if v is not None}
        return dataclasses.replace(self, **changes) if changes else self

    def resolve(self, design: dict) -> Scenario:
        """Every field given (design.toml's for the None ones), the horizon checked against dt."""
        sim = design["simulation"]
        out = Scenario(
            dt=float(sim["dt"]) if self.dt is None else self.dt,
            horizon=float(sim["horizon"]) if self.horizon is None else self.horizon,
            theta0=float(sim["theta0"]) if self.theta0 is None else self.theta0,
            reference=self.reference.resolve(design),
            wind=self.wind.resolve(design),
        )
        step_count(out.dt, out.horizon)
        return out

    @property
    def steps(self) -> int:
        """RK4 steps of the horizon (of a resolved scenario)."""
        return step_count(self._given("dt"), self._given("horizon"))

    def wind_hold(self) -> int:
        """RK4 steps per crosswind sample (of a resolved scenario): the wind period over dt.

        Raises
        ------
        ValueError
            If dt does not divide the wind period.
        """
        return wind_hold(self._given("dt"), self._given("wind.period", self.wind.period))

    def wind_scale(self) -> np.ndarray:
        return np.asarray(self._given("wind.scale", self.wind.scale), dtype=float)

    def _given(self, name: str, value=None):
        """A field of a resolved scenario (``resolve``); an InputError where it is still None (design.toml's)."""
        value = getattr(self, name) if value is None and "." not in name else value
        if value is None:
            raise InputError(
                f"Scenario.{name} is None (design.toml's): resolve the scenario first "
                "(pvtol.core.scenario.resolve, or Scenario.resolve(design))"
            )
        return value

    def describe(self) -> str:
        """One line for tables and figure titles (of a resolved scenario)."""
        r = self.reference
        return (
            f"{self.horizon:g} s at dt = {self.dt:g} s, theta0 = {self.theta0:g} rad; y_d to {r.A_ref:g} m "
            f"(c_1 = {r.c_1:g} s, c_2 = {r.c_2:g} s); crosswind scale {', '.join(f'{v:g}' for v in self.wind_scale())}"
            f" held {self.wind.period:g} s"
        )

    def as_dict(self) -> dict:
        """The fields as plain data (JSON-friendly)."""
        return {
            "dt": self.dt,
            "horizon": self.horizon,
            "theta0": self.theta0,
            "reference": dataclasses.asdict(self.reference),
            "wind": {"scale": None if self.wind.scale is None else list(self.wind.scale), "period": self.wind.period},
        }


def resolve(design: dict, scenario: Scenario | None = None, keywords: dict | None = None) -> Scenario:
    """The one path from a study's arguments to its resolved Scenario (``Scenario.replace``, ``resolve``).

    Raises
    ------
    ValueError
        For a ``scenario`` that is not a Scenario, and whatever the fields refuse (naming them).
    """
    if scenario is None:
        scenario = Scenario()
    elif not isinstance(scenario, Scenario):
        raise InputError(f"scenario = {scenario!r}; allowed: a pvtol.Scenario, or None for design.toml's")
    if keywords:
        scenario = scenario.replace(**keywords)
    return scenario.resolve(design)


def reference_gains(scenario: Scenario | None, gains_override: dict | None) -> dict | None:
    """The gains override of a study: ``gains_override`` with the reference fields its scenario gives.

    A reference gain given both ways with different values is refused (ValueError naming it): the scenario
    owns the reference.
    """
    given = scenario.reference.given() if scenario is not None else {}
    if not given:
        return gains_override
    over = dict(gains_override or {})
    both = sorted(n for n in set(given) & set(over) if float(over[n]) != given[n])
    if both:
        raise InputError(
            f"the reference gain(s) {', '.join(both)} are given by scenario.reference and by "
            "gains_override: give them in one place (scenario=Scenario(reference=HeightProfile(...)))"
        )
    return {**over, **given}

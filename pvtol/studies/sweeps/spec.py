"""The sweep spec: a TOML file (or a dict of the same shape), checked whole and expanded into grid points.

A spec names the controllers, the axes (gains and plant or model
parameters, each a list of values, a range or random samples with a seed),
the wind seeds per point and the scenario::

    name = "mass-mismatch"          # the study; an output directory holds one study
    controllers = ["adrc", "smc"]   # pvtol.controller_names()
    seeds = 500                     # wind realisations per point: runs 0 .. seeds-1
    seed = 0                        # run i of every point: SeedSequence(seed, spawn_key=(i,))
    block = 250                     # runs per task (default min(seeds, 1000))
    math = "fast"                   # or "exact", as for pvtol.montecarlo

    [scenario]                      # defaults: [simulation] of derive/design.toml
    horizon = 30.0
    dt = 0.01
    theta0 = 0.1

    [axes.m_p]                      # a parameter of assumptions.toml [parameters] ...
    vary = "plant"                  # ... of the plant, the controller's "model", or "both"
    values = [0.2, 0.3, 0.4]        # grid values, or
    [axes.sigma_1]                  # a gain (gains_override of every controller)
    range = [1.0, 3.0]              # num values from the first to the last, inclusive, or
    num = 3
    [axes.omega_n_y]
    uniform = [2.0, 4.0]            # random samples (also normal = [mean, std])
    samples = 4
    seed = 7

    [implementation]                # optional: every point's implementation model (pvtol.core.implementation)
    sample_period = 0.01            # keys as the keywords of pvtol.montecarlo: sample_period, discretization,
    noise = {theta = 0.002}         # delay, noise, quantization, actuator_lag, limits
    [axes.delay]                    # an implementation axis (IMPLEMENTATION_AXES): sample_period, delay,
    values = [0.0, 0.005, 0.01]     # actuator_lag (both inputs), noise_std_<channel> (x_v, y_v, alpha, theta)

The points are the Cartesian product of the controllers and the axes, in
that order (the controller outermost, then the axes as written). Every point
runs the same wind seeds, so points are compared on the same realisations.
A parameter that no axis varies keeps its assumptions.toml value in the
plant and in the model; a gain that no axis varies keeps its design.toml
value (for smc, K_L1 and K_L2 by LQR at the model's parameters). An
implementation axis sets its keyword over ``[implementation]`` (a noise std
axis one channel of its ``noise``); without either, the continuous loop runs.
Every point's implementation is checked as ``pvtol.montecarlo`` would
(``Implementation.at_step``) before any task starts.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math as _math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...contract.assumptions import physical_error
from ...contract.errors import InputError
from ...core import gains, implementation
from ...core.implementation import Implementation
from ...core.scenario import Scenario, reference_gains
from ...core.validation import finite_scalar, integer, resolve_model_parameters, resolve_parameters
from ...engines.batch import MATH

TOP_KEYS = ("name", "controllers", "seeds", "seed", "block", "math", "scenario", "axes", "implementation")
#: the prefix of a noise std axis: noise_std_<channel>, one of implementation.CHANNELS
NOISE_AXIS = implementation.NOISE_AXIS
#: the implementation keywords that can be axes (each a number; actuator_lag: the lag of both inputs)
IMPLEMENTATION_AXES = implementation.AXES
SCENARIO_KEYS = ("horizon", "dt", "theta0")
AXIS_KEYS = ("vary", "values", "range", "num", "uniform", "normal", "samples", "seed")
VARY = ("plant", "model", "both")
#: default runs per task: long enough (about 0.3 s a task on this machine's cores) that the driver's work per task
#: (scheduling, receiving, writing: 7-12 ms of CPU, taken from the workers of a local cluster) counts little: a
#: 40,000-run sweep on 2 workers ran at a median 0.88 of montecarlo's runs/s over 9 sweeps with 500 (0.80-1.03),
#: at 0.99 over 5 with 1000 (0.86-1.01)
DEFAULT_BLOCK = 1000

#: the commented example spec that `pvtol sweep --example` prints (package data; examples/sweep.toml is the same)
EXAMPLE_SPEC = Path(__file__).parent / "example.toml"


class SpecError(InputError):
    """A bad sweep spec; the message names the key, the value and what is allowed."""


@dataclass(frozen=True)
class Axis:
    """One axis of the grid: a gain or a parameter and its values."""

    name: str
    kind: str  # "parameter", "gain" or "implementation" (IMPLEMENTATION_AXES)
    vary: str | None  # for a parameter: "plant", "model" or "both"
    values: tuple


@dataclass(frozen=True)
class Point:
    """One grid point: a controller and one value of every axis."""

    index: int
    controller: str
    coords: dict = field(hash=False)


@dataclass
class Spec:
    """A checked sweep spec (see the module docstring for its keys).

    Attributes
    ----------
    name : str
    controllers : list of str
    seeds, seed, block : int
    math : str
    scenario : dict
        ``horizon``, ``dt``, ``theta0`` (defaults filled in from design.toml).
    axes : list of Axis
    source : str
        The file it was read from, or ``"<dict>"``.
    implementation : dict
        The ``[implementation]`` table: implementation keywords of every point, over ``base``,
        under the implementation axes.
    base : pvtol.Implementation
        The implementation under the table (``sweep(implementation=...)``; default design.toml's
        ``[implementation]``, the continuous loop).
    world : pvtol.Scenario
        The scenario under ``[scenario]`` (``sweep(scenario=...)``: its reference and wind); default
        design.toml's.
    """

    name: str
    controllers: list
    seeds: int
    seed: int
    block: int
    math: str
    scenario: dict
    axes: list
    source: str
    implementation: dict = field(default_factory=dict)
    base: Implementation | None = None
    world: Scenario = field(default_factory=Scenario)

    @property
    def n_points(self) -> int:
        """Number of grid points (controllers times the product of the axes' lengths)."""
        return len(self.controllers) * _math.prod(len(a.values) for a in self.axes)

    @property
    def sampled(self) -> bool:
        """Whether some point may run the sampled-data loop (an implementation with a sample period, or an axis)."""
        base = self.base if self.base is not None else Implementation()
        return bool(self.implementation) or not base.ideal or any(a.kind == "implementation" for a in self.axes)

    @property
    def n_runs(self) -> int:
        """Number of runs of the sweep."""
        return self.n_points * self.seeds

    def points(self):
        """The grid points in order (the controller outermost, then the axes as written)."""
        names = [a.name for a in self.axes]
        grid = itertools.product(self.controllers, *[a.values for a in self.axes])
        for i, (c, *values) in enumerate(grid):
            yield Point(i, c, dict(zip(names, values)))

    def point_implementation(self, point: Point) -> Implementation:
        """The Implementation of ``point``: ``base``, the ``[implementation]`` table, the point's implementation
        axes."""
        base = self.base if self.base is not None else Implementation()
        return implementation.at_axes(
            base, {a.name: point.coords[a.name] for a in self.axes if a.kind == "implementation"}, self.implementation
        )

    def point_scenario(self) -> Scenario:
        """The Scenario of every point: ``world`` with the ``[scenario]`` table (horizon, dt, theta0)."""
        return self.world.replace(**self.scenario)

    def arguments(self, point: Point) -> dict:
        """The ``pvtol.montecarlo`` keyword arguments of ``point`` (without runs and first_run)."""
        plant, model, gain = {}, {}, {}
        for a in self.axes:
            v = point.coords[a.name]
            if a.kind == "gain":
                gain[a.name] = v
            elif a.kind == "implementation":
                continue
            else:
                if a.vary in ("plant", "both"):
                    plant[a.name] = v
                if a.vary in ("model", "both"):
                    model[a.name] = v
        # the model is given explicitly: a parameter varied in the plant only stays nominal in the model
        return {
            "controller": point.controller,
            "seed": self.seed,
            "parameters": plant,
            "model_parameters": model,
            "gains_override": gain,
            "math": self.math,
            "scenario": self.point_scenario(),
            "implementation": self.point_implementation(point),
        }

    def canonical(self) -> dict:
        """Everything that defines the runs, as JSON-able data (what the fingerprint hashes).

        ``implementation`` is there only when the spec has that table (a spec without it keeps its fingerprint).
        """
        out = {
            "name": self.name,
            "controllers": list(self.controllers),
            "seeds": self.seeds,
            "seed": self.seed,
            "block": self.block,
            "math": self.math,
            "scenario": dict(self.scenario),
            "axes": [
                {"name": a.name, "kind": a.kind, "vary": a.vary, "values": [repr(v) for v in a.values]}
                for a in self.axes
            ],
        }
        if self.implementation:
            out["implementation"] = {
                k: (
                    {c: repr(x) for c, x in v.items()}
                    if isinstance(v, dict)
                    else [repr(x) for x in v]
                    if isinstance(v, (list, tuple))
                    else v
                    if isinstance(v, str)
                    else repr(v)
                )
                for k, v in self.implementation.items()
            }
        if self.base is not None:  # given as an object (pvtol.sweep(implementation=...))
            out["base_implementation"] = _canonical(self.base.as_dict())
        if self.world != Scenario():  # a reference or wind of sweep(scenario=...)
            out["world"] = _canonical(self.world.as_dict())
        return out

    def fingerprint(self, gen) -> str:
        """SHA-256 of the canonical spec and the generated/ fingerprint: names the sweep's sub-directory."""
        text = json.dumps({"spec": self.canonical(), "generated": gen.fingerprint}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()


def _canonical(v):
    """Plain data with every number as its repr (exact, as the fingerprint needs)."""
    if isinstance(v, dict):
        return {k: _canonical(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_canonical(x) for x in v]
    return v if v is None or isinstance(v, str) else repr(v)


def _table(where, value, allowed):
    if not isinstance(value, dict):
        raise SpecError(f"{where} = {value!r}: expected a table with keys from {', '.join(allowed)}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        raise SpecError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(allowed)}")
    return value


def _number(where, value) -> float:
    try:
        return finite_scalar(where, value)
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _int(where, value, minimum) -> int:
    try:
        return integer(where, value, minimum)
    except ValueError as exc:
        raise SpecError(str(exc)) from None


def _pair(where, value):
    if not isinstance(value, list) or len(value) != 2:
        raise SpecError(f"{where} = {value!r}: expected two numbers [a, b]")
    return tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))


def _values(name, ax) -> tuple:
    where = f"axes.{name}"
    forms = [k for k in ("values", "range", "uniform", "normal") if k in ax]
    if len(forms) != 1:
        raise SpecError(
            f"{where}: give exactly one of values, range (with num), uniform or normal (with samples); "
            f"got {', '.join(forms) or 'none'}"
        )
    form = forms[0]
    extra = {
        "values": ("num", "samples", "seed"),
        "range": ("samples", "seed"),
        "uniform": ("num",),
        "normal": ("num",),
    }[form]
    bad = [k for k in extra if k in ax]
    if bad:
        raise SpecError(f"{where}: {bad[0]} does not go with {form}")
    if form == "values":
        vals = ax["values"]
        if not isinstance(vals, list):
            raise SpecError(f"{where}.values = {vals!r}: expected a list of numbers")
        out = [_number(f"{where}.values[{i}]", v) for i, v in enumerate(vals)]
    elif form == "range":
        lo, hi = _pair(f"{where}.range", ax["range"])
        if "num" not in ax:
            raise SpecError(f"{where}: range needs num (the number of values, first and last included)")
        num = _int(f"{where}.num", ax["num"], 0)
        out = np.linspace(lo, hi, num).tolist() if num != 1 else [lo]
    else:
        a, b = _pair(f"{where}.{form}", ax[form])
        if "samples" not in ax or "seed" not in ax:
            raise SpecError(f"{where}: {form} needs samples (how many) and seed (of the draw)")
        n = _int(f"{where}.samples", ax["samples"], 0)
        rng = np.random.default_rng(_int(f"{where}.seed", ax["seed"], 0))
        if form == "uniform":
            if not a < b:
                raise SpecError(f"{where}.uniform = [{a!r}, {b!r}]: needs low < high")
            out = sorted(rng.uniform(a, b, n).tolist())
        else:
            if not b > 0:
                raise SpecError(f"{where}.normal = [{a!r}, {b!r}]: the standard deviation must be > 0")
            out = sorted(rng.normal(a, b, n).tolist())
    if not out:
        raise SpecError(f"{where} is empty: it has no values")
    if len(set(out)) != len(out):
        raise SpecError(f"{where}: the value {next(v for v in out if out.count(v) > 1)!r} appears twice")
    return tuple(float(v) for v in out)


def load_spec(spec, gen, keywords=None, implementation=None, scenario=None) -> Spec:
    """Read and check a sweep spec, from a TOML file or a dict, against the generated/ in use.

    Parameters
    ----------
    spec : str, os.PathLike or dict
        A TOML file, or a dict with the same keys.
    gen : pvtol.Generated
        Gives the controllers, parameters, gains and scenario defaults.
    keywords : dict, optional
        Implementation keywords set over the spec's ``[implementation]`` table,
        key by key (the command line's flags); part of the fingerprint.
    implementation : pvtol.Implementation, optional
        The implementation under the spec's ``[implementation]`` table (default design.toml's);
        part of the fingerprint.
    scenario : pvtol.Scenario, optional
        The scenario under the spec's ``[scenario]`` table (its reference and crosswind; horizon,
        dt and theta0 where the table does not give them); part of the fingerprint.

    Returns
    -------
    Spec

    Raises
    ------
    SpecError
        (a ValueError) for an unreadable file, an unknown key, axis or
        controller, an empty axis, a non-physical value or a gain that breaks
        its rule (at any point of the grid), seeds <= 0, a bad scenario; the
        message names it. Nothing runs before the whole spec is checked.
    """
    if isinstance(spec, dict):
        data, source = spec, "<dict>"
    elif isinstance(spec, (str, Path)):
        path = Path(spec)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as exc:
            raise SpecError(f"sweep spec {path}: cannot be read ({exc.strerror or exc})") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise SpecError(f"sweep spec {path}: not valid TOML ({exc})") from None
        source = str(path)
    else:
        raise SpecError(f"spec = {spec!r}: expected the path of a TOML file or a dict")
    if keywords:
        if not isinstance(keywords, dict):
            raise SpecError(f"keywords = {keywords!r}: expected a dict of implementation keywords")
        table = data.get("implementation", {})
        data = {**data, "implementation": {**(table if isinstance(table, dict) else {}), **keywords}}
    if implementation is not None and not isinstance(implementation, Implementation):
        raise SpecError(
            f"implementation = {implementation!r}: expected a pvtol.Implementation (the base of the "
            "spec's [implementation] table)"
        )
    if scenario is not None and not isinstance(scenario, Scenario):
        raise SpecError(f"scenario = {scenario!r}: expected a pvtol.Scenario (the base of the spec's [scenario])")
    try:
        return _check(data, source, gen, implementation, scenario or Scenario())
    except SpecError as exc:
        raise SpecError(f"sweep spec {source}: {exc}") from None


def _check(data, source, gen, base, world) -> Spec:
    _table("the spec", data, TOP_KEYS)
    for key in ("name", "controllers", "seeds"):
        if key not in data:
            raise SpecError(f"missing key {key!r}")
    study = data["name"]
    if not isinstance(study, str) or not study.strip() or any(c in study for c in "/\\\0\n"):
        raise SpecError(f"name = {study!r}: expected a non-empty string without /, \\ or newlines")
    controllers = data["controllers"]
    if isinstance(controllers, str):
        controllers = [controllers]
    if not isinstance(controllers, list) or not controllers:
        raise SpecError(f"controllers = {data['controllers']!r}: expected a non-empty list of controller names")
    allowed = gen.controller_names()
    for c in controllers:
        if c not in allowed:
            raise SpecError(f"unknown controller {c!r}; allowed: {', '.join(allowed)}")
    if len(set(controllers)) != len(controllers):
        raise SpecError(f"controllers = {controllers!r}: a controller is listed twice")
    seeds = _int("seeds", data["seeds"], 1)
    seed = _int("seed", data.get("seed", 0), 0)
    block = _int("block", data.get("block", min(seeds, DEFAULT_BLOCK)), 1)
    math = data.get("math", "fast")
    if math not in MATH:
        raise SpecError(f"math = {math!r}; allowed: {', '.join(MATH)}")

    sc = _table("[scenario]", data.get("scenario", {}), SCENARIO_KEYS)
    try:
        resolved = world.replace(**{k: _number(f"scenario.{k}", v) for k, v in sc.items()}).resolve(gen.design)
        resolved.wind_hold()
    except ValueError as exc:
        raise SpecError(f"[scenario]: {exc}") from None
    scenario = {k: getattr(resolved, k) for k in SCENARIO_KEYS}

    impl = _implementation_table(data.get("implementation", {}))

    axes_in = data.get("axes", {})
    if not isinstance(axes_in, dict):
        raise SpecError(f"axes = {axes_in!r}: expected tables [axes.NAME]")
    params = gen.parameter_names()
    gain_sets = {c: gen.controller(c)["gain_names"] for c in controllers}
    axes = []
    for name, ax in axes_in.items():
        if name in implementation.KEYWORDS and name not in IMPLEMENTATION_AXES:
            raise SpecError(
                f"axes.{name}: {name} is not an axis (set it in [implementation]); the implementation "
                f"axes are {', '.join(IMPLEMENTATION_AXES)}"
            )
        if name.startswith(NOISE_AXIS) and name not in IMPLEMENTATION_AXES:
            raise SpecError(
                f"axes.{name}: unknown noise channel {name[len(NOISE_AXIS) :]!r}; allowed: "
                f"{', '.join(NOISE_AXIS + c for c in implementation.CHANNELS)}"
            )
        _table(f"[axes.{name}]", ax, AXIS_KEYS)
        if name in IMPLEMENTATION_AXES:
            kind, vary = "implementation", None
            if "vary" in ax:
                raise SpecError(
                    f"axes.{name}.vary: {name} is an implementation keyword, not a parameter; vary is for parameters"
                )
        elif name in params:
            kind = "parameter"
            vary = ax.get("vary")
            if vary not in VARY:
                raise SpecError(
                    f"axes.{name}.vary = {vary!r}: a parameter axis must say what it varies; allowed: {', '.join(VARY)}"
                )
        elif any(name in g for g in gain_sets.values()):
            kind, vary = "gain", None
            missing = [c for c, g in gain_sets.items() if name not in g]
            if missing:
                raise SpecError(
                    f"axes.{name}: {name} is not a gain of {', '.join(missing)} "
                    f"(a gain axis applies to every controller of the sweep: run them apart)"
                )
            if "vary" in ax:
                raise SpecError(f"axes.{name}.vary: {name} is a gain, not a parameter; vary is for parameters")
        else:
            every = sorted({g for gs in gain_sets.values() for g in gs})
            raise SpecError(
                f"unknown axis {name!r}: neither a parameter ({', '.join(params)}), a gain of "
                f"{', '.join(controllers)} ({', '.join(every)}) nor an implementation keyword "
                f"({', '.join(IMPLEMENTATION_AXES)})"
            )
        values = _values(name, ax)
        if kind == "parameter":
            for v in values:
                why = physical_error(name, v)
                if why:
                    raise SpecError(f"axes.{name}: {why}")
        axes.append(Axis(name, kind, vary, values))

    if base is None and not gen.design["implementation"]["sample_period"]:
        base_impl = None  # design.toml's, the continuous loop: the spec's fingerprint stays what it was
    else:
        base_impl = base if base is not None else Implementation.from_design(gen.design)
    spec = Spec(study, list(controllers), seeds, seed, block, math, scenario, axes, source, impl, base_impl, world)
    _check_points(spec, gen)
    return spec


def _implementation_table(table) -> dict:
    """The ``[implementation]`` table, its keys and their kinds checked (the values by ``implementation.resolve``)."""
    _table("[implementation]", table, implementation.KEYWORDS)
    out = {}
    for key, value in table.items():
        where = f"implementation.{key}"
        names = {"discretization": implementation.DISCRETIZATIONS} | {
            name: allowed for name, (allowed, _) in (implementation.PLANT_CHOICES | implementation.CHOICES).items()
        }
        if key in names:
            if not isinstance(value, str):
                raise SpecError(f"{where} = {value!r}: expected a name, one of {', '.join(map(repr, names[key]))}")
            out[key] = value
        elif key in ("noise", "quantization", "limits", "controller_limits"):
            if not isinstance(value, dict):
                allowed = {
                    "limits": implementation.LIMIT_KEYS,
                    "controller_limits": implementation.CONTROLLER_LIMIT_KEYS,
                }.get(key, implementation.CHANNELS)
                raise SpecError(f"{where} = {value!r}: expected a table of {', '.join(allowed)}")
            out[key] = {
                name: _number(f"{where}.{name}", v) if not (isinstance(v, float) and _math.isinf(v)) else v
                for name, v in value.items()
            }
        elif key in ("actuator_lag", "controller_actuator_lag") and isinstance(value, (list, tuple)):
            if len(value) != 2:
                raise SpecError(f"{where} = {value!r}: expected one tau (s) for both inputs, or [tau_u1, tau_u2]")
            out[key] = tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))
        else:
            out[key] = _number(where, value)
    return out


def _check_points(spec: Spec, gen) -> None:
    """Every point's parameters, gains and implementation as pvtol.montecarlo would check them, before any task
    starts."""
    for point in spec.points():
        try:
            args = spec.arguments(point)
            p = resolve_parameters(gen, args["parameters"])
            pm = resolve_model_parameters(gen, args["model_parameters"], p)
            gains.gain_vector(gen, point.controller, pm, reference_gains(spec.world, args["gains_override"]))
            args["implementation"].at_step(spec.scenario["dt"])
        except ValueError as exc:
            coords = ", ".join(f"{k} = {v!r}" for k, v in point.coords.items())
            raise SpecError(
                f"point {point.index} ({point.controller}{', ' if coords else ''}{coords}): {exc}"
            ) from None

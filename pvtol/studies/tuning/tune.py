"""``pvtol.tune``: the gains of an ADRC loop by exact gradients through the compiled closed loop.

Decision variables are gains of the controller (default: every loop gain of
design.toml's [alpha_loop], [height_loop], [flat_loop]: k_alpha_1, k_y_2, ..., the
observer bandwidths omega_n_* and dampings epsilon_*, the flat-loop K_1..K_4), optimized as log k
(so they stay positive) within the bounds of ``[tuning]`` in design.toml. The
observers keep their pole structure: the generated closed loop takes
(omega_n, epsilon) and expands (s^2 + 2 eps w_n s + w_n^2)^k itself ((48)-(51)).

Objective: the mean over the plants (the box's vertices and centre, or the
nominal plant) and the crosswind seeds run_seed(seed, i), i < seeds, of
sum_i w_i index_i over the paper's 30 s scenario (pvtol.studies.tuning.objective),
controller at the nominal model; gradient by CasADi's reverse mode, compiled.

Under an implementation model (``implementation=`` with a sample period; forward Euler
only) the objective's runs, the nominal runs and the held-out Monte Carlo are the
sampled-data loop's, each run's noise from its seed, and the stability constraint is
that loop's (``SampledHoverStability``: the equivalent abscissa log(rho)/T_s of the
sampled loop with its delay and actuator lags at hover, as ``pvtol.analyze`` computes
it).

Constraints, at every plant: the smooth spectral abscissa at hover <= -sigma
(pvtol.studies.tuning.stability), and for the continuous loop max |lambda| dt <=
rk4_bound (the fixed-step RK4 stays accurate, so the optimizer cannot win by
integration error). Solver: scipy's SLSQP with the exact gradients. The steps
(``tune``): the problem is built and checked (``TuneProblem``); phase 1
(``_stabilize``), when the starting gains break the constraint, finds the smallest
change that meets it (the objective of an unstable loop is meaningless: its runs
diverge); phase 2 (``_optimize``) lowers the objective under the constraint, fewer
diverged runs first (a diverged run weighs ``DEAD_RUN`` less the time it flew, plus its
integrals until it fell: the objective keeps a slope where every run diverges);
``_verdict`` checks the result on the nominal run and the held-out Monte Carlo. A
result is feasible only where all of these hold; otherwise ``message`` names why.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ...contract.errors import InputError
from ...core import gains as gains_mod
from ...core.controllers import check, function_name
from ...core.implementation import Implementation, step_inputs
from ...core.options import options
from ...core.scenario import Scenario, reference_gains
from ...core.validation import check_generated, finite_scalar, integer, resolve_parameters
from ...engines import wind as wind_mod
from ...engines.select import default_backend
from ..monte_carlo import run_seed, summarize
from ..simulation import initial_state
from .gains_file import GAIN_TABLES, gains_toml, write_text_atomic
from .objective import WEIGHTED, RunSet, check_differentiable, weight_vector
from .stability import HoverStability, SampledHoverStability

#: phase 2: trust box (in log k) of each SLSQP round, iterations a round, least relative gain a round
TRUST_STEP = math.log(2.0)
ROUND_ITER = 20
ROUND_TOL = 1e-3
#: phase 2 asks the smooth abscissa <= bound - PHASE2_MARGIN and accepts iterates <= bound
#: (SLSQP approaches the constraint from outside)
PHASE2_MARGIN = 0.005
#: and likewise max |lambda| dt <= rk4_bound (1 - PHASE2_RK4_MARGIN), accepting <= rk4_bound
PHASE2_RK4_MARGIN = 0.002

#: the first phase stops once the worst smooth abscissa is this far below -sigma
PHASE1_MARGIN = 0.02


def decision_gains(gen, controller) -> list:
    """The gains ``tune`` may vary: every entry of k from design.toml's loop tables (not the reference, not the
    floor)."""
    info = gen.controller(controller)
    return [n for n, src in zip(info["gain_names"], info["gain_sources"]) if src is not None and src[0] in GAIN_TABLES]


def tunable_controllers(gen) -> list:
    """The controllers ``tune`` takes: those with a smooth linearization (the ADRC variants) and loop gains."""
    return [
        c
        for c in gen.controller_names()
        if f"{function_name(gen, c)}_linearization" in gen.manifest["functions"] and decision_gains(gen, c)
    ]


def gain_bounds(gen, controller, name) -> tuple:
    """(lower, upper) of gain ``name``: [tuning] bandwidth_*, damping_* or gain_* by its design.toml key."""
    tu = gen.design["tuning"]
    src = dict(zip(gen.controller(controller)["gain_names"], gen.controller(controller)["gain_sources"]))[name]
    key = src[1]
    if key.startswith("omega_n"):
        return tu["bandwidth_min"], tu["bandwidth_max"]
    if key.startswith("epsilon"):
        return tu["damping_min"], tu["damping_max"]
    return tu["gain_min"], tu["gain_max"]


def check_box(gen, box) -> dict:
    """{parameter: (lo, hi)} checked: known names, finite lo < hi, both physical (ValueError naming it)."""
    if box is None:
        return {}
    if not isinstance(box, dict):
        raise InputError(
            f"box = {box!r}; allowed: a dict {{parameter: (lo, hi)}} with parameters from "
            f"{', '.join(gen.parameter_names())}"
        )
    out = {}
    for name, rng in box.items():
        if name not in gen.parameter_names():
            raise InputError(f"box: unknown parameter {name!r}; allowed: {', '.join(gen.parameter_names())}")
        try:
            lo, hi = rng
        except (TypeError, ValueError):
            raise InputError(f"box[{name!r}] = {rng!r}; allowed: a pair (lo, hi)") from None
        lo, hi = finite_scalar(f"box[{name!r}] lo", lo), finite_scalar(f"box[{name!r}] hi", hi)
        if not lo < hi:
            raise InputError(f"box[{name!r}] = ({lo!r}, {hi!r}): lo must be < hi")
        for v in (lo, hi):
            try:
                resolve_parameters(gen, {name: v})
            except ValueError as exc:
                raise InputError(f"box[{name!r}]: {exc}") from None
        out[name] = (lo, hi)
    return out


def box_plants(gen, box: dict) -> list:
    """The plants of the objective and constraints: the box's vertices and centre (the nominal plant if no box)."""
    if not box:
        return [gen.default_parameters()]
    names = list(box)
    corners = [resolve_parameters(gen, dict(zip(names, c))) for c in itertools.product(*[box[n] for n in names])]
    centre = resolve_parameters(gen, {n: (lo + hi) / 2 for n, (lo, hi) in box.items()})
    return corners + [centre]


@dataclass
class TuneResult:
    """What ``pvtol.tune`` found.

    Attributes
    ----------
    controller : str
    names : list of str
        The decision gains.
    start, gains : dict
        Every loop gain before and after ({name: value}); ``gains`` is what
        ``save`` writes and ``gains_override=`` takes.
    objective, constraint, step : list of float
        Per iteration of the second phase: mean objective, worst smooth
        abscissa over the plants (constraint: <= -sigma), ``|step|`` in log k.
    phase1 : list of float
        Worst smooth abscissa per iteration of the first phase (empty if the start was feasible).
    sigma, sigma_achieved : float
        The margin asked for and the one reached: -(worst true spectral abscissa over the plants).
    feasible : bool
        Whether the result holds the constraints of the loop it was tuned for: the margin at every plant (of the
        continuous loop, or of the implementation's sampled loop: ``constraint_loop``), no objective run diverged,
        the nominal run flies and settles, and the held-out Monte Carlo (if any) has no diverged and no unsettled
        run. ``message`` names every cause that fails, ``checks`` holds each.
    plants : list of ndarray
        The plants of objective and constraint.
    box : dict
        The parameter box the plants span, {name: (low, high)} ({} for the nominal plant).
    seeds, seed : int
        The objective's crosswind seeds ``run_seed(seed, i)``, ``i < seeds``.
    eigen : dict
        ``start``/``tuned``: per plant, the largest real part and ``max |lambda| dt`` at hover.
    nominal : dict
        ``start``/``tuned``: the indices of the no-wind scenario at the nominal plant.
    heldout : dict
        ``start``/``tuned``: Monte Carlo summaries over held-out plants and seeds (``runs``, ``plants``).
    implementation : pvtol.Implementation
        How the controller ran in every run (``implementation.ideal``: the continuous loop).
    scenario : pvtol.Scenario
        What every run flew through (resolved).
    elapsed : float
        Wall time of the tuning (s).
    message : str
        The verdict, never empty: "feasible: ..." with what holds, or "NOT feasible: ..." with each binding cause.
    constraint_loop : str
        The stability constraint of the loop tuned for, in words.
    checks : dict
        Each part of the verdict: ``margin`` (bool), ``objective_runs_diverged``, ``nominal_diverged``,
        ``heldout_diverged``, ``heldout_unsettled`` (None without a held-out check).
    phase1_failed : bool
        Whether no stabilizing gains were found.
    """

    controller: str
    names: list
    start: dict
    gains: dict
    objective: list = field(default_factory=list)
    constraint: list = field(default_factory=list)
    step: list = field(default_factory=list)
    phase1: list = field(default_factory=list)
    sigma: float = 0.0
    sigma_achieved: float = float("nan")
    feasible: bool = False
    plants: list = field(default_factory=list)
    box: dict = field(default_factory=dict)
    seeds: int = 0
    seed: int = 0
    eigen: dict = field(default_factory=dict)
    nominal: dict = field(default_factory=dict)
    heldout: dict = field(default_factory=dict)
    elapsed: float = 0.0
    message: str = ""
    implementation: Implementation = field(default_factory=Implementation)
    scenario: Scenario = field(default=None)
    constraint_loop: str = ""
    checks: dict = field(default_factory=dict)
    phase1_failed: bool = False

    def toml(self, gen=None) -> str:
        """The gains file text (design.toml's loop tables) with a header saying how it was made."""
        from ...core.generated import default_generated

        gen = gen or default_generated()
        box = ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in self.box.items()) or "the nominal plant"
        header = (
            f"Gains of {self.controller} tuned by `pvtol tune` (a tuned variant, not the paper's gains)\n"
            f"objective: mean weighted indices over {self.seeds} crosswind seeds (seed {self.seed}) and "
            f"{len(self.plants)} plants ({box}), controller at the nominal model\n"
            f"stability margin asked: sigma = {self.sigma:g}; reached: {self.sigma_achieved:.4g} "
            f"({'feasible' if self.feasible else 'NOT feasible'})\n"
            + (f"implementation: {self.implementation.describe()}\n" if not self.implementation.ideal else "")
            + "load with pvtol.load_gains(path) or --gains FILE"
        )
        return gains_toml(self.gains, self.controller, gen, header)

    def __repr__(self) -> str:
        return (
            f"TuneResult({self.controller}, {len(self.names)} gains, {len(self.plants)} plant(s): "
            f"{'feasible' if self.feasible else 'NOT feasible'}, sigma reached {self.sigma_achieved:.4g} "
            f"(asked {self.sigma:g}), {len(self.objective)} iterations, {self.elapsed:.1f} s)"
        )

    def to_dataframe(self):
        """The gains as a pandas DataFrame, a row per loop gain: ``start``, ``tuned`` and their ratio; the units in
        ``DataFrame.attrs["units"]`` ({gain: unit}), the verdict in ``attrs["feasible"]`` and ``attrs["message"]``."""
        import pandas as pd

        from ...core.units import unit

        df = pd.DataFrame({"start": self.start, "tuned": self.gains})
        df.index.name = "gain"
        df["ratio"] = df["tuned"] / df["start"]
        df.attrs["units"] = {g: u for g in df.index if (u := unit(g))}
        df.attrs.update(feasible=self.feasible, message=self.message, controller=self.controller)
        return df

    def report(self) -> str:
        """The result as text: the margin reached and the verdict, the eigenvalues and the held-out checks."""
        lines = [
            self.message,
            f"constraint: {self.constraint_loop}; sigma reached {self.sigma_achieved:.4g} (asked {self.sigma:g})",
        ]
        for label in ("start", "tuned"):
            e = self.eigen.get(label)
            if e:
                lines.append(
                    f"{label}: abscissa at hover per plant (1/s) {', '.join(f'{v:+.4f}' for v in e['max_real'])}; "
                    f"max |lambda| dt {max(e['rk4']):.3f}"
                )
            h = self.heldout.get(label)
            if h:
                means = ", ".join(f"{k} {h['indices'][k]['mean']:.4g}" for k in WEIGHTED)
                lines.append(
                    f"  held-out: {h['runs']} runs over {h['plants']} plant(s), diverged {h['diverged']}, "
                    f"not settled {h['unsettled']}; means {means}"
                )
        return "\n".join(lines)

    def save(self, path, gen=None) -> None:
        """Write the gains file (atomically)."""
        write_text_atomic(path, self.toml(gen))

    def to_dict(self) -> dict:
        """Everything but the plants' vectors as plain data (JSON)."""
        return {
            "controller": self.controller,
            "names": self.names,
            "start": self.start,
            "gains": self.gains,
            "objective": self.objective,
            "constraint": self.constraint,
            "step": self.step,
            "phase1": self.phase1,
            "sigma": self.sigma,
            "sigma_achieved": self.sigma_achieved,
            "feasible": self.feasible,
            "plants": [p.tolist() for p in self.plants],
            "box": {k: list(v) for k, v in self.box.items()},
            "seeds": self.seeds,
            "seed": self.seed,
            "eigen": self.eigen,
            "nominal": self.nominal,
            "heldout": self.heldout,
            "elapsed": self.elapsed,
            "message": self.message,
            "implementation": self.implementation.as_dict(),
            "scenario": self.scenario.as_dict(),
        }

    def plot(self, path):
        """Convergence (objective, constraint) and the held-out indices before and after, as one PNG
        (pvtol.interface.figures.tuning). Returns the path."""
        from ...interface.figures.tuning import plot_tuning  # the hand-off to the interface (docs/architecture.md)

        return plot_tuning(self, path)


def heldout(
    gen, controller, gains_override, box, p_model, seed, runs, threads=None, scenario=None, implementation=None
) -> dict:
    """A Monte Carlo over plants and seeds that the objective did not use (``runs`` runs in all).

    With a box: ``runs // 8`` plants drawn uniformly from it (numpy's Generator of
    ``seed + 1``), 8 crosswind runs each, plant j with ``pvtol.montecarlo(seed = seed + 1 + j)``;
    without: ``runs`` runs at the nominal plant, ``montecarlo(seed = seed + 1)``.
    The controller is at ``p_model`` throughout; ``scenario`` and ``implementation`` those of every run.
    """
    from ..monte_carlo import montecarlo

    if box:
        per = 8
        n_plants = max(1, runs // per)
        rng = np.random.default_rng(seed + 1)
        plants = [{n: float(rng.uniform(lo, hi)) for n, (lo, hi) in box.items()} for _ in range(n_plants)]
    else:
        per, plants = runs, [{}]
    parts = []
    for j, plant in enumerate(plants):
        r = montecarlo(
            controller,
            runs=per,
            seed=seed + 1 + j,
            parameters=plant or None,
            model_parameters=p_model,
            gains_override=gains_override,
            generated=gen,
            threads=threads,
            progress=False,
            scenario=scenario,
            implementation=implementation,
        )
        parts.append(r.runs)
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out = summarize(merged)
    out["runs"] = int(merged["diverged"].size)
    out["plants"] = len(plants)
    return out


def tune(
    controller,
    gains=None,
    *,
    seeds=None,
    box=None,
    sigma=None,
    weights=None,
    seed=None,
    max_iter=100,
    heldout_runs=1000,
    start=None,
    progress=True,
    threads=None,
    generated=None,
    scenario=None,
    implementation=None,
    **shorthand,
) -> TuneResult:
    """Tune gains of an ADRC loop: exact gradients of the weighted 30 s indices, stability at hover as constraint.

    Parameters
    ----------
    controller : str
        An ADRC variant ('adrc', 'adrc-printed'); the sliding-mode laws are refused (not differentiable).
    gains : list of str, optional
        The gains to vary (default: every loop gain, ``decision_gains``); the others stay at ``start``.
    seeds : int, optional
        Crosswind seeds of the objective (default ``[tuning] seeds`` of design.toml, 8).
    box : dict, optional
        {parameter: (lo, hi)}: the plants are the box's vertices and centre, the
        controller at the nominal model (default: the nominal plant only).
    sigma : float, optional
        Stability margin: max Re(lambda) <= -sigma at hover for every plant
        (default ``[tuning] sigma``, 0.2); >= 0.
    weights : dict, optional
        {index: weight} replacing ``[tuning] w_<index>`` (int_alpha_sq, ise_ey, int_u1_sq, int_u2_sq).
    seed : int, optional
        Seed of the objective's winds (default ``[tuning] seed``); the held-out check uses seed + 1 on.
    max_iter : int
        Iterations of each SLSQP phase.
    heldout_runs : int
        Runs of the held-out Monte Carlo (0: none).
    start : dict, optional
        Starting gains {name: value} (a ``gains_override``; default: design.toml's).
    progress : bool
        A line per iteration on stderr (objective, constraint, step).
    threads : int, optional
        Worker threads of the objective and the Monte Carlo (default: every core).
    generated : pvtol.Generated, optional
        Another generated/ directory.
    scenario : pvtol.Scenario, optional
        The scenario of every run (its dt, horizon, theta0, reference, wind); default design.toml's.
    implementation : pvtol.Implementation, optional
        The implementation model of the runs, as for ``pvtol.simulate`` (default: design.toml's, the
        continuous loop). With a sample period the objective's runs are the sampled-data
        loop's (run i's noise from ``run_seed(seed, i)``), differentiated through the
        discrete observer: ``discretization`` must be 'forward-euler'. The held-out
        Monte Carlo and the nominal runs use it too, and the stability constraint is that loop's.
    **shorthand
        The scenario's and the implementation's fields loose, as for ``pvtol.simulate``.

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError
        For bad input, naming it: an unknown gain name (the allowed listed), a
        box with an unknown parameter or lo >= hi or non-physical bounds,
        sigma < 0, a sliding-mode controller, a bad implementation model or
        one with the 'zoh' discretization.
    """
    t_start = time.perf_counter()
    problem = TuneProblem(
        controller,
        gains=gains,
        seeds=seeds,
        box=box,
        sigma=sigma,
        weights=weights,
        seed=seed,
        max_iter=max_iter,
        heldout_runs=heldout_runs,
        start=start,
        threads=threads,
        generated=generated,
        scenario=scenario,
        implementation=implementation,
        shorthand=shorthand,
    )
    say = (lambda text: print(text, file=sys.stderr, flush=True)) if progress else (lambda text: None)
    result = TuneResult(
        controller,
        problem.names,
        problem.start_gains,
        dict(problem.start_gains),
        sigma=problem.sigma,
        plants=problem.plants,
        box=problem.box,
        seeds=problem.seeds,
        seed=problem.seed,
        implementation=problem.impl,
        scenario=problem.scn,
        constraint_loop=problem.loop,
    )
    say(
        f"tune {controller}: {len(problem.names)} gains, {len(problem.plants)} plant(s) x {problem.seeds} seeds x "
        f"{problem.steps} steps; gradient by {problem.runset.path}; constraint: {problem.loop}"
    )
    z = _stabilize(problem, result, say)
    if result.phase1_failed:
        say(result.message)
    else:
        z = _optimize(problem, z, result, say)
    _verdict(problem, z, result, say)
    result.elapsed = time.perf_counter() - t_start
    say(f"tune {controller} in {result.elapsed:.1f} s: {result.message}")
    return result


#: a run that diverges stops integrating; in the objective it weighs this much more than any run that flies, less
#: the longer it flew (so an iterate where runs fly longer is better), plus its integrals up to divergence scaled
#: to the horizon (so the objective keeps the slope of what the run did before it fell)
DEAD_RUN = 1e3


class TuneProblem:
    """What ``tune`` optimizes, checked and built once: the decision variables (log k of ``names``) and their
    bounds, the plants, the objective's runs (``RunSet``) and the stability constraint of the loop tuned for
    (``HoverStability`` of the continuous loop, or ``SampledHoverStability`` of the implementation's loop), with
    their values cached per iterate."""

    def __init__(
        self,
        controller,
        *,
        max_iter,
        heldout_runs,
        gains=None,
        seeds=None,
        box=None,
        sigma=None,
        weights=None,
        seed=None,
        start=None,
        threads=None,
        generated=None,
        scenario=None,
        implementation=None,
        shorthand=None,
    ):
        """``tune``'s arguments (its defaults: None is design.toml's), ``shorthand`` its loose keywords."""
        from ...core.generated import default_generated

        gen = self.gen = check_generated(generated) or default_generated()
        check(gen, controller)
        self.controller = controller
        if controller not in tunable_controllers(gen):
            raise InputError(
                f"tune: {controller} is a sliding-mode law (sign functions): its indices are not "
                "differentiable in the gains; tune takes the ADRC variants: " + ", ".join(tunable_controllers(gen))
            )
        self.names = _decision_names(gen, controller, gains)
        tu = gen.design["tuning"]
        self.seeds = integer("seeds", int(tu["seeds"]) if seeds is None else seeds, 1)
        self.seed = integer("seed", int(tu["seed"]) if seed is None else seed, 0)
        self.sigma = finite_scalar("sigma", tu["sigma"] if sigma is None else sigma)
        if self.sigma < 0:
            raise InputError(f"sigma = {self.sigma!r}; allowed: a number >= 0 (the margin of max Re(lambda) <= -sigma)")
        self.max_iter = integer("max_iter", max_iter, 1)
        self.heldout_runs = integer("heldout_runs", heldout_runs, 0)
        self.box = check_box(gen, box)
        w = weight_vector(gen, controller, weights)
        self.threads = integer("threads", threads, 1, allow_none=True)
        self.scn, self.impl = options(gen, scenario, implementation, shorthand or {}, "tune")
        self.dt, self.steps = self.scn.dt, self.scn.steps
        check_differentiable(self.impl)
        self.p_model = gen.default_parameters()
        all_names = self.all_names = gen.controller(controller)["gain_names"]
        self.k0 = gains_mod.gain_vector(gen, controller, self.p_model, reference_gains(scenario, start))
        self.idx = [all_names.index(n) for n in self.names]
        bounds = np.array([gain_bounds(gen, controller, n) for n in self.names], dtype=float)
        self.z0 = np.log(np.clip(self.k0[self.idx], bounds[:, 0], bounds[:, 1]))
        self.zb = list(zip(np.log(bounds[:, 0]), np.log(bounds[:, 1])))
        self.loop_names = decision_gains(gen, controller)
        self.start_gains = {n: float(self.k0[all_names.index(n)]) for n in self.loop_names}
        self.plants = box_plants(gen, self.box)
        self.runset = RunSet(
            gen,
            controller,
            self.plants,
            self.p_model,
            self._winds(),
            initial_state(gen, controller, self.scn.theta0),
            self.dt,
            w,
            threads=self.threads,
            impl=self.impl,
        )
        beta = tu["softmax_beta"]
        if not self.impl.ideal:
            self.stabs = [
                SampledHoverStability(gen, controller, p, self.p_model, beta, self.impl, self.dt, self.idx)
                for p in self.plants
            ]
            self.rk4_bound = None
            self.constrained = "the sampled-data loop's equivalent abscissa log(rho)/T_s"
            self.loop = f"{self.constrained} <= -sigma at hover ({self.impl.describe()})"
        else:
            self.stabs = [HoverStability(gen, controller, p, self.p_model, beta, self.dt) for p in self.plants]
            self.rk4_bound = float(tu["rk4_bound"])
            self.constrained = "the continuous loop's spectral abscissa"
            self.loop = (
                f"{self.constrained} <= -sigma at hover, and max |lambda| dt <= "
                f"rk4_bound = {self.rk4_bound:g} (RK4 accurate at dt = {self.dt:g} s)"
            )
        self.cache: dict = {}

    def _winds(self) -> list:
        """Each seed's per-step input: its crosswind, and under a sample period its noise and the schedule."""
        be = default_backend(self.gen)
        hold = self.scn.wind_hold()
        n_w = wind_mod.samples(self.steps, hold)
        scale = self.scn.wind_scale()
        winds = [
            wind_mod.held(be.wind(wind_mod.uniforms(run_seed(self.seed, i), n_w), scale), self.steps, hold)
            for i in range(self.seeds)
        ]
        if not self.impl.ideal:
            winds = [
                step_inputs(self.impl, d, self.steps, self.dt, run_seed(self.seed, i), self.gen)
                for i, d in enumerate(winds)
            ]
        return winds

    def k_of(self, z) -> np.ndarray:
        k = self.k0.copy()
        k[self.idx] = np.exp(z)
        return k

    def stab(self, z) -> tuple:
        """(smooth values, their gradients in z, rk4 values, gradients, true values) over the plants; a plant without
        hover equilibrium counts as far unstable."""
        key = ("stab", z.tobytes())
        if key not in self.cache:
            k = self.k_of(z)
            res = [s.evaluate(k) for s in self.stabs]
            if any(r is None for r in res):  # no hover equilibrium: as bad as unstable
                res = [
                    r
                    or {
                        "s": 10.0,
                        "ds_dk": np.zeros(k.size),
                        "rk4": 10.0,
                        "drk4_dk": np.zeros(k.size),
                        "max_real": float("inf"),
                    }
                    for r in res
                ]
            sm = np.array([r["s"] for r in res])
            ds = np.array([r["ds_dk"][self.idx] * np.exp(z) for r in res])
            rk = np.array([r["rk4"] for r in res])
            drk = np.array([r["drk4_dk"][self.idx] * np.exp(z) for r in res])
            self.cache[key] = (sm, ds, rk, drk, np.array([r["max_real"] for r in res]))
        return self.cache[key]

    def stability_rows(self, z, bound_s, margin=0.0, rk4_margin=0.0) -> tuple:
        """(values, Jacobian) of the inequality constraints c(z) >= 0: bound_s - margin - s per plant, and where the
        loop is the continuous one, rk4_bound (1 - rk4_margin) - rk per plant."""
        s, ds, rk, drk, _ = self.stab(z)
        if self.rk4_bound is None:
            return bound_s - margin - s, -ds
        return (np.concatenate([bound_s - margin - s, self.rk4_bound * (1 - rk4_margin) - rk]), np.vstack([-ds, -drk]))

    def obj(self, z, gradient) -> tuple:
        """(objective, its gradient in z or None, runs that diverged) over the objective's runs (``DEAD_RUN``)."""
        key = ("obj", gradient, z.tobytes())
        if key not in self.cache:
            out = self.runset.evaluate(self.k_of(z), gradient)
            J, alive, t_end = out[:, 0], out[:, 1] > 0, out[:, 2]
            horizon = self.steps * self.dt
            flown = np.maximum(t_end, self.dt) / horizon
            scale = np.where(alive, 1.0, 1.0 / flown)
            value = np.where(alive, J, DEAD_RUN * (2.0 - flown) + J * scale)
            g = (scale[:, None] * out[:, 3:]).mean(axis=0)[self.idx] * np.exp(z) if gradient else None
            self.cache[key] = (float(value.mean()), g, int((~alive).sum()))
        return self.cache[key]


def _decision_names(gen, controller, gains) -> list:
    allowed = decision_gains(gen, controller)
    if gains is None:
        return list(allowed)
    if isinstance(gains, str) or not all(isinstance(g, str) for g in gains):
        raise InputError(f"gains = {gains!r}; allowed: a list of gain names from {', '.join(allowed)}")
    names = []
    for g in gains:
        if g not in allowed:
            raise InputError(f"tune: unknown gain {g!r} for {controller}; allowed: {', '.join(allowed)}")
        if g in names:
            raise InputError(f"tune: gain {g!r} is given twice")
        names.append(g)
    if not names:
        raise InputError(f"gains = []; allowed: at least one gain name from {', '.join(allowed)}")
    return names


def _stabilize(pr: TuneProblem, result: TuneResult, say) -> np.ndarray:
    """Phase 1: when the start breaks the margin, the smallest change of log k that meets it, or failing that
    the most stable gains (the objective of an unstable loop is meaningless: its runs diverge)."""
    z = pr.z0.copy()
    s0 = pr.stab(z)[0]
    sigma = pr.sigma
    if s0.max() <= -sigma:
        say(
            f"phase 1 skipped: the starting gains already meet the margin sigma = {sigma:g} (worst smooth "
            f"abscissa {s0.max():.4g} <= {-sigma:g}); nothing to change"
        )
        return z
    r0 = pr.stab(z)[4].max()
    say(
        f"phase 1: worst smooth abscissa {s0.max():.4g} > -sigma = {-sigma:g}: minimizing it first"
        + (
            f" (the starting gains' true abscissa {r0:.4g} already meets the margin; its smooth upper bound, which "
            f"the constraint uses, does not)"
            if r0 <= -sigma
            else ""
        )
    )
    t_floor = -sigma - PHASE1_MARGIN
    it = [0]

    def cb1(y):
        it[0] += 1
        worst = pr.stab(y[:-1])[0].max()
        result.phase1.append(float(worst))
        say(f"  phase 1 iter {it[0]:3d}  worst smooth abscissa {worst:+.5f}  true {pr.stab(y[:-1])[4].max():+.5f}")

    def cons_min(z):
        return pr.stability_rows(z, t_floor)[0]

    def cons_min_jac(z):
        return pr.stability_rows(z, t_floor)[1]

    met = []  # (distance from the start, iterate number, z) of the iterates that meet the constraints

    def cb_min(z):
        cb1(np.append(z, 0))
        if cons_min(z).min() >= -1e-6:
            met.append((float(np.sum((z - pr.z0) ** 2)), it[0], z.copy()))

    res1 = minimize(
        lambda z: float(np.sum((z - pr.z0) ** 2)),
        z,
        jac=lambda z: 2 * (z - pr.z0),
        method="SLSQP",
        bounds=pr.zb,
        constraints=[{"type": "ineq", "fun": cons_min, "jac": cons_min_jac}],
        options={"maxiter": pr.max_iter, "ftol": 1e-10},
        callback=cb_min,
    )
    if cons_min(res1.x).min() >= -1e-6:
        z = res1.x
    elif met:  # SLSQP stopped (e.g. at its iteration limit) past iterates that already meet the margin
        _, n_it, z_met = min(met, key=lambda m: m[0])
        say(
            f"  iterate {n_it} already meets the margin (worst smooth abscissa {pr.stab(z_met)[0].max():.5f} <= "
            f"{t_floor:g}); SLSQP then stopped ({res1.message}) before a smaller change: phase 1 keeps iterate {n_it}"
        )
        z = z_met
    else:  # ... else the most stable gains: minimize the worst smooth abscissa t
        say(
            f"  no change of the gains met the margin within {pr.max_iter} iteration(s) ({res1.message}); "
            "minimizing the worst abscissa instead"
        )
        n_p = len(pr.plants)

        def cons1(y):  # the stability rows with t as the abscissa's bound
            return pr.stability_rows(y[:-1], y[-1])[0]

        def cons1_jac(y):
            jac = pr.stability_rows(y[:-1], y[-1])[1]
            t_col = np.zeros((jac.shape[0], 1))
            t_col[:n_p] = 1.0  # d(t - s)/dt; the rk4 rows do not depend on t
            return np.hstack([jac, t_col])

        y0 = np.append(z, s0.max() + 0.01)
        res = minimize(
            lambda y: y[-1],
            y0,
            jac=lambda y: np.eye(y.size)[-1],
            method="SLSQP",
            bounds=pr.zb + [(t_floor, None)],
            constraints=[{"type": "ineq", "fun": cons1, "jac": cons1_jac}],
            options={"maxiter": pr.max_iter, "ftol": 1e-9},
            callback=cb1,
        )
        z = res.x[:-1]
    z = np.clip(z, [b[0] for b in pr.zb], [b[1] for b in pr.zb])
    reached = pr.stab(z)[0].max()
    say(f"phase 1 done: worst smooth abscissa {reached:.5f}")
    if reached >= 0:
        result.phase1_failed = True
        result.message = (
            f"no stabilizing gains found: the worst smooth abscissa over the plants is {reached:.4g} "
            f">= 0 after phase 1 ({pr.loop}); phase 2 (performance) skipped"
        )
    return z


def _optimize(pr: TuneProblem, z, result: TuneResult, say) -> np.ndarray:
    """Phase 2: the weighted indices under the stability constraint, by SLSQP rounds in a trust box of +-TRUST_STEP
    (log k) about the best iterate, re-centred after each round, until a round gains less than ROUND_TOL.

    The best iterate is the one with the fewest diverged runs, then the lowest objective, among those that keep the
    constraint: where every run diverges at first, the objective's slope (``DEAD_RUN``) still moves it."""
    s_reached = pr.stab(z)[0].max()
    bound_s = -pr.sigma if s_reached <= -pr.sigma + 1e-9 else s_reached  # keep the best margin found
    if bound_s > -pr.sigma:
        say(
            f"the margin sigma = {pr.sigma:g} is not reached over the plants: phase 2 keeps the smooth abscissa "
            f"<= {bound_s:.4g} (the best phase 1 found)"
        )
    n_p = len(pr.plants)

    def cons2(z):
        return pr.stability_rows(z, bound_s, PHASE2_MARGIN, PHASE2_RK4_MARGIN)[0]

    def cons2_jac(z):
        return pr.stability_rows(z, bound_s, PHASE2_MARGIN, PHASE2_RK4_MARGIN)[1]

    def keeps_constraint(z):
        c = cons2(z)
        return c[:n_p].min() >= -PHASE2_MARGIN and (
            pr.rk4_bound is None or c[n_p:].min() >= -pr.rk4_bound * PHASE2_RK4_MARGIN
        )

    def merit(z):
        J, _, dead = pr.obj(z, False)
        return (dead, J)

    J_ref = max(pr.obj(z, False)[0], 1e-300)  # the objective is log(J / J_ref): scaled, and its range compressed

    def f2(z):
        return math.log(pr.obj(z, False)[0] / J_ref)

    def g2(z):
        J, g, _ = pr.obj(z, True)
        return g / J

    best = [z.copy(), merit(z)]
    last = [z.copy()]

    def cb2(zk):
        J, _, dead = pr.obj(zk, False)
        s = pr.stab(zk)[0].max()
        step = float(np.linalg.norm(zk - last[0]))
        last[0] = zk.copy()
        ok = keeps_constraint(zk)
        if ok and merit(zk) < best[1]:
            best[0], best[1] = zk.copy(), merit(zk)
        result.objective.append(J)
        result.constraint.append(float(s))
        result.step.append(step)
        say(
            f"  iter {len(result.objective):3d}  objective {J:.6g}  worst smooth abscissa {s:+.5f} (<= {bound_s:+.4g})"
            f"  |step| {step:.3g}{'' if ok else '  (breaks the constraint)'}"
            f"{f'  {dead} run(s) diverged' if dead else ''}"
        )

    start_dead = pr.obj(z, False)[2]
    say(
        f"phase 2: objective {pr.obj(z, False)[0]:.6g} at the start"
        + (
            f" ({start_dead} of {len(pr.runset.runs)} runs diverge: the objective weighs each by DEAD_RUN, less the "
            f"longer it flew, plus its integrals until it fell)"
            if start_dead
            else ""
        )
    )
    lo_b, hi_b = np.array([b[0] for b in pr.zb]), np.array([b[1] for b in pr.zb])
    trust = TRUST_STEP
    while len(result.objective) < pr.max_iter and trust > TRUST_STEP / 8:
        centre, before = best[0].copy(), best[1]
        box_r = list(zip(np.maximum(lo_b, centre - trust), np.minimum(hi_b, centre + trust)))
        res2 = minimize(
            f2,
            centre,
            jac=g2,
            method="SLSQP",
            bounds=box_r,
            constraints=[{"type": "ineq", "fun": cons2, "jac": cons2_jac}],
            options={"maxiter": max(1, min(ROUND_ITER, pr.max_iter - len(result.objective))), "ftol": 1e-10},
            callback=cb2,
        )
        zr = np.clip(res2.x, lo_b, hi_b)
        if keeps_constraint(zr) and merit(zr) < best[1]:
            best[0], best[1] = zr.copy(), merit(zr)
        say(f"  round: {res2.message}; best: {best[1][0]} run(s) diverged, objective {best[1][1]:.6g}")
        gained = best[1][0] < before[0] or best[1][1] < before[1] * (1 - ROUND_TOL)
        if not gained:
            trust /= 2
    say(f"phase 2 done: objective {J_ref:.6g} -> {best[1][1]:.6g}, runs diverged {start_dead} -> {best[1][0]}")
    return best[0]


def _verdict(pr: TuneProblem, z, result: TuneResult, say) -> None:
    """The result's gains, eigenvalues, nominal and held-out runs, and its verdict: feasible only where the loop
    tuned for keeps the margin at every plant, none of the objective's runs diverges, the nominal run flies, and
    the held-out Monte Carlo (if any) has no diverged and no unsettled run; ``message`` names each cause that fails."""
    from ..simulation import simulate

    k = pr.k_of(z)
    result.gains = {n: float(k[pr.all_names.index(n)]) for n in pr.loop_names}
    final, start = pr.stab(z), pr.stab(pr.z0)
    result.sigma_achieved = float(-final[4].max())
    result.eigen = {
        "start": {"max_real": start[4].tolist(), "rk4": start[2].tolist()},
        "tuned": {"max_real": final[4].tolist(), "rk4": final[2].tolist(), "smooth": final[0].tolist()},
    }
    for label, g in (("start", result.start), ("tuned", result.gains)):
        r = simulate(pr.controller, gains_override=g, generated=pr.gen, scenario=pr.scn, implementation=pr.impl)
        result.nominal[label] = dict(r.metrics)
    if pr.heldout_runs:
        for label, g in (("start", result.start), ("tuned", result.gains)):
            result.heldout[label] = heldout(
                pr.gen, pr.controller, g, pr.box, pr.p_model, pr.seed, pr.heldout_runs, pr.threads, pr.scn, pr.impl
            )
    dead = pr.obj(z, False)[2]
    causes = []
    if result.phase1_failed:
        causes.append(result.message)
    elif final[4].max() > -pr.sigma:
        worst = int(np.argmax(final[4]))
        causes.append(
            f"the margin is not reached: {pr.constrained} is {final[4].max():.4g} at plant "
            f"{worst} of {len(pr.plants)}, above -sigma = {-pr.sigma:g}"
        )
    if dead:
        causes.append(f"{dead} of {len(pr.runset.runs)} objective runs diverge")
    if result.nominal["tuned"]["diverged"]:
        causes.append(f"the nominal run (no wind) diverges at t = {result.nominal['tuned']['t_end']:g} s")
    elif result.nominal["tuned"].get("settled") is False:
        causes.append("the nominal run (no wind) does not settle at hover")
    h = result.heldout.get("tuned")
    if h and (h["diverged"] or h["unsettled"]):
        start_h = result.heldout["start"]
        causes.append(
            f"held-out Monte Carlo: {h['diverged']} of {h['runs']} runs diverge and {h['unsettled']} do "
            f"not settle (the start's: {start_h['diverged']} and {start_h['unsettled']})"
        )
    result.feasible = not causes
    result.checks = {
        "margin": bool(final[4].max() <= -pr.sigma),
        "objective_runs_diverged": dead,
        "nominal_diverged": bool(result.nominal["tuned"]["diverged"]),
        "heldout_diverged": None if not h else h["diverged"],
        "heldout_unsettled": None if not h else h["unsettled"],
    }
    if result.feasible:
        result.message = (
            f"feasible: {pr.constrained} {final[4].max():.4g} <= -sigma = {-pr.sigma:g} at "
            f"every plant, every objective run flies, the nominal run settles"
            + (
                f", the held-out Monte Carlo ({h['runs']} runs) has no diverged or unsettled run"
                if h
                else " (no held-out check: heldout_runs = 0)"
            )
        )
    else:
        result.message = "NOT feasible: " + "; ".join(causes)


def grid_abscissa(controller, box, gains_override=None, n=21, generated=None) -> tuple:
    """The spectral abscissa at hover over an n x n grid of a two-parameter box, controller at the nominal model.

    Parameters
    ----------
    controller : str
        An ADRC variant.
    box : dict
        {parameter: (lo, hi)}, two parameters.
    gains_override : dict, optional
        Gains ({name: value}, e.g. ``load_gains(path)``).
    n : int
        Grid points per parameter (both ends included).
    generated : pvtol.Generated, optional
        Another generated/ directory.

    Returns
    -------
    (names, axes, grid)
        The two parameter names, their n values each, and the n x n array of
        max Re(lambda) (``grid[i, j]`` at the i-th value of the first, the
        j-th of the second; nan where ``pvtol.analyze`` finds no equilibrium).
    """
    from ...core.generated import default_generated
    from ..analysis import analyze

    gen = check_generated(generated) or default_generated()
    box = check_box(gen, box)
    if len(box) != 2:
        raise InputError(f"box = {box!r}; allowed: exactly two parameters")
    n = integer("n", n, 2)
    names = list(box)
    axes = [np.linspace(*box[nm], n) for nm in names]
    grid = np.full((n, n), np.nan)
    for i, a in enumerate(axes[0]):
        for j, b in enumerate(axes[1]):
            r = analyze(
                controller,
                parameters={names[0]: a, names[1]: b},
                model_parameters={},
                gains_override=gains_override,
                generated=gen,
            )
            grid[i, j] = r["max_real"]
    return names, axes, grid

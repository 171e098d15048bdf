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

Under an implementation model (``sample_period=`` and the other keywords of
``pvtol.simulate``; forward Euler only) the objective's runs, the nominal runs
and the held-out Monte Carlo are the sampled-data loop's, each run's noise from
its seed; the constraints stay those of the continuous loop at hover.

Constraints, at every plant: the smooth spectral abscissa at hover
<= -sigma (pvtol.studies.tuning.stability), and max |lambda| dt <= rk4_bound (the
fixed-step RK4 stays accurate, so the optimizer cannot win by integration
error). Solver: scipy's SLSQP with the exact gradients. When the starting
gains break the stability constraint (adrc-printed; adrc over a box), a first
phase minimizes the worst smooth abscissa over the plants alone (the objective
of an unstable loop is meaningless: its runs diverge); if the margin sigma
cannot be reached, the second phase keeps the best margin found and the result
says so (``feasible``).
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ...core import gains as gains_mod
from ...core.implementation import Implementation, step_inputs
from ...core.scenario import Scenario
from ...engines import wind as wind_mod
from ...engines.select import default_backend
from ...core.controllers import check, function_name
from ..monte_carlo import run_seed, summarize
from ..simulation import initial_state
from ...core.options import options
from ...core.validation import check_generated, finite_scalar, integer, resolve_parameters, step_count
from .gains_file import GAIN_TABLES, gains_toml, write_text_atomic
from .objective import WEIGHTED, RunSet, check_differentiable, weight_vector
from .stability import HoverStability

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
    """The gains ``tune`` may vary: every entry of k from design.toml's loop tables (not the reference, not the floor)."""
    info = gen.controller(controller)
    return [n for n, src in zip(info["gain_names"], info["gain_sources"]) if src is not None and src[0] in GAIN_TABLES]


def tunable_controllers(gen) -> list:
    """The controllers ``tune`` takes: those with a smooth linearization (the ADRC variants) and loop gains."""
    return [c for c in gen.controller_names()
            if f"{function_name(gen, c)}_linearization" in gen.manifest["functions"] and decision_gains(gen, c)]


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
        raise ValueError(f"box = {box!r}; allowed: a dict {{parameter: (lo, hi)}} with parameters from "
                         f"{', '.join(gen.parameter_names())}")
    out = {}
    for name, rng in box.items():
        if name not in gen.parameter_names():
            raise ValueError(f"box: unknown parameter {name!r}; allowed: {', '.join(gen.parameter_names())}")
        try:
            lo, hi = rng
        except (TypeError, ValueError):
            raise ValueError(f"box[{name!r}] = {rng!r}; allowed: a pair (lo, hi)") from None
        lo, hi = finite_scalar(f"box[{name!r}] lo", lo), finite_scalar(f"box[{name!r}] hi", hi)
        if not lo < hi:
            raise ValueError(f"box[{name!r}] = ({lo!r}, {hi!r}): lo must be < hi")
        for v in (lo, hi):
            try:
                resolve_parameters(gen, {name: v})
            except ValueError as exc:
                raise ValueError(f"box[{name!r}]: {exc}") from None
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
        Whether every plant reached max Re(lambda) <= -sigma.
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
        What the optimizer reported at its end.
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

    def toml(self, gen=None) -> str:
        """The gains file text (design.toml's loop tables) with a header saying how it was made."""
        from ...core.generated import default_generated

        gen = gen or default_generated()
        box = ", ".join(f"{n} in [{lo:g}, {hi:g}]" for n, (lo, hi) in self.box.items()) or "the nominal plant"
        header = (f"Gains of {self.controller} tuned by `pvtol tune` (a tuned variant, not the paper's gains)\n"
                  f"objective: mean weighted indices over {self.seeds} crosswind seeds (seed {self.seed}) and "
                  f"{len(self.plants)} plants ({box}), controller at the nominal model\n"
                  f"stability margin asked: sigma = {self.sigma:g}; reached: {self.sigma_achieved:.4g} "
                  f"({'feasible' if self.feasible else 'NOT feasible'})\n"
                  + (f"implementation: {self.implementation.describe()}\n" if not self.implementation.ideal else "")
                  + "load with pvtol.load_gains(path) or --gains FILE")
        return gains_toml(self.gains, self.controller, gen, header)

    def report(self) -> str:
        """The result as text: the margin reached and the verdict, the eigenvalues and the held-out checks."""
        lines = [f"sigma reached: {self.sigma_achieved:.4g} (asked {self.sigma:g}): "
                 f"{'feasible' if self.feasible else 'NOT feasible'}; {self.message or 'ok'}"]
        for label in ("start", "tuned"):
            e = self.eigen.get(label)
            if e:
                lines.append(f"{label}: max Re at hover per plant {', '.join(f'{v:+.4f}' for v in e['max_real'])}; "
                             f"max |lambda| dt {max(e['rk4']):.3f}")
            h = self.heldout.get(label)
            if h:
                means = ", ".join(f"{k} {h['indices'][k]['mean']:.4g}" for k in ("int_alpha_sq", "ise_ey",
                                                                                 "int_u1_sq", "int_u2_sq"))
                lines.append(f"  held-out: {h['runs']} runs over {h['plants']} plant(s), diverged {h['diverged']}; "
                             f"means {means}")
        return "\n".join(lines)

    def save(self, path, gen=None) -> None:
        """Write the gains file (atomically)."""
        write_text_atomic(path, self.toml(gen))

    def to_dict(self) -> dict:
        """Everything but the plants' vectors as plain data (JSON)."""
        return {
            "controller": self.controller, "names": self.names, "start": self.start, "gains": self.gains,
            "objective": self.objective, "constraint": self.constraint, "step": self.step, "phase1": self.phase1,
            "sigma": self.sigma, "sigma_achieved": self.sigma_achieved, "feasible": self.feasible,
            "plants": [p.tolist() for p in self.plants], "box": {k: list(v) for k, v in self.box.items()},
            "seeds": self.seeds, "seed": self.seed, "eigen": self.eigen, "nominal": self.nominal,
            "heldout": self.heldout, "elapsed": self.elapsed, "message": self.message,
            "implementation": self.implementation.as_dict(), "scenario": self.scenario.as_dict(),
        }

    def plot(self, path):
        """Convergence (objective, constraint) and the held-out indices before and after, as one PNG
        (pvtol.interface.figures.tuning). Returns the path."""
        from ...interface.figures.tuning import plot_tuning  # the hand-off to the interface (docs/architecture.md)

        return plot_tuning(self, path)


def _say(progress, text):
    if progress:
        print(text, file=sys.stderr, flush=True)


def heldout(gen, controller, gains_override, box, p_model, seed, runs, threads=None, scenario=None,
            implementation=None) -> dict:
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
        r = montecarlo(controller, runs=per, seed=seed + 1 + j, parameters=plant or None, model_parameters=p_model,
                       gains_override=gains_override, generated=gen, threads=threads, progress=False,
                       scenario=scenario, implementation=implementation)
        parts.append(r.runs)
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out = summarize(merged)
    out["runs"] = int(merged["diverged"].size)
    out["plants"] = len(plants)
    return out


def tune(controller, gains=None, *, seeds=None, box=None, sigma=None, weights=None, seed=None, max_iter=100,
         heldout_runs=1000, start=None, progress=True, threads=None, generated=None, scenario=None,
         implementation=None, **shorthand) -> TuneResult:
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
    from ...core.generated import default_generated

    t_start = time.perf_counter()
    gen = check_generated(generated) or default_generated()
    check(gen, controller)
    if controller not in tunable_controllers(gen):
        raise ValueError(f"tune: {controller} is a sliding-mode law (sign functions): its indices are not "
                         "differentiable in the gains; tune takes the ADRC variants: "
                         + ", ".join(tunable_controllers(gen)))
    allowed = decision_gains(gen, controller)
    if gains is None:
        names = list(allowed)
    else:
        if isinstance(gains, str) or not all(isinstance(g, str) for g in gains):
            raise ValueError(f"gains = {gains!r}; allowed: a list of gain names from {', '.join(allowed)}")
        names = []
        for g in gains:
            if g not in allowed:
                raise ValueError(f"tune: unknown gain {g!r} for {controller}; allowed: {', '.join(allowed)}")
            if g in names:
                raise ValueError(f"tune: gain {g!r} is given twice")
            names.append(g)
        if not names:
            raise ValueError(f"gains = []; allowed: at least one gain name from {', '.join(allowed)}")
    tu = gen.design["tuning"]
    seeds = integer("seeds", int(tu["seeds"]) if seeds is None else seeds, 1)
    seed = integer("seed", int(tu["seed"]) if seed is None else seed, 0)
    sigma = finite_scalar("sigma", tu["sigma"] if sigma is None else sigma)
    if sigma < 0:
        raise ValueError(f"sigma = {sigma!r}; allowed: a number >= 0 (the margin of max Re(lambda) <= -sigma)")
    max_iter = integer("max_iter", max_iter, 1)
    heldout_runs = integer("heldout_runs", heldout_runs, 0)
    box = check_box(gen, box)
    w = weight_vector(gen, controller, weights)
    threads = integer("threads", threads, 1, allow_none=True)

    scn, impl = options(gen, scenario, implementation, shorthand, "tune")
    dt, steps = scn.dt, scn.steps
    check_differentiable(impl)
    p_model = gen.default_parameters()
    all_names = gen.controller(controller)["gain_names"]
    k0 = gains_mod.gain_vector(gen, controller, p_model, start)
    idx = [all_names.index(n) for n in names]
    bounds = np.array([gain_bounds(gen, controller, n) for n in names], dtype=float)
    z0 = np.log(np.clip(k0[idx], bounds[:, 0], bounds[:, 1]))
    zb = list(zip(np.log(bounds[:, 0]), np.log(bounds[:, 1])))
    loop_names = decision_gains(gen, controller)
    start_gains = {n: float(k0[all_names.index(n)]) for n in loop_names}

    plants = box_plants(gen, box)
    be = default_backend(gen)
    hold = scn.wind_hold()
    n_w = wind_mod.samples(steps, hold)
    scale = scn.wind_scale()
    winds = [wind_mod.held(be.wind(wind_mod.uniforms(run_seed(seed, i), n_w), scale), steps, hold)
             for i in range(seeds)]
    if not impl.ideal:  # each run's per-step input of the sampled loop: its wind, its noise, the schedule
        winds = [step_inputs(impl, d, steps, dt, run_seed(seed, i), gen)
                 for i, d in enumerate(winds)]
    runset = RunSet(gen, controller, plants, p_model, winds, initial_state(gen, controller, scn.theta0), dt, w,
                    threads=threads, impl=impl)
    stabs = [HoverStability(gen, controller, p, p_model, tu["softmax_beta"], dt) for p in plants]
    rk4_bound = float(tu["rk4_bound"])
    _say(progress, f"tune {controller}: {len(names)} gains, {len(plants)} plant(s) x {seeds} seeds x {steps} steps; "
                   f"gradient by {runset.path}")

    def k_of(z):
        k = k0.copy()
        k[idx] = np.exp(z)
        return k

    cache: dict = {}

    def stab(z):
        key = ("stab", z.tobytes())
        if key not in cache:
            k = k_of(z)
            res = [s.evaluate(k) for s in stabs]
            if any(r is None for r in res):  # no hover equilibrium: as bad as unstable
                res = [r or {"s": 10.0, "ds_dk": np.zeros(k.size), "rk4": 10.0, "drk4_dk": np.zeros(k.size),
                             "max_real": float("inf")} for r in res]
            s = np.array([r["s"] for r in res])
            ds = np.array([r["ds_dk"][idx] * np.exp(z) for r in res])
            rk = np.array([r["rk4"] for r in res])
            drk = np.array([r["drk4_dk"][idx] * np.exp(z) for r in res])
            cache[key] = (s, ds, rk, drk, np.array([r["max_real"] for r in res]))
        return cache[key]

    def obj(z, gradient):
        key = ("obj", gradient, z.tobytes())
        if key not in cache:
            out = runset.evaluate(k_of(z), gradient)
            J = float(out[:, 0].mean())
            dead = int((out[:, 1] <= 0).sum())
            if dead:  # a diverged run stops integrating: its small integrals must not look good
                J = 1e3 * (1 + dead)
            g = out[:, 2:].mean(axis=0)[idx] * np.exp(z) if gradient else None
            cache[key] = (J, g, dead)
        return cache[key]

    result = TuneResult(controller, names, start_gains, dict(start_gains), sigma=sigma, plants=plants, box=box,
                        seeds=seeds, seed=seed, implementation=impl, scenario=scn)

    # -- phase 1: stabilize (minimize the worst smooth abscissa), if the start breaks the margin
    z = z0.copy()
    s0 = stab(z)[0]
    if s0.max() <= -sigma:
        _say(progress, f"phase 1 skipped: the starting gains already meet the margin sigma = {sigma:g} (worst smooth "
                       f"abscissa {s0.max():.4g} <= {-sigma:g}); nothing to change")
    else:
        r0 = stab(z)[4].max()
        _say(progress, f"phase 1: worst smooth abscissa {s0.max():.4g} > -sigma = {-sigma:g}: minimizing it first"
             + (f" (the starting gains' max Re {r0:.4g} already meets the margin; its smooth upper bound, which the "
                f"constraint uses, does not)" if r0 <= -sigma else ""))
        y0 = np.append(z, s0.max() + 0.01)
        t_floor = -sigma - PHASE1_MARGIN

        def cons1(y):
            s, ds, rk, drk, _ = stab(y[:-1])
            return np.concatenate([y[-1] - s, rk4_bound - rk])

        def cons1_jac(y):
            s, ds, rk, drk, _ = stab(y[:-1])
            top = np.hstack([-ds, np.ones((len(s), 1))])
            bot = np.hstack([-drk, np.zeros((len(s), 1))])
            return np.vstack([top, bot])

        it = [0]

        def cb1(y):
            it[0] += 1
            worst = stab(y[:-1])[0].max()
            result.phase1.append(float(worst))
            _say(progress, f"  phase 1 iter {it[0]:3d}  worst smooth abscissa {worst:+.5f}  "
                           f"max Re {stab(y[:-1])[4].max():+.5f}")

        # the smallest change of log k that meets the margin (stays near the start's performance) ...
        def cons_min(z):
            s, ds, rk, drk, _ = stab(z)
            return np.concatenate([t_floor - s, rk4_bound - rk])

        def cons_min_jac(z):
            s, ds, rk, drk, _ = stab(z)
            return np.vstack([-ds, -drk])

        met = []  # (distance from the start, iterate number, z) of the iterates that meet the constraints

        def cb_min(z):
            cb1(np.append(z, 0))
            if cons_min(z).min() >= -1e-6:
                met.append((float(np.sum((z - z0) ** 2)), it[0], z.copy()))

        res1 = minimize(lambda z: float(np.sum((z - z0) ** 2)), z, jac=lambda z: 2 * (z - z0), method="SLSQP",
                        bounds=zb, constraints=[{"type": "ineq", "fun": cons_min, "jac": cons_min_jac}],
                        options={"maxiter": max_iter, "ftol": 1e-10}, callback=cb_min)
        if cons_min(res1.x).min() >= -1e-6:
            res1.x = np.append(res1.x, 0.0)
        elif met:  # SLSQP stopped (e.g. at its iteration limit) past iterates that already meet the margin
            _, n_it, z_met = min(met, key=lambda m: m[0])
            _say(progress, f"  iterate {n_it} already meets the margin (worst smooth abscissa "
                           f"{stab(z_met)[0].max():.5f} <= {t_floor:g}); SLSQP then stopped ({res1.message}) "
                           f"before a smaller change: phase 1 keeps iterate {n_it}")
            res1.x = np.append(z_met, 0.0)
        else:  # ... else the most stable gains: minimize the worst smooth abscissa t
            _say(progress, f"  no change of the gains met the margin within {max_iter} iteration(s) ({res1.message}); "
                           f"minimizing the worst abscissa instead")
            res1 = minimize(lambda y: y[-1], y0, jac=lambda y: np.eye(y.size)[-1], method="SLSQP",
                            bounds=zb + [(t_floor, None)],
                            constraints=[{"type": "ineq", "fun": cons1, "jac": cons1_jac}],
                            options={"maxiter": max_iter, "ftol": 1e-9}, callback=cb1)
        z = np.clip(res1.x[:-1], [b[0] for b in zb], [b[1] for b in zb])
        _say(progress, f"phase 1 done: {res1.message}; worst smooth abscissa {stab(z)[0].max():.5f}")
    s_reached = stab(z)[0].max()
    bound_s = -sigma if s_reached <= -sigma + 1e-9 else s_reached  # keep the best margin found
    if s_reached >= 0:
        result.message = (f"no stabilizing gains found: the worst smooth spectral abscissa over the plants is "
                          f"{s_reached:.4g} >= 0 after phase 1; phase 2 (performance) skipped")
        _say(progress, result.message)
    else:
        if bound_s > -sigma:
            result.message = (f"the margin sigma = {sigma:g} is not reached over the plants: phase 2 keeps the smooth "
                              f"abscissa <= {bound_s:.4g} (the best phase 1 found)")
            _say(progress, result.message)

        def cons2(z):
            s, ds, rk, drk, _ = stab(z)
            return np.concatenate([bound_s - PHASE2_MARGIN - s, rk4_bound * (1 - PHASE2_RK4_MARGIN) - rk])

        def cons2_jac(z):
            s, ds, rk, drk, _ = stab(z)
            return np.vstack([-ds, -drk])

        J_ref = obj(z, False)[0]  # the objective is log(J / J_ref): scaled, and its range compressed

        def f2(z):
            return math.log(obj(z, False)[0] / J_ref)

        def g2(z):
            J, g, _ = obj(z, True)
            return g / J

        def feasible(z):
            c = cons2(z)
            return not obj(z, False)[2] and c[:len(plants)].min() >= -PHASE2_MARGIN and c[len(plants):].min() >= -rk4_bound * PHASE2_RK4_MARGIN

        best = [z.copy(), J_ref]
        last = [z.copy()]

        def cb2(zk):
            J, _, dead = obj(zk, False)
            s = stab(zk)[0].max()
            step = float(np.linalg.norm(zk - last[0]))
            last[0] = zk.copy()
            ok = feasible(zk)
            if ok and J < best[1]:
                best[0], best[1] = zk.copy(), J
            result.objective.append(J)
            result.constraint.append(float(s))
            result.step.append(step)
            _say(progress, f"  iter {len(result.objective):3d}  objective {J:.6g}  worst smooth abscissa {s:+.5f} "
                           f"(<= {bound_s:+.4g})  |step| {step:.3g}{'' if ok else '  (infeasible)'}"
                           f"{f'  {dead} run(s) diverged' if dead else ''}")

        _say(progress, f"phase 2: objective {J_ref:.6g} at the start")
        # SLSQP has no step control: it runs in a trust box of +-TRUST_STEP (in log k) about the best
        # feasible point, re-centred after every round, until a round gains less than ROUND_TOL
        lo_b, hi_b = np.array([b[0] for b in zb]), np.array([b[1] for b in zb])
        trust = TRUST_STEP
        while len(result.objective) < max_iter and trust > TRUST_STEP / 8:
            centre, J_before = best[0].copy(), best[1]
            box_r = list(zip(np.maximum(lo_b, centre - trust), np.minimum(hi_b, centre + trust)))
            res2 = minimize(f2, centre, jac=g2, method="SLSQP", bounds=box_r,
                            constraints=[{"type": "ineq", "fun": cons2, "jac": cons2_jac}],
                            options={"maxiter": max(1, min(ROUND_ITER, max_iter - len(result.objective))),
                                     "ftol": 1e-10}, callback=cb2)
            zr = np.clip(res2.x, lo_b, hi_b)
            if feasible(zr) and obj(zr, False)[0] < best[1]:
                best[0], best[1] = zr.copy(), obj(zr, False)[0]
            _say(progress, f"  round: {res2.message}; best feasible objective {best[1]:.6g}")
            if best[1] > J_before * (1 - ROUND_TOL):
                trust /= 2
        z = best[0]
        _say(progress, f"phase 2 done: objective {J_ref:.6g} -> {best[1]:.6g}")
    k = k_of(z)
    result.gains = {n: float(k[all_names.index(n)]) for n in loop_names}
    final = stab(z)
    result.sigma_achieved = float(-final[4].max())
    result.feasible = bool(final[4].max() <= -sigma)
    start_stab = stab(z0)
    result.eigen = {
        "start": {"max_real": start_stab[4].tolist(), "rk4": start_stab[2].tolist()},
        "tuned": {"max_real": final[4].tolist(), "rk4": final[2].tolist(), "smooth": final[0].tolist()},
    }
    from ..simulation import simulate

    for label, g in (("start", result.start), ("tuned", result.gains)):
        r = simulate(controller, gains_override=g, generated=gen, scenario=scn, implementation=impl)
        result.nominal[label] = {kk: v for kk, v in r.metrics.items()}
    if heldout_runs:
        for label, g in (("start", result.start), ("tuned", result.gains)):
            result.heldout[label] = heldout(gen, controller, g, box, p_model, seed, heldout_runs, threads, scn, impl)
    result.elapsed = time.perf_counter() - t_start
    _say(progress, f"tune {controller}: sigma reached {result.sigma_achieved:.4g} "
                   f"({'feasible' if result.feasible else 'not feasible'} for sigma = {sigma:g}) "
                   f"in {result.elapsed:.1f} s")
    return result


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
    from ..analysis import analyze

    from ...core.generated import default_generated

    gen = check_generated(generated) or default_generated()
    box = check_box(gen, box)
    if len(box) != 2:
        raise ValueError(f"box = {box!r}; allowed: exactly two parameters")
    n = integer("n", n, 2)
    names = list(box)
    axes = [np.linspace(*box[nm], n) for nm in names]
    grid = np.full((n, n), np.nan)
    for i, a in enumerate(axes[0]):
        for j, b in enumerate(axes[1]):
            r = analyze(controller, parameters={names[0]: a, names[1]: b}, model_parameters={},
                        gains_override=gains_override, generated=gen)
            grid[i, j] = r["max_real"]
    return names, axes, grid

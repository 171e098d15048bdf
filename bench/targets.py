"""The targets of make bench as data, their evaluation on one run's figures, and docs/performance.md.

Every bound of bench/bench.py is a record of TARGETS: what is measured, the figure's key in the run's
figures (bench.py's JSON), the comparison, the bound and its unit. ``evaluate`` gives each target its
figure and verdict (met, missed, or not measured when the run has no such figure); ``render_page``
writes the page from the run's figures alone, in a fixed layout (the same sections and rows in every
run, a figure that is missing shown as "not measured"), so that a diff of the page shows only figures.

Pure Python: no numpy or pvtol, so that tests/test_bench_targets.py checks it on synthetic figures.
"""

from __future__ import annotations

import math
import numbers
import operator
from dataclasses import dataclass

OPS = {">=": (operator.ge, "≥"), "<=": (operator.le, "≤"), "<": (operator.lt, "<"), ">": (operator.gt, ">")}
#: the two run modes: what the page says of them
MODES = {
    "full": "`make bench`: every figure at the targets' conditions",
    "quick": "`bench/bench.py --quick`: fewer repeats and smaller batches than the targets' conditions, "
    "the whole tune and `--suite` left out; a check of the machinery, not a measurement of the "
    "targets",
}


@dataclass(frozen=True)
class Target:
    """One target: ``figure op bound``, e.g. simulate_over_trajectory.ratio <= 1.3.

    name : the target's short name (the row of the table)
    figure : the key of the figure in the run's figures, dotted for a nested one ("a.b")
    op : one of OPS
    bound : the bound, in the figure's own scale (a share of 0.9, not 90)
    unit : shown after the figure and the bound; "%" shows them as percentages
    decimals : decimals shown (more where fewer would hide the difference from the bound)
    means : what is measured, and how (the page's list of targets)
    origin : the issue that set the target
    """

    name: str
    figure: str
    op: str
    bound: float
    unit: str
    decimals: int
    means: str
    origin: str

    def __post_init__(self):
        if self.op not in OPS:
            raise ValueError(f"target {self.name!r}: op {self.op!r} is not one of {sorted(OPS)}")


TARGETS = (
    Target(
        "compiled simulate over the numpy reference",
        "speedup_over_numpy_reference",
        ">=",
        200,
        "×",
        0,
        "One 30 s run (3000 RK4 steps): the plain numpy reference loop's time over the compiled "
        "`pvtol.simulate`'s (medians).",
        "issue 4",
    ),
    Target(
        "compiled simulate over the naive loop",
        "speedup_over_naive_loop",
        ">=",
        1000,
        "×",
        0,
        "The same run: a Python loop over the plant, observer and controller functions (CasADi VM, RK4 by "
        "hand) over the compiled `pvtol.simulate` (medians).",
        "issue 4",
    ),
    Target(
        "fast Monte Carlo, 2 threads",
        "montecarlo_runs_per_s_2_threads",
        ">=",
        3000,
        "runs/s",
        0,
        '`pvtol.montecarlo` of `adrc` (indices only, the seeded kernel, `math="fast"`) on two threads '
        "(issue 4 set 2,500 runs/s, issue 11 raised it to 3,000).",
        "issues 4, 11",
    ),
    Target(
        "Monte Carlo, 2 threads over 1 thread",
        "montecarlo_thread_speedup",
        ">=",
        1.6,
        "×",
        2,
        "The same Monte Carlo on two threads over one, the two timed in turn, the median of the pairs.",
        "issue 4",
    ),
    Target(
        "fast Monte Carlo's share of the compute floor",
        "montecarlo_floor_share",
        ">=",
        0.9,
        "%",
        0,
        "The fast Monte Carlo's runs/s over the floor's: the seeded kernel alone, in a C harness on every "
        "core at once (no Python), as many runs as the Monte Carlo; the two timed in turn, the median of "
        "the pairs.",
        "issue 11",
    ),
    Target(
        "exact Monte Carlo, 2 threads",
        "montecarlo_exact_runs_per_s_2_threads",
        ">=",
        1900,
        "runs/s",
        0,
        '`pvtol.montecarlo` with `math="exact"` (run i bit for bit `pvtol.simulate`) on two threads.',
        "issue 11",
    ),
    Target(
        "Monte Carlo per run outside the kernel",
        "montecarlo_per_run_us_1_thread.seeded.outside_us",
        "<",
        10,
        "µs",
        1,
        "One thread: a run's wall time less its time in the kernel's C call (the median of three calls).",
        "issue 11",
    ),
    Target(
        "`pvtol.simulate` over the bare compiled trajectory",
        "simulate_over_trajectory.ratio",
        "<=",
        1.3,
        "×",
        2,
        "`pvtol.simulate` (states, signals, metrics, wind drawn) over the compiled trajectory alone, timed in "
        "turn, the median of the pairs' ratios.",
        "issue 11",
    ),
    Target(
        "per-run kernel over the per-batch kernel",
        "kernel_lanes_over_batch",
        ">=",
        0.9,
        "×",
        2,
        "The Monte Carlo kernels alone on two threads (uniform numbers drawn beforehand): the per-run kernel "
        "with every row equal over the per-batch kernel, timed in turn, the median of the repeats' ratios "
        "(issue 9: within 10 %).",
        "issue 9",
    ),
    Target(
        "sampled kernel over the continuous kernel",
        "sampled_kernel_over_continuous",
        ">=",
        0.9,
        "×",
        2,
        "The Monte Carlo kernel of the sampled loop of `adrc` (100 Hz at dt = 0.01 s: a sample every RK4 "
        "step; noise on x, y, alpha, theta, a 30 ms actuator lag, limits; wind and noise drawn in C, gains "
        "and q per run) over the continuous loop's seeded kernel, on two threads, timed in turn, the median "
        "of the repeats' ratios of runs/s.",
        "issue 24",
    ),
    Target(
        "sampled kernel, every controller choice over the paper's",
        "sampled_kernel_every_choice_over_paper",
        ">=",
        0.9,
        "×",
        2,
        "The Monte Carlo kernel of the sampled loop of `adrc` (a sample every RK4 step at dt = 0.01 s, the noise "
        "above, 20 ms motors, |u_2| <= 10 N m, from rest, where both fly) with the controller's choices of issue "
        "32 all on (the applied input through its limits and a 20 ms lag model, the measured start, the current "
        "estimator) over the same kernel with the paper's choices, timed in turn on two threads, the median of "
        "the repeats' ratios of runs/s.",
        "issue 32",
    ),
    Target(
        "sweep over Monte Carlo",
        "sweep_ratio",
        ">=",
        0.9,
        "×",
        2,
        "A `pvtol.sweep` of at least 20,000 runs on the local cluster (a worker a core), its runs/s while "
        "computing over `pvtol.montecarlo`'s on as many runs, each sweep against the mean of the calls "
        "before and after it, the median of the sweeps.",
        "issue 11",
    ),
    Target(
        "linear stability map, `vary=both`",
        "stability_map_points_per_s_both",
        ">=",
        8000,
        "points/s",
        0,
        "`pvtol.stability_map` over 100 × 100 (m_p, l_p), equilibria and eigenvalues included, on every core "
        "(issue 9 set 5,000 points/s, issue 24 raised it to 8,000 on a 2-core machine).",
        "issues 9, 24",
    ),
    Target(
        "linear stability map, `vary=plant`",
        "stability_map_points_per_s_plant",
        ">=",
        8000,
        "points/s",
        0,
        "The same map with a Newton equilibrium of the plant at every point.",
        "issues 9, 24",
    ),
    Target(
        "linear map of the sampled loop",
        "stability_map_points_per_s_sampled",
        ">=",
        8000,
        "points/s",
        0,
        "`pvtol.stability_map` of the sampled-data loop over 100 × 100 (sample_period 0.001-0.05 s, "
        "omega_n_alpha 5-40 rad/s), forward-euler observers: the equivalent abscissa log(rho)/T_s of every "
        "point, on every core.",
        "issue 24",
    ),
    Target(
        "linear map of the sampled loop, zoh observers",
        "stability_map_points_per_s_sampled_zoh",
        ">=",
        8000,
        "points/s",
        0,
        "The same map with the observers discretized exactly (zero-order hold): a matrix exponential of the "
        "plant and of each observer block a point (pvtol.core.exponential, on stacks).",
        "issue 24",
    ),
    Target(
        "tune: gradient over one objective",
        "tune_gradient_over_objective",
        "<=",
        10,
        "×",
        1,
        "`pvtol tune`'s objective (8 seeds × 3000 steps, one thread) and its reverse-mode gradient over "
        "every gain, timed in turn, the median of the pairs' ratios.",
        "issue 10",
    ),
    Target(
        "tune: central differences over the gradient",
        "tune_central_differences_over_gradient",
        ">=",
        3,
        "×",
        1,
        "Central finite differences over the same gains over the gradient, timed in turn.",
        "issue 10",
    ),
    Target(
        "a whole `pvtol tune` of `adrc` over the box",
        "tune_box_s",
        "<=",
        600,
        "s",
        0,
        "m_p in [0.15, 0.6], l_p in [0.35, 0.75], the 1,000-run held-out check included (not in `--quick`).",
        "issue 10",
    ),
    Target(
        "exported `adrc` step, double precision",
        "flight.double.step_ns",
        "<=",
        1000,
        "ns",
        0,
        "`pvtol export` of `adrc` (T_s = 0.02 s), compiled with gcc -O2 -ffp-contract=off: one `step` timed in "
        "C (bench/flight_harness.c, clock_gettime around passes over the 1,500 recorded samples of a closed "
        "loop, init not timed), the median over 301 passes of three processes.",
        "issue 25",
    ),
    Target(
        "exported `adrc` step, every controller choice on",
        "flight.every_choice.step_ns",
        "<=",
        1000,
        "ns",
        0,
        "As above, for the export with the applied input (its limits and a 20 ms lag model), the measured start "
        "and the current estimator.",
        "issue 32",
    ),
    Target(
        "exported `adrc`, every choice on: stack of step",
        "flight.every_choice.stack.step",
        "<=",
        1024,
        "B",
        0,
        "`-fstack-usage` of `step` of that export (as below).",
        "issue 32",
    ),
    Target(
        "exported `adrc`, every choice on: the state struct",
        "flight.every_choice.structs.state",
        "<=",
        512,
        "B",
        0,
        "sizeof `pvtol_adrc_state` of that export (the observers, the last inputs, the actuator model's state).",
        "issue 32",
    ),
    Target(
        "exported `adrc`: stack of step",
        "flight.double.stack.step",
        "<=",
        1024,
        "B",
        0,
        "`-fstack-usage` of `step` and of the library's functions it calls that the compiler did not inline "
        "(the law), double precision, x86-64 (the math library's own frames not counted).",
        "issue 25",
    ),
    Target(
        "exported `adrc`: stack of init",
        "flight.double.stack.init",
        "<=",
        1024,
        "B",
        0,
        "The same for `init` (with the observer entries and `reset`) of the default forward-Euler export; the "
        "zero-order-hold export's init (its matrix exponentials, three 6 × 6 work matrices) is in the measured "
        "table, without a target.",
        "issue 25",
    ),
    Target(
        "exported `adrc`: the state struct",
        "flight.double.structs.state",
        "<=",
        512,
        "B",
        0,
        "sizeof `pvtol_adrc_state`, the state a step changes (observer state, last inputs, first flag), double "
        "precision; the coefficients init computes (`pvtol_adrc_coefficients`, constant between inits) are "
        "apart, the whole `pvtol_adrc_controller` is in the measured table.",
        "issue 25",
    ),
    Target(
        "peak memory of a 100,000-run Monte Carlo",
        "montecarlo_peak_mib.100000",
        "<",
        1024,
        "MiB",
        0,
        "The peak resident memory of a fresh process running `pvtol.montecarlo` of 100,000 runs (`--quick` "
        "runs 10,000).",
        "issue 4",
    ),
    Target(
        "`make derive`",
        "derive_s",
        "<=",
        15,
        "s",
        1,
        "The symbolic stage into a temporary directory, the median of three runs (with `--suite` only).",
        "make bench",
    ),
    Target(
        "the test suite",
        "test_suite_s",
        "<=",
        300,
        "s",
        0,
        "`pytest` of the whole suite, its default workers (with `--suite` only).",
        "make bench",
    ),
    Target(
        "the test suite's failures",
        "test_suite_failures",
        "<=",
        0,
        "tests",
        0,
        "The tests of that suite that failed or errored (with `--suite` only).",
        "make bench",
    ),
)


@dataclass(frozen=True)
class Result:
    """A target with its figure of one run: ``met`` is None when the run has no finite figure for it."""

    target: Target
    figure: float | None
    met: bool | None

    @property
    def status(self) -> str:
        return "not measured" if self.met is None else "met" if self.met else "missed"


def lookup(figures: dict, key: str):
    """The figure at a dotted key (None where the run has none)."""
    value = figures
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def evaluate(figures: dict, targets=TARGETS) -> list[Result]:
    """Each target's figure in ``figures`` and whether it is met; a missing, non-numeric or non-finite
    figure is not measured (not missed)."""
    out = []
    for t in targets:
        v = lookup(figures, t.figure)
        if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
            out.append(Result(t, None, None))
        else:
            out.append(Result(t, float(v), bool(OPS[t.op][0](v, t.bound))))
    return out


def _number(v: float, unit: str, decimals: int) -> str:
    if unit == "%":
        return f"{v * 100:,.{decimals}f} %"
    return f"{v:,.{decimals}f}" + ("×" if unit == "×" else f" {unit}" if unit else "")


def shown(r: Result) -> tuple[str, str]:
    """The figure and the bound as text; the figure with more decimals where the target's would round it
    onto the bound's text (0.8996 against 0.90: missed, shown 0.8996, not 0.90)."""
    t = r.target
    bound = f"{OPS[t.op][1]} {_number(t.bound, t.unit, t.decimals)}"
    if r.figure is None:
        return "not measured", bound
    d = t.decimals
    while d < t.decimals + 6 and r.figure != t.bound and _number(r.figure, t.unit, d) == _number(t.bound, t.unit, d):
        d += 1
    return _number(r.figure, t.unit, d), bound


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def markdown_table(header, rows, align=None) -> str:
    """A pipe table (GitHub / MyST), cells escaped; ``align`` a string of l/r per column."""
    align = align or "l" * len(header)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(_cell(c) for c in line) + " |" for line in lines)


def targets_markdown(results) -> str:
    rows = []
    for r in results:
        fig, bound = shown(r)
        rows.append([r.target.name, fig, bound, "**missed**" if r.met is False else r.status])
    return markdown_table(["target", "this run", "bound", ""], rows, "lrrl")


def targets_text(results) -> str:
    """The targets table for a terminal: columns padded, and a line naming the misses."""
    rows = [["target", "this run", "bound", ""]]
    for r in results:
        rows.append([r.target.name.replace("`", ""), *shown(r), "MISSED" if r.met is False else r.status])
    w = [max(len(row[i]) for row in rows) for i in range(4)]
    lines = [f"{a:<{w[0]}}  {b:>{w[1]}}  {c:>{w[2]}}  {d}" for a, b, c, d in rows]
    return "\n".join(lines) + "\n" + summary(results)


def summary(results) -> str:
    """One line: how many targets were met, and the names of the missed and the not measured."""
    met = [r for r in results if r.met]
    missed = [r.target.name.replace("`", "") for r in results if r.met is False]
    absent = [r.target.name.replace("`", "") for r in results if r.met is None]
    measured = len(results) - len(absent)
    text = f"{len(met)} of {measured} measured targets met."
    if missed:
        text += f" MISSED: {'; '.join(missed)}."
    if absent:
        text += f" Not measured: {'; '.join(absent)}."
    return text


def results_json(results) -> list[dict]:
    """The evaluation, for bench.json."""
    return [
        {
            "name": r.target.name,
            "figure_key": r.target.figure,
            "figure": r.figure,
            "op": r.target.op,
            "bound": r.target.bound,
            "unit": r.target.unit,
            "status": r.status,
        }
        for r in results
    ]


# --- the measured tables -------------------------------------------------------------------------------------


class _Missing(Exception):
    pass


def _get(figures, key):
    v = lookup(figures, key)
    if v is None:
        raise _Missing(key)
    return v


def _row(label, build, width=2):
    """A row of ``width`` cells, the label's and those ``build()`` makes from the figures; "not measured"
    (and empty cells) where one of the figures is missing."""
    try:
        cells = [label, *build()]
    except (_Missing, TypeError, ValueError, ZeroDivisionError):
        cells = [label, "not measured"]
    return cells + [""] * (width - len(cells))


def _rng(values, fmt="{:.2f}"):
    lo, hi = fmt.format(min(values)), fmt.format(max(values))
    return lo if lo == hi else f"{lo}-{hi}"


#: the paths of one 30 s run: (figure key, label)
PATHS = (
    ("naive_loop_s", "Python loop over plant, observer and controller functions (VM)"),
    ("step_loop_s", "Python loop over the single RK4 step function (VM)"),
    ("vm_horizon_s", "horizon function (mapaccum chunks) in the CasADi VM"),
    ("numpy_reference_s", "plain numpy reference loop (generated numpy code)"),
    ("solve_ivp_s", "scipy `solve_ivp` RK45 (rtol 1e-6, no wind), VM right-hand side"),
    ("compiled_external_s", "compiled horizon through `casadi.external` (per-call conversion)"),
    ("compiled_horizon_s", "compiled horizon, preallocated buffers (trajectory only)"),
    ("compiled_simulate_s", "`pvtol.simulate`, compiled (states, signals, metrics in one pass)"),
)


def paths_markdown(figures) -> str:
    rows = []
    for key, label in PATHS:

        def cells(key=key):
            sec, base = _get(figures, key), _get(figures, "compiled_simulate_s")
            return [f"{sec * 1e3:.2f} ms", f"{sec / base:.1f}×"]

        rows.append(_row(label, cells, 3))
    return markdown_table(["path", "time", "× compiled simulate"], rows, "lrr")


def studies_rows(f) -> list[list[str]]:
    g = lambda key: _get(f, key)  # noqa: E731
    rows = [
        _row(
            "fast Monte Carlo, 1 thread / 2 threads (timed in turn)",
            lambda: [
                f"{g('montecarlo_runs_per_s_1_thread'):,.0f} / {g('montecarlo_runs_per_s_2_threads'):,.0f} runs/s "
                f"({g('montecarlo_thread_speedup'):.2f}×)"
            ],
        ),
        _row("exact Monte Carlo, 2 threads", lambda: [f"{g('montecarlo_exact_runs_per_s_2_threads'):,.0f} runs/s"]),
        _row(
            "compiled fold (CasADi's C), one run per call, 1 thread",
            lambda: [f"{g('fold_one_run_per_call_runs_per_s_1_thread'):,.0f} runs/s"],
        ),
        _row(
            "the compute floor (the seeded kernel alone in C on every core) and the fast Monte Carlo in turn",
            lambda: [
                f"{g('montecarlo_floor_runs_per_s'):,.0f} runs/s; Monte Carlo at "
                f"{g('montecarlo_floor_share') * 100:.0f} % "
                f"(pairs {_rng([m / x for x, m in g('montecarlo_floor_pairs')])})"
            ],
        ),
        _row(
            "the Monte Carlo kernel per run and step (C harness, 64 runs)",
            lambda: [
                f"{g('kernel_run_step_us'):.3f} µs"
                + (
                    f", {f['kernel_instructions_per_run_step']:,.0f} instructions"
                    if "kernel_instructions_per_run_step" in f
                    else ", no instruction count"
                )
            ],
        ),
        _row(
            "one RK4 step in C (one run, CasADi's C)",
            lambda: [
                f"{g('c_step_us'):.3f} µs"
                + (
                    f", {f['instructions_per_step']:,.0f} instructions"
                    if "instructions_per_step" in f
                    else ", no instruction count"
                )
            ],
        ),
        _row(
            "Monte Carlo per run, 1 thread: outside the kernel / in it",
            lambda: [
                f"{g('montecarlo_per_run_us_1_thread.seeded.outside_us'):.1f} µs / "
                f"{g('montecarlo_per_run_us_1_thread.seeded.kernel_us'):.0f} µs (numbers drawn by numpy in Python: "
                f"{g('montecarlo_per_run_us_1_thread.numpy.outside_us'):.1f} µs outside)"
            ],
        ),
        _row(
            "per-batch kernel / per-run kernel, equal rows / m_p apart (2 threads)",
            lambda: [
                f"{g('kernel_batch_runs_per_s_2_threads'):,.0f} / {g('kernel_lanes_equal_runs_per_s_2_threads'):,.0f} "
                f"({g('kernel_lanes_over_batch'):.2f}×, "
                f"repeats {_rng(g('kernel_lanes_over_batch_pairs'))}; on 1 thread "
                f"{g('kernel_lanes_over_batch_1_thread'):.2f}×) / {g('kernel_lanes_apart_runs_per_s_2_threads'):,.0f} "
                "runs/s"
            ],
        ),
        _row(
            "robust Monte Carlo (m_p uniform, l_p normal), 2 threads",
            lambda: [
                f"{g('montecarlo_robust_runs_per_s_2_threads'):,.0f} runs/s ({g('montecarlo_robust_over_plain'):.2f}× "
                "the plain one, timed in turn)"
            ],
        ),
        _row(
            "peak memory of a Monte Carlo batch (fresh process)",
            lambda: [
                "; ".join(
                    f"{int(n):,} runs: {mib:.0f} MiB"
                    for n, mib in sorted(g("montecarlo_peak_mib").items(), key=lambda kv: -int(kv[0]))
                )
            ],
        ),
        _row(
            "sweep on the local cluster: computing / with the cluster's start; Monte Carlo around each",
            lambda: [
                f"{g('sweep_runs'):,} runs: "
                f"{g('sweep_runs_per_s'):,.0f} / {g('sweep_runs_per_s_with_start'):,.0f} runs/s; "
                f"{g('sweep_montecarlo_runs_per_s'):,.0f} runs/s (ratio {g('sweep_ratio'):.2f}, sweeps "
                f"{_rng(g('sweep_ratios'))})"
            ],
        ),
        _row(
            "`pvtol.simulate` / the bare compiled trajectory, timed in turn (medians)",
            lambda: [
                f"{g('simulate_over_trajectory.simulate_s') * 1e3:.2f}"
                f" / {g('simulate_over_trajectory.trajectory_s') * 1e3:.2f}"
                f" ms ({g('simulate_over_trajectory.ratio'):.2f}×, the median of the pairs' ratios)"
            ],
        ),
        _row(
            "sampled kernel over the continuous kernel at the studies' rates (dt = 1 ms; no target)",
            lambda: [", ".join(f"{hz} Hz {r:.2f}×" for hz, r in g("sampled_kernel_over_continuous_at_rates").items())],
        ),
        _row(
            "stability map 100 × 100, `vary=both` / `vary=plant`",
            lambda: [
                f"{g('stability_map_points_per_s_both'):,.0f} / {g('stability_map_points_per_s_plant'):,.0f} points/s"
            ],
        ),
        _row(
            "map of the sampled loop 100 × 100 (sample_period, omega_n_alpha), forward-euler / zoh",
            lambda: [
                f"{g('stability_map_points_per_s_sampled'):,.0f} / {g('stability_map_points_per_s_sampled_zoh'):,.0f} "
                "points/s"
            ],
        ),
    ]
    return rows


def tuning_rows(f) -> list[list[str]]:
    g = lambda key: _get(f, key)  # noqa: E731
    return [
        _row(
            "one objective / its gradient / central differences (timed in turn)",
            lambda: [
                f"{g('tune_objective_s') * 1e3:.1f} / {g('tune_gradient_s') * 1e3:.1f} / "
                f"{g('tune_central_differences_s') * 1e3:.0f} ms"
            ],
        ),
        _row(
            "a whole `pvtol tune` of `adrc` over the box, held-out check included",
            lambda: [f"{g('tune_box_s'):.0f} s (σ reached {g('tune_box_sigma_achieved'):.3f})"],
        ),
    ]


def flight_rows(f) -> list[list[str]]:
    """The exported flight code of `adrc` (bench/flight.py): double / single precision on x86-64, the Cortex-M4F."""
    g = lambda key: _get(f, key)  # noqa: E731

    def both(key, fmt="{:,.0f}"):
        return " / ".join(fmt.format(g(f"flight.{p}.{key}")) for p in ("double", "single"))

    def ops(key):
        counts = g(f"flight.operations.{key}")
        top = ", ".join(f"{n} {c}" for n, c in counts.items() if n != "total")
        return f"{counts['total']:,} ({top})"

    return [
        _row(
            "time per step, double / single (median; least)",
            lambda: [f"{both('step_ns')} ns (least {both('step_ns_least')} ns)"],
        ),
        _row("instructions per step (callgrind), double / single", lambda: [both("instructions_per_step")]),
        _row("operations of a step (CasADi's instructions)", lambda: [ops("step")]),
        _row("operations of init's observer entries", lambda: [ops("init_observer")]),
        _row(
            "object: text / data / bss (bytes), double; single",
            lambda: [
                "; ".join(
                    f"{g(f'flight.{p}.text'):,} / {g(f'flight.{p}.data'):,} / {g(f'flight.{p}.bss'):,}"
                    for p in ("double", "single")
                )
            ],
        ),
        _row(
            "stack of step / init (bytes), double; single",
            lambda: [
                "; ".join(
                    f"{g(f'flight.{p}.stack.step'):,} / {g(f'flight.{p}.stack.init'):,}" for p in ("double", "single")
                )
            ],
        ),
        _row(
            "the zero-order-hold export, double: text; stack of step / init (bytes)",
            lambda: [f"{g('flight.zoh.text'):,}; {g('flight.zoh.stack.step'):,} / {g('flight.zoh.stack.init'):,}"],
        ),
        _row(
            "sizeof state / controller / params / output (bytes), double; single",
            lambda: [
                "; ".join(
                    " / ".join(f"{g(f'flight.{p}.structs.{n}'):,}" for n in ("state", "controller", "params", "output"))
                    for p in ("double", "single")
                )
            ],
        ),
        _row(
            "Cortex-M4F, single (arm-none-eabi-gcc -O2): text / data / bss; stack of step / init; sizeof state / "
            "controller (bytes)",
            lambda: [
                f"{g('flight.cortex_m4f.text'):,} / {g('flight.cortex_m4f.data'):,} / {g('flight.cortex_m4f.bss'):,}; "
                f"{g('flight.cortex_m4f.stack.step'):,} / {g('flight.cortex_m4f.stack.init'):,}; "
                f"{g('flight.cortex_m4f.structs.state'):,} / {g('flight.cortex_m4f.structs.controller'):,}"
            ],
        ),
    ]


def suite_rows(f) -> list[list[str]]:
    g = lambda key: _get(f, key)  # noqa: E731
    return [
        _row("`make derive` (median of three)", lambda: [f"{g('derive_s'):.1f} s"]),
        _row(
            "the whole test suite: its time and pytest's last line",
            lambda: [f"{g('test_suite_s'):.0f} s: {g('test_suite_result')}"],
        ),
    ]


def machine_rows(m) -> list[list[str]]:
    keys = (
        ("cpu", "CPU"),
        ("cores", "cores"),
        ("load", "load average (1 min) at the start / the end"),
        ("openblas", "OpenBLAS (core type, threads)"),
        ("compiler", "C compiler"),
        ("cflags", "compile flags"),
        ("python", "Python"),
        ("packages", "numpy, scipy, casadi"),
        ("platform", "system"),
    )
    return [[label, str(m.get(key, "unknown"))] for key, label in keys]


def render_page(figures: dict, results=None, *, date: str, mode: str) -> str:
    """docs/performance.md (MyST Markdown) of one run: the targets and what each means, the machine and
    date, the targets table, then the measured tables. The same headings and rows in every run."""
    if mode not in MODES:
        raise ValueError(f"mode {mode!r} is not one of {sorted(MODES)}")
    results = evaluate(figures) if results is None else results
    means = "\n".join(
        f"- **{t.name}** ({OPS[t.op][1]} {_number(t.bound, t.unit, t.decimals)}; {t.origin}): {t.means}"
        for t in (r.target for r in results)
    )
    conv = figures.get("dt_convergence_table")
    parts = [
        "# Performance",
        "",
        "<!-- Written by bench/bench.py (`make bench`) from one run; not edited by hand. -->",
        "",
        "`make bench` (`bench/bench.py --suite`) times every speed and memory figure of pvtol in one run on "
        "one machine, evaluates its targets and writes this page. Each figure is a median of repeated runs; "
        "a ratio is of two quantities timed in turn, the median of the pairs' ratios, so that the load of a "
        "shared machine moves it less. A target missed on a busy machine is a measurement, reported as such "
        "(`--strict` makes it an error). Every figure of the run is also in `results/bench.json`. Earlier "
        "runs are in the history of this file.",
        "",
        "## The targets",
        "",
        means,
        "",
        "## This run",
        "",
        f"Run on {date}, {MODES[mode]}.",
        "",
        markdown_table(["machine", ""], machine_rows(figures.get("machine", {}))),
        "",
        targets_markdown(results),
        "",
        summary(results),
        "",
        "## Measured",
        "",
        "### One 30 s run of `adrc` (3000 RK4 steps, dt = 0.01 s)",
        "",
        paths_markdown(figures),
        "",
        "### Monte Carlo and studies",
        "",
        markdown_table(["what", "measured"], studies_rows(figures)),
        "",
        "### Tuning",
        "",
        markdown_table(["what", "measured"], tuning_rows(figures)),
        "",
        "### The exported flight code (`pvtol export`, `adrc`, T_s = 0.02 s)",
        "",
        markdown_table(["what", "measured"], flight_rows(figures)),
        "",
        "### The symbolic stage and the test suite",
        "",
        markdown_table(["what", "measured"], suite_rows(figures)),
        "",
        "### Indices against the RK4 step",
        "",
        "Every index of every controller at dt = 0.01, 0.005 and 0.0025 (the wind a zero-order hold at its "
        "own period), and which rankings hold across them:",
        "",
        "```text",
        conv.rstrip() if isinstance(conv, str) else "not measured",
        "```",
        "",
    ]
    return "\n".join(parts)

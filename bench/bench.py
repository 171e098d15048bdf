"""make bench: every speed and memory figure of pvtol, side by side in one run on this machine.

Each figure is the median of repeated runs. The run's figures are evaluated against the targets
(bench/targets.py, the one place of every bound); the script prints the targets table, writes every
figure as JSON and writes docs/performance.md from this run.

  python bench/bench.py [--out PAGE] [--json FILE] [--quick] [--suite] [--strict]

--out     the page written (default docs/performance.md)
--json    the figures written (default results/bench.json)
--quick   fewer repeats, smaller batches (a 10,000-run memory batch instead of 100,000), no whole tune:
          every target's machinery, not its conditions
--suite   also time `make derive` and the whole test suite (make bench)
--strict  exit 1 when a target is missed (by default a miss is printed and the exit status is 0)
--tuning  only the figures of pvtol tune (gradient cost, a whole tune over the box); no page
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import pvtol  # noqa: E402
from pvtol.contract import kernel_symbols  # noqa: E402
from pvtol.engines import reference_loop, wind  # noqa: E402
from pvtol.engines.compiled import compiled_backend  # noqa: E402
from pvtol.engines.vm import VirtualMachine  # noqa: E402
from pvtol.studies.monte_carlo import montecarlo  # noqa: E402
from pvtol.studies.simulation import initial_state  # noqa: E402

sys.path.insert(0, str(ROOT / "bench"))
import flight  # noqa: E402
import targets  # noqa: E402

CONTROLLER = "adrc"
STEPS = 3000
DT = 0.01


def paired_times(fn_a, fn_b, repeats):
    """Medians of fn_a and fn_b called in turn, and the median of the pairs' ratios b / a: a ratio that a
    shared machine's changing load moves less (each pair is of one moment)."""
    a, b = [], []
    for _ in range(repeats):
        for fn, times in ((fn_a, a), (fn_b, b)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return statistics.median(a), statistics.median(b), statistics.median(y / x for x, y in zip(a, b))


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def setup():
    gen = pvtol.default_generated()
    p = gen.default_parameters()
    k = pvtol.default_gains(CONTROLLER)
    xa0 = initial_state(gen, CONTROLLER, 0.1)
    t = DT * np.arange(STEPS)
    d = wind.wind_sequence(1, STEPS, gen.design["wind"]["scale"], generated=gen)
    return gen, p, k, xa0, t, d


def naive_loop(gen, p, k, xa0, t, d):
    """A Python loop over separate plant, observer and controller functions (VM), RK4 by hand."""
    plant, obs, ctrl = (gen.load(n) for n in ("plant_ode", "observer_adrc", "controller_adrc"))
    x = np.array(xa0[:24])

    def rhs(z, tau, dk):
        pos = z[:4]
        u = np.array(ctrl(pos, z[8:], tau, p, k)).ravel()
        xo = np.array(obs(pos, z[8:], tau, p, k)).ravel()
        xp = np.array(plant(z[:8], u, dk, p)).ravel()
        return np.concatenate([xp, xo])

    for j in range(STEPS):
        k1 = rhs(x, t[j], d[j])
        k2 = rhs(x + DT / 2 * k1, t[j] + DT / 2, d[j])
        k3 = rhs(x + DT / 2 * k2, t[j] + DT / 2, d[j])
        k4 = rhs(x + DT * k3, t[j] + DT, d[j])
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def step_loop(vm, p, k, xa0, t, d):
    step = vm.functions(CONTROLLER)["step"]
    x = xa0
    out = np.empty((STEPS, xa0.size))
    for j in range(STEPS):
        x = np.array(step(x, t[j], d[j], p, p, k, DT)).ravel()
        out[j] = x
    return out


def external_loop(comp, p, k, xa0, t, d):
    """The compiled chunk function called through casadi.external (per-call conversions)."""
    f = comp.external(CONTROLLER, "trajectory")
    C = comp.chunk
    x = xa0
    outs = []
    for c in range(STEPS // C):
        X = np.array(f(x, t[None, c * C : (c + 1) * C], d[c * C : (c + 1) * C].T, p, p, k, DT))
        outs.append(X.T)
        x = X[:, -1]
    return np.vstack(outs)


def solve_ivp_run(gen, p, k, xa0):
    cl = gen.load("closed_loop_adrc")
    n = cl.size1_in("x")
    zero = np.zeros(3)

    def rhs(tau, z):
        out = cl(z[:n], tau, zero, p, p, k)
        return np.concatenate([np.array(out[0]).ravel(), np.array(out[2]).ravel()])

    sol = solve_ivp(
        rhs, (0.0, STEPS * DT), xa0, method="RK45", rtol=1e-6, atol=1e-9, t_eval=DT * np.arange(1, STEPS + 1)
    )
    return sol


def _build_harness(tmp, harness, src, defines, libs):
    """Compile bench/<harness> with generated C ``src`` and the runtime's flags (no -fPIC, -shared; -march
    from $PVTOL_MARCH, as the runtime's)."""
    from pvtol.engines.toolchain import cflags

    exe = Path(tmp) / Path(harness).stem
    flags = [f for f in cflags() if f not in ("-fPIC", "-shared")]
    subprocess.run(
        [os.environ.get("CC", "cc"), *flags, *defines, str(ROOT / "bench" / harness), str(src), "-o", str(exe), *libs],
        check=True,
    )
    return exe


def _median_us(exe, args, inputs, repeats=5):
    """Median of the microseconds a harness prints first."""
    runs = [
        subprocess.run([str(exe), *args], input=inputs, capture_output=True, text=True, check=True)
        for _ in range(repeats)
    ]
    return statistics.median(float(r.stdout.split()[0]) for r in runs)


def _instructions(tmp, exe, args, inputs):
    """Instructions executed by one harness run (callgrind's total); None if valgrind cannot run it.

    (valgrind stops with SIGILL on instructions it does not know, AVX-512 ones for instance, which -march=native
    may use.)
    """
    with tempfile.NamedTemporaryFile(dir=tmp, suffix=".cg") as cg:
        proc = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg.name}", str(exe), *args],
            input=inputs,
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            print(f"(no instruction count: valgrind exited with {proc.returncode} on {Path(exe).name})")
            return None
        summary = [ln for ln in open(cg.name) if ln.startswith("summary:") or ln.startswith("totals:")]
    return int(summary[-1].split()[1])


def instruction_count(gen):
    """Instructions of one compiled RK4 step (callgrind) and the time of one step in C."""
    src = gen.path(gen.manifest["compiled"]["controllers"][CONTROLLER]["source"])
    fn = gen.manifest["compiled"]["controllers"][CONTROLLER]["functions"]["step"]
    if shutil.which(os.environ.get("CC", "cc")) is None:
        return {"note": "no C compiler"}
    k = pvtol.default_gains(CONTROLLER)
    xa0 = initial_state(gen, CONTROLLER, 0.1)
    p = gen.default_parameters()
    inputs = " ".join(repr(float(v)) for v in [*xa0, 5.0, 0.1, 0.2, 0.1, *p, *p, *k, DT])  # p_model = p
    with tempfile.TemporaryDirectory() as tmp:
        exe = _build_harness(tmp, "step_harness.c", src, [f"-DSTEP={fn}"], ["-lm"])
        us = _median_us(exe, ["200000"], inputs)
        out = {"c_step_us": us}
        if shutil.which("valgrind"):
            irs = [_instructions(tmp, exe, [str(n)], inputs) for n in (1000, 3000)]
            if None in irs:
                return out
            out["instructions_per_step"] = (irs[1] - irs[0]) / 2000
            mhz = _cpu_mhz()
            if mhz:
                out["cpu_mhz"] = mhz
                out["ipc"] = out["instructions_per_step"] / (us * 1e-6 * mhz * 1e6)
        return out


def kernel_count(gen, mc_runs=4000, repeats=3):
    """The Monte Carlo kernel (fast build) per run and step, its compute floor, and montecarlo against it.

    The kernel alone runs in a C harness (no Python): one process for the time per run and step (and
    callgrind's instructions), then one process per core at once for the floor, the runs per second the
    machine's cores give the kernel alone. The floor and ``pvtol.montecarlo`` (fast, every core) are timed
    in turn, ``repeats`` times, so that the share is of one moment of a shared machine; the floor runs
    as many runs as the montecarlo (``mc_runs`` over the cores), so both halves of a pair last as long.
    """
    from pvtol.core.controllers import compiled_entry

    # p_model = p below: the kernel of the loop designed on the plant, the one montecarlo runs
    info = compiled_entry(gen, CONTROLLER, matched=True)["batch"]
    src = gen.path(info["source"])
    if shutil.which(os.environ.get("CC", "cc")) is None:
        return {"note": "no C compiler"}
    from pvtol.engines.backend import initial_accumulator

    acc0 = initial_accumulator(initial_state(gen, CONTROLLER, 0.1), gen.controller(CONTROLLER)["state_names"])
    p, k = gen.default_parameters(), pvtol.default_gains(CONTROLLER)
    inputs = " ".join(repr(float(v)) for v in [*acc0, *p, *k, DT, *gen.design["wind"]["scale"]])
    sizes = [str(len(acc0)), str(len(p)), str(len(k))]
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        exe = _build_harness(
            tmp, "kernel_harness.c", src, ["-DPVTOL_FAST_MATH", f"-DKERNEL={info['kernel']}"], ["-lmvec", "-lm"]
        )
        out = {"kernel_run_step_us": _median_us(exe, ["64", str(STEPS), *sizes], inputs)}
        whole = _build_harness(
            tmp,
            "kernel_harness.c",
            src,
            ["-DPVTOL_FAST_MATH", f"-DSEEDED={kernel_symbols.SEEDED.format(tag=info['tag'])}"],
            ["-lmvec", "-lm"],
        )

        per_core = max(64, mc_runs // cores)  # the runs of the montecarlo it is paired with, as long a time

        def floor():  # every core runs whole runs (wind drawn in C) at once: the kernel's runs/s on the machine
            procs = [
                subprocess.Popen(
                    [str(whole), str(per_core), str(STEPS), *sizes],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    text=True,
                )
                for _ in range(cores)
            ]
            for pr in procs:  # every harness gets its inputs (and starts) before any is waited for
                pr.stdin.write(inputs)
                pr.stdin.close()
            us = [float(pr.stdout.read().split()[0]) for pr in procs]
            for pr in procs:
                if pr.wait() != 0:
                    raise RuntimeError(f"{whole.name} exited with {pr.returncode}")
            return sum(1 / (STEPS * u * 1e-6) for u in us)

        montecarlo(CONTROLLER, runs=64, seed=3, progress=False)  # warm
        pairs = [
            (floor(), mc_runs / montecarlo(CONTROLLER, runs=mc_runs, seed=3, progress=False).elapsed)
            for _ in range(repeats)
        ]
        out["montecarlo_floor_runs_per_s"] = statistics.median(f for f, _ in pairs)
        out["montecarlo_floor_share"] = statistics.median(m / f for f, m in pairs)
        out["montecarlo_floor_pairs"] = pairs
        if shutil.which("valgrind"):
            irs = [_instructions(tmp, exe, ["8", str(n), *sizes], inputs) for n in (100, 300)]
            if None not in irs:
                out["kernel_instructions_per_run_step"] = (irs[1] - irs[0]) / (200 * 8)
        return out


def fold_loop(comp, gen, p, k, xa0, runs):
    """The path without kernels: one run per call of the compiled fold, wind by the compiled map."""
    from pvtol.studies.monte_carlo import run_seed

    t = DT * np.arange(STEPS)
    scale = gen.design["wind"]["scale"]
    for i in range(runs):
        comp.indices(CONTROLLER, STEPS, xa0, t, comp.wind(wind.uniforms(run_seed(3, i), STEPS), scale), p, p, k, DT)


def sweep_rate(runs, repeats):
    """runs/s of a sweep of ``runs`` runs on the local cluster (one worker per core) and of pvtol.montecarlo.

    The sweep: adrc, 8 points of the plant's m_p, runs/8 wind seeds each, the default block (runs per task,
    pvtol.studies.sweeps.spec.DEFAULT_BLOCK). Its rate is
    over the compute phase (first task submitted to last file written) and over the whole call (the
    cluster's start, the workers' imports and the summary included); montecarlo's is of the same number
    of runs of one point on every core, in this process. ``repeats`` sweeps are timed between
    ``repeats + 1`` montecarlo calls (mc, sweep, mc, sweep, ..., mc), and each sweep's ratio is to the mean
    of the montecarlo rates just before and after it: a drift of the machine's speed over the pair cancels
    to first order. The ratio is the median of the sweeps' ratios; ``ratios`` lists them, in order.
    """
    from pvtol.studies.sweeps import sweep

    seeds = runs // 8
    spec = {
        "name": "bench",
        "controllers": [CONTROLLER],
        "seeds": seeds,
        "axes": {"m_p": {"vary": "plant", "range": [0.2, 0.55], "num": 8}},
    }
    compute, whole, mc = [], [], []

    def one_montecarlo():
        mc.append(runs / montecarlo(CONTROLLER, runs=runs, seed=0, progress=False).elapsed)

    one_montecarlo()
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            res = sweep(spec, Path(tmp) / "out", progress=False)
        compute.append(res.runs_per_s)
        whole.append(res.runs / res.elapsed)
        one_montecarlo()
    ratios = [s / ((a + b) / 2) for s, a, b in zip(compute, mc, mc[1:])]
    return {
        "runs_per_s": statistics.median(compute),
        "runs_per_s_with_start": statistics.median(whole),
        "montecarlo_runs_per_s": statistics.median(mc),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
    }


def timed_in_turn(kinds: dict, starts, threads: int, repeats: int) -> dict:
    """{kind: [seconds of each repeat]} of ``kinds`` ({name: fn(start)}) mapped over ``starts`` on ``threads``
    threads: each warmed once, then ``repeats`` rounds interleaved, each kind first in turn, so that a busy moment
    of the machine hits every kind."""
    from concurrent.futures import ThreadPoolExecutor

    times = {key: [] for key in kinds}
    with ThreadPoolExecutor(max_workers=threads) as pool:
        for fn in kinds.values():
            list(pool.map(fn, starts[:threads]))  # warm
        for r in range(repeats):
            order = list(kinds.items())
            for key, fn in order[r % len(order) :] + order[: r % len(order)]:
                t0 = time.perf_counter()
                list(pool.map(fn, starts))
                times[key].append(time.perf_counter() - t0)
    return times


def kernel_rates(comp, gen, p, k, xa0, runs, threads=2, chunk=16, repeats=3):
    """Runs/s of the per-batch kernel and of the per-run kernel (every row equal, then m_p apart) on the
    same uniform numbers, chunk runs a call on ``threads`` threads (drawing the wind's uniforms not timed),
    and ``lanes_over_batch``: the median over the repeats of the per-run kernel's rate (equal rows) over the
    per-batch one's in the same repeat, a ratio of one moment (as the other paired figures). Each repeat
    starts with another kind (batch, equal, apart; equal, apart, batch; ...), so that none always follows
    the same one; short repeats, many of them, so that a slow second of the machine moves one pair, not
    the median (two threads: 0.83-1.00 from one call of five repeats of 1024 runs to the next)."""

    from pvtol.engines.backend import initial_accumulator
    from pvtol.studies.monte_carlo import run_seed

    kern = comp.batch(CONTROLLER, "fast")
    t = DT * np.arange(STEPS)
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    u = np.stack([wind.uniforms(run_seed(3, i), STEPS) for i in range(runs)])
    acc0 = initial_accumulator(xa0, gen.controller(CONTROLLER)["state_names"])
    rows = [np.tile(a, (runs, 1)) for a in (acc0, p, p, k)]
    apart = [r.copy() for r in rows]
    apart[1][:, gen.parameter_names().index("m_p")] = np.linspace(0.25, 0.35, runs)
    starts = range(0, runs, chunk)

    def batch(s):
        kern.run(acc0, t, u[s : s + chunk], p, p, k, DT, scale)

    def lanes(s, r):
        kern.run_lanes(
            *(a[s : s + chunk] for a in r[:1]), t, u[s : s + chunk], *(a[s : s + chunk] for a in r[1:]), DT, scale
        )

    kinds = {"batch": batch, "lanes_equal": lambda s: lanes(s, rows), "lanes_apart": lambda s: lanes(s, apart)}
    times = timed_in_turn(kinds, starts, threads, repeats)
    rates = {key: runs / statistics.median(v) for key, v in times.items()}
    rates["lanes_over_batch_pairs"] = [b / e for b, e in zip(times["batch"], times["lanes_equal"])]
    rates["lanes_over_batch"] = statistics.median(rates["lanes_over_batch_pairs"])
    return rates


#: the flight computer of the sampled kernel's figure: 100 Hz (a sample every RK4 step at DT, the most work per
#: step), the command acting at once, noise on every measured channel (m, m, rad, rad), a 30 ms lag on both
#: motors, thrust and torque limits
SAMPLED_BENCH = {
    "sample_period": DT,
    "delay": 0.0,
    "noise": {"x_v": 0.002, "y_v": 0.002, "alpha": 0.002, "theta": 0.003},
    "actuator_lag": 0.03,
    "limits": {"u1_max": 30.0, "u2_max": 2.0},
}


#: the flight computers of the studies (docs/vehicle.md): the plant at dt = 1 ms, the controller at these rates
STUDY_RATES_HZ = (100, 200, 500)
STUDY_DT = 0.001


#: the flight computer of the controller choices' figure: a sample every RK4 step, the noise of SAMPLED_BENCH,
#: 20 ms motors and a 10 N m torque limit, where the paper's loop and the one with every choice both fly the 30 s
#: from rest (theta0 = 0: 0 of 32 runs diverge either way; from theta0 = 0.1, or with SAMPLED_BENCH's 2 N m,
#: every run of both falls, and a fallen run's arithmetic is no measure of the kernel's)
CHOICE_BENCH = {
    "sample_period": DT,
    "noise": SAMPLED_BENCH["noise"],
    "actuator_lag": 0.02,
    "limits": {"u2_max": 10.0},
}
#: the controller's choices of issue 32 all on, as the flight code's bench has them (bench/flight.py)
EVERY_CHOICE = flight.EVERY_CHOICE


def sampled_choice_rates(gen, p, k, runs, threads=2, chunk=16, repeats=9, controller=CONTROLLER):
    """Runs/s of the sampled loop's Monte Carlo kernel with the paper's choices and with EVERY_CHOICE on (the
    CHOICE_BENCH flight computer, a sample every RK4 step, from rest), timed in turn; ``ratio``: the median over
    the repeats of every-choice runs/s over the paper's in the same repeat (issue 32: >= 0.9)."""

    from pvtol.core import implementation
    from pvtol.engines.backend import initial_accumulator, sampled_state_names
    from pvtol.engines.batch import SampledBatchKernel
    from pvtol.studies.simulation import sampled_initial_state

    info = gen.controller(controller)
    t = DT * np.arange(STEPS)
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    hold = wind.hold(gen, DT)
    samp = SampledBatchKernel(gen, controller, "fast")
    from pvtol.studies.simulation import initial_state

    rest = initial_state(gen, controller, 0.0)
    acc = initial_accumulator(sampled_initial_state(gen, controller, rest), sampled_state_names(info))
    starts = range(0, runs, chunk)
    kinds = {}
    for key, extra in (("paper", {}), ("every_choice", EVERY_CHOICE)):
        impl = implementation.resolve(gen.design, keywords={**CHOICE_BENCH, **extra}, dt=DT)
        kq = np.concatenate([k, implementation.q_vector(gen, controller, p, k, impl)])
        rows = [np.tile(a, (runs, 1)) for a in (acc, p, p, kq)]

        def run(s, rows=rows, impl=impl):
            e = min(s + chunk, runs)
            samp.run(3, range(s, e), rows[0][s:e], t, *(a[s:e] for a in rows[1:]), DT, impl, scale, hold)

        kinds[key] = run
    times = timed_in_turn(kinds, starts, threads, repeats)
    out = {key: runs / statistics.median(v) for key, v in times.items()}
    out["ratios"] = [a / b for a, b in zip(times["paper"], times["every_choice"])]
    out["ratio"] = statistics.median(out["ratios"])
    return out


def sampled_kernel_rates(
    gen, p, k, xa0, runs, threads=2, chunk=16, repeats=9, controller=CONTROLLER, dt=DT, sample_period=DT
):
    """Runs/s of the sampled loop's Monte Carlo kernel (``SAMPLED_BENCH`` at ``sample_period``: noise and actuator
    lag, the wind and the noise drawn in C, k and q per lane) and of the continuous loop's seeded kernel (what
    ``montecarlo`` runs) on the same runs, STEPS steps of ``dt``, ``chunk`` runs a call on ``threads`` threads,
    timed in turn (each first in every other repeat); ``ratio``: the median over the repeats of the sampled
    kernel's runs/s over the continuous one's in the same repeat (issue 24: >= 0.9 at a sample every step)."""

    from pvtol.core import implementation
    from pvtol.engines.backend import initial_accumulator, sampled_state_names
    from pvtol.engines.batch import BatchKernel, SampledBatchKernel
    from pvtol.studies.simulation import sampled_initial_state

    info = gen.controller(controller)
    impl = implementation.resolve(gen.design, keywords={**SAMPLED_BENCH, "sample_period": sample_period}, dt=dt)
    t = dt * np.arange(STEPS)
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    hold = wind.hold(gen, dt)
    cont = BatchKernel(gen, controller, "fast")
    samp = SampledBatchKernel(gen, controller, "fast")
    acc_c = initial_accumulator(xa0, info["state_names"])
    acc_s = initial_accumulator(sampled_initial_state(gen, controller, xa0), sampled_state_names(info))
    kq = np.concatenate([k, implementation.q_vector(gen, controller, p, k, impl)])
    rows = [np.tile(a, (runs, 1)) for a in (acc_s, p, p, kq)]
    starts = range(0, runs, chunk)

    def continuous(s):
        cont.run_seeded(3, s, min(chunk, runs - s), acc_c, t, p, p, k, dt, scale, hold)

    def sampled(s):
        e = min(s + chunk, runs)
        samp.run(3, range(s, e), *(a[s:e] for a in rows[:1]), t, *(a[s:e] for a in rows[1:]), dt, impl, scale, hold)

    kinds = {"continuous": continuous, "sampled": sampled}
    times = timed_in_turn(kinds, starts, threads, repeats)
    out = {key: runs / statistics.median(v) for key, v in times.items()}
    out["ratios"] = [c / s for c, s in zip(times["continuous"], times["sampled"])]
    out["ratio"] = statistics.median(out["ratios"])
    out["math"] = samp.math
    return out


def run_overhead(math="fast", runs=480, numpy_path=False):
    """Per run of a 1-thread Monte Carlo: wall time, time in the kernel's C call, and the rest (outside the kernel).

    ``numpy_path``: the uniform numbers drawn by numpy in Python and passed in (the path before the kernels drew
    them), for comparison.
    """
    from pvtol.engines.batch import BatchKernel

    gen = pvtol.default_generated()
    p = gen.default_parameters()  # p_model = p: the kernel of the loop designed on the plant runs the batches
    kern = compiled_backend(gen).batch(CONTROLLER, math).kernel_for(p, p)
    attr = "_f" if numpy_path else "_seeded"
    call, inside = getattr(kern, attr), [0.0]

    def timed(*args):
        t0 = time.perf_counter()
        status = call(*args)
        inside[0] += time.perf_counter() - t0
        return status

    seeded = BatchKernel.seeded
    try:
        if numpy_path:
            BatchKernel.seeded = property(lambda self: False)
        montecarlo(CONTROLLER, runs=16, seed=3, threads=1, progress=False, math=math)  # warm
        setattr(kern, attr, timed)
        inside[0] = 0.0
        r = montecarlo(CONTROLLER, runs=runs, seed=3, threads=1, progress=False, math=math)
    finally:
        setattr(kern, attr, call)
        BatchKernel.seeded = seeded
    return {
        "wall_us": r.elapsed / runs * 1e6,
        "kernel_us": inside[0] / runs * 1e6,
        "outside_us": (r.elapsed - inside[0]) / runs * 1e6,
    }


def map_rates(reps) -> dict:
    """The linear maps' points/s: 100 x 100 (m_p, l_p) continuous maps and 100 x 100 maps of the sampled loop.

    Every core (pvtol.studies.sampled_analysis.threads); one untimed call first builds the CasADi maps.
    """
    fig = {}
    grid = {"m_p": np.linspace(0.05, 2.0, 100), "l_p": np.linspace(0.1, 1.5, 100)}
    for vary in ("both", "plant"):
        pvtol.stability_map(CONTROLLER, grid, vary=vary, crossings=False)
        sec = median_time(lambda vary=vary: pvtol.stability_map(CONTROLLER, grid, vary=vary, crossings=False), reps)
        fig[f"stability_map_points_per_s_{vary}"] = 1e4 / sec
        print(
            f"stability map 100 x 100 (m_p, l_p), vary = {vary}: {1e4 / sec:.0f} points/s "
            f"(vary = plant solves a Newton equilibrium at every point)"
        )
    sampled = {"sample_period": np.linspace(0.001, 0.05, 100), "omega_n_alpha": np.linspace(5.0, 40.0, 100)}
    for method, key in (("forward-euler", "sampled"), ("zoh", "sampled_zoh")):
        pvtol.stability_map(CONTROLLER, sampled, discretization=method, crossings=False)
        sec = median_time(
            lambda method=method: pvtol.stability_map(CONTROLLER, sampled, discretization=method, crossings=False), reps
        )
        fig[f"stability_map_points_per_s_{key}"] = 1e4 / sec
        print(f"map of the sampled loop 100 x 100 (sample_period, omega_n_alpha), {method}: {1e4 / sec:.0f} points/s")
    return fig


def _cpu_mhz():
    try:
        vals = [float(ln.split(":")[1]) for ln in open("/proc/cpuinfo") if ln.startswith("cpu MHz")]
        return statistics.median(vals) if vals else None
    except OSError:
        return None


def memory_run(runs):
    """Peak resident memory (MiB) of a Monte Carlo batch in a fresh process."""
    code = (
        "import resource, pvtol.studies.monte_carlo as m\n"
        f"r = m.montecarlo('{CONTROLLER}', runs={runs}, seed=7, progress=False)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, r.elapsed, r.summary['diverged'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    mib, elapsed, diverged = out.stdout.split()
    return float(mib), float(elapsed), int(diverged)


def tuning_figures(quick):
    """pvtol tune: one objective (8 seeds x 3000 steps), its gradient, central differences, a whole box tune."""
    from pvtol.studies.monte_carlo import run_seed
    from pvtol.studies.tuning import decision_gains, tune
    from pvtol.studies.tuning.objective import RunSet, weight_vector

    gen = pvtol.default_generated()
    comp = compiled_backend(gen)
    scale = gen.design["wind"]["scale"]
    winds = [wind.held(comp.wind(wind.uniforms(run_seed(2022, i), STEPS), scale), STEPS, 1) for i in range(8)]
    rs = RunSet(
        gen,
        CONTROLLER,
        [gen.default_parameters()],
        gen.default_parameters(),
        winds,
        initial_state(gen, CONTROLLER, 0.1),
        DT,
        weight_vector(gen, CONTROLLER),
        threads=1,
    )
    k = pvtol.default_gains(CONTROLLER)
    names = gen.controller(CONTROLLER)["gain_names"]
    idx = [names.index(n) for n in decision_gains(gen, CONTROLLER)]

    def central():
        for i in idx:
            for sgn in (1, -1):
                kk = k.copy()
                kk[i] += sgn * 1e-5 * abs(k[i])
                rs.evaluate(kk)

    reps = 3 if quick else 7
    # each ratio of quantities timed in turn, the median of the pairs' ratios (as the other ratios here): the
    # machine's speed moves between two medians taken apart
    objective_s, gradient_s, over_objective = paired_times(lambda: rs.evaluate(k), lambda: rs.evaluate(k, True), reps)
    _, central_s, over_gradient = paired_times(lambda: rs.evaluate(k, True), central, 3)
    f = {
        "tune_objective_s": objective_s,
        "tune_gradient_s": gradient_s,
        "tune_central_differences_s": central_s,
        "tune_gradient_over_objective": over_objective,
        "tune_central_differences_over_gradient": over_gradient,
    }
    print(
        f"\npvtol tune, {CONTROLLER}, 8 seeds x {STEPS} steps, {len(idx)} gains (1 thread), timed in turn: "
        f"objective {f['tune_objective_s'] * 1e3:.1f} ms, reverse-mode gradient {f['tune_gradient_s'] * 1e3:.1f} ms "
        f"({f['tune_gradient_over_objective']:.1f}x the objective, the median of the pairs' ratios), "
        f"central differences {f['tune_central_differences_s'] * 1e3:.0f} ms "
        f"({f['tune_central_differences_over_gradient']:.1f}x the gradient)"
    )
    if not quick:
        t0 = time.perf_counter()
        r = tune(CONTROLLER, box={"m_p": (0.15, 0.6), "l_p": (0.35, 0.75)}, progress=False)
        f["tune_box_s"] = time.perf_counter() - t0
        f["tune_box_sigma_achieved"] = r.sigma_achieved
        print(
            f"whole `pvtol tune --controller {CONTROLLER}` over m_p in [0.15, 0.6], l_p in [0.35, 0.75] (with the "
            f"1000-run held-out check): {f['tune_box_s']:.0f} s; sigma reached "
            f"{r.sigma_achieved:.3f}"
        )
    return f


def machine_info():
    """The machine and software a run's figures depend on (the page's machine table)."""
    import casadi
    import scipy

    try:
        from threadpoolctl import threadpool_info

        blas = [
            f"{Path(i['filepath']).parent.name}: {i.get('architecture', '?')}, {i.get('num_threads', '?')} "
            f"threads (OpenBLAS {i.get('version', '?')})"
            for i in threadpool_info()
            if i.get("internal_api") == "openblas"
        ]
        openblas = "; ".join(blas) or "none loaded"
    except ImportError:
        openblas = "unknown (threadpoolctl is not installed)"
    if os.environ.get("OPENBLAS_CORETYPE"):
        openblas += f", OPENBLAS_CORETYPE={os.environ['OPENBLAS_CORETYPE']}"
    cc = os.environ.get("PVTOL_CC") or os.environ.get("CC") or "cc"
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=True).stdout
        compiler = f"{cc}: {version.splitlines()[0]}" if version.strip() else cc
    except (OSError, subprocess.CalledProcessError):
        compiler = f"{cc}: not found"
    from pvtol.engines.toolchain import _machine, cflags

    return {
        "cpu": _machine(),
        "cores": os.cpu_count(),
        "load": f"{os.getloadavg()[0]:.1f}",
        "openblas": openblas,
        "compiler": compiler,
        "cflags": " ".join(f for f in cflags() if f not in ("-fPIC", "-shared")),
        "python": platform.python_version(),
        "packages": f"numpy {np.__version__}, scipy {scipy.__version__}, casadi {casadi.__version__}",
        "platform": f"{platform.system()} {platform.release()}",
    }


def finish(fig, args, page=True):
    """Evaluate the targets on the run's figures, write the figures (JSON) and the page, print the targets
    table; the exit status: 1 with --strict when a target is missed, else 0."""
    if "load" in fig.get("machine", {}):
        fig["machine"]["load"] += f" / {os.getloadavg()[0]:.1f}"
    results = targets.evaluate(fig)
    fig["targets"] = targets.results_json(results)
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(fig, indent=2) + "\n")
    print(f"\nfigures written to {out}")
    if page:
        text = targets.render_page(
            fig, results, date=datetime.date.today().isoformat(), mode="quick" if args.quick else "full"
        )
        page_path = Path(args.out)
        page_path.parent.mkdir(parents=True, exist_ok=True)
        page_path.write_text(text)
        print(f"page written to {page_path}")
    else:
        results = [r for r in results if r.met is not None]
    print("\ntargets:\n" + targets.targets_text(results))
    return 1 if args.strict and any(r.met is False for r in results) else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        default=str(ROOT / "docs" / "performance.md"),
        metavar="PAGE",
        help="the page written from this run (default docs/performance.md)",
    )
    ap.add_argument(
        "--json",
        default=str(ROOT / "results" / "bench.json"),
        metavar="FILE",
        help="every figure of the run as JSON (default results/bench.json; --tuning: bench_tuning.json beside it)",
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="fewer repeats, smaller batches, no whole tune: every target's machinery, not its conditions",
    )
    ap.add_argument("--suite", action="store_true", help="also time `make derive` and the whole test suite")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a target is missed")
    ap.add_argument("--tuning", action="store_true", help="only the figures of pvtol tune (no page)")
    args = ap.parse_args(argv)
    if args.tuning:
        fig = tuning_figures(args.quick)
        args.json = str(Path(args.json).with_name("bench_tuning.json"))
        return finish(fig, args, page=False)
    reps = 3 if args.quick else 5
    gen, p, k, xa0, t, d = setup()
    vm = VirtualMachine(gen)
    comp = compiled_backend(gen)
    fig = {"machine": machine_info()}
    rows = []

    def add(key, label, seconds, note=""):
        fig[key] = seconds
        rows.append((label, seconds, note))

    add(
        "naive_loop_s",
        "Python loop over plant/observer/controller functions (VM)",
        median_time(lambda: naive_loop(gen, p, k, xa0, t, d), 1 if args.quick else 3),
    )
    add(
        "step_loop_s",
        "Python loop over the single RK4 step function (VM)",
        median_time(lambda: step_loop(vm, p, k, xa0, t, d), reps),
    )
    add(
        "vm_horizon_s",
        "horizon function (mapaccum chunks) in the CasADi VM",
        median_time(lambda: vm.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), reps),
    )
    add(
        "numpy_reference_s",
        "plain numpy reference loop (generated numpy code)",
        median_time(
            lambda: reference_loop.trajectory(gen, CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), 1 if args.quick else 3
        ),
    )
    sol = solve_ivp_run(gen, p, k, xa0)
    add(
        "solve_ivp_s",
        "scipy solve_ivp RK45 (rtol 1e-6, no wind), VM right-hand side",
        median_time(lambda: solve_ivp_run(gen, p, k, xa0), 1 if args.quick else 3),
        f"{sol.nfev} evaluations",
    )
    add(
        "compiled_external_s",
        "compiled horizon through casadi.external (per-call conversion)",
        median_time(lambda: external_loop(comp, p, k, xa0, t, d), 20),
    )
    add(
        "compiled_horizon_s",
        "compiled horizon, preallocated buffers (trajectory only)",
        median_time(lambda: comp.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), 50),
    )
    add(
        "compiled_simulate_s",
        "pvtol.simulate, compiled (all trajectories, signals, indices)",
        median_time(lambda: pvtol.simulate(CONTROLLER, wind_seed=1, backend=comp), 50),
    )
    fig["speedup_over_numpy_reference"] = fig["numpy_reference_s"] / fig["compiled_simulate_s"]
    fig["speedup_over_naive_loop"] = fig["naive_loop_s"] / fig["compiled_simulate_s"]

    n_mc = 1000 if args.quick else 4000

    def rate(threads, math="fast", repeats=3):
        montecarlo(CONTROLLER, runs=16, seed=3, threads=threads, progress=False, math=math)  # compiled, warm
        return statistics.median(
            n_mc / montecarlo(CONTROLLER, runs=n_mc, seed=3, threads=threads, progress=False, math=math).elapsed
            for _ in range(repeats)
        )

    montecarlo(CONTROLLER, runs=16, seed=3, threads=1, progress=False)  # compiled, warm
    threads_pairs = [(rate(1, repeats=1), rate(2, repeats=1)) for _ in range(3)]  # in turn: the speed-up of a moment
    mc1, mc2 = (statistics.median(r[i] for r in threads_pairs) for i in (0, 1))
    mc_speedup = statistics.median(b / a for a, b in threads_pairs)
    mc_exact = rate(2, "exact")
    n_fold = 100 if args.quick else 300
    fold = n_fold / median_time(lambda: fold_loop(comp, gen, p, k, xa0, n_fold), 3)
    fig["montecarlo_runs_per_s_1_thread"] = mc1
    fig["montecarlo_runs_per_s_2_threads"] = mc2
    fig["montecarlo_thread_speedup"] = mc_speedup
    fig["montecarlo_exact_runs_per_s_2_threads"] = mc_exact
    fig["fold_one_run_per_call_runs_per_s_1_thread"] = fold
    kr = kernel_rates(comp, gen, p, k, xa0, 256 if args.quick else 512, repeats=2 * reps + 5)
    fig["kernel_batch_runs_per_s_2_threads"] = kr["batch"]
    fig["kernel_lanes_equal_runs_per_s_2_threads"] = kr["lanes_equal"]
    fig["kernel_lanes_apart_runs_per_s_2_threads"] = kr["lanes_apart"]
    fig["kernel_lanes_over_batch"] = kr["lanes_over_batch"]
    fig["kernel_lanes_over_batch_pairs"] = kr["lanes_over_batch_pairs"]
    # the same on one thread (no target: what the kernels cost apart from the two cores' sharing)
    kr1 = kernel_rates(comp, gen, p, k, xa0, 128 if args.quick else 256, threads=1, repeats=2 * reps + 5)
    fig["kernel_lanes_over_batch_1_thread"] = kr1["lanes_over_batch"]
    sk = sampled_kernel_rates(gen, p, k, xa0, 256 if args.quick else 512, repeats=2 * reps + 5)
    fig["sampled_kernel_runs_per_s_2_threads"] = sk["sampled"]
    fig["sampled_kernel_continuous_runs_per_s_2_threads"] = sk["continuous"]
    fig["sampled_kernel_over_continuous"] = sk["ratio"]
    fig["sampled_kernel_over_continuous_pairs"] = sk["ratios"]
    sc = sampled_choice_rates(gen, p, k, 256 if args.quick else 512, repeats=2 * reps + 5)
    fig["sampled_kernel_every_choice_runs_per_s_2_threads"] = sc["every_choice"]
    fig["sampled_kernel_paper_choices_runs_per_s_2_threads"] = sc["paper"]
    fig["sampled_kernel_every_choice_over_paper"] = sc["ratio"]
    # the same at the studies' flight computers (no target): a sample every dt / T_s steps, the noise with it
    fig["sampled_kernel_over_continuous_at_rates"] = {
        str(hz): sampled_kernel_rates(
            gen, p, k, xa0, 256 if args.quick else 512, repeats=reps + 3, dt=STUDY_DT, sample_period=1.0 / hz
        )["ratio"]
        for hz in STUDY_RATES_HZ
    }
    robust = {"m_p": ("uniform", 0.2, 0.4), "l_p": ("normal", 0.5, 0.05)}
    montecarlo(CONTROLLER, runs=16, seed=3, threads=2, progress=False, parameters=robust)  # warm
    pairs = [
        (
            n_mc / montecarlo(CONTROLLER, runs=n_mc, seed=3, threads=2, progress=False).elapsed,
            n_mc / montecarlo(CONTROLLER, runs=n_mc, seed=3, threads=2, progress=False, parameters=robust).elapsed,
        )
        for _ in range(3)
    ]  # interleaved with plain ones, for the ratio on a shared machine
    mc_robust = statistics.median(r for _, r in pairs)
    robust_ratio = statistics.median(r / q for q, r in pairs)
    fig["montecarlo_robust_runs_per_s_2_threads"] = mc_robust
    fig["montecarlo_robust_over_plain"] = robust_ratio

    n_sweep = 20_000 if args.quick else 40_000
    swr = sweep_rate(n_sweep, 1 if args.quick else 7)
    fig["sweep_runs"] = n_sweep
    fig["sweep_runs_per_s"] = sw = swr["runs_per_s"]
    fig["sweep_runs_per_s_with_start"] = sw_whole = swr["runs_per_s_with_start"]
    fig["sweep_montecarlo_runs_per_s"] = sw_mc = swr["montecarlo_runs_per_s"]
    fig["sweep_ratio"] = sw_ratio = swr["ratio"]
    fig["sweep_ratios"] = swr["ratios"]
    traj_s, sim_s, sim_ratio = paired_times(
        lambda: comp.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT),
        lambda: pvtol.simulate(CONTROLLER, wind_seed=1, backend=comp),
        100,
    )
    fig["simulate_over_trajectory"] = {
        "trajectory_s": traj_s,
        "simulate_s": sim_s,
        "ratio": sim_ratio,
        "ratio_of_medians": sim_s / traj_s,
    }
    n_ov = 160 if args.quick else 480

    def median_run(**kw):  # the repeat of median time outside the kernel
        return sorted((run_overhead(runs=n_ov, **kw) for _ in range(3)), key=lambda o: o["outside_us"])[1]

    over = {"seeded": median_run(), "numpy": median_run(numpy_path=True)}
    fig["montecarlo_per_run_us_1_thread"] = over

    ic = instruction_count(gen)
    fig.update(ic)
    kc = kernel_count(gen, n_mc, 3 if args.quick else 7)
    fig.update(kc)

    fl = flight.cost()  # the exported flight code (issue 25): bench/flight.py
    fig["flight"] = fl
    dbl, sgl, m4 = fl["double"], fl["single"], fl["cortex_m4f"]
    print(
        f"exported {flight.CONTROLLER} step (C harness, {fl['samples']} recorded samples a pass): "
        f"{dbl['step_ns']:.0f} ns double, {sgl['step_ns']:.0f} ns single (medians); "
        f"{fl['operations']['step']['total']} operations; stack of step / init {dbl['stack']['step']} / "
        f"{dbl['stack']['init']} B; text {dbl['text']} B; state {dbl['structs']['state']} B of "
        f"{dbl['structs']['controller']} B"
        + (f"; Cortex-M4F text {m4['text']} B, stack {m4['stack']['step']} B" if m4 else "; no Cortex-M4F toolchain")
    )

    big = 10_000 if args.quick else 100_000
    mib, el, div = memory_run(big)
    small_mib, _, _ = memory_run(1000)
    fig["montecarlo_peak_mib"] = {str(big): mib, "1000": small_mib}
    fig["montecarlo_big_runs_per_s"] = big / el

    # --- report ---------------------------------------------------------------
    base = fig["compiled_simulate_s"]
    print(
        f"One 30 s run of {CONTROLLER} ({STEPS} RK4 steps, dt = {DT} s) on {fig['machine']['cpu']}, "
        f"{fig['machine']['cores']} cores; medians"
    )
    print(f"{'path':<72} {'time':>11} {'x compiled':>11}")
    for label, sec, note in rows:
        print(f"{label:<72} {sec * 1e3:>8.2f} ms {sec / base:>10.1f}x  {note}")
    print(f"\ncompiled simulate vs numpy reference: {fig['speedup_over_numpy_reference']:.0f}x")
    print(f"compiled simulate vs naive loop:      {fig['speedup_over_naive_loop']:.0f}x")
    print(
        f"Monte Carlo (indices only, kernel, fast math): {mc1:.0f} runs/s on 1 thread, {mc2:.0f} runs/s on 2 threads "
        f"({mc_speedup:.2f}x, 1 and 2 threads timed in turn)"
    )
    print(
        f"Monte Carlo, exact kernel (bit for bit simulate): {mc_exact:.0f} runs/s on 2 threads; "
        f"compiled fold one run per call: {fold:.0f} runs/s on 1 thread"
    )
    print(
        f"Sweep of {n_sweep} runs on the local cluster ({os.cpu_count()} workers): {sw:.0f} runs/s computing, "
        f"{sw_whole:.0f} runs/s with the cluster's start; pvtol.montecarlo: {sw_mc:.0f} runs/s; "
        f"ratio {sw_ratio:.2f}, the median of the sweeps' ratios to the montecarlo calls before and after each "
        f"({', '.join(f'{r:.2f}' for r in fig['sweep_ratios'])})"
    )
    print(
        f"Monte Carlo kernels alone (2 threads, uniforms drawn beforehand): per-batch {kr['batch']:.0f} runs/s, "
        f"per-run with equal rows {kr['lanes_equal']:.0f} runs/s ({kr['lanes_over_batch']:.2f}x, the median of "
        f"the repeats' ratios, {min(kr['lanes_over_batch_pairs']):.2f}-{max(kr['lanes_over_batch_pairs']):.2f}"
        f"), per-run with m_p apart {kr['lanes_apart']:.0f} runs/s; on 1 thread "
        f"{fig['kernel_lanes_over_batch_1_thread']:.2f}x"
    )
    print(
        f"sampled loop's kernel (100 Hz, noise, lag, limits; 2 threads): {sk['sampled']:.0f} runs/s, the "
        f"continuous loop's seeded kernel {sk['continuous']:.0f} runs/s; {sk['ratio']:.2f}x, the median of the "
        f"repeats' ratios ({min(sk['ratios']):.2f}-{max(sk['ratios']):.2f}); at dt = {STUDY_DT} s and "
        + ", ".join(f"{hz} Hz {r:.2f}x" for hz, r in fig["sampled_kernel_over_continuous_at_rates"].items())
    )
    print(
        f"robust Monte Carlo (m_p uniform, l_p normal, per-run kernel): {mc_robust:.0f} runs/s on 2 threads "
        f"({robust_ratio:.2f}x the plain one, measured alternately)"
    )
    sd, npy = over["seeded"], over["numpy"]
    print(
        f"Monte Carlo per run, 1 thread, fast: {sd['outside_us']:.1f} us outside the kernel, "
        f"{sd['kernel_us']:.0f} us in it (the wind's uniform numbers drawn there), {sd['wall_us']:.0f} us in all; "
        f"numbers drawn by numpy and passed in: {npy['outside_us']:.1f} us outside, {npy['kernel_us']:.0f} us in it"
    )
    so = fig["simulate_over_trajectory"]
    print(
        f"pvtol.simulate vs the bare compiled trajectory, timed in turn: medians {so['simulate_s'] * 1e3:.2f} ms / "
        f"{so['trajectory_s'] * 1e3:.2f} ms ({so['ratio_of_medians']:.2f}x); median of the pairs' ratios "
        f"{so['ratio']:.2f}x"
    )
    if "c_step_us" in ic:
        print(
            f"one RK4 step in C (one run, CasADi's C): {ic['c_step_us']:.3f} us"
            + (
                f", {ic['instructions_per_step']:.0f} instructions (IPC {ic.get('ipc', float('nan')):.2f})"
                if "instructions_per_step" in ic
                else ""
            )
        )
    if "kernel_run_step_us" in kc:
        print(
            f"Monte Carlo kernel per run and step: {kc['kernel_run_step_us']:.3f} us"
            + (
                f", {kc['kernel_instructions_per_run_step']:.0f} instructions"
                if "kernel_instructions_per_run_step" in kc
                else ""
            )
            + f"; compute floor (the kernel alone in C on all {os.cpu_count()} cores at once) "
            + f"{fig['montecarlo_floor_runs_per_s']:.0f} runs/s; fast Monte Carlo at "
            + f"{fig['montecarlo_floor_share']:.0%} of it, timed in turn"
        )
    print(f"peak memory: {mib:.0f} MiB for {big} runs, {small_mib:.0f} MiB for 1000 runs")
    fig.update(map_rates(reps))
    # not a speed figure, but what every comparison of the controllers rests on (their rankings across dt)
    from pvtol.studies.convergence import dt_convergence, format_table, rankings

    conv = dt_convergence()
    fig["dt_convergence"] = conv
    fig["dt_rankings"] = [{**r, "orders": {str(k): v for k, v in r["orders"].items()}} for r in rankings(conv)]
    fig["dt_convergence_table"] = format_table(conv)
    print("\nIndices against the RK4 step (the wind a zero-order hold at its own period):")
    print(fig["dt_convergence_table"])
    fig.update(tuning_figures(args.quick))
    if args.suite:
        with tempfile.TemporaryDirectory() as tmp:
            derive_times = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run(
                    [sys.executable, "-m", "derive", "--out", str(Path(tmp) / "g")],
                    cwd=ROOT,
                    check=True,
                    capture_output=True,
                )
                derive_times.append(time.perf_counter() - t0)
        fig["derive_s"] = statistics.median(derive_times)
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider"],
            cwd=ROOT,
            capture_output=True,
            text=True,
        )
        fig["test_suite_s"] = time.perf_counter() - t0
        fig["test_suite_result"] = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-500:]
        fig["test_suite_failed"] = [ln for ln in proc.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
        fig["test_suite_failures"] = max(len(fig["test_suite_failed"]), int(proc.returncode != 0))
        for ln in fig["test_suite_failed"]:
            print(ln)
        print(
            f"make derive: {fig['derive_s']:.1f} s; test suite: {fig['test_suite_s']:.0f} s: {fig['test_suite_result']}"
        )
    return finish(fig, args)


if __name__ == "__main__":
    sys.exit(main())

"""make bench: every speed and memory figure of pvtol, side by side in one run on this machine.

Each figure is the median of repeated runs. Prints a table and writes the
figures as JSON (default results/bench.json).

  python bench/bench.py [--out FILE] [--quick] [--suite]

--quick   fewer repeats and a 10,000-run memory batch instead of 100,000
--suite   also time `make derive` and the whole test suite
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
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
from pvtol import reference_loop, wind  # noqa: E402
from pvtol.backend import VirtualMachine  # noqa: E402
from pvtol.compiled import compiled_backend  # noqa: E402
from pvtol.monte_carlo import montecarlo  # noqa: E402
from pvtol.simulation import initial_state  # noqa: E402

CONTROLLER = "adrc"
STEPS = 3000
DT = 0.01


def paired_times(fn_a, fn_b, repeats):
    """Medians of fn_a and fn_b called in turn: a ratio that a shared machine's changing load moves less."""
    a, b = [], []
    for _ in range(repeats):
        for fn, times in ((fn_a, a), (fn_b, b)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return statistics.median(a), statistics.median(b)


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
        X = np.array(f(x, t[None, c * C:(c + 1) * C], d[c * C:(c + 1) * C].T, p, p, k, DT))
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

    sol = solve_ivp(rhs, (0.0, STEPS * DT), xa0, method="RK45", rtol=1e-6, atol=1e-9,
                    t_eval=DT * np.arange(1, STEPS + 1))
    return sol


def _build_harness(tmp, harness, src, defines, libs):
    """Compile bench/<harness> with generated C ``src`` and the runtime's flags (no -fPIC, -shared)."""
    from pvtol.compiled import CFLAGS

    exe = Path(tmp) / Path(harness).stem
    flags = [f for f in CFLAGS if f not in ("-fPIC", "-shared")]
    subprocess.run([os.environ.get("CC", "cc"), *flags, *defines, str(ROOT / "bench" / harness), str(src),
                    "-o", str(exe), *libs], check=True)
    return exe


def _median_us(exe, args, inputs, repeats=5):
    """Median of the microseconds a harness prints first."""
    runs = [subprocess.run([str(exe), *args], input=inputs, capture_output=True, text=True, check=True)
            for _ in range(repeats)]
    return statistics.median(float(r.stdout.split()[0]) for r in runs)


def _instructions(tmp, exe, args, inputs):
    """Instructions executed by one harness run (callgrind's total); None if valgrind cannot run it.

    (valgrind stops with SIGILL on instructions it does not know, AVX-512 ones for instance, which -march=native
    may use.)
    """
    with tempfile.NamedTemporaryFile(dir=tmp, suffix=".cg") as cg:
        proc = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg.name}", str(exe), *args],
                              input=inputs, capture_output=True, text=True)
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


def kernel_count(gen):
    """The Monte Carlo kernel (fast build) per run and step: time in C and instructions (callgrind)."""
    info = gen.manifest["compiled"]["controllers"][CONTROLLER]["batch"]
    src = gen.path(info["source"])
    if shutil.which(os.environ.get("CC", "cc")) is None:
        return {"note": "no C compiler"}
    from pvtol.backend import initial_accumulator

    acc0 = initial_accumulator(initial_state(gen, CONTROLLER, 0.1), gen.controller(CONTROLLER)["state_names"])
    p, k = gen.default_parameters(), pvtol.default_gains(CONTROLLER)
    inputs = " ".join(repr(float(v)) for v in [*acc0, *p, *k, DT, *gen.design["wind"]["scale"]])
    sizes = [str(len(acc0)), str(len(p)), str(len(k))]
    with tempfile.TemporaryDirectory() as tmp:
        exe = _build_harness(tmp, "kernel_harness.c", src, ["-DPVTOL_FAST_MATH", f"-DKERNEL={info['kernel']}"],
                             ["-lmvec", "-lm"])
        out = {"kernel_run_step_us": _median_us(exe, ["64", str(STEPS), *sizes], inputs)}
        if shutil.which("valgrind"):
            irs = [_instructions(tmp, exe, ["8", str(n), *sizes], inputs) for n in (100, 300)]
            if None not in irs:
                out["kernel_instructions_per_run_step"] = (irs[1] - irs[0]) / (200 * 8)
        return out


def fold_loop(comp, gen, p, k, xa0, runs):
    """The path without kernels: one run per call of the compiled fold, wind by the compiled map."""
    from pvtol.monte_carlo import run_seed

    t = DT * np.arange(STEPS)
    scale = gen.design["wind"]["scale"]
    for i in range(runs):
        comp.indices(CONTROLLER, STEPS, xa0, t, comp.wind(wind.uniforms(run_seed(3, i), STEPS), scale), p, p, k, DT)


def run_overhead(math="fast", runs=480, numpy_path=False):
    """Per run of a 1-thread Monte Carlo: wall time, time in the kernel's C call, and the rest (outside the kernel).

    ``numpy_path``: the uniform numbers drawn by numpy in Python and passed in (the path before the kernels drew
    them), for comparison.
    """
    from pvtol.batch import BatchKernel

    kern = compiled_backend(pvtol.default_generated()).batch(CONTROLLER, math)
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
    return {"wall_us": r.elapsed / runs * 1e6, "kernel_us": inside[0] / runs * 1e6,
            "outside_us": (r.elapsed - inside[0]) / runs * 1e6}


def _cpu_mhz():
    try:
        vals = [float(ln.split(":")[1]) for ln in open("/proc/cpuinfo") if ln.startswith("cpu MHz")]
        return statistics.median(vals) if vals else None
    except OSError:
        return None


def memory_run(runs):
    """Peak resident memory (MiB) of a Monte Carlo batch in a fresh process."""
    code = (
        "import resource, pvtol.monte_carlo as m\n"
        f"r = m.montecarlo('{CONTROLLER}', runs={runs}, seed=7, progress=False)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, r.elapsed, r.summary['diverged'])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    mib, elapsed, diverged = out.stdout.split()
    return float(mib), float(elapsed), int(diverged)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "bench.json"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--suite", action="store_true")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else 5
    gen, p, k, xa0, t, d = setup()
    vm = VirtualMachine(gen)
    comp = compiled_backend(gen)
    fig = {"machine": {"cpu": pvtol.compiled._machine(), "cores": os.cpu_count(), "python": platform.python_version()}}
    rows = []

    def add(key, label, seconds, note=""):
        fig[key] = seconds
        rows.append((label, seconds, note))

    add("naive_loop_s", "Python loop over plant/observer/controller functions (VM)",
        median_time(lambda: naive_loop(gen, p, k, xa0, t, d), 1 if args.quick else 3))
    add("step_loop_s", "Python loop over the single RK4 step function (VM)",
        median_time(lambda: step_loop(vm, p, k, xa0, t, d), reps))
    add("vm_horizon_s", "horizon function (mapaccum chunks) in the CasADi VM",
        median_time(lambda: vm.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), reps))
    add("numpy_reference_s", "plain numpy reference loop (generated numpy code)",
        median_time(lambda: reference_loop.trajectory(gen, CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), 1 if args.quick else 3))
    sol = solve_ivp_run(gen, p, k, xa0)
    add("solve_ivp_s", "scipy solve_ivp RK45 (rtol 1e-6, no wind), VM right-hand side",
        median_time(lambda: solve_ivp_run(gen, p, k, xa0), 1 if args.quick else 3), f"{sol.nfev} evaluations")
    add("compiled_external_s", "compiled horizon through casadi.external (per-call conversion)",
        median_time(lambda: external_loop(comp, p, k, xa0, t, d), 20))
    add("compiled_horizon_s", "compiled horizon, preallocated buffers (trajectory only)",
        median_time(lambda: comp.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT), 50))
    add("compiled_simulate_s", "pvtol.simulate, compiled (all trajectories, signals, indices)",
        median_time(lambda: pvtol.simulate(CONTROLLER, wind_seed=1, backend=comp), 50))

    n_mc = 1000 if args.quick else 4000

    def rate(threads, math="fast"):
        montecarlo(CONTROLLER, runs=16, seed=3, threads=threads, progress=False, math=math)  # compiled, warm
        return statistics.median(
            n_mc / montecarlo(CONTROLLER, runs=n_mc, seed=3, threads=threads, progress=False, math=math).elapsed
            for _ in range(3))

    mc1, mc2, mc_exact = rate(1), rate(2), rate(2, "exact")
    n_fold = 100 if args.quick else 300
    fold = n_fold / median_time(lambda: fold_loop(comp, gen, p, k, xa0, n_fold), 3)
    fig["montecarlo_runs_per_s_1_thread"] = mc1
    fig["montecarlo_runs_per_s_2_threads"] = mc2
    fig["montecarlo_thread_speedup"] = mc2 / mc1
    fig["montecarlo_exact_runs_per_s_2_threads"] = mc_exact
    fig["fold_one_run_per_call_runs_per_s_1_thread"] = fold
    traj_s, sim_s = paired_times(lambda: comp.trajectory(CONTROLLER, STEPS, xa0, t, d, p, p, k, DT),
                                 lambda: pvtol.simulate(CONTROLLER, wind_seed=1, backend=comp), 100)
    fig["simulate_over_trajectory"] = {"trajectory_s": traj_s, "simulate_s": sim_s, "ratio": sim_s / traj_s}
    n_ov = 160 if args.quick else 480
    def median_run(**kw):  # the repeat of median time outside the kernel
        return sorted((run_overhead(runs=n_ov, **kw) for _ in range(3)), key=lambda o: o["outside_us"])[1]

    over = {"seeded": median_run(), "numpy": median_run(numpy_path=True)}
    fig["montecarlo_per_run_us_1_thread"] = over

    ic = instruction_count(gen)
    fig.update(ic)
    kc = kernel_count(gen)
    fig.update(kc)
    if "kernel_run_step_us" in kc:
        fig["montecarlo_floor_runs_per_s"] = (os.cpu_count() or 1) / (STEPS * kc["kernel_run_step_us"] * 1e-6)

    big = 10_000 if args.quick else 100_000
    mib, el, div = memory_run(big)
    small_mib, _, _ = memory_run(1000)
    fig["montecarlo_peak_mib"] = {str(big): mib, "1000": small_mib}
    fig["montecarlo_big_runs_per_s"] = big / el

    # --- report ---------------------------------------------------------------
    base = fig["compiled_simulate_s"]
    print(f"One 30 s run of {CONTROLLER} ({STEPS} RK4 steps, dt = {DT} s) on {fig['machine']['cpu']}, "
          f"{fig['machine']['cores']} cores; medians")
    print(f"{'path':<72} {'time':>11} {'x compiled':>11}")
    for label, sec, note in rows:
        print(f"{label:<72} {sec * 1e3:>8.2f} ms {sec / base:>10.1f}x  {note}")
    print(f"\ncompiled simulate vs numpy reference: {fig['numpy_reference_s'] / base:.0f}x (target >= 200x)")
    print(f"compiled simulate vs naive loop:      {fig['naive_loop_s'] / base:.0f}x (target >= 1000x)")
    print(f"Monte Carlo (indices only, kernel, fast math): {mc1:.0f} runs/s on 1 thread, {mc2:.0f} runs/s on 2 threads "
          f"({mc2 / mc1:.2f}x; target >= 2500 runs/s and >= 1.6x)")
    print(f"Monte Carlo, exact kernel (bit for bit simulate): {mc_exact:.0f} runs/s on 2 threads (target >= 1900); "
          f"compiled fold one run per call: {fold:.0f} runs/s on 1 thread")
    sd, npy = over["seeded"], over["numpy"]
    print(f"Monte Carlo per run, 1 thread, fast: {sd['outside_us']:.1f} us outside the kernel (target < 10 us), "
          f"{sd['kernel_us']:.0f} us in it (the wind's uniform numbers drawn there), {sd['wall_us']:.0f} us in all; "
          f"numbers drawn by numpy and passed in: {npy['outside_us']:.1f} us outside, {npy['kernel_us']:.0f} us in it")
    so = fig["simulate_over_trajectory"]
    print(f"pvtol.simulate vs the bare compiled trajectory, timed in turn: {so['simulate_s'] * 1e3:.2f} ms / "
          f"{so['trajectory_s'] * 1e3:.2f} ms = {so['ratio']:.2f}x (target <= 1.3x)")
    if "c_step_us" in ic:
        print(f"one RK4 step in C (one run, CasADi's C): {ic['c_step_us']:.3f} us"
              + (f", {ic['instructions_per_step']:.0f} instructions (IPC {ic.get('ipc', float('nan')):.2f})"
                 if "instructions_per_step" in ic else ""))
    if "kernel_run_step_us" in kc:
        print(f"Monte Carlo kernel per run and step: {kc['kernel_run_step_us']:.3f} us"
              + (f", {kc['kernel_instructions_per_run_step']:.0f} instructions"
                 if "kernel_instructions_per_run_step" in kc else "")
              + f"; compute floor {fig['montecarlo_floor_runs_per_s']:.0f} runs/s on {os.cpu_count()} cores"
              + f" (fast Monte Carlo at {mc2 / fig['montecarlo_floor_runs_per_s']:.0%} of it; target >= 90%)")
    print(f"peak memory: {mib:.0f} MiB for {big} runs, {small_mib:.0f} MiB for 1000 runs (target < 1024 MiB)")
    # not a speed figure, but what every comparison of the README rests on
    from pvtol.convergence import dt_convergence, format_table, rankings
    conv = dt_convergence()
    fig["dt_convergence"] = conv
    fig["dt_rankings"] = [{**r, "orders": {str(k): v for k, v in r["orders"].items()}} for r in rankings(conv)]
    print("\nIndices against the RK4 step (the wind a zero-order hold at its own period):")
    print(format_table(conv))
    if args.suite:
        with tempfile.TemporaryDirectory() as tmp:
            derive_times = []
            for _ in range(3):
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "derive", "--out", str(Path(tmp) / "g")], cwd=ROOT, check=True,
                               capture_output=True)
                derive_times.append(time.perf_counter() - t0)
        fig["derive_s"] = statistics.median(derive_times)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rf", "-p", "no:cacheprovider"], cwd=ROOT,
                              capture_output=True, text=True)
        fig["test_suite_s"] = time.perf_counter() - t0
        fig["test_suite_result"] = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else proc.stderr[-500:]
        fig["test_suite_failed"] = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED")]
        for ln in fig["test_suite_failed"]:
            print(ln)
        print(f"make derive: {fig['derive_s']:.1f} s (target <= 15 s); test suite: {fig['test_suite_s']:.0f} s "
              f"(target <= 300 s): {fig['test_suite_result']}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(fig, indent=2) + "\n")
    print(f"\nfigures written to {out}")


if __name__ == "__main__":
    main()

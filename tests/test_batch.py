"""The Monte Carlo kernels (generated/batch_<c>.c): against simulate, the compiled fold, each other."""

import numpy as np
import pytest
from metrics import same

import pvtol
from pvtol.contract import rk4
from pvtol.core.controllers import compiled_entry
from pvtol.engines import wind
from pvtol.engines.backend import initial_accumulator
from pvtol.engines.batch import BatchKernel
from pvtol.engines.select import default_backend
from pvtol.engines.toolchain import compile_source, compiler
from pvtol.studies.monte_carlo import montecarlo, run_seed
from pvtol.studies.simulation import initial_state

SCALE = [0.5, 1.0, 0.5]


@pytest.mark.parametrize("controller", ["adrc", "adrc-printed", "smc"])
def test_exact_kernel_is_simulate_bit_for_bit(controller):
    """9 runs: two lane groups and a padded one; every index of every run equals simulate's."""
    mc = montecarlo(controller, runs=9, seed=21, threads=2, chunk=5, progress=False, math="exact", horizon=6.0)
    for i in (0, 4, 8):
        r = pvtol.simulate(controller, wind_seed=run_seed(21, i), horizon=6.0)
        for key, value in r.metrics.items():
            assert same(mc.runs[key][i], value), (key, i)


def test_fast_kernel_against_exact(gen):
    """What docs/monte-carlo.md states about math="fast", measured on 200 runs (seed 2).

    ADRC loops: every index of every run within 1e-12 relative. The sliding-mode law
    switches sign on last-bit differences, so its per-run ISE of e_y moves by tens of
    percent; the bounds below on every statistic of every index are those docs/monte-carlo.md
    quotes (measured: for ise_ey mean 0.9 %, std 1.6 %, p95 4.7 %, worst 8.3 %; for min_y p95 7.5 %).
    """
    probe = montecarlo("adrc", runs=1, seed=2, progress=False, horizon=0.1)
    if probe.math != "libmvec":  # the fast build is the exact one here: nothing to compare
        pytest.skip(f"libmvec unavailable (the fast kernel uses {probe.math}): fast-vs-exact not tested")
    for controller in ("adrc", "adrc-printed"):
        fast = montecarlo(controller, runs=200, seed=2, progress=False)
        exact = montecarlo(controller, runs=200, seed=2, progress=False, math="exact")
        assert fast.math == "libmvec" and exact.math == "libm"
        for key in fast.runs:
            np.testing.assert_allclose(fast.runs[key], exact.runs[key], rtol=1e-12, atol=1e-15, err_msg=key)
    fast = montecarlo("smc", runs=200, seed=2, progress=False)
    exact = montecarlo("smc", runs=200, seed=2, progress=False, math="exact")
    np.testing.assert_array_equal(fast.runs["diverged"], exact.runs["diverged"])
    bounds = {"mean": 0.02, "std": 0.05, "p5": 0.02, "p50": 0.02, "p95": 0.1, "worst": 0.1}
    # the hover window's integrals of alpha^2 and theta^2 hold the sign law's chattering over 5 s only: per run
    # they move by tens of percent too, and their use, the settled verdict (a band 25 times the RMS they hold),
    # is the same run by run
    np.testing.assert_array_equal(fast.runs["settled"], exact.runs["settled"])
    for key, stats in exact.summary["indices"].items():
        if key.startswith("hover_"):
            continue
        for stat, bound in bounds.items():
            ref = stats[stat]
            assert abs(fast.summary["indices"][key][stat] - ref) <= bound * abs(ref) + 1e-12, (key, stat)
    rel = np.abs(fast.runs["ise_ey"] / exact.runs["ise_ey"] - 1)
    assert rel.max() > 0.05  # per run, the fast and exact sliding-mode runs do differ (docs/monte-carlo.md says so)


def test_fast_kernel_reproducible_whatever_lanes_and_threads():
    a = montecarlo("smc", runs=21, seed=5, threads=1, chunk=21, progress=False)
    b = montecarlo("smc", runs=21, seed=5, threads=2, chunk=3, progress=False)
    c = montecarlo("smc", runs=30, seed=5, threads=2, chunk=16, progress=False)
    for key in a.runs:
        np.testing.assert_array_equal(a.runs[key], b.runs[key])
        np.testing.assert_array_equal(a.runs[key], c.runs[key][:21])


def test_kernel_equals_fold_and_pads(gen):
    """The kernel's accumulators against the compiled fold (exact build), for 3 runs (5 lanes padded)."""
    be = default_backend(gen)
    kernel = BatchKernel(gen, "adrc", "exact")
    p, k = gen.default_parameters(), pvtol.default_gains("adrc")
    xa0 = initial_state(gen, "adrc", 0.1)
    steps = 250
    t = 0.01 * np.arange(steps)
    u = np.stack([wind.uniforms(run_seed(9, i), steps) for i in range(3)])
    acc0 = initial_accumulator(xa0, gen.controller("adrc")["state_names"])
    got = kernel.run(acc0, t, u, p, p, k, 0.01, SCALE)
    for i in range(3):
        ref = be.indices("adrc", steps, xa0, t, be.wind(u[i], SCALE), p, p, k, 0.01)
        np.testing.assert_array_equal(got[i], ref)
    # a wind sample held over 4 steps (dt = period / 4): the kernel holds it as the runtime does
    uh = np.ascontiguousarray(u[:, : wind.samples(steps, 4)])
    got = kernel.run(acc0, t / 4, uh, p, p, k, 0.0025, SCALE, hold=4)
    for i in range(3):
        ref = be.indices("adrc", steps, xa0, t / 4, wind.held(be.wind(uh[i], SCALE), steps, 4), p, p, k, 0.0025)
        np.testing.assert_array_equal(got[i], ref)
    with pytest.raises(ValueError, match="hold = 0"):
        kernel.run(acc0, t, u, p, p, k, 0.01, SCALE, hold=0)
    with pytest.raises(ValueError, match="expected"):
        kernel.run(acc0, t, u[:, :10], p, p, k, 0.01, SCALE)
    with pytest.raises(ValueError, match=r"k has shape \(3,\); the kernel of adrc takes \(22,\)"):
        kernel.run(acc0, t, u, p, p, k[:3], 0.01, SCALE)
    with pytest.raises(ValueError, match="acc0 has shape"):
        kernel.run(xa0, t, u, p, p, k, 0.01, SCALE)
    with pytest.raises(ValueError, match="math"):
        BatchKernel(gen, "adrc", "approximate")


def test_generic_vector_code_is_exact_too(gen, tmp_path, monkeypatch):
    """Without AVX the kernel's vectors are plain scalar code (and the fast build falls back to libm): same bits."""
    avx = default_backend(gen).batch("smc", "exact")
    monkeypatch.setenv("PVTOL_CACHE_DIR", str(tmp_path))
    # p_model = p below: the run is the kernel of the loop designed on the plant
    src = gen.path(compiled_entry(gen, "smc", matched=True)["batch"]["source"])
    lib = compile_source(src, ("-DPVTOL_FAST_MATH", "-mno-avx", "-mno-avx2", "-mno-fma"), ("-lm",), "-generic")
    generic = BatchKernel.from_library(gen, "smc", lib, matched=True)
    assert generic.math == "libm" and avx.math == "libm"
    p, k = gen.default_parameters(), pvtol.default_gains("smc")
    acc0 = initial_accumulator(initial_state(gen, "smc", 0.1), gen.controller("smc")["state_names"])
    t = 0.01 * np.arange(400)
    u = np.stack([wind.uniforms(run_seed(3, i), 400) for i in range(8)])
    np.testing.assert_array_equal(
        generic.run(acc0, t, u, p, p, k, 0.01, SCALE), avx.run(acc0, t, u, p, p, k, 0.01, SCALE)
    )


def test_fast_build_falls_back_to_exact_without_libmvec(gen, tmp_path, monkeypatch):
    cc = tmp_path / "cc-without-libmvec"
    cc.write_text(
        f'#!/bin/sh\nfor a in "$@"; do [ "$a" = -lmvec ] && {{ echo "cannot find -lmvec" >&2; exit 1; }}; done\n'
        f'exec {compiler()} "$@"\n'
    )
    cc.chmod(0o755)
    monkeypatch.setenv("PVTOL_CC", str(cc))
    monkeypatch.setenv("PVTOL_CACHE_DIR", str(tmp_path / "cache"))
    with pytest.warns(RuntimeWarning, match="fast Monte Carlo kernel unavailable.*lmvec"):
        kernel = BatchKernel(gen, "adrc-printed", "fast")
    assert kernel.math == "libm"


def _lanes_inputs(gen, controller, runs, vary):
    """Per-run start, parameters, model parameters and gains: all rows equal, or each run its own."""
    names = gen.parameter_names()
    p0 = gen.default_parameters()
    rows = []
    for i in range(runs):
        f = 1 + 0.03 * i if vary else 1.0
        p = p0.copy()
        p[names.index("m_p")] *= f
        p[names.index("l_p")] /= f
        pm = p0.copy()
        pm[names.index("m_v")] *= 2 - f
        k = pvtol.core.gains.gain_vector(gen, controller, pm, {"A_ref": 1.0 + 0.1 * i} if vary else None)
        xa0 = initial_state(gen, controller, 0.1 + (0.02 * i if vary else 0.0))
        rows.append((initial_accumulator(xa0, gen.controller(controller)["state_names"]), p, pm, k))
    return [np.stack(c) for c in zip(*rows)]


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize("math", ["exact", "fast"])
def test_lanes_kernel_with_equal_rows_is_run_bit_for_bit(gen, controller, math):
    """11 runs (a padded lane group), every row the same: the per-run kernel gives run()'s bits, in either build."""
    kernel = default_backend(gen).batch(controller, math)
    acc0, p, pm, k = _lanes_inputs(gen, controller, 11, vary=False)
    steps = 300
    t = 0.01 * np.arange(steps)
    u = np.stack([wind.uniforms(run_seed(4, i), steps) for i in range(11)])
    np.testing.assert_array_equal(
        kernel.run_lanes(acc0, t, u, p, pm, k, 0.01, SCALE), kernel.run(acc0[0], t, u, p[0], pm[0], k[0], 0.01, SCALE)
    )


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_lanes_kernel_with_rows_apart_is_the_fold_of_each_run(gen, controller):
    """10 runs, each its own theta0, p, p_model and gains (A_ref): each row is the compiled fold's run, bit for bit."""
    be = default_backend(gen)
    kernel = be.batch(controller, "exact")
    acc0, p, pm, k = _lanes_inputs(gen, controller, 10, vary=True)
    steps, n_xa = 300, acc0.shape[1] - len(rk4.MONITOR)
    t = 0.01 * np.arange(steps)
    u = np.stack([wind.uniforms(run_seed(6, i), steps) for i in range(10)])
    got = kernel.run_lanes(acc0, t, u, p, pm, k, 0.01, SCALE)
    assert len({tuple(r) for r in got}) == 10  # the rows do differ
    for i in range(10):
        ref = be.indices(controller, steps, acc0[i, :n_xa], t, be.wind(u[i], SCALE), p[i], pm[i], k[i], 0.01)
        np.testing.assert_array_equal(got[i], ref)


@pytest.mark.parametrize("math", ["exact", "fast"])
@pytest.mark.parametrize("model", ["plant", "apart"])
@pytest.mark.parametrize("pattern", ["gains_equal", "gains_by_group"])
def test_lanes_kernel_reference_by_lane_groups(gen, math, model, pattern):
    """The per-run kernel computes the reference trajectory (values of t and the gains) once, as scalars, when every
    lane of a group of 8 runs holds the same gains (lanes_agree_<c>), else lane by lane. 16 runs, each its own plant:
    with equal gains (the scalar path), and with A_ref equal within each group of 4 lanes but apart between the two
    groups of a call and from one call to the next (the lane path); each row is run()'s result for that row alone,
    bit for bit, in either build, for the loop designed on the plant and for the split one."""
    kernel = default_backend(gen).batch("adrc", math)
    names, p0 = gen.parameter_names(), gen.default_parameters()
    runs, steps = 16, 300
    p = np.tile(p0, (runs, 1))
    p[:, names.index("m_p")] *= 1.02 + 0.02 * np.arange(runs)  # no row the defaults: pm = p0 splits every one
    pm = p.copy() if model == "plant" else np.tile(p0, (runs, 1))
    assert (p == pm).all(axis=1).all() if model == "plant" else not (p == pm).all(axis=1).any()
    a_ref = np.ones(runs) if pattern == "gains_equal" else 1.0 + 0.1 * (np.arange(runs) // 4)
    k = np.stack([pvtol.core.gains.gain_vector(gen, "adrc", pm[i], {"A_ref": float(a_ref[i])}) for i in range(runs)])
    acc0 = np.tile(
        initial_accumulator(initial_state(gen, "adrc", 0.1), gen.controller("adrc")["state_names"]), (runs, 1)
    )
    t = 0.01 * np.arange(steps)
    u = np.stack([wind.uniforms(run_seed(9, i), steps) for i in range(runs)])
    got = kernel.run_lanes(acc0, t, u, p, pm, k, 0.01, SCALE)
    assert len({tuple(r) for r in got}) == runs  # every row its own plant
    for i in range(runs):
        np.testing.assert_array_equal(got[i], kernel.run(acc0[i], t, u[i : i + 1], p[i], pm[i], k[i], 0.01, SCALE)[0])


def test_lanes_kernel_checks_sizes(gen):
    kernel = default_backend(gen).batch("adrc", "exact")
    acc0, p, pm, k = _lanes_inputs(gen, "adrc", 3, vary=False)
    t = 0.01 * np.arange(20)
    u = np.stack([wind.uniforms(run_seed(1, i), 20) for i in range(3)])
    kernel.run_lanes(acc0, t, u, p, pm, k, 0.01, SCALE)
    with pytest.raises(ValueError, match=r"p has shape \(4,\); the kernel of adrc takes \(3, 4\) \(one row per run\)"):
        kernel.run_lanes(acc0, t, u, p[0], pm, k, 0.01, SCALE)
    with pytest.raises(ValueError, match=r"k has shape \(2, 22\)"):
        kernel.run_lanes(acc0, t, u, p, pm, k[:2], 0.01, SCALE)
    with pytest.raises(ValueError, match=r"acc0 has shape"):
        kernel.run_lanes(acc0[:, :5], t, u, p, pm, k, 0.01, SCALE)
    with pytest.raises(ValueError, match="hold = 0"):
        kernel.run_lanes(acc0, t, u, p, pm, k, 0.01, SCALE, hold=0)

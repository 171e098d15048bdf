"""numpy's generator in C (derive/emit/batch_kernels.py _RNG) against numpy itself, and the results it gives.

The Monte Carlo kernels draw each run's uniform numbers inside their step
loop, and generated/wind.c draws those of ``pvtol.simulate``; both must be
bit for bit ``numpy.random.default_rng(seq).random(...)``. Checked here
against numpy for many seeds (of any size), run indices (past 2**32, where
the spawn key takes two words) and SeedSequences, on the 128-bit integer path
and the emulated one, and by the results: ``montecarlo`` gives the same bits
with the kernel drawing the numbers as with numpy drawing them.
"""

import ctypes

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pvtol
from pvtol.contract import kernel_symbols
from pvtol.engines import seeds, wind
from pvtol.engines.backend import initial_accumulator
from pvtol.engines.batch import BatchKernel, _call_uniforms, _uniforms_function
from pvtol.engines.select import default_backend
from pvtol.engines.toolchain import compile_source
from pvtol.engines.vm import VirtualMachine
from pvtol.studies.monte_carlo import montecarlo, run_seed
from pvtol.studies.simulation import initial_state

#: seeds and run indices at the edges of numpy's word rules: 0, one word, two words, five words; 2**32 - 1 / 2**32
SEEDS = [0, 1, 2**32 - 1, 2**32, 2**70 + 5, 2**128 + 3]
RUNS = [0, 1, 2**32 - 1, 2**32, 2**40 + 7, 2**64 - 1]


def numpy_uniforms(seed, run, count):
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(run,))).random(count)


@pytest.fixture(scope="module")
def kernel(gen):
    return default_backend(gen).batch("adrc", "fast")


@pytest.fixture(scope="module")
def emulated(emulated_wind):
    """generated/wind.c's run generator compiled without the 128-bit integer type (numpy's emulated math)."""
    return _uniforms_function(emulated_wind, kernel_symbols.UNIFORMS_RUN)


@pytest.fixture(scope="module")
def emulated_wind(gen, tmp_path_factory):
    """generated/wind.c compiled without the 128-bit integer type (numpy's emulated math)."""
    import os

    old = os.environ.get("PVTOL_CACHE_DIR")
    os.environ["PVTOL_CACHE_DIR"] = str(tmp_path_factory.mktemp("cache"))
    try:
        lib = ctypes.CDLL(
            str(
                compile_source(
                    gen.path(gen.manifest["compiled"]["wind"]["source"]),
                    ("-DPVTOL_RNG_EMULATED",),
                    ("-lm",),
                    "-emulated",
                )
            )
        )
    finally:
        if old is None:
            del os.environ["PVTOL_CACHE_DIR"]
        else:
            os.environ["PVTOL_CACHE_DIR"] = old
    return lib


@pytest.mark.parametrize("seed", SEEDS)
def test_kernel_generator_is_numpy_at_the_word_edges(kernel, emulated, seed):
    for run in RUNS:
        ref = numpy_uniforms(seed, run, 40)
        np.testing.assert_array_equal(kernel.uniforms(seed, run, 40), ref, err_msg=f"seed {seed}, run {run}")
        np.testing.assert_array_equal(
            _call_uniforms(emulated, seed, run, 40), ref, err_msg=f"emulated 128 bits: seed {seed}, run {run}"
        )


def test_kernel_generator_is_numpy_over_a_whole_run(gen, kernel):
    """9,000 numbers (a 30 s run): the stream stays numpy's; wind.c's copy of the code too."""
    wm = default_backend(gen)._wind_map()
    for seed, run in ((3, 5), (2**70 + 5, 2**32 + 1)):
        ref = numpy_uniforms(seed, run, 9000)
        np.testing.assert_array_equal(kernel.uniforms(seed, run, 9000), ref)
        np.testing.assert_array_equal(wm.run_uniforms(seed, run, 9000), ref)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**300), run=st.integers(0, 2**64 - 1), count=st.integers(0, 12))
def test_kernel_generator_is_numpy_for_any_seed_and_run(kernel, emulated, seed, run, count):
    ref = numpy_uniforms(seed, run, count)
    np.testing.assert_array_equal(kernel.uniforms(seed, run, count), ref)
    np.testing.assert_array_equal(_call_uniforms(emulated, seed, run, count), ref)


@settings(max_examples=150, deadline=None)
@given(
    entropy=st.one_of(st.integers(0, 2**200), st.lists(st.integers(0, 2**40), min_size=1, max_size=6)),
    spawn_key=st.lists(st.integers(0, 2**70), max_size=3),
    pool_size=st.integers(4, 9),
    count=st.integers(0, 12),
)
def test_pool_generator_is_numpy_for_any_seed_sequence(gen, entropy, spawn_key, pool_size, count):
    """What simulate's wind uses: any SeedSequence, through its pool (any entropy, spawn key, pool size)."""
    seq = np.random.SeedSequence(entropy, spawn_key=spawn_key, pool_size=pool_size)
    got = default_backend(gen)._wind_map().uniforms(seeds.seed_pool(seq), count)
    np.testing.assert_array_equal(got, np.random.default_rng(seq).random(count))


@pytest.mark.parametrize("count", [0, 1, 7, 8, 9, 11, 12, 13, 40, 9000])
def test_filled_numbers_are_numpys_on_both_integer_paths(gen, emulated_wind, count):
    """rng_fill (four states a draw apart, stepped four draws at a time, then one at a time) is rng_double's
    sequence: numpy's numbers for every count (below 8, the one-at-a-time loop alone; remainders 0 to 3)."""
    f = emulated_wind[kernel_symbols.UNIFORMS_POOL]
    f.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_void_p]
    for entropy in (0, 2**70 + 5, [3, 4, 5]):
        seq = np.random.SeedSequence(entropy)
        ref = np.random.default_rng(seq).random(count)
        np.testing.assert_array_equal(default_backend(gen)._wind_map().uniforms(seeds.seed_pool(seq), count), ref)
        pool, out = seeds.seed_pool(seq), np.empty(count)
        assert f(pool.ctypes.data, pool.size, count, out.ctypes.data) == 0
        np.testing.assert_array_equal(out, ref, err_msg=f"emulated, entropy {entropy}")


@settings(max_examples=60, deadline=None)
@given(seed=st.one_of(st.integers(0, 2**33), st.integers(0, 2**160)), samples=st.integers(0, 40))
def test_wind_of_an_integer_seed_is_numpys(gen, seed, samples):
    """pvtol_wind_seed (the SeedSequence of an integer made in C) against the map of numpy's numbers (VM)."""
    scale = gen.design["wind"]["scale"]
    got = default_backend(gen).seeded_wind(seed, samples, scale)
    np.testing.assert_array_equal(got, VirtualMachine(gen).wind(seeds.uniforms(seed, samples), scale))


def numpy_stream(seed, runs, stream, n_words):
    """The definition (pvtol.studies.distributions): the first 53 bits of the uint64 words of each run's
    SeedSequence."""
    words = np.array(
        [np.random.SeedSequence(seed, spawn_key=(i, stream)).generate_state(n_words, np.uint64) for i in runs],
        dtype=np.uint64,
    ).reshape(len(runs), n_words)
    return (words >> np.uint64(11)).astype(float) * 2.0**-53


@pytest.mark.parametrize("seed", SEEDS)
def test_parameter_streams_are_numpys_at_the_word_edges(gen, seed):
    """pvtol_stream_uniforms (the robust Monte Carlo's plant draws in C): runs across 2**32 (a run of two words
    in the spawn key), up to the last index; streams of one word; 0 to 13 words (a pool of 4 read cyclically)."""
    wm = default_backend(gen)._wind_map()
    for first, runs in ((0, 3), (2**32 - 2, 4), (2**40 + 7, 2), (2**64 - 3, 3)):
        for stream in (1, 0, 2**32 - 1):
            for n_words in (0, 1, 2, 9, 13):
                np.testing.assert_array_equal(
                    wm.stream_uniforms(seed, first, runs, stream, n_words),
                    numpy_stream(seed, range(first, first + runs), stream, n_words),
                    err_msg=f"seed {seed}, runs from {first}, stream {stream}",
                )


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**300), first=st.integers(0, 2**64 - 1), runs=st.integers(0, 5), n_words=st.integers(0, 12))
def test_parameter_streams_are_numpys_for_any_seed_and_run(gen, seed, first, runs, n_words):
    runs = min(runs, 2**64 - first)
    np.testing.assert_array_equal(
        default_backend(gen).stream_uniforms(seed, first, runs, 1, n_words),
        numpy_stream(seed, range(first, first + runs), 1, n_words),
    )


def test_parameter_streams_refuse_bad_input(gen):
    wm = default_backend(gen)._wind_map()
    with pytest.raises(ValueError, match="seed = -1"):
        wm.stream_uniforms(-1, 0, 2, 1, 3)
    with pytest.raises(ValueError, match=r"runs 18446744073709551615 \.\. 18446744073709551616 go past 2\*\*64 - 1"):
        wm.stream_uniforms(1, 2**64 - 1, 2, 1, 3)
    with pytest.raises(ValueError, match=r"stream = 4294967296 must be an integer in \[0, 4294967296\)"):
        wm.stream_uniforms(1, 0, 2, 2**32, 3)
    with pytest.raises(ValueError, match="runs = True"):
        wm.stream_uniforms(1, 0, True, 1, 3)
    with pytest.raises(ValueError, match="n_words = -1"):
        wm.stream_uniforms(1, 0, 2, 1, -1)
    assert wm.stream_uniforms(1, 2**64 - 1, 1, 1, 2).shape == (1, 2)  # the last run index there is
    assert wm.stream_uniforms(1, 5, 0, 1, 2).shape == (0, 2)


def test_seed_words_are_numpys():
    assert seeds.seed_words(0).tolist() == [0]
    assert seeds.seed_words(2**32 - 1).tolist() == [2**32 - 1]
    assert seeds.seed_words(2**32).tolist() == [0, 1]
    assert seeds.seed_words(2**70 + 5).tolist() == [5, 0, 64]
    with pytest.raises(ValueError, match="seed = -1"):
        seeds.seed_words(-1)


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize("math", ["fast", "exact"])
def test_seeded_kernel_is_the_kernel_on_numpys_numbers(gen, controller, math):
    """run_seeded against run on numpy's uniform numbers: padded lane groups, hold 1 and 2, runs across 2**32."""
    kern = default_backend(gen).batch(controller, math)
    p, k = gen.default_parameters(), pvtol.default_gains(controller)
    acc0 = initial_accumulator(initial_state(gen, controller, 0.1), gen.controller(controller)["state_names"])
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    for seed, first, runs, hold in ((0, 0, 9, 1), (7, 3, 5, 2), (2**70 + 5, 2**32 - 4, 9, 1)):
        steps = 160
        t = 0.01 / hold * np.arange(steps)
        n_w = wind.samples(steps, hold)
        u = np.stack([numpy_uniforms(seed, first + j, 3 * n_w).reshape(n_w, 3) for j in range(runs)])
        ref = kern.run(acc0, t, u, p, p, k, 0.01 / hold, scale, hold)
        got = kern.run_seeded(seed, first, runs, acc0, t, p, p, k, 0.01 / hold, scale, hold)
        np.testing.assert_array_equal(got, ref, err_msg=f"seed {seed}, runs {first}..{first + runs - 1}")


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize("math", ["fast", "exact"])
def test_montecarlo_unchanged(controller, math, monkeypatch):
    """montecarlo with the kernel drawing the wind gives the bits of the numpy path (the kernel on numpy's numbers)."""
    for seed in (4, 2**70 + 5):
        new = montecarlo(controller, runs=11, seed=seed, threads=2, chunk=8, progress=False, math=math, horizon=2.0)
        with monkeypatch.context() as m:
            m.setattr(BatchKernel, "seeded", property(lambda self: False))
            old = montecarlo(controller, runs=11, seed=seed, threads=2, chunk=8, progress=False, math=math, horizon=2.0)
        for key in new.runs:
            np.testing.assert_array_equal(new.runs[key], old.runs[key], err_msg=f"{key}, seed {seed}")


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize("math", ["fast", "exact"])
def test_robust_montecarlo_unchanged(controller, math, monkeypatch):
    """Robust montecarlo (a plant per run: the per-run kernel) with the kernel drawing the wind gives the bits of
    the per-run kernel on numpy's numbers, from run 0 and across run 2**32 (two words in the spawn key)."""
    robust = {"m_p": ("uniform", 0.2, 0.4), "l_p": ("normal", 0.5, 0.05)}
    for seed, first in ((4, 0), (2**70 + 5, 2**32 - 5)):
        kw = dict(
            runs=11,
            seed=seed,
            first_run=first,
            threads=2,
            chunk=8,
            progress=False,
            math=math,
            horizon=2.0,
            parameters=robust,
        )
        new = montecarlo(controller, **kw)
        with monkeypatch.context() as m:
            m.setattr(BatchKernel, "seeded_lanes", property(lambda self: False))
            old = montecarlo(controller, **kw)
        for key in new.runs:
            np.testing.assert_array_equal(new.runs[key], old.runs[key], err_msg=f"{key}, seed {seed}")
        for key in new.parameters:
            np.testing.assert_array_equal(new.parameters[key], old.parameters[key])


def test_seeded_lanes_are_run_lanes_on_numpys_numbers(gen, kernel):
    """Rows of their own plants, some equal to their models (those run on the loop designed on the plant), in any
    order of run indices: the seeded per-run kernel is run_lanes on numpy's numbers of each row's run."""
    names, p0, k = gen.parameter_names(), gen.default_parameters(), pvtol.default_gains("adrc")
    acc0 = initial_accumulator(initial_state(gen, "adrc", 0.1), gen.controller("adrc")["state_names"])
    index = [7, 2**32, 0, 2**64 - 1, 3, 11, 5, 9, 1, 4]
    p = np.tile(p0, (len(index), 1))
    p[1::3, names.index("m_p")] = 0.33
    pm = np.tile(p0, (len(index), 1))
    steps, hold = 120, 2
    t, scale = 0.01 * np.arange(steps), gen.design["wind"]["scale"]
    u = np.stack([numpy_uniforms(5, i, 3 * steps // hold).reshape(-1, 3) for i in index])
    rows = (np.tile(acc0, (len(index), 1)), t)
    got = kernel.run_lanes_seeded(5, index, *rows, p, pm, np.tile(k, (len(index), 1)), 0.01, scale, hold)
    ref = kernel.run_lanes(*rows, u, p, pm, np.tile(k, (len(index), 1)), 0.01, scale, hold)
    np.testing.assert_array_equal(got, ref)


def test_seeded_lanes_refuse_bad_input(gen, kernel):
    p, k = gen.default_parameters(), pvtol.default_gains("adrc")
    acc0 = initial_accumulator(initial_state(gen, "adrc", 0.1), gen.controller("adrc")["state_names"])
    t, scale = 0.01 * np.arange(10), gen.design["wind"]["scale"]
    rows = [np.tile(a, (2, 1)) for a in (acc0, p, p, k)]
    args = (rows[0], t, *rows[1:], 0.01, scale)
    with pytest.raises(ValueError, match="seed = -1"):
        kernel.run_lanes_seeded(-1, [0, 1], *args)
    with pytest.raises(ValueError, match=r"run_index holds -1: each must be an integer in \[0, 2\*\*64\)"):
        kernel.run_lanes_seeded(1, [0, -1], *args)
    with pytest.raises(ValueError, match=r"run_index holds 18446744073709551616"):
        kernel.run_lanes_seeded(1, [0, 2**64], *args)
    with pytest.raises(ValueError, match="run_index holds True"):
        kernel.run_lanes_seeded(1, [True, 1], *args)
    n = args[0].shape[1]  # the accumulator: state, index integrals, monitor
    with pytest.raises(ValueError, match=rf"acc0 has shape \(2, {n}\); the kernel of adrc takes \(3, {n}\)"):
        kernel.run_lanes_seeded(1, [0, 1, 2], *args)
    with pytest.raises(ValueError, match="hold = 0"):
        kernel.run_lanes_seeded(1, [0, 1], *args, hold=0)
    assert kernel.run_lanes_seeded(
        1,
        [],
        *(np.empty((0, a.shape[1])) for a in rows[:1]),
        t,
        *(np.empty((0, a.shape[1])) for a in rows[1:]),
        0.01,
        scale,
    ).shape == (0, acc0.size)


def test_simulate_wind_drawn_in_c_is_numpys(gen):
    """wind_sequence on the compiled path (drawn in generated/wind.c) against the VM path (numpy's numbers)."""
    comp, vm = default_backend(gen), VirtualMachine(gen)
    assert hasattr(comp, "seeded_wind")
    scale = gen.design["wind"]["scale"]
    for seed, steps, hold in (
        (1, 300, 1),
        (2**70 + 5, 301, 4),
        (run_seed(9, 2**33), 50, 2),
        (np.random.SeedSequence([3, 4], pool_size=6), 17, 1),
    ):
        np.testing.assert_array_equal(
            wind.wind_sequence(seed, steps, scale, hold, backend=comp),
            wind.wind_sequence(seed, steps, scale, hold, backend=vm),
        )


def test_seeded_entry_points_refuse_bad_input(gen, kernel):
    p, k = gen.default_parameters(), pvtol.default_gains("adrc")
    acc0 = initial_accumulator(initial_state(gen, "adrc", 0.1), gen.controller("adrc")["state_names"])
    t, scale = 0.01 * np.arange(10), gen.design["wind"]["scale"]
    args = (acc0, t, p, p, k, 0.01, scale)
    with pytest.raises(ValueError, match="seed = -1"):
        kernel.run_seeded(-1, 0, 2, *args)
    with pytest.raises(ValueError, match="first_run"):
        kernel.run_seeded(1, 2**64 - 1, 2, *args)
    with pytest.raises(ValueError, match="runs = 1.5"):
        kernel.run_seeded(1, 0, 1.5, *args)
    with pytest.raises(ValueError, match="hold = 0"):
        kernel.run_seeded(1, 0, 2, *args, hold=0)
    with pytest.raises(ValueError, match=r"k has shape \(3,\)"):
        kernel.run_seeded(1, 0, 2, acc0, t, p, p, k[:3], 0.01, scale)
    assert kernel.run_seeded(1, 2**64 - 1, 1, *args).shape == (1, acc0.size)  # the last run index there is
    with pytest.raises(ValueError, match="run = "):
        kernel.uniforms(1, 2**64, 3)
    with pytest.raises(ValueError, match="pool must be"):
        default_backend(gen)._wind_map().uniforms(np.array([1, 2], dtype=np.int64), 3)


def test_health_fast_path_is_the_row_search():
    """simulate's divergence check (its one-pass common case) against a row-by-row search of every criterion."""
    from pvtol.contract import rk4
    from pvtol.studies.simulation import health

    gen = pvtol.default_generated()
    names = gen.controller("adrc")["state_names"]
    sim = gen.design["simulation"]
    limits = rk4.admissible_limits(sim["position_bound"], sim["rate_bound"])

    def reference(X):
        for row in range(X.shape[0]):
            if not np.isfinite(X[row]).all():
                return row, rk4.NOT_FINITE
            for reason, keys, bound in limits:
                if any(abs(X[row, names.index(n)]) >= bound for n in keys):
                    return row, reason
        return None, None

    rng = np.random.default_rng(0)
    for case in range(40):
        X = rng.uniform(-0.5, 0.5, (30, len(names) + 5))
        row, col = rng.integers(30), rng.integers(X.shape[1])
        X[row, col] = [np.nan, np.inf, -np.inf, 1e308, 2.0, -1e4, 0.3][case % 7]
        if case % 5 == 0:
            X[:, -1] = 1.7e308  # finite, but its sum overflows: the row search decides
        assert health(gen, X, names) == reference(X), case

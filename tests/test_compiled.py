"""The compiled path against the VM and the numpy reference; fallback, cache, Monte Carlo."""

import json
import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
from conftest import ROOT, seed_cache

import pvtol
from pvtol.contract import rk4
from pvtol.core.controllers import compiled_entry
from pvtol.engines import reference_loop, wind
from pvtol.engines.compiled import CFunction, Compiled
from pvtol.engines.select import default_backend
from pvtol.engines.vm import VirtualMachine
from pvtol.studies.monte_carlo import montecarlo
from pvtol.studies.simulation import initial_state


@pytest.fixture(scope="module")
def compiled(gen):
    be = default_backend(gen)
    assert isinstance(be, Compiled), "a C compiler is part of the set-up; the compiled path must be the default"
    return be


@pytest.mark.parametrize("controller", ["adrc", "adrc-printed", "smc"])
@pytest.mark.parametrize("horizon", [30.0, 2.37])
def test_compiled_equals_vm(gen, compiled, controller, horizon):
    vm = VirtualMachine(gen)
    a = pvtol.simulate(controller, wind_seed=4, horizon=horizon, backend=compiled)
    b = pvtol.simulate(controller, wind_seed=4, horizon=horizon, backend=vm)
    assert a.x.shape == b.x.shape
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.observer, b.observer, rtol=1e-12, atol=1e-12)
    for key in a.signals:
        np.testing.assert_allclose(a.signals[key], b.signals[key], rtol=1e-12, atol=1e-12, err_msg=key)
    assert a.metrics.pop("settled") == b.metrics.pop("settled")
    assert a.metrics == pytest.approx(b.metrics, rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("controller, steps", [("adrc", 3000), ("smc", 3000), ("adrc-printed", 50)])
def test_numpy_reference_agrees(gen, compiled, controller, steps):
    """An independent backend: sympy's NumPyPrinter and a plain numpy RK4 loop."""
    p = gen.default_parameters()
    k = pvtol.default_gains(controller)
    xa0 = initial_state(gen, controller, 0.1)
    t = 0.01 * np.arange(steps)
    d = wind.wind_sequence(8, steps, gen.design["wind"]["scale"])
    ref = reference_loop.trajectory(gen, controller, steps, xa0, t, d, p, p, k, 0.01)
    got = compiled.trajectory(controller, steps, xa0, t, d, p, p, k, 0.01)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


def test_indices_fold_matches_trajectory(gen, compiled):
    for controller in ("adrc", "adrc-printed"):
        r = pvtol.simulate(controller, wind_seed=2, backend=compiled)
        n = len(gen.controller(controller)["state_names"])
        acc = compiled.indices(
            controller,
            3000,
            initial_state(gen, controller, 0.1),
            r.t if len(r.t) == 3000 else 0.01 * np.arange(3000),
            wind.wind_sequence(2, 3000, gen.design["wind"]["scale"]),
            r.parameters,
            r.parameters,
            pvtol.default_gains(controller),
            0.01,
        )
        names = gen.controller(controller)["index_names"]
        for j, key in enumerate(names):
            assert acc[n + j] == pytest.approx(r.metrics[key], rel=1e-12, abs=1e-15)
        mon = dict(zip(rk4.MONITOR, acc[-len(rk4.MONITOR) :]))
        for key in ("max_abs_x", "max_abs_theta", "min_y"):
            assert mon[key] == pytest.approx(r.metrics[key], rel=1e-12), key
        assert bool(mon["alive"] == 0) == r.metrics["diverged"]


@pytest.mark.parametrize("matched", [False, True])
def test_external_equals_buffers(gen, compiled, matched):
    """casadi.external of either loop's trajectory equals the buffer path (p_model = p: the matched loop)."""
    f = compiled.external("adrc", "trajectory", matched)
    p, k = gen.default_parameters(), pvtol.default_gains("adrc")
    pm = p if matched else p * 1.01
    xa0 = initial_state(gen, "adrc", 0.1)
    t = 0.01 * np.arange(100)
    d = wind.wind_sequence(1, 100, gen.design["wind"]["scale"])
    X = np.array(f(xa0, t[None, :], d.T, p, pm, k, 0.01)).T
    np.testing.assert_array_equal(X, compiled.trajectory("adrc", 100, xa0, t, d, p, pm, k, 0.01))


def test_cfunction_rejects_bad_buffers(compiled):
    ev = compiled.evaluator("adrc", "trajectory")
    assert isinstance(ev, CFunction)
    n = ev._shapes[0][0]  # closed-loop state and index integrals
    good = [np.zeros(n), np.zeros(100), np.zeros((100, 3)), np.zeros(4), np.zeros(4), np.zeros(22), np.zeros(1)]
    with pytest.raises(ValueError, match="C-contiguous float64"):
        ev.bind(good[:2] + [np.zeros((3, 100)).T] + good[3:], np.zeros((100, n)))
    with pytest.raises(ValueError, match="6 inputs, expected 7"):
        ev.bind(good[:6], np.zeros((100, n)))


def _run(code, env):
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)


def test_fallback_without_compiler_says_so_once(tmp_path):
    env = dict(os.environ, PVTOL_CC=str(tmp_path / "no-such-cc"), PVTOL_CACHE_DIR=str(tmp_path / "cache"))
    code = (
        "import pvtol, numpy as np\n"
        "from pvtol.engines.vm import VirtualMachine\n"
        "a = pvtol.simulate('adrc', horizon=1.0)\n"
        "b = pvtol.simulate('smc', horizon=1.0)\n"
        "c = pvtol.simulate('adrc', horizon=1.0, backend=VirtualMachine(pvtol.default_generated()))\n"
        "assert np.array_equal(a.x, c.x)\n"
        "m = pvtol.montecarlo('adrc', runs=3, seed=4, horizon=0.5, progress=False)\n"
        "assert m.math == 'casadi-vm'\n"
        "import json; print(json.dumps(m.runs['int_alpha_sq'].tolist()))\n"
    )
    proc = _run(code, env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("falling back to the CasADi virtual machine") == 1
    assert "no-such-cc" in proc.stderr
    exact = montecarlo("adrc", runs=3, seed=4, horizon=0.5, progress=False, math="exact")
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == exact.runs["int_alpha_sq"].tolist()


def test_march_is_in_the_flags_and_the_cache_key(tmp_path, monkeypatch):
    """$PVTOL_MARCH replaces -march=native in the flags and the cache key: a library per target, never shared."""
    from pvtol.engines import toolchain as comp

    src = tmp_path / "one.c"
    src.write_text("double one(void) { return 1.0; }\n")
    monkeypatch.setenv("PVTOL_CACHE_DIR", str(tmp_path / "cache"))
    libs = {}
    for value in ("", "native", "x86-64"):
        monkeypatch.setenv("PVTOL_MARCH", value)
        flags = comp.cflags()
        assert flags.count(f"-march={value or 'native'}") == 1 and len(flags) == len(comp.CFLAGS)
        libs[value] = comp.compile_source(src)
    assert libs[""] == libs["native"] and libs["x86-64"].parent != libs["native"].parent
    assert sorted(p.parent.name for p in (tmp_path / "cache").rglob("one.so")) == sorted(
        {libs["native"].parent.name, libs["x86-64"].parent.name}
    )


@pytest.mark.parametrize(
    "value,message",
    [
        ("v3", "PVTOL_MARCH='v3': unknown target; allowed: native, x86-64, x86-64-v2, x86-64-v3, x86-64-v4"),
        ("haswell", "PVTOL_MARCH='haswell': unknown target"),
        ("x86-64-v3", "PVTOL_MARCH='x86-64-v3': this CPU lacks avx, avx2, bmi1, bmi2, f16c, fma, abm, movbe, xsave"),
    ],
)
def test_march_bad_value_is_refused_by_name(value, message, monkeypatch):
    from pvtol.engines import toolchain as comp

    monkeypatch.setenv("PVTOL_MARCH", value)
    if value == "x86-64-v3":  # a CPU of level v2 (every flag of v2, none of the AVX ones)
        monkeypatch.setattr(comp, "_cpu_flags", lambda: set(comp._LEVEL_FLAGS["x86-64-v2"]))
        monkeypatch.setattr(comp.platform, "machine", lambda: "x86_64")
    with pytest.raises(ValueError) as err:
        comp.cflags()
    assert message in str(err.value)
    with pytest.raises(ValueError, match="PVTOL_MARCH"):
        comp.compile_source(ROOT / "bench" / "step_harness.c")  # refused before anything is compiled


def test_compile_cache_is_keyed_and_reused(tmp_path):
    """A library is found by its key (source, compiler, flags, machine) and reused; a missing one is compiled,
    under the same key as anywhere else. The cache starts with this machine's libraries but one (copied)."""
    from pvtol.engines.toolchain import compile_source

    cache = tmp_path / "cache"
    seeded = seed_cache(cache, skip=("rk4_smc.so",))
    seeded_mtimes = [p.stat().st_mtime_ns for p in seeded]
    env = dict(os.environ, PVTOL_CACHE_DIR=str(cache))
    code = "import pvtol\npvtol.simulate('adrc', horizon=0.5)\nprint('ok')\n"
    assert _run(code, env).returncode == 0
    libs = sorted(cache.rglob("*.so"))
    gen = pvtol.default_generated()
    sources = {compiled_entry(gen, c, matched)["source"] for c in gen.controller_names() for matched in (False, True)}
    # each library once (one compiled beside a seeded copy would be a key that does not find it)
    assert sorted(p.name for p in libs) == sorted(s.replace(".c", ".so") for s in sources)
    assert [p.stat().st_mtime_ns for p in seeded] == seeded_mtimes  # found by their keys: none compiled again
    compiled = next(cache.rglob("rk4_smc.so"))
    assert compiled.parent.name == compile_source(gen.path(compiled_entry(gen, "smc")["source"])).parent.name
    mtimes = [p.stat().st_mtime_ns for p in libs]
    assert _run(code, env).returncode == 0
    assert [p.stat().st_mtime_ns for p in sorted(cache.rglob("*.so"))] == mtimes


def test_montecarlo_reproducible_whatever_the_chunking():
    a = montecarlo("adrc", runs=40, seed=3, threads=1, chunk=40, progress=False)
    b = montecarlo("adrc", runs=40, seed=3, threads=2, chunk=7, progress=False)
    for key in a.runs:
        np.testing.assert_array_equal(a.runs[key], b.runs[key])
    c = montecarlo("adrc", runs=45, seed=3, threads=2, chunk=16, progress=False)
    np.testing.assert_array_equal(c.runs["ise_e_alpha"][:40], a.runs["ise_e_alpha"])
    assert a.summary["diverged"] == 0 and a.summary["completed"] == 40
    assert set(a.summary["indices"]["ise_e_alpha"]) == {"mean", "std", "p5", "p50", "p95", "worst"}


@pytest.mark.parametrize("controller", ["adrc", "adrc-printed", "smc"])
def test_montecarlo_run_equals_simulate(controller):
    """The exact kernel: run i is bit for bit simulate with the run's seed (tests/test_batch.py: the fast one)."""
    mc = montecarlo(controller, runs=3, seed=11, threads=1, progress=False, math="exact")
    assert mc.math == "libm"
    for i in range(3):
        r = pvtol.simulate(controller, wind_seed=np.random.SeedSequence(11, spawn_key=(i,)))
        for key, value in r.metrics.items():
            assert mc.runs[key][i] == pytest.approx(float(value), rel=1e-12, abs=1e-15), key
    if controller == "adrc-printed":
        assert mc.summary["diverged"] == 3


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(runs=0), "runs = 0"),
        (dict(runs=2.5), "runs = 2.5"),
        (dict(seed=-1), "seed = -1"),
        (dict(controller="lqr"), "unknown controller 'lqr'"),
        (dict(chunk=0), "chunk = 0"),
    ],
)
def test_montecarlo_bad_input(kwargs, words):
    with pytest.raises(ValueError, match=words):
        montecarlo(**{"runs": 2, **kwargs})


def test_cli_montecarlo(tmp_path, capsys):
    from pvtol.interface import cli

    out = tmp_path / "mc.csv"
    assert cli.main(["montecarlo", "--runs", "5", "--seed", "2", "--no-progress", "--csv", str(out)]) == 0
    text = capsys.readouterr().out
    assert "int_alpha_sq" in text and "ise_e_alpha" in text and "diverged: 0" in text
    assert out.read_text().count("\n") == 6
    assert cli.main(["montecarlo", "--runs", "0"]) == 2
    assert "argument --runs: '0' must be >= 1" in capsys.readouterr().err


def test_montecarlo_gain_study_matches_simulate():
    over = {"k_y_1": 4.0, "omega_n_F3": 0.6}
    mc = montecarlo("adrc", runs=2, seed=5, threads=1, progress=False, gains_override=over)
    base = montecarlo("adrc", runs=2, seed=5, threads=1, progress=False)
    r = pvtol.simulate("adrc", wind_seed=np.random.SeedSequence(5, spawn_key=(1,)), gains_override=over)
    assert mc.runs["ise_ey"][1] == pytest.approx(r.metrics["ise_ey"], rel=1e-12)
    assert mc.runs["ise_ey"][1] != base.runs["ise_ey"][1]
    with pytest.raises(ValueError, match="unknown gain 'k_z'"):
        montecarlo("adrc", runs=1, gains_override={"k_z": 1.0})


def test_healthy_sum_test_is_every_state_finite():
    x = ca.SX.sym("x", 10)
    names = ["x_v", "y_v", "alpha", "theta", "dx_v", "dy_v", "dalpha", "dtheta", "o_1", "o_2"]
    f = ca.Function("h", [x], [rk4.healthy(x, names, 1e3, 1e3)])
    rng = np.random.default_rng(1)
    for _ in range(300):
        v = rng.uniform(-1, 1, 10)  # the limited states (0-7) inside their limits
        v[8:] = rng.normal(size=2) * 10.0 ** rng.integers(-300, 300, size=2)  # the others anything finite
        if rng.random() < 0.5:
            v[rng.integers(10)] = rng.choice([np.inf, -np.inf, np.nan])
        assert float(f(v)) == float(np.isfinite(v).all()), v


@pytest.mark.parametrize("backend", ["compiled", "vm"])
def test_call_is_bind_and_run(gen, compiled, backend):
    """``ev.call`` (one evaluation on whole arrays) gives bind-then-run's output bit for bit, and refuses an
    array of another size, dtype or layout, or a read-only output, naming the argument."""
    be = compiled if backend == "compiled" else VirtualMachine(gen)
    ev = be.evaluator("adrc", "signals_step", True)
    n_xa = gen.manifest["compiled"]["controllers"]["adrc"]["state_size"]
    n = n_xa + be.output_size("adrc") + len(rk4.SIGNALS_MONITOR)  # the accumulator (xa, y, monitor)
    rng = np.random.default_rng(5)
    acc = np.zeros(n)
    acc[:n_xa] = initial_state(gen, "adrc", 0.1) + 0.01 * rng.standard_normal(n_xa)
    inputs = [
        acc,
        np.array([1.25]),
        np.array([0.1, -0.2, 0.05]),
        gen.default_parameters(),
        gen.default_parameters(),
        pvtol.default_gains("adrc"),
        np.array([0.01]),
    ]
    want, got = np.empty(n), np.full(n, np.nan)
    ev.bind(inputs, want)
    ev.run([0] * len(inputs), 0)
    ev.call(inputs, got)
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match=rf": acc must .*\b{n} values; got .*\({n + 1},\)"):
        ev.call([np.zeros(n + 1), *inputs[1:]], got)
    with pytest.raises(ValueError, match="d must be a C-contiguous float64 array of 3 values; got int64"):
        ev.call([*inputs[:2], np.array([1, 2, 3]), *inputs[3:]], got)
    with pytest.raises(ValueError, match="acc must be .*not C-contiguous"):
        ev.call([np.zeros(2 * n)[::2], *inputs[1:]], got)
    ro = np.zeros(n)
    ro.setflags(write=False)
    with pytest.raises(ValueError, match="read-only"):
        ev.call(inputs, ro)
    with pytest.raises(ValueError, match="6 inputs, expected 7"):
        ev.call(inputs[:6], got)


@pytest.mark.parametrize("backend", ["compiled", "vm"])
def test_bind_as_runs_on_the_buffers_of_the_map(gen, compiled, backend):
    """``ev.bind_as(chunks)`` binds the step to the buffers its mapaccum is bound to: a run from any rows gives
    ``call`` on those rows, bit for bit; a function whose arguments have other rows is refused, by name; and
    trajectory_signals refuses a step count below 1."""
    be = compiled if backend == "compiled" else VirtualMachine(gen)
    chunks, step = (be.evaluator("adrc", role, True) for role in ("trajectory_signals", "signals_step"))
    n_xa = gen.manifest["compiled"]["controllers"]["adrc"]["state_size"]
    n, steps = n_xa + be.output_size("adrc") + len(rk4.SIGNALS_MONITOR), be.chunk
    rng = np.random.default_rng(6)
    buf = np.zeros((steps + 2, n))
    buf[:, :n_xa] = initial_state(gen, "adrc", 0.1) + 0.01 * rng.standard_normal((steps + 2, n_xa))
    t, d = 0.01 * np.arange(steps + 1), 0.1 * rng.standard_normal((steps, 3))
    p, k, dt = gen.default_parameters(), pvtol.default_gains("adrc"), np.array([0.01])
    chunks.bind([buf, t, d, p, p, k, dt], buf)
    step.bind_as(chunks)
    for row, t_row, d_row in ((steps, steps, steps - 1), (3, 7, 0)):
        want = np.empty(n)
        step.call([buf[row].copy(), t[t_row : t_row + 1].copy(), d[d_row].copy(), p, p, k, dt], want)
        step.run([row, t_row, d_row, 0, 0, 0, 0], steps + 1)
        np.testing.assert_array_equal(buf[steps + 1], want)
    with pytest.raises(ValueError, match="rk4_step_adrc"):
        be.evaluator("adrc", "step", True).bind_as(chunks)
    with pytest.raises(ValueError, match=r"n_steps = 0 must be an integer >= 1"):
        be.trajectory_signals("adrc", 0, buf[0, :n_xa], t[:1], d[:0], p, p, k, 0.01)


@pytest.mark.parametrize("backend", ["compiled", "vm"])
@pytest.mark.parametrize(
    "controller, mismatch", [("adrc", False), ("adrc", True), ("adrc-printed", False), ("smc", True)]
)
def test_trajectory_signals_is_trajectory_outputs_and_health(gen, compiled, backend, controller, mismatch):
    """The one-pass trajectory_signals: the states of trajectory, the outputs of the signals map, and the
    divergence and extremes of the numpy check over the kept samples, bit for bit (adrc-printed diverges)."""
    from pvtol.studies.simulation import health

    be = compiled if backend == "compiled" else VirtualMachine(gen)
    steps = 3000 if backend == "compiled" else 200
    p, k = gen.default_parameters(), pvtol.default_gains(controller)
    pm = p * 1.02 if mismatch else p
    xa0 = initial_state(gen, controller, 0.1)
    t = 0.01 * np.arange(steps + 1)
    d = wind.wind_sequence(4, steps, gen.design["wind"]["scale"])
    X, Y, M = be.trajectory_signals(controller, steps, xa0, t, d, p, pm, k, 0.01)
    names = gen.controller(controller)["state_names"]
    ref = np.vstack([xa0, be.trajectory(controller, steps, xa0, t[:-1], d, p, pm, k, 0.01)])
    np.testing.assert_array_equal(X, ref)
    np.testing.assert_array_equal(Y, be.outputs(controller, ref[:, : len(names)], t, np.vstack([d, d[-1:]]), p, pm, k))
    first, why = health(gen, ref, names)
    assert health(gen, X, names, M[:, 0]) == (first, why)
    assert (first is not None) == (controller == "adrc-printed")
    kept = ref[:first]
    for j, key in enumerate(rk4.SIGNALS_MONITOR[1:], start=1):
        col = kept[:, gen.state_index(controller, {"max_abs_x": "x_v", "max_abs_theta": "theta", "min_y": "y_v"}[key])]
        assert M[-1, j] == (col.min() if key == "min_y" else np.abs(col).max()), key


def test_address_is_the_first_elements():
    """compiled.address (the buffer protocol) is ``a.ctypes.data`` for every array a bind or a kernel call can get."""
    from pvtol.engines.toolchain import address

    a = np.arange(24.0).reshape(4, 6)
    ro = a.copy()
    ro.setflags(write=False)
    for arr in (a, a[2], a[1:, 3:], a[:, 1], ro, np.zeros(0), np.arange(5, dtype=np.uint32), a.T):
        assert address(arr) == arr.ctypes.data

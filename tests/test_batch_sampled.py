"""The Monte Carlo kernel of the sampled-data loop (generated/batch_<c>_sampled.c) against the VM, run by run."""

import numpy as np
import pytest

from pvtol.core import gains, implementation
from pvtol.engines import wind
from pvtol.engines.backend import initial_accumulator, sampled_state_names
from pvtol.engines.batch import SampledBatchKernel
from pvtol.engines.vm import VirtualMachine
from pvtol.studies.monte_carlo import run_seed
from pvtol.studies.simulation import initial_state, resolve_parameters, sampled_initial_state

#: a flight computer with everything on: noise on every channel, a delay, lags, limits (one rate limit)
NOISE = {"x_v": 0.01, "y_v": 0.01, "alpha": 0.003, "theta": 0.004}
FULL = {"noise": NOISE, "actuator_lag": (0.03, 0.02), "limits": {"u1_max": 30.0, "u2_max": 2.0, "u1_rate": 300.0}}
STEPS = 120


@pytest.fixture(scope="module")
def vm(gen):
    return VirtualMachine(gen)


def _setup(gen, controller, impl, runs, spread):
    """(acc0, t, p, p_model rows, kq rows, dt, scale, hold, xa0): p_model apart per run when ``spread``."""
    dt = gen.design["simulation"]["dt"]
    p = resolve_parameters(gen, None)
    k = gains.gain_vector(gen, controller, p)
    xa0 = sampled_initial_state(gen, controller, initial_state(gen, controller, gen.design["simulation"]["theta0"]))
    acc0 = initial_accumulator(xa0, sampled_state_names(gen.controller(controller)))
    pm = np.tile(p, (len(runs), 1))
    if spread:
        pm[:, 0] *= 1 + 0.04 * np.arange(len(runs))  # each lane its own model: its own q
    kq = np.array([np.concatenate([k, implementation.q_vector(gen, controller, m, k, impl)]) for m in pm])
    scale = np.asarray(gen.design["wind"]["scale"], dtype=float)
    return (
        np.tile(acc0, (len(runs), 1)),
        dt * np.arange(STEPS),
        np.tile(p, (len(runs), 1)),
        pm,
        kq,
        dt,
        scale,
        wind.hold(gen, dt),
        xa0,
    )


def _vm_run(gen, vm, controller, impl, seed, run, xa0, t, p, pm, kq, dt, scale, hold):
    """The VM's final accumulator of run ``run`` of the batch ``seed``: d from implementation.step_inputs."""
    ws = run_seed(seed, run)
    d = wind.wind_sequence(ws, STEPS, scale, hold=hold, generated=gen, backend=vm)
    ds = implementation.step_inputs(impl, d, STEPS, dt, ws, gen)
    return vm.indices(controller, STEPS, xa0, t, ds, p, pm, kq, dt, sampled=True)


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize(
    "n_sample, n_delay, seed, runs",
    [
        (3, 1, 7, [0, 5, 2**32 + 1]),  # a delay inside the period; a run index of two words
        (2, 2, 123456789012345, [9, 3]),  # delay = T_s; a seed of two words
        (1, 0, 0, [1]),  # every step a sample, no delay
        (4, 0, 11, [40, 41, 42]),  # first_run offsets: runs 40 .. 42
    ],
)
def test_exact_kernel_is_the_vm_bit_for_bit(gen, vm, controller, n_sample, n_delay, seed, runs):
    dt = gen.design["simulation"]["dt"]
    impl = implementation.resolve(
        gen.design, keywords=dict(sample_period=n_sample * dt, delay=n_delay * dt, **FULL), dt=dt
    )
    acc0, t, p, pm, kq, dt, scale, hold, xa0 = _setup(gen, controller, impl, runs, spread=True)
    out = SampledBatchKernel(gen, controller, "exact").run(seed, runs, acc0, t, p, pm, kq, dt, impl, scale, hold)
    for j, r in enumerate(runs):
        ref = _vm_run(gen, vm, controller, impl, seed, r, xa0, t, p[j], pm[j], kq[j], dt, scale, hold)
        np.testing.assert_array_equal(out[j], ref, err_msg=f"{controller} run {r}")


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_exact_kernel_without_noise_and_with_quantization(gen, vm, controller):
    """No std > 0: the noise rows stay zero (no noise drawn), as step_inputs leaves them; quantized measurements."""
    dt = gen.design["simulation"]["dt"]
    impl = implementation.resolve(
        gen.design,
        keywords=dict(sample_period=2 * dt, quantization={"x_v": 0.001, "alpha": 0.002}, actuator_lag=0.04),
        dt=dt,
    )
    assert not impl.noisy
    runs = [2, 6]
    acc0, t, p, pm, kq, dt, scale, hold, xa0 = _setup(gen, controller, impl, runs, spread=False)
    out = SampledBatchKernel(gen, controller, "exact").run(5, runs, acc0, t, p, pm, kq, dt, impl, scale, hold)
    for j, r in enumerate(runs):
        ref = _vm_run(gen, vm, controller, impl, 5, r, xa0, t, p[j], pm[j], kq[j], dt, scale, hold)
        np.testing.assert_array_equal(out[j], ref, err_msg=f"{controller} run {r}")


@pytest.mark.parametrize("math", ["exact", "fast"])
def test_run_does_not_depend_on_batch_or_lane(gen, math):
    """A run's accumulator is the same alone, in any lane of a larger batch (padded or not), with equal rows
    around it (the lanes-agree path) or rows apart; and the noise does act on it."""
    dt = gen.design["simulation"]["dt"]
    impl = implementation.resolve(gen.design, keywords=dict(sample_period=2 * dt, delay=dt, **FULL), dt=dt)
    kern = SampledBatchKernel(gen, "adrc", math)
    runs = list(range(20, 31))  # 11 runs: one lane group of 8 and a padded one
    acc0, t, p, pm, kq, dt, scale, hold, _ = _setup(gen, "adrc", impl, runs, spread=False)
    together = kern.run(3, runs, acc0, t, p, pm, kq, dt, impl, scale, hold)
    for j in (0, 7, 10):
        alone = kern.run(
            3, [runs[j]], acc0[j : j + 1], t, p[j : j + 1], pm[j : j + 1], kq[j : j + 1], dt, impl, scale, hold
        )
        np.testing.assert_array_equal(alone[0], together[j])
    order = np.roll(np.arange(len(runs)), 3)  # every run in another lane
    moved = kern.run(3, [runs[i] for i in order], acc0[order], t, p[order], pm[order], kq[order], dt, impl, scale, hold)
    np.testing.assert_array_equal(moved, together[order])
    # the other lanes with other models (lanes apart): run 25 unchanged
    _, _, _, pm2, kq2, _, _, _, _ = _setup(gen, "adrc", impl, runs, spread=True)
    pm2[5], kq2[5] = pm[5], kq[5]
    apart = kern.run(3, runs, acc0, t, p, pm2, kq2, dt, impl, scale, hold)
    np.testing.assert_array_equal(apart[5], together[5])
    quiet = implementation.resolve(
        gen.design, keywords=dict(sample_period=2 * dt, delay=dt, **{**FULL, "noise": dict.fromkeys(NOISE, 0.0)}), dt=dt
    )
    silent = kern.run(3, runs, acc0, t, p, pm, kq, dt, quiet, scale, hold)
    assert np.all(np.any(silent != together, axis=1))  # every run moves with its noise


def test_compiled_backend_hands_out_one_kernel_per_build(gen):
    from pvtol.engines.compiled import compiled_backend

    comp = compiled_backend(gen)
    kern = comp.sampled_batch("adrc", "exact")
    assert kern is comp.sampled_batch("adrc", "exact") and kern.math == "libm" and kern.controller == "adrc"
    assert kern is not comp.sampled_batch("smc", "exact")


def test_bad_inputs_are_refused_by_name(gen):
    dt = gen.design["simulation"]["dt"]
    impl = implementation.resolve(gen.design, keywords=dict(sample_period=2 * dt), dt=dt)
    kern = SampledBatchKernel(gen, "adrc", "exact")
    acc0, t, p, pm, kq, dt, scale, hold, _ = _setup(gen, "adrc", impl, [0, 1], spread=False)
    with pytest.raises(ValueError, match="sampled Implementation"):
        kern.run(0, [0, 1], acc0, t, p, pm, kq, dt, implementation.resolve(gen.design, dt=dt), scale, hold)
    with pytest.raises(ValueError, match="kq has shape"):
        kern.run(0, [0, 1], acc0, t, p, pm, kq[:, :-1], dt, impl, scale, hold)
    with pytest.raises(ValueError, match="acc0 has shape"):
        kern.run(0, [0], acc0, t, p[:1], pm[:1], kq[:1], dt, impl, scale, hold)
    with pytest.raises(ValueError, match="multiples of it"):
        kern.run(0, [0, 1], acc0, t, p, pm, kq, 0.003, impl, scale, hold)
    with pytest.raises(ValueError, match="hold"):
        kern.run(0, [0, 1], acc0, t, p, pm, kq, dt, impl, scale, 0)
    with pytest.raises(ValueError, match="seed"):
        kern.run(-1, [0, 1], acc0, t, p, pm, kq, dt, impl, scale, hold)
    with pytest.raises(ValueError, match="run_index"):
        kern.run(0, [0, -1], acc0, t, p, pm, kq, dt, impl, scale, hold)
    with pytest.raises(ValueError, match="math"):
        SampledBatchKernel(gen, "adrc", "quick")


def test_fast_kernel_against_exact(gen):
    """The fast build (libmvec's sin, cos, atan, exp of the step's lane values, each within 4 ulp; the noise is the
    same in both builds) moves an adrc run's accumulator in the last bits only, as the continuous loop's kernels
    (tests/test_batch.py: 1e-12 relative over 3000 steps; these runs are 120 steps of the same stable loop)."""
    fast = SampledBatchKernel(gen, "adrc", "fast")
    if fast.math != "libmvec":
        pytest.skip(f"libmvec unavailable (the fast kernel uses {fast.math}): fast-vs-exact not tested")
    dt = gen.design["simulation"]["dt"]
    impl = implementation.resolve(gen.design, keywords=dict(sample_period=dt, **FULL), dt=dt)
    runs = list(range(16))
    args = _setup(gen, "adrc", impl, runs, spread=True)[:-1]
    acc0, t, p, pm, kq, dt, scale, hold = args
    a = fast.run(9, runs, acc0, t, p, pm, kq, dt, impl, scale, hold)
    b = SampledBatchKernel(gen, "adrc", "exact").run(9, runs, acc0, t, p, pm, kq, dt, impl, scale, hold)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    assert np.any(a != b)  # the builds do differ (else this tests nothing)

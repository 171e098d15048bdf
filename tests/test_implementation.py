"""The sampled-data loop (issue 24): the implementation model, its discrete observers, noise and actuators.

What is checked: the schedule of samples and delays, the discrete observer
matrices against their definitions (the noise's ziggurat: tests/test_ziggurat.py),
the compiled C against the VM bit for bit, noise reproducibility, limits and
quantization as the plant and the law see them, convergence to the continuous
loop as T_s -> 0, and every bad value refused by name.
"""

import numpy as np
import pytest
import scipy.linalg

import pvtol
from pvtol.contract import sampled
from pvtol.core import implementation
from pvtol.core.implementation import discrete_observer, observer_matrices, resolve
from pvtol.engines.compiled import Compiled
from pvtol.engines.select import default_backend
from pvtol.engines.vm import VirtualMachine

EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def vm(gen):
    return VirtualMachine(gen)


def _k(gen, controller):
    return pvtol.core.gains.gain_vector(gen, controller, pvtol.core.validation.resolve_parameters(gen, None))


# -- the implementation model ----------------------------------------------------------------------
def test_defaults_are_the_ideal_loop(gen):
    impl = resolve(gen.design, dt=0.01)
    assert impl.ideal and not impl.noisy and impl == pvtol.Implementation()
    assert impl.describe() == "continuous (ideal) loop"
    assert pvtol.simulate("adrc").implementation.ideal


@pytest.mark.parametrize(
    "kw, words",
    [
        (dict(sample_period=0.015), ["sample_period = 0.015", "not a multiple of dt = 0.01"]),
        (dict(sample_period=-0.01), ["sample_period", "> 0"]),
        (dict(sample_period=0.02, delay=0.03), ["delay = 0.03", "outside [0, sample_period]"]),
        (dict(sample_period=0.02, delay=0.005), ["delay = 0.005", "not a multiple of dt"]),
        (dict(sample_period=0.01, discretization="tustin"), ["discretization = 'tustin'", "'forward-euler'", "'zoh'"]),
        (dict(sample_period=0.01, noise={"z": 0.1}), ["unknown channel 'z'", "x_v, y_v, alpha, theta"]),
        (dict(sample_period=0.01, noise={"theta": -1.0}), ["noise['theta']", ">= 0"]),
        (dict(sample_period=0.01, noise=0.1), ["noise = 0.1", "dict"]),
        (dict(sample_period=0.01, quantization={"alpha": float("nan")}), ["quantization['alpha']", "finite"]),
        (dict(sample_period=0.01, actuator_lag=(0.1,)), ["actuator_lag", "(tau_u1, tau_u2)"]),
        (dict(sample_period=0.01, actuator_lag=-0.02), ["actuator_lag[0]", ">= 0"]),
        (dict(sample_period=0.01, limits={"u3_max": 1.0}), ["unknown key 'u3_max'", "u1_min"]),
        (dict(sample_period=0.01, limits={"u1_min": 5.0, "u1_max": 1.0}), ["u1_min = 5.0 > u1_max = 1.0"]),
        (dict(sample_period=0.01, limits={"u2_max": 0.0}), ["limits['u2_max'] = 0.0", "> 0"]),
        (dict(sample_period=0.01, limits={"u1_rate": 10.0}), ["limits['u1_rate']", "needs a lag", "actuator_lag[0]"]),
        (dict(actuator_lag=0.03), ["actuator_lag = (0.03, 0.03) given without a sample_period"]),
        (dict(noise={"x_v": 0.01}), ["noise given without a sample_period"]),
        (dict(sample_period=0.01, actuator_lag=0.002), ["actuator_lag[0] = 0.002", "too fast for RK4"]),
    ],
)
def test_bad_values_refused_by_name(kw, words):
    with pytest.raises(ValueError) as err:
        pvtol.simulate("adrc", horizon=0.1, **kw)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_design_toml_implementation_checked(tmp_path):
    from pvtol.contract.assumptions import DEFAULT_DESIGN, AssumptionsError, load_design

    text = DEFAULT_DESIGN.read_text()
    for old, new, words in [
        ('discretization = "forward-euler"', 'discretization = "tustin"', ["tustin", "allowed"]),
        ("delay = 0.0 ", "delay = -1.0 ", ["[implementation] delay = -1.0", ">= 0"]),
        ("u1_max = inf", "u1_max = nan", ["[implementation] u1_max", "inf or -inf"]),
        ("noise_std = [0.0, 0.0, 0.0, 0.0]", "noise_std = [0.0, -1.0, 0.0, 0.0]", ["noise_std[1] = -1.0"]),
    ]:
        assert old in text
        bad = tmp_path / "design.toml"
        bad.write_text(text.replace(old, new))
        with pytest.raises(AssumptionsError) as err:
            load_design(bad)
        for w in words:
            assert w in str(err.value), (w, str(err.value))


@pytest.mark.parametrize("delay_steps", [0, 1, 3, 4])
def test_schedule(delay_steps):
    """Samples every N steps; the command takes over D steps after its sample (at the next one for D = N)."""
    impl = implementation.Implementation(sample_period=0.04, delay=0.01 * delay_steps)
    d = implementation.step_inputs(impl, np.zeros((20, 3)), 20, 0.01, 0, None)
    j = np.arange(20)
    assert (d[:, 7] == (j % 4 == 0)).all()
    takes_over = (d[:, 8] + d[:, 9]) > 0
    expected = (j % 4 == delay_steps % 4) & ((j >= 4) if delay_steps == 4 else True)
    expected[0] = True  # the first command acts at once
    assert (takes_over == expected).all()
    assert d[0, 10] == 1 and d[1:, 10].sum() == 0
    assert not d[:, 3:7].any()  # no noise asked, none added


# -- the discrete observers ------------------------------------------------------------------------
def test_observer_matrices_reproduce_the_continuous_observer(gen):
    """A_o xo + B_m m + B_nu nu, with m, nu from the sampled law, is the generated observer_<c> right-hand side."""
    k = _k(gen, "adrc")
    p = np.array(gen.manifest["parameters"]["defaults"])
    A, Bm, Bn = observer_matrices(gen, "adrc", p, k)
    law = gen.load("sampled_law_adrc")
    obs = gen.load("observer_adrc")
    rng = np.random.default_rng(3)
    for _ in range(5):
        z, xo, t = rng.normal(size=4) * 0.1, rng.normal(size=16) * 0.1, float(rng.uniform(0, 30))
        out = law(z=z, xo=xo, t=t, p_model=p, k=k)
        lin = A @ xo + Bm @ np.array(out["m"]).ravel() + Bn @ np.array(out["nu"]).ravel()
        ref = np.array(obs(z=z, xo=xo, t=t, p_model=p, k=k)["xo_dot"]).ravel()
        # the same sums in another order: a few ulps of the largest term
        scale = (
            np.abs(A) @ np.abs(xo)
            + np.abs(Bm) @ np.abs(np.array(out["m"]).ravel())
            + np.abs(Bn) @ np.abs(np.array(out["nu"]).ravel())
        )
        assert np.all(np.abs(lin - ref) <= 64 * EPS * (scale + 1e-300))


def test_discretizations_against_their_definitions():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5)) - 2 * np.eye(5)
    Bm, Bn = rng.normal(size=(5, 2)), rng.normal(size=(5, 3))
    T, delay = 0.02, 0.005
    phi, gm, g0, g1 = discrete_observer(A, Bm, Bn, T, delay, "forward-euler")
    assert np.array_equal(phi, np.eye(5) + T * A) and np.array_equal(gm, T * Bm)
    assert np.allclose(g0 + g1, T * Bn, rtol=0, atol=4 * EPS * T * np.abs(Bn).max())
    phi, gm, g0, g1 = discrete_observer(A, Bm, Bn, T, delay, "zoh")
    # the exact solution of xo' = A xo + B_m m + B_nu nu over one period, by a fine RK4 (error ~ (h |A|)^4)
    x0, m, nu_new, nu_old = rng.normal(size=5), rng.normal(size=2), rng.normal(size=3), rng.normal(size=3)
    h, x = T / 4000, x0.copy()
    for i in range(4000):
        nu = nu_old if (i + 0.5) * h < delay else nu_new

        def f(v, nu=nu):
            return A @ v + Bm @ m + Bn @ nu

        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    exact = phi @ x0 + gm @ m + g0 @ nu_new + g1 @ nu_old
    norm_a = np.linalg.norm(A, 2)
    assert np.allclose(exact, x, rtol=0, atol=(h * norm_a) ** 4 * 10 + 1e-13)
    assert np.allclose(phi, scipy.linalg.expm(A * T), rtol=0, atol=1e-13)


def test_patterns_hold_every_discretization(gen):
    """q_vector refuses matrices with entries off the manifest's patterns: it builds for both methods."""
    k = _k(gen, "adrc")
    p = np.array(gen.manifest["parameters"]["defaults"])
    for method in ("forward-euler", "zoh"):
        impl = implementation.Implementation(sample_period=0.02, delay=0.01, discretization=method)
        q = implementation.q_vector(gen, "adrc", p, k, impl)
        assert q.size == sampled.q_size(gen.controller("adrc")["sampled"])
    assert len(gen.controller("adrc")["sampled"]["patterns"]["Phi"]) < 16 * 16  # block-diagonal, not dense


# -- the noise -------------------------------------------------------------------------------------
def test_noise_reproducible_and_apart_from_the_wind(gen):
    """The noise of a seed is drawn per sample up front: a longer run starts with the same noise, and turning on
    another channel or another std does not change a channel's draws; the wind does not depend on the noise."""
    kw = dict(sample_period=0.02, wind_seed=7)
    a = pvtol.simulate("adrc", horizon=4.0, noise={"theta": 1e-3}, **kw)
    b = pvtol.simulate("adrc", horizon=8.0, noise={"theta": 1e-3}, **kw)
    assert np.array_equal(a.x, b.x[: a.x.shape[0]])
    impl = implementation.Implementation(
        sample_period=0.02, noise={"x_v": 0.0, "y_v": 0.0, "alpha": 0.0, "theta": 1e-3}
    )
    impl2 = implementation.Implementation(
        sample_period=0.02, noise={"x_v": 1e-2, "y_v": 0.0, "alpha": 0.0, "theta": 1e-3}
    )
    d1 = implementation.step_inputs(impl, np.zeros((400, 3)), 400, 0.01, 7, gen)
    d2 = implementation.step_inputs(impl2, np.zeros((400, 3)), 400, 0.01, 7, gen)
    assert np.array_equal(d1[:, 6], d2[:, 6]) and d2[:, 3].any() and not d1[:, 3].any()
    assert np.array_equal(a.wind, pvtol.simulate("adrc", horizon=4.0, **kw).wind)
    assert not np.array_equal(a.x, pvtol.simulate("adrc", horizon=4.0, **kw).x)
    c = pvtol.simulate("adrc", horizon=4.0, noise={"theta": 1e-3}, noise_seed=8, **kw)
    assert np.array_equal(a.wind, c.wind) and not np.array_equal(a.x, c.x)


# -- the closed loop -------------------------------------------------------------------------------
CASES = [
    ("adrc", dict(sample_period=0.01)),
    (
        "adrc",
        dict(
            sample_period=0.02,
            discretization="zoh",
            delay=0.01,
            actuator_lag=(0.03, 0.02),
            noise={"x_v": 2e-3, "y_v": 2e-3, "alpha": 1e-3, "theta": 1e-3},
            wind_seed=3,
            limits={"u1_max": 40.0, "u2_max": 5.0, "u1_rate": 400.0},
        ),
    ),
    ("adrc-printed", dict(sample_period=0.01, delay=0.01, quantization={"x_v": 1e-3, "theta": 1e-3})),
    ("smc", dict(sample_period=0.01, noise={"theta": 1e-3}, wind_seed=4, actuator_lag=0.02)),
]


@pytest.mark.parametrize("controller, kw", CASES, ids=lambda c: c if isinstance(c, str) else "")
def test_compiled_equals_vm(gen, vm, controller, kw):
    be = default_backend(gen)
    assert isinstance(be, Compiled)
    a = pvtol.simulate(controller, horizon=6.0, backend=vm, **kw)
    b = pvtol.simulate(controller, horizon=6.0, backend=be, **kw)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) and np.array_equal(a.observer, b.observer)
    assert a.metrics == b.metrics
    for name in a.signals:
        assert np.array_equal(a.signals[name], b.signals[name]), name


def test_received_input_follows_limits_and_delay(gen):
    u1_max = 17.68  # just above the hover thrust g (m_v + m_p): the take-off needs more
    r = pvtol.simulate("adrc", horizon=12.0, sample_period=0.04, delay=0.02, limits={"u1_max": u1_max, "u2_max": 0.5})
    assert r.u[:, 0].max() == u1_max and np.abs(r.u[:, 1]).max() <= 0.5  # the limits act
    # without lag the received input changes only where a command takes over: 2 steps after each sample
    changes = np.flatnonzero(np.any(np.diff(r.u, axis=0) != 0, axis=1)) + 1
    assert changes.size and np.all(changes % 4 == 2)
    # the commands are the held law outputs, the received input their clipped values
    # the command of the sample at step 4 k (held from row 4 k of the signals) acts from step 4 k + 2, clipped
    cmd, recv = r.signals["u_1"][0::4], r.u[2::4, 0]
    n = min(cmd.size, recv.size)
    assert np.array_equal(np.minimum(cmd[:n], u1_max), recv[:n])
    assert (cmd > u1_max).any()


def test_quantized_measurement_reaches_the_law():
    """With y_v quantized and no noise, y_d - e_y (the measured height) is a multiple of the step."""
    step = 0.01
    r = pvtol.simulate("adrc", horizon=12.0, sample_period=0.02, quantization={"y_v": step})
    y_meas = r.signals["y_d"] - r.signals["e_y"]
    assert np.all(np.abs(y_meas / step - np.round(y_meas / step)) < 1e-9)
    assert np.ptp(y_meas) > 0.5  # it took off


def test_actuator_lag_is_a_first_order_response():
    """With a lag tau the received u_1 moves towards the command by 1 - exp(-dt/tau) a step (RK4's error ~
    (dt/tau)^5)."""
    tau = 0.05
    r = pvtol.simulate("adrc", horizon=12.0, dt=0.005, sample_period=0.01, actuator_lag=(tau, tau))
    cmd = r.signals["u_1"]
    a = r.u[:, 0]
    j = np.arange(1, a.size - 1)
    j = j[j % 2 == 1]  # steps within a period: the command is held across them
    ratio = (a[j + 1] - cmd[j]) / np.where(a[j] - cmd[j] == 0, np.nan, a[j] - cmd[j])
    ok = np.isfinite(ratio) & (np.abs(a[j] - cmd[j]) > 1e-6)
    z = -0.005 / tau
    rk4 = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24  # RK4's exact amplification of a linear mode
    assert ok.sum() > 100 and np.allclose(ratio[ok], rk4, rtol=0, atol=1e-6)


@pytest.mark.slow
def test_sampling_converges_to_the_continuous_loop():
    """The indices of the sampled loop tend to the continuous loop's at O(T_s) (forward Euler, a held input)."""
    ref = pvtol.simulate("adrc", dt=0.0005).metrics["int_alpha_sq"]
    err = [
        abs(pvtol.simulate("adrc", dt=0.0005, sample_period=T).metrics["int_alpha_sq"] - ref)
        for T in (0.004, 0.002, 0.001)
    ]
    assert err[0] > err[1] > err[2]
    for coarse, fine in zip(err, err[1:]):
        assert 1.5 < coarse / fine < 2.7  # first order: halving T_s halves the error

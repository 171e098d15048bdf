"""The controller's own implementation choices (issue 32): applied-input observers with the controller's actuator
model, the bumpless start, the current estimator, and their software-in-the-loop replay.

Each against an independent computation: the observers' input against the input the plant receives (read from
the sampled loop's own state), the lag model against the plant's RK4-integrated actuator, the start against the
measurements, the current estimator's poles against exp(lambda T_s) of the continuous design, the linear
analysis against one period of the nonlinear loop, and the flight library against pvtol.simulate bit for bit.
The defaults are the paper's: the rest of the suite's golden values hold them.
"""

import math
import shutil

import numpy as np
import pytest
from conditioning import eigenvalue_bound

import pvtol
from pvtol.contract import sampled
from pvtol.core import gains
from pvtol.core import implementation as im
from pvtol.core.implementation import Implementation
from pvtol.engines.backend import sampled_state_names
from pvtol.engines.select import default_backend
from pvtol.interface.cli import main
from pvtol.studies import sampled_analysis as sa
from pvtol.studies.simulation import initial_state, sampled_initial_state

GEN = pvtol.default_generated()
P = GEN.default_parameters()
K = gains.gain_vector(GEN, "adrc", P, None)
ENTRY = GEN.controller("adrc")["sampled"]
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")


def _trajectory(impl, n_steps=3000, dt=0.001, theta0=0.1):
    """The sampled loop's whole state xa (every row a step) and the input the plant receives, no wind."""
    kq = np.concatenate([K, im.q_vector(GEN, "adrc", P, K, impl)])
    ds = im.step_inputs(impl, np.zeros((n_steps, 3)), n_steps, dt, 0, GEN)
    xa0 = sampled_initial_state(GEN, "adrc", initial_state(GEN, "adrc", theta0))
    t = np.arange(n_steps + 1) * dt
    X, Y, _ = default_backend(GEN).trajectory_signals("adrc", n_steps, xa0, t, ds, P, P, kq, dt, sampled=True)
    return X, Y[:, -2:], sampled_state_names(GEN.controller("adrc"))


def test_the_observers_model_and_correction_rebuild_their_matrices():
    """observer_model_<c>: A_o = A_model - L C and B_m = B_known + L; the model holds no correction gain (moving
    an observer bandwidth moves L only), and each block estimates one measured output."""
    A_o, B_m, _ = im.observer_matrices(GEN, "adrc", P, K)
    A, Bk, L = im.observer_model(GEN, "adrc", P, K)
    C = im.estimate_matrix(GEN, "adrc")
    assert np.array_equal(A - L @ C, A_o) and np.array_equal(Bk + L, B_m)
    k2 = gains.gain_vector(GEN, "adrc", P, {"omega_n_alpha": 2 * GEN.design["alpha_loop"]["omega_n_alpha"]})
    A2, Bk2, L2 = im.observer_model(GEN, "adrc", P, k2)
    assert np.array_equal(A2, A) and np.array_equal(Bk2, Bk) and not np.array_equal(L2, L)
    names = ENTRY["observer_names"]
    assert [names[i] for _, i in ENTRY["estimates"]] == ["e1_alpha_hat", "e1_y_hat", "F1_hat", "F3_hat"]


@pytest.mark.parametrize("delay", [0.0, 0.004])
def test_applied_input_is_what_the_plant_receives(delay):
    """With the controller's limits the plant's and no lag, the alpha observer's u_2 at each sample is the torque
    the plant receives over the period from t_k + delay (clipped: 10 N m); with a wider model it is not."""
    base = Implementation(sample_period=0.01, delay=delay, limits={"u2_max": 10.0}, observer_input="applied")
    N, D = 10, round(delay / 0.001)
    for impl, equal in ((base, True), (base.replace(controller_limits={"u2_max": 20.0}), False)):
        X, U, names = _trajectory(impl)
        rows = np.arange(1, X.shape[0] - N, N)  # the state just after each sample
        nu = X[rows, names.index("nu_u_2_last")]
        received = U[rows - 1 + D, 1]
        assert np.abs(U[:, 1]).max() == pytest.approx(10.0)
        assert np.array_equal(nu, received) == equal, np.abs(nu - received).max()


def test_the_lag_model_is_the_plants_lag_when_they_agree():
    """A lag model equal to the motors' (20 ms, no rate limit) gives, at the samples, the actuator's output the
    plant integrates by RK4 at dt = 1 ms: they differ by RK4's error on a'=(c-a)/tau, O((dt/tau)^4) of |c|
    (dt/tau = 0.05: 6e-6), not by the 35 ms lag a wrong model assumes."""
    base = Implementation(
        sample_period=0.01, actuator_lag=0.02, limits={"u2_max": 10.0}, observer_input="applied"
    ).replace(controller_actuator_lag=0.02)
    errors = []
    for impl in (base, base.replace(controller_actuator_lag=0.035)):
        X, _, names = _trajectory(impl, n_steps=2000)
        rows = np.arange(10, X.shape[0], 10)  # the state at each sample, before it
        model = X[rows, names.index("model_u_2")]
        plant = X[rows, names.index("actuator_u_2")]
        errors.append(np.abs(model - plant).max() / np.abs(plant).max())
    assert errors[0] < (0.001 / 0.02) ** 4 * 10, errors
    assert errors[1] > 100 * errors[0], errors


def test_measured_start_starts_the_estimates_at_the_measurements():
    """At the first sample the observer errors O_alpha, O_y, O_F1, O_F3 (measurement - estimate) are the
    measurements themselves from a zero start, and 0 from a measured one; later samples differ as they come."""
    zero = pvtol.simulate("adrc", dt=0.001, sample_period=0.01, horizon=0.5)
    measured = pvtol.simulate("adrc", dt=0.001, sample_period=0.01, horizon=0.5, observer_start="measured")
    for name in ("O_alpha", "O_y", "O_F1", "O_F3"):
        assert measured.signals[name][0] == 0.0, name
    # theta0 = 0.1 rad: F_1 = theta - x / l_p = 0.1 and F_3 = g theta (1 + m_p / m_v) / ... from the measurement
    assert zero.signals["O_F1"][0] == pytest.approx(zero.signals["F_1"][0]) and zero.signals["F_1"][0] > 0
    assert zero.signals["O_F3"][0] == pytest.approx(zero.signals["F_3"][0]) and zero.signals["F_3"][0] > 1
    peak = [np.abs(r.u[r.t <= 0.5, 1]).max() for r in (zero, measured)]
    assert peak[1] < peak[0] / 3, peak  # the bumpless start takes away the first samples' torque spike


@pytest.mark.parametrize("method", ["forward-euler", "zoh"])
@pytest.mark.parametrize("T", [0.001, 0.01, 0.03])
def test_current_estimator_poles_are_the_continuous_designs_mapped(method, T):
    """Each block's error matrix (I - L_d C) Phi has the poles exp(lambda T) ('zoh') or 1 + lambda T
    ('forward-euler') of the continuous ESO's lambda, within twice their conditioning bound in the delta
    form (M - I) / T, whose eigenvalues are those of the continuous design to O(T) (tests/conditioning.py)."""
    impl = Implementation(sample_period=T, discretization=method, estimator="current")
    mats = im.discrete_matrices(GEN, "adrc", P, K, impl)
    A_o = im.observer_matrices(GEN, "adrc", P, K)[0]
    C = im.estimate_matrix(GEN, "adrc")
    for rows, _ in im.observer_blocks(GEN, "adrc"):
        ix = np.ix_(rows, rows)
        err = (np.eye(len(rows)) - mats["L"][rows] @ C[:, rows]) @ mats["Phi"][ix]
        lam = np.linalg.eigvals(A_o[ix])
        want = np.expm1(lam * T) / T if method == "zoh" else lam
        D = (err - np.eye(len(rows))) / T
        ev = np.linalg.eigvals(D)
        for i in range(len(rows)):
            b = eigenvalue_bound(D, i)
            # the wanted pole nearest to this computed one, within the cluster's bound of D and of A_o's
            scale = eigenvalue_bound(A_o[ix], int(np.argmin(np.abs(lam - want[i] if method != "zoh" else lam))))
            tol = 2 * (b["bound"] + scale["bound"] * (1 + abs(lam).max() * T))
            assert np.min(np.abs(want - ev[i])) <= tol, (rows.tolist(), ev[i], want, tol)


def test_current_estimator_gain_can_be_wrong():
    """The pole check can fail: the predictive form's gain (L_d = T L of the continuous design) puts the current
    estimator's poles elsewhere at a coarse period."""
    T = 0.03
    impl = Implementation(sample_period=T, discretization="zoh", estimator="current")
    mats = im.discrete_matrices(GEN, "adrc", P, K, impl)
    _, _, L = im.observer_model(GEN, "adrc", P, K)
    A_o = im.observer_matrices(GEN, "adrc", P, K)[0]
    C = im.estimate_matrix(GEN, "adrc")
    rows = im.observer_blocks(GEN, "adrc")[0][0]
    ix = np.ix_(rows, rows)
    naive = np.linalg.eigvals((np.eye(len(rows)) - T * L[rows] @ C[:, rows]) @ mats["Phi"][ix])
    want = np.exp(np.linalg.eigvals(A_o[ix]) * T)
    assert max(np.min(np.abs(want - z)) for z in naive) > 1e-3


@pytest.mark.parametrize(
    "kw",
    [
        {"estimator": "current"},
        {"estimator": "current", "discretization": "zoh", "delay": 0.01},
        {"observer_input": "applied", "controller_actuator_lag": 0.03, "actuator_lag": 0.02},
        {"observer_input": "applied", "controller_actuator_lag": (0.0, 0.02), "delay": 0.01, "estimator": "current"},
    ],
)
def test_the_matrix_is_one_period_of_the_sampled_loop(kw):
    """The discrete matrix of the analysis (current estimator; the lag model's states) predicts one period of the
    nonlinear sampled loop from its own state at a sample to second order: the one-step relative deviation falls
    tenfold with the amplitude."""
    T, N = 0.02, 10
    impl = Implementation(sample_period=T, **kw)
    fn = sa.jacobians(GEN, "adrc")
    from pvtol.studies.equilibrium import _params

    J = {k: np.array(v) for k, v in fn(x=np.zeros(24), params=_params(GEN, "adrc", P, P, K)).items()}
    M = sa.discrete_matrix(J, impl, im.observer_blocks(GEN, "adrc"))
    k0 = gains.gain_vector(GEN, "adrc", P, {"A_ref": 0.0})
    lagged = [i for i in range(2) if impl.actuator_lag[i] > 0]
    modelled = [i for i in range(2) if impl.controller_actuator_lag[i] > 0]
    rel = []
    kq = np.concatenate([k0, im.q_vector(GEN, "adrc", P, k0, impl)])
    n = 40 * N
    ds = im.step_inputs(impl, np.zeros((n, 3)), n, T / N, 0, GEN)

    def run(theta0):
        xa0 = sampled_initial_state(GEN, "adrc", initial_state(GEN, "adrc", theta0))
        return default_backend(GEN).trajectory_signals(
            "adrc", n, xa0, np.arange(n + 1) * T / N, ds, P, P, kq, T / N, sampled=True
        )[0]

    rest = run(0.0)  # hover: the equilibrium the matrix is the Jacobian at (the held thrust is g (m_v + m_p))
    for theta0 in (1e-2, 1e-3):
        X = run(theta0) - rest
        names = sampled_state_names(GEN.controller("adrc"))
        cols = list(range(8)) + [names.index(f"actuator_u_{i + 1}") for i in lagged]
        cols += [names.index(o) for o in ENTRY["observer_names"]]
        if impl.delay > 0:
            cols += [names.index(f"{v}_last") for v in ENTRY["nu_names"]] + [names.index(f"u_{i}_next") for i in (1, 2)]
        cols += [names.index(f"model_u_{i + 1}") for i in modelled]
        S = X[::N][1:, cols]  # the states at samples 1, 2, ...: after the first sample's special rules
        assert S.shape[1] == M.shape[0]
        pred = S[:-1] @ M.T
        rel.append(np.abs(S[1:] - pred).max() / np.abs(S[1:] - S[:-1]).max())
    assert rel[1] < rel[0] / 5, rel


def test_current_estimator_tolerates_longer_periods():
    """The equivalent abscissa of the sampled loop at hover: at 30 ms (zoh) the predictive loop is unstable and
    the current estimator's stable; the linear verdicts are confirmed by the nonlinear runs."""
    pred = pvtol.analyze("adrc", sample_period=0.03, discretization="zoh")
    cur = pvtol.analyze("adrc", sample_period=0.03, discretization="zoh", estimator="current")
    assert not pred["stable"] and cur["stable"], (pred["spectral_abscissa"], cur["spectral_abscissa"])
    for est, flies in (("predictive", False), ("current", True)):
        r = pvtol.simulate("adrc", dt=0.001, sample_period=0.03, discretization="zoh", estimator=est)
        assert (not r.metrics["diverged"] and r.metrics["settled"]) == flies, est


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"observer_input": "sensed"}, r"observer_input = 'sensed'; allowed: 'commanded', 'applied'"),
        ({"observer_start": "warm"}, r"observer_start = 'warm'; allowed: 'zero', 'measured'"),
        ({"estimator": "kalman"}, r"estimator = 'kalman'; allowed: 'predictive', 'current'"),
        ({"controller_limits": {"u2_max": 5}}, r"controller_limits given with observer_input = 'commanded'"),
        ({"controller_actuator_lag": 0.02}, r"controller_actuator_lag given with observer_input = 'commanded'"),
        (
            {"observer_input": "applied", "controller_limits": {"u1_rate": 5}},
            r"controller_limits: unknown key 'u1_rate'; allowed: u1_min, u1_max, u2_max",
        ),
        ({"observer_input": "applied", "controller_actuator_lag": -1}, r"controller_actuator_lag\[0\] = -1.0"),
    ],
)
def test_bad_choices_refused_by_name(kw, match):
    with pytest.raises(ValueError, match=match):
        Implementation(sample_period=0.01, **kw)


def test_choices_need_a_sample_period_and_tune_refuses_the_zoh():
    with pytest.raises(ValueError, match=r"estimator given without a sample_period \(a simulation\)"):
        pvtol.simulate("adrc", estimator="current")
    with pytest.raises(ValueError, match=r"estimator given without a sample_period \(the linear analysis\)"):
        pvtol.analyze("adrc", estimator="current")
    with pytest.raises(ValueError, match="discretization = 'zoh': the tuning gradient"):
        pvtol.tune("adrc", sample_period=0.01, estimator="current", discretization="zoh")


def test_the_choices_describe_and_round_trip():
    impl = Implementation(
        sample_period=0.01, observer_input="applied", controller_limits={"u2_max": 8.0}, estimator="current"
    )
    assert "observer_input applied" in impl.describe() and "controller limits u2_max=8" in impl.describe()
    assert Implementation(**impl.as_dict()) == impl
    assert impl.replace(controller_limits={"u1_max": 20.0}).model_limits == {
        "u1_min": -math.inf,
        "u1_max": 20.0,
        "u2_max": 8.0,
        "f_max": math.inf,
    }
    assert Implementation(sample_period=0.01, limits={"u2_max": 9.0}).model_limits["u2_max"] == 9.0
    assert Implementation().paper_controller and not impl.paper_controller


def test_cli_flags_reach_the_run_and_bad_ones_name_the_flag(capsys, tmp_path):
    code = main(["simulate", "--controller", "adrc", "--sample-period", "0.01", "--estimator", "kalman"])
    assert code == 2 and "argument --estimator: invalid choice: 'kalman'" in capsys.readouterr().err
    code = main(["simulate", "--controller", "adrc", "--sample-period", "0.01", "--controller-lag", "0.02"])
    assert code == 2 and "argument --controller-lag: controller_actuator_lag given" in capsys.readouterr().err
    code = main(
        [
            "simulate",
            "--controller",
            "adrc",
            "--sample-period",
            "0.01",
            "--dt",
            "0.001",
            "--horizon",
            "1",
            "--observer-start",
            "measured",
            "--no-wind",
            "--json",
        ]
    )
    assert code == 0 and '"observer_start": "measured"' in capsys.readouterr().out


@needs_cc
@pytest.mark.parametrize("discretization", ["forward-euler", "zoh"])
def test_sil_with_every_option_is_bit_for_bit(tmp_path, discretization):
    """The exported library with every option on (applied input with the controller's limits and lag model,
    measured start, current estimator, a delay) replays pvtol.simulate bit for bit in forward Euler; the zoh's
    init computes its exponentials in C (within their conditioning, not necessarily the bits). A changed gain
    makes the verdict false."""
    out = tmp_path / "flight"
    pvtol.export(
        "adrc",
        0.02,
        out,
        delay=0.01,
        discretization=discretization,
        observer_input="applied",
        controller_limits={"u2_max": 10.0},
        controller_actuator_lag=0.02,
        observer_start="measured",
        estimator="current",
    )
    plant = Implementation(sample_period=0.02, actuator_lag=0.03, limits={"u2_max": 10.0}, noise={"alpha": 1e-3})
    # the measured start makes the paper's design drop the pendulum at 1.3 s (docs/vehicle.md): replay 1 s
    r = pvtol.sil(out, implementation=plant, scenario=pvtol.Scenario(dt=0.002, horizon=1.0))
    assert r.steps == 500
    if discretization == "forward-euler":
        assert r.bit_for_bit, {k: v for k, v in r.differences.items() if v}
    else:  # within the exponential's conditioning (the model's chains are nilpotent: here even the bits)
        assert max(r.differences.values()) < 1e-6
    src = out / "pvtol_adrc.c"
    src.write_text(
        src.read_text().replace(
            "const pvtol_adrc_params pvtol_adrc_default_params = {\n  {",
            "const pvtol_adrc_params pvtol_adrc_default_params = {\n  {1.0001 * ",
        )
    )
    assert not pvtol.sil(out, implementation=plant, scenario=pvtol.Scenario(dt=0.002, horizon=0.2)).bit_for_bit


@needs_cc
def test_cli_sil_reports_and_fails_on_a_difference(tmp_path, capsys):
    out = tmp_path / "f"
    assert (
        main(
            [
                "export",
                "--controller",
                "adrc",
                "--sample-period",
                "0.02",
                "--out",
                str(out),
                "--observer-input",
                "applied",
                "--controller-limit",
                "u2_max=10",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["sil", str(out), "--dt", "0.002", "--horizon", "2", "--limit", "u2_max=10"]) == 0
    text = capsys.readouterr().out
    assert "verdict: bit for bit" in text and "u_2 received" in text
    meta = out / "pvtol_adrc.json"
    meta.write_text(meta.read_text().replace('"observer_input": "applied"', '"observer_input": "commanded"', 1))
    assert main(["sil", str(out), "--dt", "0.002", "--horizon", "2", "--limit", "u2_max=10"]) == 1
    assert "verdict: differs" in capsys.readouterr().out
    assert main(["sil", str(tmp_path / "nothing")]) == 2
    assert "no such directory" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("mixer", "u", "f"),
    [
        # within the limits every mixer gives the split itself: f = ((u_1 - u_2/a)/2, (u_1 + u_2/a)/2), a = 1 m
        ("attitude", (10.0, 2.0), (4.0, 6.0)),
        ("thrust", (10.0, 2.0), (4.0, 6.0)),
        ("clip", (10.0, 2.0), (4.0, 6.0)),
        # f_max = 8: a torque beyond what thrust allows; attitude keeps u_2 = 6 and gives up thrust (u_1 = 10)
        ("attitude", (14.0, 6.0), (2.0, 8.0)),
        ("thrust", (14.0, 6.0), (6.0, 8.0)),
        ("clip", (14.0, 6.0), (4.0, 8.0)),
        # no reverse thrust: a torque at low thrust; thrust priority keeps u_1 = 2, the torque is cut to 2
        ("attitude", (2.0, 6.0), (0.0, 6.0)),
        ("thrust", (2.0, 6.0), (0.0, 2.0)),
        ("clip", (2.0, 6.0), (0.0, 4.0)),
    ],
)
def test_the_mixer_gives_up_what_its_priority_says(mixer, u, f):
    """sampled.mix with f_max = 8 N, a = 1 m against hand-worked cases (each rotor in [0, 8])."""
    import casadi as ca

    out = np.array(ca.DM(sampled.mix(ca.DM(u), 1.0, 8.0, ca.DM(sampled.MIXER_FLAGS[mixer])))).ravel()
    assert out.tolist() == list(f)
    got = np.array(ca.DM(sampled.unmix(ca.DM(out), 1.0))).ravel()
    if mixer == "attitude" and abs(u[1]) <= 8.0:
        assert got[1] == u[1]  # the torque kept
    if mixer == "thrust" and 0 <= u[0] <= 16.0:
        assert got[0] == u[0]  # the thrust kept


def test_rotors_in_the_plant_and_in_the_controllers_model():
    """With rotors (f_max = 9 N, attitude priority) the plant receives rotor thrusts in [0, f_max], the torque as
    commanded wherever |u_2| <= a f_max, and the applied-input observers are told exactly what it receives."""
    impl = Implementation(sample_period=0.01, actuators="rotors", limits={"f_max": 9.0}, observer_input="applied")
    X, U, names = _trajectory(impl)
    a = im.moment_arm(GEN)
    f1, f2 = (U[:, 0] - U[:, 1] / a) / 2, (U[:, 0] + U[:, 1] / a) / 2
    tiny = 1e-12 * 9.0
    assert f1.min() >= -tiny and f2.min() >= -tiny and max(f1.max(), f2.max()) <= 9.0 + tiny
    assert max(f1.max(), f2.max()) >= 9.0 - tiny  # the limit acts in this run
    rows = np.arange(1, X.shape[0] - 10, 10)
    assert np.array_equal(X[rows, names.index("nu_u_2_last")], U[rows - 1, 1])
    box = _trajectory(impl.replace(actuators="box", limits={"f_max": math.inf}))[1]
    assert not np.array_equal(box, U)


def test_rotor_choices_refused_by_name():
    with pytest.raises(ValueError, match=r"limits\['f_max'\] = 9.0 with actuators = 'box'"):
        Implementation(sample_period=0.01, limits={"f_max": 9.0})
    with pytest.raises(ValueError, match=r"limits\['u2_max'\] = 5.0 with actuators = 'rotors': the rotors' limit is"):
        Implementation(sample_period=0.01, actuators="rotors", limits={"u2_max": 5.0})
    with pytest.raises(ValueError, match="mixer = 'thrust' with actuators = 'box'"):
        Implementation(sample_period=0.01, mixer="thrust")
    with pytest.raises(ValueError, match="actuators given without a sample_period"):
        pvtol.simulate("adrc", actuators="rotors")
    with pytest.raises(ValueError, match="unequal lags"):
        pvtol.analyze("adrc", sample_period=0.01, actuators="rotors", actuator_lag=(0.02, 0.03))
    same = pvtol.analyze("adrc", sample_period=0.01, actuators="rotors", actuator_lag=0.02, limits={"f_max": 9.0})
    assert same["eigenvalues"] == pvtol.analyze("adrc", sample_period=0.01, actuator_lag=0.02)["eigenvalues"]


@needs_cc
def test_sil_with_rotors_is_bit_for_bit(tmp_path):
    """The export with rotors (its model's f_max and mixer) replays pvtol.simulate bit for bit, and its step
    returns the rotor commands."""
    out = tmp_path / "rotors"
    exp = pvtol.export(
        "adrc",
        0.02,
        out,
        actuators="rotors",
        mixer="thrust",
        observer_input="applied",
        controller_limits={"f_max": 9.0},
    )
    assert exp.meta["defaults"]["f_max"] == 9.0 and exp.meta["defaults"]["mixer"] == 1
    plant = Implementation(sample_period=0.02, actuators="rotors", mixer="thrust", limits={"f_max": 9.0})
    r = pvtol.sil(out, implementation=plant, scenario=pvtol.Scenario(dt=0.002, horizon=2.0))
    assert r.bit_for_bit, {k: v for k, v in r.differences.items() if v}


def test_sweep_specs_take_the_choices_and_refuse_bad_ones_by_name():
    """A sweep spec's [implementation] takes the controller's choices and the rotors; each point's
    Implementation carries them; a bad name is refused naming the key."""
    from pvtol.studies.sweeps.spec import SpecError, load_spec

    base = {
        "name": "t",
        "controllers": ["adrc"],
        "seeds": 2,
        "scenario": {"horizon": 1.0, "dt": 0.001},
        "axes": {"m_p": {"vary": "plant", "values": [0.25, 0.35]}},
    }
    table = {
        "sample_period": 0.01,
        "estimator": "current",
        "observer_input": "applied",
        "controller_limits": {"f_max": 9.0},
        "actuators": "rotors",
        "mixer": "thrust",
        "limits": {"f_max": 10.0},
    }
    s = load_spec({**base, "implementation": table}, GEN)
    impl = s.arguments(next(iter(s.points())))["implementation"]
    assert (impl.estimator, impl.observer_input, impl.actuators, impl.mixer) == (
        "current",
        "applied",
        "rotors",
        "thrust",
    )
    assert impl.model_limits["f_max"] == 9.0 and impl.limits["f_max"] == 10.0
    with pytest.raises(SpecError, match=r"implementation.estimator = 3: expected a name, one of 'predictive'"):
        load_spec({**base, "implementation": {"sample_period": 0.01, "estimator": 3}}, GEN)
    with pytest.raises((SpecError, ValueError), match=r"mixer = 'fast'; allowed: 'attitude', 'thrust', 'clip'"):
        load_spec({**base, "implementation": {"sample_period": 0.01, "actuators": "rotors", "mixer": "fast"}}, GEN)


def test_the_choices_study_rows():
    """controller_choices_study: one row a rate, motor and choice; a lag model of None is the motors' own, a rotor
    row has the rotor limits in place of the box; the render names them."""
    from pvtol.studies import vehicle

    choices = {
        k: vehicle.CHOICES[k] for k in ("paper: commanded, zero start, predictive", "applied, lag model = motors")
    }
    choices["rotors, attitude priority, current"] = vehicle.CHOICES["rotors, attitude priority, current"]
    rows = vehicle.controller_choices_study(
        runs=2, rates=(200,), motors=(0.02,), choices=choices, scenario=pvtol.Scenario(horizon=2.0)
    )
    assert [r.configuration.split(": ", 1)[1] for r in rows] == list(choices)
    assert all(r.runs == 2 and r.rate == 200 for r in rows)
    assert all(r.indices["peak_u2_first_second"]["mean"] > 0 for r in rows)
    text = vehicle.render_choices(rows)
    assert "| 200 Hz | 20 ms motors | rotors, attitude priority, current | 2 |" in text


@pytest.mark.parametrize("T", [0.001, 0.01, 0.03])
def test_the_tuners_current_gain_is_the_analysis_one(T):
    """The forward-Euler current estimator's gain as a CasADi expression (Faddeev-LeVerrier and Ackermann, what the
    tuner differentiates) equals python-control's acker on the same poles, within the conditioning of the
    placement (the delta form's observability matrix, cond O ~ 1e3 here: 1e-9 relative allows it 1e4 times eps);
    and it moves with the observer gains."""
    import casadi as ca

    impl = Implementation(sample_period=T, estimator="current")
    A_o = im.observer_matrices(GEN, "adrc", P, K)[0]
    blocks = im.observer_blocks(GEN, "adrc")
    C = im.estimate_matrix(GEN, "adrc")
    ref = im.discrete_matrices(GEN, "adrc", P, K, impl)["L"]
    expr = im.current_gain_forward_euler(ca.DM(A_o), im.constant_observer_model(GEN, "adrc"), C, blocks, T)
    got = np.zeros_like(ref)
    for (r, c), v in expr.items():
        got[r, c] = float(v)
    assert np.abs(got - ref).max() <= 1e-9 * np.abs(ref).max()
    k2 = gains.gain_vector(GEN, "adrc", P, {"omega_n_y": 2 * GEN.design["height_loop"]["omega_n_y"]})
    A2 = im.observer_matrices(GEN, "adrc", P, k2)[0]
    moved = im.current_gain_forward_euler(ca.DM(A2), im.constant_observer_model(GEN, "adrc"), C, blocks, T)
    assert any(float(moved[key]) != float(expr[key]) for key in expr)


@pytest.mark.parametrize("kw", [{"estimator": "current"}, {"estimator": "current", "delay": 0.004}, {}])
def test_the_tuners_q_is_the_simulations(kw):
    """The tuner's q as an expression of the gains (forward Euler: the current estimator's model matrices and its
    gain) is the simulation's q_vector at the gains, entry by entry within rounding."""
    import casadi as ca

    from pvtol.studies.tuning import objective

    impl = Implementation(sample_period=0.01, **kw)
    tail = objective.q_tail(GEN, "adrc", P, K, impl)
    k = ca.SX.sym("k", K.size)
    q = ca.Function("q", [k], [objective.sampled_q(GEN, "adrc", P, k, impl, tail)])
    got = np.array(q(K)).ravel()
    want = im.q_vector(GEN, "adrc", P, K, impl)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want[np.isfinite(want)]).max())


@pytest.mark.parametrize("method", ["forward-euler", "zoh"])
def test_the_current_estimators_largest_period_predicts_the_nonlinear_loop(method):
    """docs/sampled-analysis.md's current-estimator columns: the scenario (no wind, dt = T_s / 3, 30 s) at 0.9 x
    the bisected largest stable T_s flies and settles; at 1.1 x it diverges (forward Euler) or oscillates
    without settling (zoh: the linear loop's equivalent abscissa there is positive but small)."""
    from pvtol.studies.stability_map import stability_boundary

    b = stability_boundary("adrc", "sample_period", discretization=method, estimator="current")
    T = b["value"]
    assert T is not None and b["stable_at_lo"] and not b["stable_throughout"]
    pred = stability_boundary("adrc", "sample_period", discretization=method)["value"]
    assert T > 1.8 * pred  # about twice the predictive form's (docs: 0.059 and 0.084 s against 0.032 and 0.028)

    def run(period):
        steps = round(30.0 / period)
        return pvtol.simulate(
            "adrc",
            sample_period=period,
            dt=period / 3,
            horizon=steps * period,
            discretization=method,
            estimator="current",
        )

    below, above = run(0.9 * T), run(1.1 * T)
    assert not below.metrics["diverged"] and below.metrics["settled"]
    assert above.metrics["diverged"] or not above.metrics["settled"]

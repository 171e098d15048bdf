"""The linear analysis of the implementation model (pvtol.studies.sampled_analysis) and its maps and boundaries.

Against known cases: without lag the loop built from plant_ode, sampled_law_<c> and observer_matrices_<c>
is the continuous closed loop's Jacobian (within the conditioning of its eigenvalues); as T_s -> 0 the
equivalent abscissa tends to the continuous abscissa at first order; one period of the nonlinear sampled
simulation is the discrete matrix to second order in the amplitude. And the issue's test: the largest
stable sample period and lag that the linear analysis bisects separate bounded runs of the scenario from
diverged ones (0.9 x and 1.1 x the boundary).
"""

import json

import numpy as np
import pytest
import scipy.linalg as sla
from conditioning import backward_error, eigenvalue_bound

import pvtol
from pvtol.core import gains
from pvtol.core.implementation import Implementation
from pvtol.studies import sampled_analysis as sa
from pvtol.studies.simulation import initial_state
from pvtol.studies.stability_map import stability_boundary

GEN = pvtol.default_generated()
P = GEN.default_parameters()
K = gains.gain_vector(GEN, "adrc", P, None)
X0 = np.zeros(len(GEN.controller("adrc")["state_names"]))  # the hover equilibrium with p_model = p


def _matrix(setting):
    return sa.eigen(GEN, "adrc", X0, P, P, K, setting)[1]


def test_without_lag_the_pieces_give_the_continuous_loop():
    """The continuous loop's matrix without lag (sa.point_matrices) equals closed_loop_adrc_linearization
    within a backward error, and its eigenvalues are today's within twice their conditioning bound
    (tests/conditioning.py)."""
    A = np.array(GEN.load("closed_loop_adrc_linearization")(p=P, k=K)["A_cl"])
    M = _matrix(Implementation(discretization="forward-euler"))
    # M - A in the balanced coordinates of A is within the eigensolver's own backward error
    _, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    E = (M - A) * scale[None, :] / scale[:, None]
    B, e = backward_error(A)
    assert np.linalg.norm(E, 2) <= e
    ev_M = np.linalg.eigvals(M)
    for i in range(A.shape[0]):
        b = eigenvalue_bound(A, i)
        assert np.min(np.abs(ev_M - b["value"])) <= 2 * b["bound"], (i, b["value"])
    r0 = pvtol.analyze("adrc")
    r1 = pvtol.analyze("adrc", actuator_lag=0.0)
    assert r1 == r0  # no lag, no sample period: today's analysis, unchanged


def test_with_a_wrong_model_the_pieces_give_the_jacobian_at_newtons_equilibrium():
    """p_model != p: at the Newton equilibrium the pieces give the closed loop's AD Jacobian there (within a
    backward error of it), and a small sample period the continuous abscissa at first order."""
    from pvtol.studies.equilibrium import hover_equilibrium, jacobian

    pm = GEN.default_parameters().copy()
    pm[GEN.parameter_names().index("m_p")] = 0.36
    k = gains.gain_vector(GEN, "adrc", pm, None)
    eq = hover_equilibrium(GEN, "adrc", P, pm, k)
    assert eq.found and np.abs(eq.x).max() > 0
    A = jacobian(GEN, "adrc", eq.x, P, pm, k)
    M = sa.eigen(GEN, "adrc", eq.x, P, pm, k, Implementation(discretization="zoh"))[1]
    _, (scale, _) = sla.matrix_balance(A, permute=False, separate=True)
    _, e = backward_error(A)
    assert np.linalg.norm((M - A) * scale[None, :] / scale[:, None], 2) <= e
    lam = pvtol.analyze("adrc", model_parameters=pm)["max_real"]
    errs = [
        abs(pvtol.analyze("adrc", model_parameters=pm, sample_period=T)["equivalent_abscissa"] - lam)
        for T in (1e-3, 1e-4)
    ]
    assert 5 < errs[0] / errs[1] < 20, errs


def test_defaults_are_todays_result():
    """No implementation keyword: the same keys and values as the continuous analysis (no new fields)."""
    r = pvtol.analyze("adrc")
    assert "spectral_radius" not in r and "sample_period" not in r
    assert r["max_real"] == pytest.approx(
        float(
            np.max(np.real(np.linalg.eigvals(np.array(GEN.load("closed_loop_adrc_linearization")(p=P, k=K)["A_cl"]))))
        ),
        rel=0,
        abs=1e-12,
    )


@pytest.mark.parametrize("method", ["forward-euler", "zoh"])
def test_small_periods_tend_to_the_continuous_loop(method):
    """log(rho)/T_s -> max Re(lambda) at first order in T_s (the error falls tenfold with T_s), and every
    log(mu)/T_s -> its continuous eigenvalue lambda: the sampling perturbs the loop by O(T_s), which moves
    an eigenvalue of a cluster of m by O(T_s^(1/m)) (tests/conditioning.py), so the largest error falls
    at least by 10^(1/m) per decade of T_s, m the largest cluster of the continuous spectrum."""
    from scipy.optimize import linear_sum_assignment

    lam = pvtol.analyze("adrc")["max_real"]
    errs = []
    for T in (1e-3, 1e-4):
        r = pvtol.analyze("adrc", sample_period=T, discretization=method)
        assert r["stable"] and r["states"] == 24
        errs.append(abs(r["equivalent_abscissa"] - lam))
    assert 5 < errs[0] / errs[1] < 20, errs  # first order: a factor 10
    A = np.array(GEN.load("closed_loop_adrc_linearization")(p=P, k=K)["A_cl"])
    m = max(len(eigenvalue_bound(A, i)["cluster"]) for i in range(A.shape[0]))
    ev_c = np.array([complex(*z) for z in pvtol.analyze("adrc")["eigenvalues"]])
    worst = []
    for T in (1e-4, 1e-5):
        ev_d = np.array(
            [complex(*z) for z in pvtol.analyze("adrc", sample_period=T, discretization=method)["eigenvalues"]]
        )
        cost = np.abs(ev_c[:, None] - np.log(ev_d)[None, :] / T)
        rows, cols = linear_sum_assignment(cost)
        worst.append(cost[rows, cols].max())
    assert worst[1] <= worst[0] * 10 ** (-1 / m), (worst, m)


def test_forward_euler_and_zoh_differ_only_in_the_observers():
    """With the same plant hold, the two discretizations share the plant rows and differ at O(T^2) in the
    observers: the observer block of zoh minus forward Euler is the expm's second-order term."""
    T = 0.002
    fe = _matrix(Implementation(sample_period=T, discretization="forward-euler"))
    zo = _matrix(Implementation(sample_period=T, discretization="zoh"))
    np.testing.assert_array_equal(fe[:8], zo[:8])
    A_o = np.array(GEN.load("observer_matrices_adrc")(p_model=P, k=K)["A_o"])
    diff = zo[8:, 8:] - fe[8:, 8:]
    assert np.linalg.norm(diff, 2) <= np.linalg.norm(A_o @ A_o, 2) * T**2  # |expm(AT) - I - AT| <= |A|^2 T^2 e^..


def _linear_prediction(M, s0, n):
    out = [s0]
    for _ in range(n):
        out.append(M @ out[-1])
    return np.array(out)


@pytest.mark.parametrize(
    "method,delay,lag",
    [("forward-euler", 0.0, (0.0, 0.0)), ("zoh", 0.01, (0.03, 0.02)), ("forward-euler", 0.02, (0.0, 0.025))],
)
def test_the_matrix_is_one_period_of_the_sampled_simulation(method, delay, lag):
    """From hover with a small pendulum angle theta0, the sampled simulation's plant at the samples is the
    discrete matrix's prediction to second order: the relative deviation falls tenfold with theta0."""
    T, N, n = 0.02, 10, 100
    setting = Implementation(sample_period=T, delay=delay, actuator_lag=lag, discretization=method)
    fn = sa.jacobians(GEN, "adrc")
    from pvtol.studies.equilibrium import _params

    J = {k: np.array(v) for k, v in fn(x=X0, params=_params(GEN, "adrc", P, P, K)).items()}
    M = sa.discrete_matrix(J, setting)
    n_l = sum(v > 0 for v in lag)
    rel = []
    for theta0 in (1e-2, 1e-3):
        r = pvtol.simulate(
            "adrc",
            theta0=theta0,
            sample_period=T,
            dt=T / N,
            horizon=n * T,
            discretization=method,
            delay=delay,
            actuator_lag=lag,
            gains_override={"A_ref": 0.0},
        )
        x0 = initial_state(GEN, "adrc", theta0)[:8]
        u0, nu0 = J["G_ux"] @ x0, J["G_nx"] @ x0  # the first command acts at once, and is the "previous" one
        s0 = np.concatenate(
            [x0, u0[[i for i in range(2) if lag[i] > 0]], np.zeros(16)] + ([nu0, u0] if delay > 0 else [])
        )
        assert s0.size == M.shape[0] and 8 + n_l + 16 <= s0.size
        lin = _linear_prediction(M, s0, n)[:, :8]
        sim = r.x[::N]
        assert sim.shape == lin.shape
        rel.append(np.abs(sim - lin).max() / np.abs(lin).max())
    assert rel[1] < rel[0] / 5, rel  # the remainder is second order in the amplitude: the matrix is the Jacobian


def _bounded(T, method=None, lag=None, n=3, horizon=30.0):
    steps = round(horizon / T)
    r = pvtol.simulate("adrc", sample_period=T, dt=T / n, horizon=steps * T, discretization=method, actuator_lag=lag)
    return not r.metrics["diverged"]


@pytest.mark.parametrize("method", ["forward-euler", "zoh"])
def test_largest_stable_sample_period_predicts_the_nonlinear_loop(method):
    """The scenario (no wind) at 0.9 x the bisected largest stable T_s stays bounded; at 1.1 x it diverges."""
    b = stability_boundary("adrc", "sample_period", discretization=method)
    T = b["value"]
    assert T is not None and b["stable_at_lo"] and not b["stable_throughout"]
    below = pvtol.analyze("adrc", sample_period=0.9 * T, discretization=method)
    above = pvtol.analyze("adrc", sample_period=1.1 * T, discretization=method)
    assert below["stable"] and not above["stable"]
    assert below["spectral_radius"] < 1 < above["spectral_radius"]
    assert _bounded(0.9 * T, method)
    assert not _bounded(1.1 * T, method)


def test_largest_actuator_lag_predicts_the_nonlinear_loop():
    """The same for the actuator lag of both inputs, the loop sampled at T_s = dt = 0.005 s."""
    T = 0.005
    b = stability_boundary("adrc", "actuator_lag", sample_period=T)
    tau = b["value"]
    assert tau is not None
    assert pvtol.analyze("adrc", sample_period=T, actuator_lag=0.9 * tau)["stable"]
    assert not pvtol.analyze("adrc", sample_period=T, actuator_lag=1.1 * tau)["stable"]
    assert _bounded(T, lag=0.9 * tau, n=1)
    assert not _bounded(T, lag=1.1 * tau, n=1)
    # the continuous loop with its lags has its own boundary, near the sampled one at this small T_s
    c = stability_boundary("adrc", "actuator_lag")["value"]
    assert (
        pvtol.analyze("adrc", actuator_lag=0.99 * c)["stable"]
        and not pvtol.analyze("adrc", actuator_lag=1.01 * c)["stable"]
    )


def test_map_values_are_the_analysis():
    """A sample_period x omega_n_alpha map holds analyze's equivalent abscissa at every point."""
    Ts, wn = np.array([0.005, 0.02, 0.04]), np.array([10.0, 20.0])
    m = pvtol.stability_map("adrc", {"sample_period": Ts, "omega_n_alpha": wn}, discretization="zoh", crossings=False)
    assert m.quantity == "equivalent_abscissa" and "equivalent abscissa" in m.label
    for i, T in enumerate(Ts):
        for j, w in enumerate(wn):
            r = pvtol.analyze("adrc", sample_period=T, discretization="zoh", gains_override={"omega_n_alpha": w})
            assert m.max_real[i, j] == r["equivalent_abscissa"]
            assert bool(m.stable[i, j]) == r["stable"]


def test_threads_give_the_serial_result(monkeypatch):
    """The chunked, threaded evaluation is the serial one, bit for bit (continuous, lagged and sampled maps)."""
    cases = [
        ({"m_p": np.linspace(0.1, 1.0, 30), "l_p": np.linspace(0.2, 1.0, 30)}, {"vary": "plant"}),
        ({"m_p": np.linspace(0.1, 1.0, 30), "actuator_lag": np.linspace(0.0, 0.06, 20)}, {}),
        (
            {"sample_period": np.linspace(0.001, 0.04, 30), "delay": np.linspace(0.0, 0.001, 10)},
            {"discretization": "zoh"},
        ),
    ]
    for axes, kw in cases:
        out = {}
        for n in (1, 2):
            monkeypatch.setattr(sa, "threads", lambda n=n: n)
            out[n] = pvtol.stability_map("adrc", axes, crossings=False, **kw).max_real
        np.testing.assert_array_equal(out[1], out[2])


def test_delay_costs_stability():
    """At T_s = 0.02 s the delay moves the equivalent abscissa, and the delay boundary (if any) lies in [0, T_s]."""
    a0 = pvtol.analyze("adrc", sample_period=0.02)
    a1 = pvtol.analyze("adrc", sample_period=0.02, delay=0.02)
    assert a1["states"] == a0["states"] + 5  # nu_{k-1} (3) and u_{k-1} (2)
    assert a1["equivalent_abscissa"] != a0["equivalent_abscissa"]
    b = stability_boundary("adrc", "delay", sample_period=0.02)
    assert b["range"] == [0.0, 0.02]
    assert b["stable_throughout"] or 0 < b["value"] < 0.02
    assert stability_boundary("adrc", "delay", implementation=pvtol.Implementation(sample_period=0.02)) == b


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"sample_period": -0.01}, "sample_period"),
        ({"sample_period": 0.0}, "sample_period"),
        ({"sample_period": "fast"}, "sample_period"),
        ({"sample_period": 0.01, "discretization": "tustin"}, "discretization"),
        ({"sample_period": 0.01, "delay": 0.02}, "delay"),
        ({"sample_period": 0.01, "delay": -0.001}, "delay"),
        ({"delay": 0.001}, "delay"),
        ({"actuator_lag": -0.1}, r"actuator_lag\[0\]"),
        ({"actuator_lag": (0.1, 0.2, 0.3)}, "actuator_lag"),
        ({"actuator_lag": "slow"}, "actuator_lag"),
    ],
)
def test_bad_values_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        pvtol.analyze("adrc", **kwargs)
    with pytest.raises(ValueError, match=match):
        pvtol.stability_map("adrc", {"m_p": [0.3, 0.4]}, **kwargs)


@pytest.mark.parametrize("kwargs", [{"sample_period": 0.01}, {"actuator_lag": 0.02}])
def test_sliding_mode_refused_with_the_reason(kwargs):
    with pytest.raises(ValueError, match="sliding-mode law has no linearization.*simulat"):
        pvtol.analyze("smc", **kwargs)
    with pytest.raises(ValueError, match="sliding-mode law has no linearization"):
        pvtol.stability_map("smc", {"m_p": [0.3, 0.4]}, **kwargs)


@pytest.mark.parametrize(
    "axes,kw,match",
    [
        ({"noise_alpha": [0.0, 0.01]}, {}, "noise has no effect on a linear analysis"),
        ({"noise": [0.0, 0.01]}, {}, "noise has no effect on a linear analysis"),
        ({"quantization_x_v": [0.0, 0.01]}, {}, "quantization has no effect on a linear analysis"),
        ({"delay": [0.0, 0.01]}, {}, "axis 'delay' needs a sample period"),
        ({"delay": [0.0, 0.02]}, {"sample_period": 0.01}, "delay"),
        ({"sample_period": [0.0, 0.01]}, {}, "axis 'sample_period': value 0.0"),
        ({"actuator_lag": [-0.01, 0.01]}, {}, "axis 'actuator_lag': value -0.01"),
        ({"wobble": [1.0]}, {}, "sample_period, delay, actuator_lag"),
    ],
)
def test_bad_axes_refused_by_name(axes, kw, match):
    with pytest.raises(ValueError, match=match):
        pvtol.stability_map("adrc", axes, **kw)


def test_bad_boundary_requests_refused_by_name():
    with pytest.raises(ValueError, match="noise has no effect on a linear analysis"):
        stability_boundary("adrc", "noise_theta")
    with pytest.raises(ValueError, match="axis = 'm_p'; allowed: sample_period, delay, actuator_lag"):
        stability_boundary("adrc", "m_p")
    with pytest.raises(ValueError, match="axis 'delay' needs a sample period"):
        stability_boundary("adrc", "delay")
    with pytest.raises(ValueError, match="lo = 0.1, hi = 0.01"):
        stability_boundary("adrc", "sample_period", lo=0.1, hi=0.01)
    with pytest.raises(ValueError, match="points = 1"):
        stability_boundary("adrc", "sample_period", points=1)


def test_nonlinear_map_over_implementation_axes_is_montecarlo_per_point():
    """index= over sample_period and a noise std: each point is pvtol.montecarlo of that implementation."""
    axes = {"sample_period": [0.01, 0.02], "noise_std_alpha": [0.0, 0.005]}
    m = pvtol.nonlinear_map("adrc", axes, "ise_ey", 3, seed=2, noise={"x_v": 0.001}, actuator_lag=0.02)
    assert "sampled-data loop" in m.method and m.implementation.noise["x_v"] == 0.001
    for i, T in enumerate(axes["sample_period"]):
        for j, s in enumerate(axes["noise_std_alpha"]):
            mc = pvtol.montecarlo(
                "adrc",
                runs=3,
                seed=2,
                sample_period=T,
                noise={"x_v": 0.001, "alpha": s},
                actuator_lag=0.02,
                progress=False,
            )
            assert m.max_real[i, j] == mc.summary["indices"]["ise_ey"]["mean"]
    assert m.max_real[0, 1] != m.max_real[0, 0]  # the noise axis acts
    # at another RK4 step: a period that is a multiple of it only
    f = pvtol.nonlinear_map("adrc", {"sample_period": [0.005]}, "diverged", 2, dt=0.005)
    mc = pvtol.montecarlo("adrc", runs=2, sample_period=0.005, dt=0.005, progress=False)
    assert "dt = 0.005 s" in f.method and f.max_real[0] == mc.summary["diverged"] / 2


@pytest.mark.parametrize(
    "axes, kw, match",
    [
        ({"noise_std_wind": [0.1]}, {}, "unknown noise channel 'wind'; allowed: noise_std_x_v"),
        ({"noise_std_alpha": [-0.1]}, {"sample_period": 0.01}, "value -0.1; allowed: a standard deviation >= 0"),
        ({"noise_std_alpha": [0.0, 0.1]}, {}, r"grid point \{'noise_std_alpha': 0.1\}: noise given without a sample"),
        ({"delay": [0.0, 0.02]}, {"sample_period": 0.01}, r"grid point \{'delay': 0.02\}: delay = 0.02 is outside"),
        ({"sample_period": [0.015]}, {}, r"grid point \{'sample_period': 0.015\}: .*multiple"),
        ({"quantization_alpha": [0.1]}, {}, "set quantization and limits in implementation="),
        ({"m_p": [0.3]}, {"limits": {"u9": 1.0}, "sample_period": 0.01}, "limits: unknown key 'u9'"),
        ({"m_p": [0.3]}, {"dt": -0.01}, r"dt = -0.01; allowed: a number > 0"),
        ({"m_p": [0.3]}, {"dt": "0.01"}, "dt"),
    ],
)
def test_nonlinear_implementation_axes_refused_by_name(axes, kw, match):
    """Every bad point is refused, named, before any run (a mistake at the grid's end loses no work)."""
    with pytest.raises(ValueError, match=match):
        pvtol.nonlinear_map("adrc", axes, "diverged", 2, **kw)


def test_linear_maps_refuse_the_keywords_without_linear_effect():
    for key, value in (("noise", {"alpha": 0.01}), ("quantization", {"x_v": 0.001}), ("limits", {"u2_max": 5.0})):
        with pytest.raises(ValueError, match=f"{key} = .* given to a linear map: {key} has no effect"):
            pvtol.stability_map("adrc", {"m_p": [0.3]}, **{key: value})
    with pytest.raises(ValueError, match="dt = 0.001 is the RK4 step of a nonlinear map's runs"):
        pvtol.stability_map("adrc", {"m_p": [0.3]}, dt=0.001)


def test_cli_nonlinear_map_over_a_noise_axis(tmp_path, capsys):
    from pvtol.interface.cli import main

    assert (
        main(
            [
                "map",
                "--axis",
                "noise_std_theta=0:0.01:2",
                "--sample-period",
                "0.01",
                "--noise",
                "x_v=0.001",
                "--index",
                "diverged",
                "--runs",
                "2",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    (path,) = tmp_path.glob("map_adrc_noise_std_theta_diverged_fraction_forward_euler_T0.01s_2runs_seed0_*.json")
    data = json.loads(path.read_text())
    assert data["implementation"]["sample_period"] == 0.01 and data["implementation"]["noise"]["x_v"] == 0.001
    assert data["quantity"] == "diverged_fraction"
    assert main(["map", "--axis", "m_p=0.2,0.3", "--noise", "x_v=0.001", "--out", str(tmp_path)]) == 2
    assert "--noise is for nonlinear maps (--index): noise has no effect" in capsys.readouterr().err


def test_cli_map_reports_the_largest_stable_period(tmp_path, capsys):
    from pvtol.interface.cli import main

    assert (
        main(["map", "--axis", "sample_period=0.001:0.05:25", "--discretization", "zoh", "--out", str(tmp_path)]) == 0
    )
    out = capsys.readouterr().out
    b = stability_boundary("adrc", "sample_period", lo=0.001, hi=0.05, points=25, discretization="zoh")
    assert f"largest stable sample_period: {b['value']:.6g} (bisected)" in out
    assert (tmp_path / "map_adrc_sample_period_zoh.json").is_file()


def test_boundaries_per_value_of_the_other_axis():
    """A 2-D map's boundaries along sample_period, one per omega_n_alpha, are stability_boundary's there."""
    Ts = np.linspace(1e-4, 0.1, 40)
    m = pvtol.stability_map("adrc", {"omega_n_alpha": [20.0, 30.0], "sample_period": Ts})
    rows = m.boundaries["sample_period"]
    assert [r["at"] for r in rows] == [{"omega_n_alpha": 20.0}, {"omega_n_alpha": 30.0}]
    for r in rows:
        b = stability_boundary("adrc", "sample_period", gains_override=dict(r["at"]))
        assert r["value"] == pytest.approx(b["value"], rel=2e-6)  # two bisections to 1e-6 relative
        assert pvtol.analyze("adrc", sample_period=r["value"] * (1 - 1e-5), gains_override=dict(r["at"]))["stable"]
        assert not pvtol.analyze("adrc", sample_period=r["value"] * (1 + 1e-5), gains_override=dict(r["at"]))["stable"]
    assert "omega_n_alpha" not in m.boundaries  # a gain axis has no boundary of its own

"""The control scheme on the nonlinear model: stability at hover, boundedness, observers, RK4 order."""

import json

import numpy as np
import pytest
import scipy.stats

import pvtol
from pvtol.interface import cli

SEEDS = [1, 2, 3]


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_stable_at_hover(controller):
    res = pvtol.analyze(controller)
    assert res["stable"] and res["max_real"] < 0
    assert len(res["eigenvalues"]) == (24 if controller == "adrc" else 6)


def test_adrc_printed_is_unstable_and_diverges():
    """The scheme exactly as printed: asserted as it is."""
    res = pvtol.analyze("adrc-printed")
    assert not res["stable"]
    assert res["max_real"] == pytest.approx(4.5215, abs=1e-3)
    r = pvtol.simulate("adrc-printed")
    assert r.metrics["diverged"] is True
    assert "pendulum fell" in r.divergence
    assert r.metrics["t_end"] < 2.0
    assert np.isfinite(r.x).all() and all(np.isfinite(v).all() for v in r.signals.values())
    assert len(r.t) == len(r.x) == len(r.u)


@pytest.mark.parametrize("controller", ["adrc", "smc"])
@pytest.mark.parametrize("seed", [None] + SEEDS)
def test_bounded_over_30_s(controller, seed):
    r = pvtol.simulate(controller, wind_seed=seed)
    m = r.metrics
    assert not m["diverged"] and m["t_end"] == pytest.approx(30.0)
    assert m["max_abs_theta"] < 0.3 and m["max_abs_x"] < 2.0
    assert np.abs(r.signals["e_y"][r.t > 5]).max() < 0.05
    assert list(m) == pvtol.studies.simulation.metric_keys(pvtol.default_generated(), controller)


def test_observation_errors_converge():
    r = pvtol.simulate("adrc")
    early, late = r.t < 5, r.t > 25
    for name in ("O_alpha", "O_y", "O_F1", "O_F3", "O_F2", "O_F4"):
        e = np.abs(r.signals[name])
        assert e[late].max() < 0.05 * e[early].max(), name
    # with wind they stay in a small neighbourhood of zero
    w = pvtol.simulate("adrc", wind_seed=1)
    bounds = {"O_alpha": 1e-3, "O_y": 5e-3, "O_F1": 1e-3, "O_F3": 0.1}
    for name, bound in bounds.items():
        assert np.abs(w.signals[name][w.t > 25]).max() < bound, name


def test_rk4_order():
    """Halving dt changes the trajectory by about 1/16 of the previous change."""
    runs = {dt: pvtol.simulate("adrc", dt=dt, horizon=2.0) for dt in (0.02, 0.01, 0.005)}
    common = runs[0.02].x
    x10 = runs[0.01].x[::2]
    x05 = runs[0.005].x[::4]
    ratio = np.abs(common - x10).max() / np.abs(x10 - x05).max()
    assert 12 < ratio < 20, ratio


def test_changed_assumptions_adrc(changed_case):
    gen = changed_case.gen
    res = pvtol.analyze("adrc", generated=gen)
    assert res["stable"]
    for seed in (None, 4):
        r = pvtol.simulate("adrc", wind_seed=seed, generated=gen)
        assert not r.metrics["diverged"] and r.metrics["max_abs_theta"] < 0.3


def test_adrc_against_smc():
    """Only the comparisons that hold, with and without wind."""
    for seed in (None, 1):
        a = pvtol.simulate("adrc", wind_seed=seed).metrics
        s = pvtol.simulate("smc", wind_seed=seed).metrics
        assert a["int_alpha_sq"] < s["int_alpha_sq"]
        assert a["int_u2_sq"] < s["int_u2_sq"]
        assert a["int_u1_sq"] < s["int_u1_sq"]
        assert a["max_abs_theta"] < s["max_abs_theta"]
        assert a["max_abs_x"] < s["max_abs_x"]


def test_wind_is_reproducible_and_truncated():
    a = pvtol.simulate("adrc", wind_seed=5, horizon=1.0)
    b = pvtol.simulate("adrc", wind_seed=5, horizon=1.0)
    np.testing.assert_array_equal(a.x, b.x)
    n = 20000
    w = pvtol.engines.wind.wind_sequence(11, n, [0.5, 1.0, 0.5])
    assert np.abs(w[:, 0]).max() < 0.5 and np.abs(w[:, 1]).max() < 1.0 and np.abs(w[:, 2]).max() < 0.5
    tn = scipy.stats.truncnorm(-1.0, 1.0)  # N(0, 1) truncated to (-1, 1): std 0.5396
    sigma, mu4 = tn.std(), tn.moment(4)
    se = np.sqrt((mu4 - sigma**4) / n) / (2 * sigma)  # standard error of a sample std (delta method)
    assert abs(w[:, 1].std() - sigma) < 4 * se, (w[:, 1].std(), sigma, se)


def test_thrust_saturation_documented_handling():
    """A reference far below the ground demands r_1 <= 0: r_1 is held at r1_min and flagged."""
    r = pvtol.simulate("adrc", gains_override={"A_ref": -50.0}, horizon=12.0)
    p = r.parameters
    r1_min = pvtol.default_generated().design["thrust"]["r1_min_fraction"] * p[3] * (p[0] + p[1])
    sat = r.signals["r1_saturated"] > 0.5
    assert sat.any()
    np.testing.assert_allclose(r.signals["r_1"][sat], r1_min, rtol=1e-12)
    assert (r.signals["u_1"] > 0).all() and np.isfinite(r.signals["alpha_d"]).all()
    assert (np.abs(r.signals["alpha_d"]) < np.pi / 2).all()


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(controller="pid"), ["unknown controller 'pid'", "adrc"]),
        (dict(dt=0.0), ["dt = 0.0", "> 0"]),
        (dict(dt=-0.01), ["dt = -0.01"]),
        (dict(horizon=0.0), ["horizon = 0.0", "> 0"]),
        (dict(horizon=1.005), ["not a multiple of dt"]),
        (dict(theta0=float("nan")), ["theta0", "not finite"]),
        (dict(theta0=2.0), ["theta0", "pi/2"]),
        (dict(parameters={"m_v": float("inf")}), ["parameter m_v", "not finite"]),
        (dict(parameters={"m_q": 1.0}), ["unknown parameter 'm_q'"]),
        (dict(parameters={"l_p": -1.0}), ["l_p", "not physical"]),
    ],
)
def test_bad_input(kwargs, words):
    with pytest.raises(ValueError) as exc:
        pvtol.simulate(**kwargs)
    for w in words:
        assert w in str(exc.value)


def test_cli_bad_input_exit_code(capsys):
    assert cli.main(["simulate", "--dt", "-1", "--out", "/tmp/never"]) == 2
    assert "dt = -1.0" in capsys.readouterr().err
    assert cli.main(["simulate", "--controller", "pid"]) == 2
    assert "invalid choice: 'pid'" in capsys.readouterr().err


def test_cli_analyze_json(capsys):
    assert cli.main(["analyze", "--controller", "adrc-printed", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["max_real"] > 0 and not res["stable"]


def test_cli_simulate_writes_outputs(tmp_path, capsys):
    out = tmp_path / "res"
    assert cli.main(["simulate", "--horizon", "2", "--wind-seed", "3", "--out", str(out)]) == 0
    table = capsys.readouterr().out
    assert "int_alpha_sq" in table and "ise_e_alpha" in table and "adrc" in table and "smc" in table
    m = json.loads((out / "wind-seed-3" / "adrc" / "metrics.json").read_text())
    assert list(m) == pvtol.studies.simulation.metric_keys(pvtol.default_generated(), "adrc") + ["provenance"]
    assert (out / "metrics.csv").read_text().count("\n") == 3
    assert len(list((out / "wind-seed-3").glob("fig*.png"))) == 12

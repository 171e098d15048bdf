"""Honest statistics and comparisons: diverged runs apart, common indices, the wind's own clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate

import pvtol
from pvtol.contract import rk4
from pvtol.studies.convergence import dt_convergence, rankings
from pvtol.studies.monte_carlo import montecarlo, summarize
from pvtol.studies.simulation import common_index_names, health, metric_keys


def test_summary_leaves_diverged_runs_out():
    runs = {
        "ise_ey": np.array([1.0, 2.0, 3.0, 0.001]),
        "min_y": np.array([-1.0, 0.0, 1.0, 5.0]),
        "below_ground": np.array([1.0, 0, 0, 0]),
        "diverged": np.array([0, 0, 0, 1.0]),
        "t_end": np.array([30, 30, 30, 0.8]),
    }
    s = summarize(runs)
    assert s["completed"] == 3 and s["diverged"] == 1 and s["below_ground"] == 1
    assert s["indices"]["ise_ey"]["mean"] == pytest.approx(2.0) and s["indices"]["ise_ey"]["worst"] == 3.0
    assert s["indices"]["min_y"]["worst"] == -1.0  # lowest height is the worst
    assert s["divergence_times"] == {"min": 0.8, "p50": 0.8, "max": 0.8}
    assert "t_end" not in s["indices"] and "diverged" not in s["indices"]


def test_unstable_loop_does_not_look_best():
    """adrc-printed falls at t ~ 0.8 s in every run: no statistic of it is reported as if it had flown."""
    bad = montecarlo("adrc-printed", runs=16, seed=0, progress=False)
    assert bad.summary["completed"] == 0 and bad.summary["diverged"] == 16
    assert all(math.isnan(v) for s in bad.summary["indices"].values() for v in s.values())
    assert 0.7 < bad.summary["divergence_times"]["max"] < 0.9
    np.testing.assert_array_equal(bad.diverged_runs["run"], np.arange(16))
    text = bad.table()
    assert "completed: 0" in text and "diverged: 16" in text and "excluded" in text


def test_indices_say_what_they_are():
    gen = pvtol.default_generated()
    common = common_index_names(gen)
    assert common == ["int_alpha_sq", "int_u1_sq", "int_u2_sq", "ise_ey", "hover_alpha_sq", "hover_theta_sq"]
    assert "ise_e_alpha" in gen.controller("adrc")["index_names"]
    assert "ise_e_alpha" not in gen.controller("smc")["index_names"]
    a = pvtol.simulate("adrc", horizon=5.0)
    s = pvtol.simulate("smc", horizon=5.0)
    dt = 0.01
    # RK4 quadratures of alpha^2 and (alpha_d - alpha)^2, against the trapezoidal rule of the samples
    for r, key, f in (
        (a, "int_alpha_sq", r_alpha2 := lambda r: r.x[:, 2] ** 2),
        (s, "int_alpha_sq", r_alpha2),
        (a, "ise_e_alpha", lambda r: (r.signals["alpha_d"] - r.x[:, 2]) ** 2),
    ):
        assert r.metrics[key] == pytest.approx(scipy.integrate.trapezoid(f(r), dx=dt), rel=2e-3), key
    assert list(a.metrics) == metric_keys(gen, "adrc")


def test_hover_indices_integrate_over_the_hover_window():
    """hover_alpha_sq, hover_theta_sq: RK4 quadratures of alpha^2, theta^2 over [(c_1 + c_2)/2, c_2] = [15, 20] s
    (the trapezoidal rule of the samples there agrees within the window's edge steps), zero before it."""
    r = pvtol.simulate("adrc", wind_seed=3)
    on = (r.t >= 15.0) & (r.t <= 20.0)
    for key, name in (("hover_alpha_sq", "alpha"), ("hover_theta_sq", "theta")):
        v = r.x[on, r.state_names.index(name)] ** 2
        assert r.metrics[key] == pytest.approx(scipy.integrate.trapezoid(v, dx=0.01), rel=1e-2), key
        assert r.integrals[key][r.t < 15.0 - 0.01].max() == 0.0 and r.integrals[key][-1] == r.metrics[key]
    short = pvtol.simulate("adrc", horizon=12.0)
    assert short.metrics["hover_alpha_sq"] == 0.0 and short.metrics["settled"] is None  # the window not reached


def test_min_y_and_below_ground():
    r = pvtol.simulate("adrc", wind_seed=1)
    assert r.metrics["min_y"] == float(r.x[:, 1].min())
    assert r.metrics["below_ground"] == (r.metrics["min_y"] < 0)


def test_alpha_bound_is_a_divergence():
    gen = pvtol.default_generated()
    names = gen.controller("smc")["state_names"]
    X = np.zeros((5, len(names) + 4))
    X[3, names.index("alpha")] = math.pi / 2
    first, why = health(gen, X, names)
    assert first == 3 and "alpha" in why
    assert any("alpha" in reason for reason, _, _ in rk4.admissible_limits(100.0, 1000.0))


def test_wind_is_a_zero_order_hold_at_its_own_period():
    gen = pvtol.default_generated()
    period = gen.design["wind"]["period"]
    coarse = pvtol.simulate("adrc", wind_seed=4, dt=period, horizon=2.0)
    fine = pvtol.simulate("adrc", wind_seed=4, dt=period / 4, horizon=2.0)
    np.testing.assert_array_equal(fine.wind[::4], coarse.wind)
    np.testing.assert_array_equal(fine.wind[3::4], coarse.wind)
    # the same continuous-time problem: refining dt converges at RK4's order (the wind jumps
    # only at sample times, which are step times at every dt)
    finer = pvtol.simulate("adrc", wind_seed=4, dt=period / 8, horizon=2.0)
    ratio = np.abs(fine.x[::4] - coarse.x).max() / np.abs(finer.x[::8] - fine.x[::4]).max()
    assert ratio > 8, ratio
    mc = montecarlo("adrc", runs=3, seed=4, dt=period / 2, horizon=2.0, progress=False, math="exact")
    for i in range(3):
        r = pvtol.simulate("adrc", wind_seed=pvtol.studies.monte_carlo.run_seed(4, i), dt=period / 2, horizon=2.0)
        assert mc.runs["ise_ey"][i] == r.metrics["ise_ey"]
    with pytest.raises(ValueError, match=r"dt = 0.003 must divide the wind period 0.01"):
        pvtol.simulate("adrc", wind_seed=1, dt=0.003, horizon=0.3)


def test_dt_convergence_table_and_rankings():
    rows = dt_convergence(["adrc", "smc"], wind_seeds=(None,))
    by = {(r["controller"], r["dt"]): r for r in rows}
    for key in ("int_alpha_sq", "ise_ey", "int_u1_sq"):  # ADRC's indices converge
        a, b = by["adrc", 0.005][key], by["adrc", 0.0025][key]
        assert abs(a - b) <= 1e-4 * abs(b), key
    # the sliding mode's ISE of e_y does not: sign() in every RK4 stage
    assert by["smc", 0.01]["ise_ey"] > 5 * by["smc", 0.0025]["ise_ey"]
    ranks = {(r["wind"], r["index"]): r for r in rankings(rows)}
    assert ranks["no-wind", "ise_ey"]["holds"] is False
    assert ranks["no-wind", "int_alpha_sq"]["holds"] is True
    assert ranks["no-wind", "int_alpha_sq"]["orders"][0.01] == ["adrc", "smc"]


def test_dt_convergence_takes_a_scenario_and_an_implementation():
    """Each row is the given scenario at its dt, run under the given implementation; a dt that does not divide
    the sample period is refused by name."""
    scn = pvtol.Scenario(horizon=1.0, theta0=0.05)
    impl = pvtol.Implementation(sample_period=0.01, delay=0.01)
    rows = dt_convergence(["adrc"], dts=(0.01, 0.005), wind_seeds=(None,), scenario=scn, implementation=impl)
    for row in rows:
        r = pvtol.simulate("adrc", scenario=scn.replace(dt=row["dt"]), implementation=impl)
        assert row["int_alpha_sq"] == r.metrics["int_alpha_sq"]
    assert rows[0]["int_alpha_sq"] != dt_convergence(["adrc"], dts=(0.01,), wind_seeds=(None,))[0]["int_alpha_sq"]
    with pytest.raises(ValueError, match="sample_period"):
        dt_convergence(["adrc"], dts=(0.004,), wind_seeds=(None,), scenario=scn, implementation=impl)

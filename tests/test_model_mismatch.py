"""Plant and controller's model apart: p and p_model, hover equilibria at mismatch."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conditioning import abscissa_bound, analyze_matrices, cluster_mean_bound

import pvtol
from pvtol.core.controllers import function_name
from pvtol.studies.equilibrium import hover_equilibrium, jacobian

GOLDEN = Path(__file__).parent / "golden" / "pre_split_metrics.json"


def test_default_model_is_the_plant_bit_for_bit():
    """model_parameters defaults to parameters: the same run, bit for bit, as passing them explicitly."""
    for c in pvtol.default_generated().controller_names():
        a = pvtol.simulate(c, wind_seed=2, parameters={"m_p": 0.35})
        b = pvtol.simulate(c, wind_seed=2, parameters={"m_p": 0.35}, model_parameters={"m_p": 0.35})
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.model_parameters, a.parameters)
        assert a.metrics == b.metrics


@pytest.mark.parametrize("backend", ["c", "vm"])
def test_nominal_results_as_before_the_split(backend, monkeypatch):
    """Against the runs recorded before p and p_model were split (tests/golden): bit for bit.

    With p_model = p the runtime runs each controller's loop designed on the plant
    (closed_loop_<c>_matched, one set of parameter symbols), on either path.
    """
    monkeypatch.setenv("PVTOL_BACKEND", backend)
    golden = json.loads(GOLDEN.read_text())["runs"]
    for entry in golden:
        c = entry["controller"]
        if backend == "vm" and "metrics" not in entry:
            continue  # the Monte Carlo kernels are compiled only
        if "metrics" in entry:
            r = pvtol.simulate(c, wind_seed=entry["wind_seed"])
            # the metrics recorded then, bit for bit; the ones added since (the settled index) beside them
            assert {k: r.metrics[k] for k in entry["metrics"]} == entry["metrics"], c
            assert set(r.metrics) - set(entry["metrics"]) == {"hover_alpha_sq", "hover_theta_sq", "settled"}, c
            assert r.x[-1][: len(entry["x_final"])].tolist() == entry["x_final"], c
        else:
            m = pvtol.montecarlo(c, runs=8, seed=entry["montecarlo_seed"], progress=False, math="exact")
            for key, values in entry["runs"].items():
                assert np.asarray(m.runs[key]).tolist() == values, (c, key)


def test_split_loop_equals_the_nominal_loop_at_model_equal_plant():
    """closed_loop_<c> at p_model = p is closed_loop_<c>_matched up to rounding, at random closed-loop states."""
    gen = pvtol.default_generated()
    rng = np.random.default_rng(5)
    p = gen.default_parameters()
    for c in gen.controller_names():
        split = gen.load(function_name(gen, c))
        nominal = gen.load(function_name(gen, c, matched=True))
        assert nominal.name_in() == split.name_in()
        k = pvtol.default_gains(c)
        for _ in range(20):
            args = {
                "x": rng.uniform(-0.3, 0.3, split.size1_in("x")),
                "t": rng.uniform(0, 30),
                "d": rng.uniform(-1, 1, 3),
                "p": p,
                "k": k,
            }
            a = split(**args, p_model=p)
            b = nominal(**args, p_model=np.full(p.size, np.nan))  # p_model is not read
            for out in split.name_out():
                np.testing.assert_allclose(
                    np.asarray(b[out]), np.asarray(a[out]), rtol=1e-12, atol=1e-12, err_msg=f"{c} {out}"
                )


def test_designed_on_plant_is_array_equal():
    """controllers.designed_on_plant (a fast path for float64 vectors) answers as numpy.array_equal."""
    from pvtol.core.controllers import designed_on_plant

    p = pvtol.default_generated().default_parameters()
    cases = [
        (p, p.copy()),
        (p, np.nextafter(p, np.inf)),
        (p, list(p)),
        (list(p), tuple(p)),
        (p, p[:3]),
        (np.array([0.0, 1.0]), np.array([-0.0, 1.0])),
        (np.array([np.nan]), np.array([np.nan])),
        (p, p.astype(np.float32)),
        (p.reshape(2, 2), p.reshape(2, 2).copy()),
        (p.reshape(2, 2), p),
    ]
    for a, b in cases:
        assert designed_on_plant(a, b) == np.array_equal(np.asarray(a, float), np.asarray(b, float)), (a, b)


def test_one_ulp_of_mismatch_runs_the_split_loop():
    """p_model one ulp from p runs the split loop: another run, equal to rounding (ADRC)."""
    gen = pvtol.default_generated()
    pm = np.nextafter(gen.default_parameters(), np.inf)
    for c in ("adrc", "adrc-printed"):
        a = pvtol.simulate(c, wind_seed=1, horizon=2.0)
        b = pvtol.simulate(c, wind_seed=1, horizon=2.0, model_parameters=pm)
        assert not np.array_equal(a.x, b.x), c
        np.testing.assert_allclose(b.x, a.x, rtol=1e-9, atol=1e-12, err_msg=c)


def test_mismatch_acts_on_the_controller_only():
    """A wrong model changes the run; a plant change with the model following changes it otherwise."""
    gen = pvtol.default_generated()
    nominal = pvtol.simulate("adrc", horizon=3.0)
    plant = pvtol.simulate("adrc", horizon=3.0, parameters={"m_p": 0.33}, model_parameters={})
    both = pvtol.simulate("adrc", horizon=3.0, parameters={"m_p": 0.33})
    assert not np.array_equal(plant.x, nominal.x) and not np.array_equal(plant.x, both.x)
    np.testing.assert_array_equal(plant.model_parameters, gen.default_parameters())
    # the controller alone (controller_adrc) sees only p_model: its u at the same state equals the loop's
    ctrl = gen.load("controller_adrc")
    x = plant.x[-1]
    xo = plant.observer[-1]
    u = np.array(
        ctrl(z=x[:4], xo=xo, t=plant.t[-1], p_model=plant.model_parameters, k=pvtol.default_gains("adrc"))["u"]
    ).ravel()
    np.testing.assert_allclose(u, plant.u[-1], rtol=1e-12)


@pytest.mark.parametrize("controller", ["adrc", "adrc-printed"])
def test_equilibrium_at_mismatch(controller):
    gen = pvtol.default_generated()
    p = gen.default_parameters()
    pm = p.copy()
    p[gen.parameter_names().index("m_p")] = 0.36
    k = pvtol.default_gains(controller)
    eq = hover_equilibrium(gen, controller, p, pm, k)
    assert eq.found and eq.residual < 1e-10
    # the plant hovers at rest; the height ESO's disturbance estimate carries the weight error g dm / (m_v + m_p)
    assert np.abs(eq.x[:8]).max() < 1e-9
    i = gen.controller(controller)["state_names"].index("D1_y_hat")
    m_v, m_p, g = (gen.default_parameters()[gen.parameter_names().index(n)] for n in ("m_v", "m_p", "g"))
    assert abs(eq.x[i]) == pytest.approx(g * (0.36 - m_p) / (m_v + m_p), rel=1e-9)
    # the Jacobian by AD equals central differences of the generated closed loop
    cl = gen.load(f"closed_loop_{controller.replace('-', '_')}")
    kk = k.copy()
    kk[gen.controller(controller)["gain_names"].index("A_ref")] = 0.0
    A = jacobian(gen, controller, eq.x, p, pm, k)
    h = 1e-6
    for j in (0, 3, 14):
        e = np.zeros_like(eq.x)
        e[j] = h
        f = lambda z: np.array(cl(x=z, t=0, d=np.zeros(3), p=p, p_model=pm, k=kk)["xdot"]).ravel()  # noqa: E731
        np.testing.assert_allclose(A[:, j], (f(eq.x + e) - f(eq.x - e)) / (2 * h), rtol=1e-5, atol=1e-6)
    res = pvtol.analyze(controller, parameters=p, model_parameters=pm)
    assert res["residual"] == eq.residual and "Newton" in res["method"]
    np.testing.assert_allclose(res["equilibrium"], eq.x)
    assert res["max_real"] == pytest.approx(np.linalg.eigvals(A).real.max())


def test_analyze_nominal_uses_the_symbolic_linearization():
    """The slowest eigenvalue at the nominal plant, and the mean of the triple it belongs to.

    It is one of the F3 observer's triple (designed at -0.134, split by 1.7e-3 in the closed loop): its
    condition number is 1.3e7 (balanced matrix), so a backward error n eps ||B|| moves it by up to 9e-6
    (tests/conditioning.py). Measured under the OpenBLAS kernels SkylakeX, Haswell and Prescott:
    -0.13283459992, -0.13283460055, -0.13283460101 (1.1e-9 apart; 1e-9 does not hold). The triple's mean
    is a well-conditioned function of A, within ||P|| n eps ||B|| = 1.7e-8 (measured: 8.7e-13 apart).
    """
    res = pvtol.analyze("adrc")
    assert res["equilibrium"] == [0.0] * 24 and res["residual"] == 0.0 and "linearization" in res["method"]
    (A,) = analyze_matrices("adrc")
    assert res["max_real"] == pytest.approx(-0.13283460, abs=abscissa_bound(A) + 5e-9)  # + the literal's rounding
    ev = np.array([complex(a, b) for a, b in res["eigenvalues"]])
    triple = ev[np.argsort(np.abs(ev - ev[np.argmax(ev.real)]))[:3]]
    assert np.ptp(triple.real) > 1e-3  # split: three simple eigenvalues (the bound above is first order)
    assert triple.mean().real == pytest.approx(-0.1339730117, abs=cluster_mean_bound(A, triple) + 5e-11)


def test_no_equilibrium_is_said(monkeypatch):
    gen = pvtol.default_generated()
    from pvtol.studies import equilibrium

    monkeypatch.setattr(equilibrium, "MAX_ITER", 0)
    equilibrium._functions.cache_clear()
    try:
        res = pvtol.analyze("adrc", parameters={"m_p": 0.5}, model_parameters={})
    finally:
        equilibrium._functions.cache_clear()
    assert res["stable"] is None and res["eigenvalues"] == [] and "no hover equilibrium" in res["reason"]
    assert gen  # the default generated/ stays usable


def test_model_parameters_bad_input():
    with pytest.raises(ValueError, match=r"model_parameters: unknown parameter 'm_x'; allowed: m_v, m_p, l_p, g"):
        pvtol.simulate("adrc", horizon=0.1, model_parameters={"m_x": 1.0})
    with pytest.raises(ValueError, match=r"model_parameters: .*m_p"):
        pvtol.analyze("adrc", model_parameters={"m_p": -1.0})


def test_cli_parameters(capsys):
    from pvtol.interface import cli

    assert cli.main(["analyze", "--parameter", "m_p=0.4", "--model-parameter", "m_p=0.3"]) == 0
    out = capsys.readouterr().out
    assert "hover equilibrium" in out and "D1_y_hat = 0.8175" in out and "UNSTABLE" in out
    assert cli.main(["analyze", "--parameter", "m_p=0.4"]) == 0  # redesigned for the heavier pendulum
    assert "(stable)" in capsys.readouterr().out
    assert cli.main(["analyze", "--parameter", "m_p0.4"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err
    assert cli.main(["simulate", "--no-wind", "--horizon", "0.5", "--parameter", "m_p=abc", "--out", "/tmp/x"]) == 2
    assert "argument --parameter: m_p='abc' is not a number" in capsys.readouterr().err

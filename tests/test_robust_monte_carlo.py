"""Robust Monte Carlo (plants drawn per run) and evaluate_runs (per-run plants, gains, starts)."""

import csv

import numpy as np
import pytest
from metrics import same
from scipy import stats

import pvtol
from pvtol.engines.select import default_backend
from pvtol.engines.vm import VirtualMachine
from pvtol.interface import cli
from pvtol.studies.distributions import TRUNCATION, draw_parameters, parse
from pvtol.studies.monte_carlo import evaluate_runs, montecarlo, run_seed

ROBUST = {"m_p": ("uniform", 0.2, 0.4), "l_p": ["normal", 0.5, 0.05]}


def test_robust_montecarlo_whatever_chunk_and_threads(gen):
    """The draws and the results of each run depend on (seed, i) alone (fast build, sliding mode: the sensitive one)."""
    a = montecarlo("smc", runs=19, seed=8, threads=1, chunk=19, progress=False, horizon=4.0, parameters=ROBUST)
    b = montecarlo("smc", runs=19, seed=8, threads=2, chunk=3, progress=False, horizon=4.0, parameters=ROBUST)
    c = montecarlo("smc", runs=27, seed=8, threads=2, chunk=1, progress=False, horizon=4.0, parameters=ROBUST)
    assert set(a.parameters) == {"m_p", "l_p"}
    for key in a.parameters:
        np.testing.assert_array_equal(a.parameters[key], b.parameters[key])
        np.testing.assert_array_equal(a.parameters[key], c.parameters[key][:19])
    for key in a.runs:
        np.testing.assert_array_equal(a.runs[key], b.runs[key])
        np.testing.assert_array_equal(a.runs[key], c.runs[key][:19])
    assert np.unique(a.runs["ise_ey"]).size == 19


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_robust_run_is_simulate_of_its_draw(gen, controller):
    """Run i: simulate with its wind seed, its drawn plant, the nominal model (exact build, every metric)."""
    mc = montecarlo(
        controller,
        runs=9,
        seed=2,
        chunk=4,
        threads=2,
        progress=False,
        math="exact",
        horizon=3.0,
        parameters={**ROBUST, "m_v": 0.95},
    )
    names = gen.parameter_names()
    nominal = dict(zip(names, gen.default_parameters()), m_v=0.95)
    for i in (0, 5, 8):
        plant = {**nominal, "m_p": mc.parameters["m_p"][i], "l_p": mc.parameters["l_p"][i]}
        r = pvtol.simulate(
            controller, wind_seed=run_seed(2, i), horizon=3.0, parameters=plant, model_parameters=nominal
        )
        for key, value in r.metrics.items():
            assert same(mc.runs[key][i], value), (key, i)


def test_robust_montecarlo_keeps_the_wind_and_plain_montecarlo(gen):
    """A plain Monte Carlo draws nothing; robust run i is plain run i of the same seed (the same wind) with
    the drawn plant given as a number: the same indices."""
    robust = montecarlo(
        "adrc",
        runs=3,
        seed=4,
        progress=False,
        math="exact",
        horizon=2.0,
        parameters={"m_p": ("uniform", 0.25, 0.35)},
        model_parameters={"m_p": 0.3},
    )
    plain = montecarlo("adrc", runs=3, seed=4, progress=False, math="exact", horizon=2.0)
    assert plain.parameters == {}
    for i in range(3):
        one = montecarlo(
            "adrc",
            runs=i + 1,
            seed=4,
            progress=False,
            math="exact",
            horizon=2.0,
            parameters={"m_p": float(robust.parameters["m_p"][i])},
            model_parameters={"m_p": 0.3},
        )
        for key in plain.runs:
            assert same(one.runs[key][i], robust.runs[key][i]), key


def test_robust_montecarlo_on_the_vm(gen):
    """Without a compiler (the VM fold) the runs are the kernel's (exact build), bit for bit."""
    vm = VirtualMachine(gen)
    a = montecarlo("adrc", runs=3, seed=6, progress=False, math="exact", horizon=1.0, parameters=ROBUST, backend=vm)
    b = montecarlo("adrc", runs=3, seed=6, progress=False, math="exact", horizon=1.0, parameters=ROBUST)
    assert a.math == "casadi-vm"
    for key in a.runs:
        np.testing.assert_array_equal(a.runs[key], b.runs[key])


def test_draws_have_their_distributions(gen):
    """4000 draws against scipy's uniform and truncated normal (Kolmogorov-Smirnov), inside their supports."""
    names = gen.parameter_names()
    dists = {"m_p": parse("m_p", ROBUST["m_p"]), "l_p": parse("l_p", ROBUST["l_p"])}
    p = draw_parameters(names, gen.default_parameters(), dists, 11, range(4000))
    m_p, l_p = p[:, names.index("m_p")], p[:, names.index("l_p")]
    assert stats.kstest(m_p, stats.uniform(0.2, 0.2).cdf).pvalue > 1e-3
    trunc = stats.truncnorm(-TRUNCATION, TRUNCATION, loc=0.5, scale=0.05)
    assert stats.kstest(l_p, trunc.cdf).pvalue > 1e-3
    assert 0.2 <= m_p.min() and m_p.max() < 0.4
    assert 0.5 - 3 * 0.05 <= l_p.min() and l_p.max() <= 0.5 + 3 * 0.05
    assert abs(np.corrcoef(m_p, l_p)[0, 1]) < 0.06  # independent streams per parameter
    np.testing.assert_array_equal(p[:, names.index("m_v")], gen.default_parameters()[names.index("m_v")])
    # a parameter's draws do not depend on which others are drawn
    only = draw_parameters(names, gen.default_parameters(), {"l_p": dists["l_p"]}, 11, range(4000))
    np.testing.assert_array_equal(only[:, names.index("l_p")], l_p)


def test_draws_in_c_are_numpys(gen):
    """draw_parameters with a compiled backend (the streams in C) gives numpy's draws, bit for bit: for a range of
    runs past 2**32 and from 0; any other sequence of runs, and the VM, draw with numpy."""
    names, p0 = gen.parameter_names(), gen.default_parameters()
    dists = {"m_p": parse("m_p", ROBUST["m_p"]), "l_p": parse("l_p", ROBUST["l_p"])}
    compiled = default_backend(gen)
    assert hasattr(compiled, "stream_uniforms") and not hasattr(VirtualMachine(gen), "stream_uniforms")
    for runs in (range(300), range(2**32 - 150, 2**32 + 150)):
        np.testing.assert_array_equal(
            draw_parameters(names, p0, dists, 11, runs, compiled), draw_parameters(names, p0, dists, 11, runs)
        )
    np.testing.assert_array_equal(
        draw_parameters(names, p0, dists, 11, [5, 2, 9], compiled),
        draw_parameters(names, p0, dists, 11, range(10))[[5, 2, 9]],
    )


@pytest.mark.parametrize(
    "spec, message",
    [
        (
            ("gamma", 1, 2),
            r"m_p = \('gamma', 1, 2\): unknown distribution 'gamma'; allowed: uniform:LO:HI, normal:MEAN:STD",
        ),
        (("uniform", 0.4, 0.2), "m_p .* uniform needs lo < hi, got lo = 0.4, hi = 0.2"),
        (("uniform", 0.3, 0.3), "uniform needs lo < hi"),
        (("normal", 0.3, 0.0), "m_p .* normal needs std > 0, got std = 0.0"),
        (("normal", 0.3, float("inf")), "normal std = inf is not finite"),
        (("uniform", 0.0, 0.4), "m_p .* lower bound lo = 0.0; m_p = 0.0 is not physical"),
        (("normal", 0.3, 0.2), r"m_p .* mean - 3 std .* is not physical: m_p is the mass"),
        (("uniform", 0.2), "expected a distribution KIND and two numbers"),
        ("uniform:0.2:heavy", "uniform hi = 'heavy' is not a number"),
        (("uniform", "0.2", 0.4), "uniform lo = '0.2' is not a number"),
    ],
)
def test_bad_distributions_are_refused_up_front(spec, message):
    with pytest.raises(ValueError, match=message):
        montecarlo("adrc", runs=2, progress=False, horizon=0.1, parameters={"m_p": spec})


def test_unknown_parameter_of_a_distribution():
    with pytest.raises(ValueError, match="unknown parameter 'mass'; allowed: m_v, m_p, l_p, g"):
        montecarlo("adrc", runs=2, progress=False, horizon=0.1, parameters={"mass": ("uniform", 1, 2)})


def test_cli_robust_montecarlo_writes_the_draws(tmp_path, capsys):
    out = tmp_path / "mc.csv"
    argv = [
        "montecarlo",
        "--runs",
        "9",
        "--seed",
        "3",
        "--no-progress",
        "--threads",
        "2",
        "--exact",
        "--parameter",
        "m_p=uniform:0.2:0.4",
        "--parameter",
        "l_p=normal:0.5:0.05",
        "--csv",
        str(out),
    ]
    assert cli.main(argv) == 0
    assert "m_p drawn per run, l_p drawn per run" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out)))
    ref = montecarlo(
        "adrc",
        runs=9,
        seed=3,
        progress=False,
        math="exact",
        parameters={"m_p": "uniform:0.2:0.4", "l_p": "normal:0.5:0.05"},
    )
    assert len(rows) == 9 and list(rows[0])[:3] == ["run", "m_p", "l_p"]
    for i, row in enumerate(rows):
        assert float(row["m_p"]) == ref.parameters["m_p"][i] and float(row["l_p"]) == ref.parameters["l_p"][i]
        assert float(row["ise_ey"]) == ref.runs["ise_ey"][i]


@pytest.mark.parametrize(
    "value, message",
    [
        (
            "m_p=weibull:1:2",
            "m_p = 'weibull:1:2': unknown distribution 'weibull'; allowed: uniform:LO:HI, normal:MEAN:STD",
        ),
        ("m_p=uniform:0.4:0.2", "uniform needs lo < hi"),
        ("m_p=normal:0.3:-1", "normal needs std > 0"),
        ("m_p=uniform:-1:0.4", "not physical"),
    ],
)
def test_cli_bad_distribution_exits_2(value, message, capsys):
    assert cli.main(["montecarlo", "--runs", "2", "--no-progress", "--parameter", value]) == 2
    err = capsys.readouterr().err
    assert err.startswith("pvtol: error: parameter m_p") and message in err and "Traceback" not in err


def test_cli_model_parameter_takes_no_distribution(capsys):
    assert cli.main(["montecarlo", "--runs", "2", "--no-progress", "--model-parameter", "m_p=uniform:0.2:0.4"]) == 2
    assert "argument --model-parameter: m_p='uniform:0.2:0.4' is not a number" in capsys.readouterr().err


def _table_rows(gen, controller, runs):
    names = gen.parameter_names()
    p0 = gen.default_parameters()
    p, pm, k = np.tile(p0, (runs, 1)), np.tile(p0, (runs, 1)), []
    p[:, names.index("m_p")] = np.linspace(0.2, 0.4, runs)
    pm[:, names.index("l_p")] = np.linspace(0.45, 0.55, runs)
    for i in range(runs):
        k.append(pvtol.core.gains.gain_vector(gen, controller, pm[i], {"A_ref": 0.8 + 0.05 * i}))
    return p, pm, np.array(k), np.linspace(0.0, 0.2, runs)


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_evaluate_runs_is_simulate_of_each_row(gen, controller):
    """Each run its own plant, model, gains (A_ref) and theta0; a block at first_run = 5 (exact build)."""
    p, pm, k, th = _table_rows(gen, controller, 7)
    got = evaluate_runs(controller, p, pm, k, th, seed=3, first_run=5, horizon=3.0, math="exact", threads=2, chunk=4)
    for j in (0, 3, 6):
        r = pvtol.simulate(
            controller,
            wind_seed=run_seed(3, 5 + j),
            horizon=3.0,
            parameters=p[j],
            model_parameters=pm[j],
            gains_override={"A_ref": 0.8 + 0.05 * j},
            theta0=th[j],
        )
        for key, value in r.metrics.items():
            assert same(got[key][j], value), (key, j)


def test_evaluate_runs_whatever_chunk_threads_and_kernel(gen):
    """Fast build, sliding mode: blocks of equal rows (per-batch kernel when a chunk holds one block) and rows
    apart (per-run kernel) give the same bits whatever the chunking, and a block equals montecarlo's runs."""
    p, pm, k, th = _table_rows(gen, "smc", 3)
    block = np.repeat(np.arange(3), 8)  # 3 grid points of 8 runs
    args = ("smc", p[block], pm[block], k[block], th[block])
    a = evaluate_runs(*args, seed=5, horizon=4.0, chunk=8, threads=1)  # every chunk one block: per-batch kernel
    b = evaluate_runs(*args, seed=5, horizon=4.0, chunk=5, threads=2)  # chunks across blocks: per-run kernel
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    # the block's gains to the bit: its A_ref is 0.8 + 0.05 = 0.8500000000000001, not 0.85 (with 0.85 the runs
    # differ in the last bit of ise_ey under -march=x86-64, where the fast build is the exact one)
    gains = dict(zip(pvtol.gain_names("smc"), k[1]))
    mc = montecarlo(
        "smc",
        runs=16,
        seed=5,
        horizon=4.0,
        progress=False,
        parameters=p[1],
        model_parameters=pm[1],
        gains_override=gains,
        theta0=th[1],
    )
    for key in a:
        np.testing.assert_array_equal(a[key][8:16], mc.runs[key][8:16])


def test_evaluate_runs_refuses_bad_rows(gen):
    p, pm, k, th = _table_rows(gen, "adrc", 4)
    with pytest.raises(ValueError, match=r"p has shape \(4, 3\); allowed: \(4,\) or \(runs, 4\)"):
        evaluate_runs("adrc", p[:, :3], pm, k, th, seed=0)
    with pytest.raises(ValueError, match=r"different numbers of runs: \[3, 4\]"):
        evaluate_runs("adrc", p[:3], pm, k, th, seed=0)
    bad = p.copy()
    bad[2, 1] = -0.1
    with pytest.raises(ValueError, match="p: parameter m_p = -0.1 is not physical"):
        evaluate_runs("adrc", bad, pm, k, th, seed=0)
    bad = pm.copy()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match=r"p_model\[1, 0\] = nan is not finite"):
        evaluate_runs("adrc", p, bad, k, th, seed=0)
    bad = k.copy()
    bad[3, gen.controller("adrc")["gain_names"].index("sigma_1")] = -1.0
    with pytest.raises(ValueError, match="k: gain sigma_1 of adrc = -1.0; allowed: a number > 0"):
        evaluate_runs("adrc", p, pm, bad, th, seed=0)
    with pytest.raises(ValueError, match="give runs"):
        evaluate_runs("adrc", p[0], pm[0], k[0], 0.1, seed=0)
    with pytest.raises(ValueError, match=r"theta0 = 2\.0: the pendulum must start above the horizontal"):
        evaluate_runs("adrc", p, pm, k, [0.1, 0.1, 2.0, 0.1], seed=0)
    with pytest.raises(ValueError, match="first_run = -1"):
        evaluate_runs("adrc", p, pm, k, th, seed=0, first_run=-1)

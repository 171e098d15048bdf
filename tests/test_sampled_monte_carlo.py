"""Monte Carlo, evaluate_runs, sweeps and the command line under the implementation model (issue 24, section 1).

With a sample period each run is the sampled-data loop (pvtol/contract/sampled.py), one run at a time: run i
is ``pvtol.simulate(..., wind_seed=run_seed(seed, i))`` with the same keywords, its measurement noise from its
own stream (``implementation.noise_stream``), so that it depends on (seed, i) alone, not on chunks or threads.
Without one the continuous loop runs exactly as before (tests/test_model_mismatch.py holds its golden values).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from metrics import same

import pvtol
from pvtol.core import implementation
from pvtol.engines.vm import VirtualMachine
from pvtol.interface import cli, figures
from pvtol.interface.cli.options import IMPLEMENTATION_FLAGS
from pvtol.studies.monte_carlo import evaluate_runs, montecarlo, run_seed
from pvtol.studies.sweeps import SpecError, load_spec
from pvtol.studies.sweeps.tasks import evaluate

#: a flight computer at 50 Hz with a 10 ms computation delay, noisy position and angles, a quantized height,
#: lagged, saturated, rate-limited motors
VEHICLE = {
    "sample_period": 0.02,
    "delay": 0.01,
    "noise": {"x_v": 0.01, "alpha": 0.002, "theta": 0.004},
    "quantization": {"y_v": 0.001},
    "actuator_lag": (0.03, 0.02),
    "limits": {"u2_max": 20.0, "u1_rate": 200.0},
}


def _equal_runs(a, b, n=None):
    for key in a:
        np.testing.assert_array_equal(a[key][:n], b[key][:n], err_msg=key)


def test_sampled_noisy_montecarlo_whatever_threads_and_chunk(gen):
    """The same bits on 1 or 2 threads, in chunks of 1, 2 or all runs, and as blocks (first_run) of a batch."""
    a = montecarlo("adrc", runs=5, seed=3, threads=1, chunk=5, progress=False, horizon=2.0, **VEHICLE)
    b = montecarlo("adrc", runs=5, seed=3, threads=2, chunk=2, progress=False, horizon=2.0, **VEHICLE)
    c = montecarlo("adrc", runs=7, seed=3, threads=2, chunk=1, progress=False, horizon=2.0, **VEHICLE)
    tail = montecarlo("adrc", runs=3, seed=3, first_run=2, threads=1, progress=False, horizon=2.0, **VEHICLE)
    _equal_runs(a.runs, b.runs)
    _equal_runs(a.runs, c.runs, 5)
    for key in a.runs:
        np.testing.assert_array_equal(a.runs[key][2:], tail.runs[key], err_msg=key)
    assert np.unique(a.runs["int_alpha_sq"]).size == 5 and not a.runs["diverged"].any()
    assert set(a.runs) == set(pvtol.studies.simulation.metric_keys(gen, "adrc"))
    assert set(a.summary) == {
        "indices",
        "completed",
        "diverged",
        "unsettled",
        "settle_undefined",
        "below_ground",
        "divergence_times",
    }


@pytest.mark.parametrize("controller", ["adrc", "smc"])
def test_sampled_run_is_simulate_of_its_seed(gen, controller):
    """Run i: simulate with wind_seed = run_seed(seed, i) and the same implementation, every metric to the bit."""
    mc = montecarlo(
        controller, runs=4, seed=2, threads=2, chunk=3, progress=False, math="exact", horizon=2.0, **VEHICLE
    )
    assert mc.implementation == implementation.resolve(gen.design, keywords=dict(**VEHICLE), dt=0.01)
    assert not mc.runs["diverged"].any()
    for i in (0, 3):
        r = pvtol.simulate(controller, wind_seed=run_seed(2, i), horizon=2.0, **VEHICLE)
        for key, value in r.metrics.items():
            assert same(mc.runs[key][i], value), (key, i)


def test_noise_is_its_own_stream(gen):
    """Noise changes the runs; the same noise seed with another std scales the same draws (the wind is kept): a
    run with zero std is the noiseless run, and the noise of run i is drawn from its seed, not the batch's."""
    quiet = {"sample_period": 0.02}
    base = montecarlo("adrc", runs=3, seed=5, progress=False, horizon=2.0, **quiet)
    zero = montecarlo("adrc", runs=3, seed=5, progress=False, horizon=2.0, noise={"theta": 0.0}, **quiet)
    noisy = montecarlo(
        "adrc", runs=3, seed=5, progress=False, math="exact", horizon=2.0, noise={"theta": 0.01}, **quiet
    )
    _equal_runs(base.runs, zero.runs)
    assert (noisy.runs["int_alpha_sq"] != base.runs["int_alpha_sq"]).all()
    # run 1 with its noise from run_seed(5, 1), and with the noise of another seed: different results
    own = pvtol.simulate("adrc", wind_seed=run_seed(5, 1), horizon=2.0, noise={"theta": 0.01}, **quiet)
    other = pvtol.simulate(
        "adrc", wind_seed=run_seed(5, 1), noise_seed=run_seed(5, 2), horizon=2.0, noise={"theta": 0.01}, **quiet
    )
    assert noisy.runs["int_alpha_sq"][1] == own.metrics["int_alpha_sq"] != other.metrics["int_alpha_sq"]


def test_sampled_loop_on_the_vm_is_the_compiled_one(gen):
    """The compiled C of the sampled loop and the CasADi VM: the same bits (noise, lag, limits, delay, zoh)."""
    kw = {**VEHICLE, "discretization": "zoh"}
    vm = montecarlo("adrc", runs=2, seed=9, progress=False, horizon=1.0, backend=VirtualMachine(gen), **kw)
    c = montecarlo("adrc", runs=2, seed=9, progress=False, math="exact", horizon=1.0, **kw)
    assert vm.math == "casadi-vm" and c.math != "casadi-vm"
    _equal_runs(vm.runs, c.runs)


def test_continuous_path_unchanged(gen):
    """No implementation keyword, design.toml's (the ideal loop) or sample_period=None: the same runs as before,
    through the kernel, and no implementation recorded."""
    a = montecarlo("adrc", runs=8, seed=4, progress=False, horizon=2.0, math="exact")
    b = montecarlo(
        "adrc",
        runs=8,
        seed=4,
        progress=False,
        horizon=2.0,
        math="exact",
        sample_period=None,
        noise={"theta": 0.0},
        discretization="forward-euler",
    )
    _equal_runs(a.runs, b.runs)
    assert a.implementation.ideal and b.implementation.ideal and a.math == "libm"
    assert "implementation" not in a.table()
    sampled = montecarlo("adrc", runs=2, seed=4, progress=False, horizon=2.0, sample_period=0.01)
    assert "implementation: T_s = 0.01 s (100 Hz), forward-euler" in sampled.table()
    # the loop sampled at every RK4 step is not the continuous one (the observers step by forward Euler)
    assert (sampled.runs["int_alpha_sq"] != a.runs["int_alpha_sq"][:2]).all()


def test_robust_sampled_montecarlo_is_simulate_of_its_draw(gen):
    """Drawn plants (each run its own rows) under the implementation model: run i is simulate of its draw."""
    dists = {"m_p": ("uniform", 0.2, 0.4)}
    mc = montecarlo(
        "adrc",
        runs=3,
        seed=1,
        chunk=2,
        threads=2,
        progress=False,
        math="exact",
        horizon=2.0,
        parameters=dists,
        **VEHICLE,
    )
    nominal = dict(zip(gen.parameter_names(), gen.default_parameters()))
    for i in (0, 2):
        r = pvtol.simulate(
            "adrc",
            wind_seed=run_seed(1, i),
            horizon=2.0,
            model_parameters=nominal,
            parameters={**nominal, "m_p": mc.parameters["m_p"][i]},
            **VEHICLE,
        )
        for key, value in r.metrics.items():
            assert same(mc.runs[key][i], value), (key, i)


def test_evaluate_runs_sampled_each_row_its_own_q(gen):
    """Each run its own model and gains, so its own discrete observer (q): run j is simulate of its row."""
    names = gen.parameter_names()
    p = np.tile(gen.default_parameters(), (3, 1))
    pm = p.copy()
    pm[:, names.index("m_p")] = [0.28, 0.3, 0.33]
    k = np.stack([pvtol.core.gains.gain_vector(gen, "adrc", pm[j], {"omega_n_alpha": 8.0 + j}) for j in range(3)])
    kw = {**VEHICLE, "discretization": "zoh"}
    got = evaluate_runs(
        "adrc", p, pm, k, [0.1, 0.05, 0.1], seed=6, first_run=2, horizon=2.0, math="exact", threads=2, chunk=2, **kw
    )
    one = evaluate_runs(
        "adrc", p, pm, k, [0.1, 0.05, 0.1], seed=6, first_run=2, horizon=2.0, math="exact", threads=1, chunk=3, **kw
    )
    _equal_runs(got, one)
    for j in range(3):
        r = pvtol.simulate(
            "adrc",
            wind_seed=run_seed(6, 2 + j),
            horizon=2.0,
            parameters=p[j],
            model_parameters=pm[j],
            gains_override={"omega_n_alpha": 8.0 + j},
            theta0=[0.1, 0.05, 0.1][j],
            **kw,
        )
        for key, value in r.metrics.items():
            assert same(got[key][j], value), (key, j)


BAD = [
    ({"sample_period": 0.015}, r"sample_period = 0\.015 is not a multiple of dt = 0\.01"),
    ({"sample_period": 0.02, "delay": 0.03}, r"delay = 0\.03 is outside \[0, sample_period\] = \[0, 0\.02\]"),
    ({"sample_period": 0.02, "delay": -0.01}, r"delay = -0\.01; allowed: a number >= 0"),
    (
        {"sample_period": 0.02, "discretization": "tustin"},
        r"discretization = 'tustin'; allowed: 'forward-euler', 'zoh'",
    ),
    ({"sample_period": 0.02, "noise": {"z": 0.1}}, r"noise: unknown channel 'z'; allowed: x_v, y_v, alpha, theta"),
    ({"sample_period": 0.02, "noise": {"theta": -0.1}}, r"noise\['theta'\] = -0\.1; allowed: a number >= 0"),
    ({"sample_period": 0.02, "limits": {"u1_rate": 10.0}}, r"limits\['u1_rate'\] = 10\.0 needs a lag on that input"),
    ({"noise": {"theta": 0.01}}, r"noise given without a sample_period"),
    ({"actuator_lag": 0.03}, r"actuator_lag = \(0\.03, 0\.03\) given without a sample_period"),
    ({"sample_period": 0.02, "actuator_lag": 0.001}, r"actuator_lag\[0\] = 0\.001 s is too fast for RK4"),
]


@pytest.mark.parametrize("kw, message", BAD)
def test_bad_implementation_is_refused_by_name(kw, message):
    with pytest.raises(ValueError, match=message):
        montecarlo("adrc", runs=1, progress=False, horizon=0.1, **kw)


def test_evaluate_runs_refuses_a_bad_implementation(gen):
    p = gen.default_parameters()
    k = pvtol.core.gains.gain_vector(gen, "adrc", p)
    for kw, message in BAD[:2] + BAD[7:9]:
        with pytest.raises(ValueError, match=message):
            evaluate_runs("adrc", p, p, k, 0.1, seed=0, runs=1, horizon=0.1, **kw)


# --- sweeps --------------------------------------------------------------------------------------------------

SPEC = {
    "name": "t",
    "controllers": ["adrc"],
    "seeds": 3,
    "scenario": {"horizon": 1.0},
    "implementation": {"noise": {"theta": 0.004}, "actuator_lag": [0.03, 0.02], "limits": {"u2_max": 20.0}},
    "axes": {"sample_period": {"values": [0.01, 0.02]}, "noise_std_x_v": {"values": [0.0, 0.01]}},
}


def test_sweep_implementation_axes_and_fixed_settings(gen):
    s = load_spec(SPEC, gen)
    assert [a.kind for a in s.axes] == ["implementation", "implementation"] and s.n_points == 4
    args = s.arguments(list(s.points())[3])
    impl = args["implementation"]
    assert impl.sample_period == 0.02 and impl.noise == {"theta": 0.004, "x_v": 0.01, "y_v": 0.0, "alpha": 0.0}
    assert impl.actuator_lag == (0.03, 0.02) and impl.limits["u2_max"] == 20.0
    # a block evaluated as a worker does is montecarlo of its point
    out = evaluate(args, 1, 2, gen.fingerprint)
    ref = montecarlo(
        "adrc",
        runs=3,
        seed=0,
        horizon=1.0,
        threads=1,
        progress=False,
        sample_period=0.02,
        noise={"theta": 0.004, "x_v": 0.01},
        actuator_lag=(0.03, 0.02),
        limits={"u2_max": 20.0},
    )
    for key in ref.runs:
        np.testing.assert_array_equal(out["runs"][key], ref.runs[key][1:], err_msg=key)
    # the flags of the command line set keys of [implementation]; they are part of the fingerprint
    over = load_spec(SPEC, gen, keywords={"delay": 0.01, "noise": {"alpha": 0.001}})
    assert over.implementation["delay"] == 0.01 and over.implementation["noise"] == {"alpha": 0.001}
    assert over.fingerprint(gen) != s.fingerprint(gen)
    assert s.arguments(list(s.points())[0])["implementation"].noise["x_v"] == 0.0


def test_sweep_without_implementation_keeps_its_fingerprint(gen):
    """A spec without [implementation] hashes as before: no key added to its canonical form or arguments."""
    plain = {"name": "t", "controllers": ["adrc"], "seeds": 3, "axes": {"m_p": {"vary": "plant", "values": [0.3]}}}
    s = load_spec(plain, gen)
    assert "implementation" not in s.canonical()
    assert not set(implementation.KEYWORDS) & set(s.arguments(next(s.points())))


@pytest.mark.parametrize(
    "change, message",
    [
        (
            {"axes": {"noise_std_z": {"values": [0.1]}}},
            r"axes\.noise_std_z: unknown noise channel 'z'; allowed: "
            r"noise_std_x_v, noise_std_y_v, noise_std_alpha, noise_std_theta",
        ),
        ({"axes": {"noise": {"values": [0.1]}}}, r"axes\.noise: noise is not an axis \(set it in \[implementation\]\)"),
        ({"axes": {"discretization": {"values": [1.0]}}}, r"axes\.discretization: discretization is not an axis"),
        ({"axes": {"delay": {"vary": "plant", "values": [0.0]}}}, r"axes\.delay\.vary: delay is an implementation"),
        ({"implementation": {"jitter": 0.1}}, r"\[implementation\]: unknown key 'jitter'; allowed: sample_period"),
        (
            {"implementation": {"discretization": "tustin", "sample_period": 0.01}},
            r"point 0 \(adrc, sample_period = 0\.01, noise_std_x_v = 0\.0\): discretization = 'tustin'",
        ),
        (
            {"axes": {"sample_period": {"values": [0.01, 0.02]}, "delay": {"values": [0.015]}}},
            r"point 0 .*delay = 0\.015 is outside \[0, sample_period\] = \[0, 0\.01\]",
        ),
        (
            {"axes": {"delay": {"values": [0.01]}}},
            r"point 0 \(adrc, delay = 0\.01\): delay, noise, limits given without a sample_period",
        ),
        (
            {"implementation": {"sample_period": 0.02, "noise": {"theta": -1.0}}, "axes": {}},
            r"noise\['theta'\] = -1\.0; allowed: a number >= 0",
        ),
        (
            {"implementation": {"noise": 0.1}},
            r"implementation\.noise = 0\.1: expected a table of x_v, y_v, alpha, theta",
        ),
    ],
)
def test_bad_sweep_implementation_is_named(gen, change, message):
    with pytest.raises(SpecError, match=message):
        load_spec({**SPEC, **change}, gen)


def test_unknown_axis_lists_the_implementation_axes(gen):
    with pytest.raises(
        SpecError,
        match=r"nor an implementation keyword \(sample_period, delay, actuator_lag, "
        r"noise_std_x_v",
    ):
        load_spec({**SPEC, "axes": {"jitter": {"values": [0.1]}}}, gen)


# --- the command line ----------------------------------------------------------------------------------------


def _run(args, capsys):
    try:
        code = cli.main(args)
    except SystemExit as exc:
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.parametrize("command", ["simulate", "montecarlo", "sweep", "tune"])
def test_every_command_has_the_implementation_flags(command):
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    flags = {o for a in sub._actions for o in a.option_strings}
    assert set(IMPLEMENTATION_FLAGS.values()) <= flags
    group = next(g for g in sub._action_groups if g.title == "implementation model")
    assert {o for a in group._group_actions for o in a.option_strings} == set(IMPLEMENTATION_FLAGS.values())


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--sample-period", "0"], r"argument --sample-period: '0'; allowed: a number > 0 \(s\)"),
        (["--sample-period", "x"], r"argument --sample-period: 'x' is not a number"),
        (["--sample-period", "0.015"], r"argument --sample-period: sample_period = 0\.015 is not a multiple of dt"),
        (["--sample-period", "0.02", "--delay", "0.03"], r"argument --delay: delay = 0\.03 is outside \[0, sample_"),
        (
            ["--sample-period", "0.02", "--discretization", "tustin"],
            r"argument --discretization: invalid choice: 'tustin'",
        ),
        (
            ["--sample-period", "0.02", "--noise", "z=0.1"],
            r"argument --noise: unknown name 'z'; allowed: x_v, y_v, alpha",
        ),
        (["--sample-period", "0.02", "--noise", "theta=-1"], r"argument --noise: theta='-1'; allowed: a standard dev"),
        (["--sample-period", "0.02", "--noise", "theta"], r"argument --noise: 'theta': expected NAME=VALUE"),
        (["--sample-period", "0.02", "--noise", "theta=0.1", "--noise", "theta=0.2"], r"--noise: theta is given twice"),
        (
            ["--sample-period", "0.02", "--limit", "u1_rate=5"],
            r"argument --limit: limits\['u1_rate'\] = 5\.0 needs a lag",
        ),
        (
            ["--sample-period", "0.02", "--limit", "u3_max=5"],
            r"argument --limit: unknown name 'u3_max'; allowed: u1_min",
        ),
        (["--sample-period", "0.02", "--actuator-lag", "0.1,0.2,0.3"], r"argument --actuator-lag: '0\.1,0\.2,0\.3'"),
        (["--sample-period", "0.02", "--quantization", "y_v=-0.1"], r"argument --quantization: y_v='-0\.1'; allowed"),
        (["--noise", "theta=0.01"], r"argument --noise: noise given without a sample_period"),
        (
            ["--actuator-lag", "0.03"],
            r"argument --actuator-lag: actuator_lag = \(0\.03, 0\.03\) given without a sample_period",
        ),
        (
            ["--sample-period", "0.02", "--actuator-lag", "0.001"],
            r"argument --actuator-lag: actuator_lag\[0\] = 0\.001 s "
            r"is too fast for RK4 at dt = 0\.01",
        ),
        (
            ["--sample-period", "0.02", "--limit", "u2_max=0"],
            r"argument --limit: limits\['u2_max'\] = 0\.0; allowed: a "
            r"number > 0, or inf",
        ),
    ],
)
def test_cli_bad_implementation_flags_exit_2_naming_the_flag(flags, message, capsys):
    code, out, err = _run(["montecarlo", "--runs", "1", "--no-progress", *flags], capsys)
    assert code == 2 and out == ""
    assert re.search(message, err), err


def test_cli_montecarlo_and_simulate_under_the_implementation(tmp_path, capsys, monkeypatch):
    drawn = []
    monkeypatch.setattr(figures, "write_figures", lambda results, d, suffix="", labels=None: drawn.append(results))
    flags = [
        "--sample-period",
        "0.02",
        "--delay",
        "0.01",
        "--noise",
        "theta=0.004",
        "--noise",
        "x_v=0.01",
        "--actuator-lag",
        "0.03,0.02",
        "--limit",
        "u2_max=20",
        "--discretization",
        "zoh",
    ]
    kw = {
        "sample_period": 0.02,
        "delay": 0.01,
        "noise": {"theta": 0.004, "x_v": 0.01},
        "actuator_lag": (0.03, 0.02),
        "limits": {"u2_max": 20.0},
        "discretization": "zoh",
    }
    code, out, err = _run(["montecarlo", "--runs", "3", "--seed", "2", "--no-progress", "--json", *flags], capsys)
    assert code == 0, err
    res = json.loads(out)
    ref = montecarlo("adrc", runs=3, seed=2, progress=False, **kw)
    assert (
        res["implementation"] == json.loads(json.dumps(ref.implementation.as_dict())) and ref.summary["completed"] == 3
    )
    assert res["summary"]["indices"]["int_alpha_sq"]["mean"] == ref.summary["indices"]["int_alpha_sq"]["mean"]
    code, out, err = _run(
        [
            "simulate",
            "--controller",
            "adrc",
            "--wind-seed",
            "3",
            "--horizon",
            "2",
            "--out",
            str(tmp_path),
            "--json",
            *flags,
        ],
        capsys,
    )
    assert code == 0, err
    r = pvtol.simulate("adrc", wind_seed=3, horizon=2.0, **kw)
    metrics = json.loads((tmp_path / "wind-seed-3" / "adrc" / "metrics.json").read_text())
    assert metrics["int_alpha_sq"] == r.metrics["int_alpha_sq"]
    assert metrics["provenance"]["implementation"] == json.loads(json.dumps(r.implementation.as_dict()))
    assert len(drawn) == 1 and drawn[0][0].implementation == r.implementation


@pytest.mark.slow
def test_cli_simulate_draws_the_sampled_runs(tmp_path, capsys):
    """The figures of sampled runs (with and without wind): the PNGs are written."""
    code, out, err = _run(
        [
            "simulate",
            "--horizon",
            "2",
            "--out",
            str(tmp_path),
            "--sample-period",
            "0.02",
            "--noise",
            "theta=0.004",
            "--actuator-lag",
            "0.03",
        ],
        capsys,
    )
    assert code == 0, err
    assert (
        len(list((tmp_path / "wind-seed-1").glob("*.png"))) >= 1
        and "implementation" in json.loads((tmp_path / "no-wind" / "adrc" / "metrics.json").read_text())["provenance"]
    )


def test_cli_sweep_passes_the_flags_over_the_spec(tmp_path, capsys, monkeypatch):
    """`pvtol sweep SPEC --sample-period ... --noise ...`: the flags reach pvtol.sweep as its implementation; a
    bad combination with the spec is named (exit 2) before any cluster starts."""
    import pvtol.studies.sweeps as sweeps

    path = tmp_path / "spec.toml"
    path.write_text('name = "t"\ncontrollers = ["adrc"]\nseeds = 2\n[scenario]\nhorizon = 1.0\n')
    code, out, err = _run(["sweep", str(path), "--out", str(tmp_path / "o"), "--noise", "theta=0.01"], capsys)
    assert code == 2 and "point 0 (adrc): noise given without a sample_period" in err, err
    seen = {}

    def fake(spec, out, **kw):
        seen.update(kw)
        raise sweeps.SweepError("stopped by the test")

    monkeypatch.setattr(sweeps, "sweep", fake)
    code, out, err = _run(
        [
            "sweep",
            str(path),
            "--out",
            str(tmp_path / "o"),
            "--sample-period",
            "0.02",
            "--noise",
            "theta=0.01",
            "--actuator-lag",
            "0.03",
        ],
        capsys,
    )
    assert code == 2 and "stopped by the test" in err
    assert seen == {
        "scheduler": None,
        "workers": None,
        "progress": None,
        "sample_period": 0.02,
        "noise": {"theta": 0.01},
        "actuator_lag": 0.03,
    }


@pytest.mark.slow
def test_sampled_sweep_on_a_local_cluster_is_montecarlo_of_its_points(tmp_path):
    from pvtol.studies.sweeps import read_sweep, sweep

    spec = {**SPEC, "seeds": 3, "block": 2}
    res = sweep(spec, tmp_path / "o", workers=1, progress=False)
    assert res.runs_done == 12
    df = read_sweep(tmp_path / "o")
    rows = df[(df["sample_period"] == 0.02) & (df["noise_std_x_v"] == 0.01)].sort_values("run")
    ref = montecarlo(
        "adrc",
        runs=3,
        seed=0,
        horizon=1.0,
        threads=1,
        progress=False,
        sample_period=0.02,
        noise={"theta": 0.004, "x_v": 0.01},
        actuator_lag=(0.03, 0.02),
        limits={"u2_max": 20.0},
    )
    np.testing.assert_array_equal(rows["int_alpha_sq"].to_numpy(), ref.runs["int_alpha_sq"])


# --- tune ----------------------------------------------------------------------------------------------------


def test_tune_refuses_what_it_cannot_differentiate(capsys):
    from pvtol.studies.tuning import tune

    with pytest.raises(
        ValueError,
        match=r"discretization = 'zoh': the tuning gradient differentiates the discrete "
        r"observer of 'forward-euler' only",
    ):
        tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False, sample_period=0.02, discretization="zoh")
    with pytest.raises(ValueError, match="noise given without a sample_period"):
        tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False, noise={"theta": 0.01})
    code, out, err = _run(
        ["tune", "--gains-out", "/nonexistent-dir-pvtol/t.toml", "--sample-period", "0.02", "--discretization", "zoh"],
        capsys,
    )
    assert code == 2 and "argument --discretization: 'zoh': tune differentiates" in err, err
    code, out, err = _run(["tune", "--noise", "theta=0.01"], capsys)
    assert code == 2 and "argument --noise: noise given without a sample_period" in err, err


def _sampled_runset(gen, kw, steps=300, seeds=2):
    from pvtol.engines import wind
    from pvtol.engines.select import default_backend
    from pvtol.studies import simulation
    from pvtol.studies.tuning.objective import RunSet, weight_vector

    be = default_backend(gen)
    impl = implementation.resolve(gen.design, keywords=dict(**kw), dt=0.01)
    ds = []
    for i in range(seeds):
        d = wind.held(be.wind(wind.uniforms(run_seed(7, i), steps), gen.design["wind"]["scale"]), steps, 1)
        ds.append(implementation.step_inputs(impl, d, steps, 0.01, run_seed(7, i), gen))
    return RunSet(
        gen,
        "adrc",
        [gen.default_parameters()],
        gen.default_parameters(),
        ds,
        simulation.initial_state(gen, "adrc", 0.1),
        0.01,
        weight_vector(gen, "adrc"),
        threads=1,
        impl=impl,
    )


@pytest.mark.slow
def test_sampled_objective_is_montecarlo_and_its_gradient_the_differences(gen):
    """The tuning fold of the sampled loop: J is montecarlo's weighted indices of the same runs (noise, delay,
    lag); dJ/dk through the discrete observer (q of k) against central differences, every decision gain.
    Step and tolerance as tests/test_tuning.py argues them (300 steps here: less rounding than its 3000)."""
    from pvtol.studies.tuning.objective import weight_vector
    from pvtol.studies.tuning.tune import decision_gains

    kw = {"sample_period": 0.02, "delay": 0.01, "noise": {"theta": 0.004, "x_v": 0.01}, "actuator_lag": 0.03}
    rs = _sampled_runset(gen, kw)
    k = pvtol.core.gains.default_gains(gen, "adrc")
    out = rs.evaluate(k, gradient=True)
    mc = montecarlo("adrc", runs=2, seed=7, horizon=3.0, progress=False, **kw)
    w = weight_vector(gen, "adrc")
    expect = sum(w[i] * mc.runs[n] for i, n in enumerate(gen.controller("adrc")["index_names"]))
    np.testing.assert_allclose(out[:, 0], expect, rtol=1e-12)
    names = gen.controller("adrc")["gain_names"]
    exact, fd = [], []
    for n in decision_gains(gen, "adrc"):
        i = names.index(n)
        h = 1e-5 * abs(k[i])
        kp, km = k.copy(), k.copy()
        kp[i] += h
        km[i] -= h
        fd.append((rs.evaluate(kp)[0, 0] - rs.evaluate(km)[0, 0]) / (2 * h))
        exact.append(out[0, 2 + i])
    exact = np.array(exact)
    assert np.max(np.abs(exact - np.array(fd))) <= 1e-6 * np.max(np.abs(exact))


@pytest.mark.slow
def test_tune_under_the_implementation_model(gen):
    """A short tune of the sampled loop: its result records the model, and its nominal runs are simulate's."""
    from pvtol.studies.tuning import tune

    kw = {"sample_period": 0.02, "noise": {"theta": 0.004}, "actuator_lag": 0.03}
    r = tune("adrc", gains=["omega_n_alpha", "k_alpha_1"], seeds=1, max_iter=2, heldout_runs=8, progress=False, **kw)
    assert r.implementation == implementation.resolve(gen.design, keywords=dict(**kw), dt=0.01).as_dict()
    assert r.heldout["tuned"]["runs"] == 8 and "implementation: T_s = 0.02 s" in r.toml(gen)
    s = pvtol.simulate("adrc", gains_override=r.gains, **kw)
    assert r.nominal["tuned"] == s.metrics

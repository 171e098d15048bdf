"""pvtol tune: the exact gradient against central differences, the stability constraint, gains files, bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conditioning import analyze_abscissa_bound

import pvtol
from pvtol.core import gains as gains_mod
from pvtol.engines import wind
from pvtol.engines.select import default_backend
from pvtol.studies import simulation
from pvtol.studies.monte_carlo import run_seed
from pvtol.studies.tuning import decision_gains, load_gains, tune
from pvtol.studies.tuning.gains_file import gains_toml
from pvtol.studies.tuning.objective import RunSet, weight_vector
from pvtol.studies.tuning.stability import HoverStability

ROOT = Path(__file__).resolve().parent.parent


def _runset(gen, controller, plants, seeds=1):
    be = default_backend(gen)
    steps = 3000
    scale = gen.design["wind"]["scale"]
    winds = [wind.held(be.wind(wind.uniforms(run_seed(7, i), steps), scale), steps, 1) for i in range(seeds)]
    return RunSet(
        gen,
        controller,
        plants,
        gen.default_parameters(),
        winds,
        simulation.initial_state(gen, controller, 0.1),
        0.01,
        weight_vector(gen, controller),
        threads=1,
    )


def test_objective_is_the_montecarlo_fold():
    """J of each run is the weighted sum of the indices that pvtol.montecarlo reports for the same seed."""
    gen = pvtol.default_generated()
    rs = _runset(gen, "adrc", [gen.default_parameters()], seeds=3)
    out = rs.evaluate(gains_mod.default_gains(gen, "adrc"))
    mc = pvtol.montecarlo("adrc", runs=3, seed=7, math="exact", threads=1, progress=False)
    w = weight_vector(gen, "adrc")
    expect = sum(w[i] * mc.runs[n] for i, n in enumerate(gen.controller("adrc")["index_names"]))
    np.testing.assert_allclose(out[:, 0], expect, rtol=1e-12)
    assert np.all(out[:, 1] == 1) and np.allclose(out[:, 2], mc.runs["t_end"], rtol=1e-12)


@pytest.mark.parametrize("plant", [{}, {"m_p": 0.25, "l_p": 0.55}])
def test_gradient_against_central_differences(plant):
    """Reverse-mode dJ/dk against central differences, every decision gain, the full 3000-step horizon.

    Step h = 1e-5 |k_i|: the truncation error of a central difference is O(h^2 J''') ~ 1e-10 relative,
    the rounding error ~ eps |J| / h with eps the ~1e-13 relative rounding of 3000 RK4 steps, ~1e-8:
    agreement to 1e-6 of the gradient's largest entry leaves two orders of magnitude for both.
    """
    gen = pvtol.default_generated()
    p = pvtol.core.validation.resolve_parameters(gen, plant)
    rs = _runset(gen, "adrc", [p])
    k = gains_mod.default_gains(gen, "adrc")
    g = rs.evaluate(k, gradient=True)[0, 3:]
    names = gen.controller("adrc")["gain_names"]
    fd = []
    for n in decision_gains(gen, "adrc"):
        i = names.index(n)
        h = 1e-5 * abs(k[i])
        kp, km = k.copy(), k.copy()
        kp[i] += h
        km[i] -= h
        fd.append((rs.evaluate(kp)[0, 0] - rs.evaluate(km)[0, 0]) / (2 * h))
    exact = np.array([g[names.index(n)] for n in decision_gains(gen, "adrc")])
    assert np.max(np.abs(exact - np.array(fd))) <= 1e-6 * np.max(np.abs(exact))


def test_stability_gradient_against_central_differences():
    """d(smooth abscissa)/dk and d(max|lambda| dt)/dk, the equilibrium moving with k (plant off the model)."""
    gen = pvtol.default_generated()
    p = pvtol.core.validation.resolve_parameters(gen, {"m_p": 0.4})
    hs = HoverStability(gen, "adrc", p, gen.default_parameters(), 50.0, 0.01)
    k = gains_mod.default_gains(gen, "adrc")
    r = hs.evaluate(k)
    names = gen.controller("adrc")["gain_names"]
    for n in ("k_alpha_1", "omega_n_alpha", "K_2", "omega_n_F1", "omega_n_F3", "epsilon_F3"):
        i = names.index(n)
        h = 1e-6 * abs(k[i])
        kp, km = k.copy(), k.copy()
        kp[i] += h
        km[i] -= h
        rp, rm = hs.evaluate(kp), hs.evaluate(km)
        for key, dkey in (("s", "ds_dk"), ("rk4", "drk4_dk")):
            fd = (rp[key] - rm[key]) / (2 * h)
            assert abs(r[dkey][i] - fd) <= 1e-5 * max(1.0, abs(fd)), (n, key, r[dkey][i], fd)
    # the smooth maximum lies above the spectral abscissa, by at most log(n) / beta
    assert r["max_real"] <= r["s"] <= r["max_real"] + math.log(len(r["eigenvalues"])) / 50.0


def _all_gains(gen, controller, factor=1.0):
    k = gains_mod.default_gains(gen, controller)
    names = gen.controller(controller)["gain_names"]
    return {n: float(k[names.index(n)] * factor) for n in decision_gains(gen, controller)}


def test_gains_file_round_trip(tmp_path):
    gen = pvtol.default_generated()
    g = _all_gains(gen, "adrc", factor=1.0 + 1e-3 * np.pi)
    path = tmp_path / "g.toml"
    path.write_text(gains_toml(g, "adrc", gen, "a header line"))
    assert load_gains(path) == g
    assert load_gains(path, "adrc-printed") == g
    assert pvtol.analyze("adrc", gains_override=load_gains(path)) == pvtol.analyze("adrc", gains_override=g)


@pytest.mark.parametrize(
    "edit,message",
    [
        (lambda t: t.replace("k_alpha_2 = ", "k_alpha_3 = ", 1), "unknown key 'k_alpha_3' in [alpha_loop]"),
        (lambda t: t.replace("epsilon_F3 = ", "# epsilon_F3 = "), "key 'epsilon_F3' missing from [flat_loop]"),
        (
            lambda t: t.replace("omega_n_alpha = ", "omega_n_alpha = nan #", 1),
            "[alpha_loop] omega_n_alpha = nan is not finite",
        ),
        (lambda t: t.replace("omega_n_alpha = ", "omega_n_alpha = -", 1), "omega_n_alpha"),
        (lambda t: t + "\n[sliding_mode]\nv_1 = 5.0\n", "unknown table [sliding_mode]"),
        (lambda t: t.replace("K_2 = ", "K_2 = true #", 1), "[flat_loop] K_2 = True is not a number"),
        (lambda t: t.replace("[height_loop]", "[height]"), "unknown table [height]"),
        # the old spelling, before the keys were the gains' names: refused, naming the old key and the new one
        (
            lambda t: t.replace("k_alpha_1 = ", "k_1 = ", 1),
            "key 'k_1' in [alpha_loop] is the old spelling: it is now k_alpha_1",
        ),
        (
            lambda t: t.replace("omega_n_y = ", "omega_n = ", 1),
            "key 'omega_n' in [height_loop] is the old spelling: it is now omega_n_y",
        ),
        (
            lambda t: t.replace("K_1 = ", "K = [1.0, 3.0, 4.2, 3.0]\nK_0 = ", 1),
            "key 'K' in [flat_loop] is the old spelling: it is now K_1, K_2, K_3, K_4 (one key each)",
        ),
    ],
)
def test_gains_file_bad_input(tmp_path, edit, message):
    gen = pvtol.default_generated()
    path = tmp_path / "g.toml"
    path.write_text(edit(gains_toml(_all_gains(gen, "adrc"), "adrc", gen)))
    with pytest.raises(ValueError) as err:
        load_gains(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_gains_file_for_the_sliding_mode_and_missing_file(tmp_path):
    with pytest.raises(ValueError, match="smc has no gains in"):
        load_gains(tmp_path / "x.toml", "smc")
    with pytest.raises(ValueError, match="no such file"):
        load_gains(tmp_path / "x.toml")


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"controller": "smc"}, "sliding-mode law"),
        ({"gains": ["k_alpha_1", "sigma_1"]}, "unknown gain 'sigma_1' for adrc; allowed: k_alpha_1"),
        ({"box": {"m_q": (0.1, 0.2)}}, "unknown parameter 'm_q'"),
        ({"box": {"m_p": (0.6, 0.15)}}, "lo must be < hi"),
        ({"box": {"m_p": (0.3, 0.3)}}, "lo must be < hi"),
        ({"box": {"l_p": (-0.1, 0.5)}}, "box['l_p']"),
        ({"box": {"m_p": (0.1, float("inf"))}}, "is not finite"),
        ({"sigma": -0.1}, "sigma = -0.1"),
        ({"seeds": 0}, "seeds = 0"),
        ({"weights": {"ise_x": 1.0}}, "unknown index 'ise_x'"),
    ],
)
def test_tune_bad_input(kwargs, message):
    kwargs = {"controller": "adrc", **kwargs}
    with pytest.raises(ValueError) as err:
        tune(**kwargs, progress=False)
    assert message in str(err.value)


class _Proc:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def _cli(args):
    """pvtol's command line in-process (the exit status and both streams), as a subprocess would see them."""
    import contextlib
    import io

    from pvtol.interface.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(args)
        except SystemExit as exc:  # argparse's own errors (e.g. an invalid choice)
            code = exc.code
    return _Proc(code, out.getvalue(), err.getvalue())


@pytest.mark.parametrize(
    "args,message",
    [
        (["--controller", "smc"], "invalid choice: 'smc' (choose from 'adrc', 'adrc-printed')"),
        (["--vary-gain", "nope"], "unknown gain 'nope'"),
        (["--box", "m_p=0.6:0.15"], "lo must be < hi"),
        (["--box", "m_p=0.1"], "expected NAME=LO:HI"),
        (["--box", "x=0.1:0.2"], "unknown parameter 'x'"),
        (["--sigma", "-1"], "argument --sigma: '-1'; allowed: a number >= 0"),
    ],
)
def test_cli_tune_bad_input_writes_nothing(tmp_path, args, message):
    out = tmp_path / "t.toml"
    proc = _cli(["tune", *args, "--gains-out", str(out), "--no-progress"])
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


def test_cli_gains_option(tmp_path):
    gen = pvtol.default_generated()
    g = _all_gains(gen, "adrc", factor=1.05)
    path = tmp_path / "g.toml"
    path.write_text(gains_toml(g, "adrc", gen))
    proc = _cli(["analyze", "--controller", "adrc", "--json", "--gains", str(path)])
    assert proc.returncode == 0, proc.stderr
    import json

    assert json.loads(proc.stdout)["max_real"] == pvtol.analyze("adrc", gains_override=g)["max_real"]
    bad = tmp_path / "bad.toml"
    bad.write_text("[alpha_loop]\nk_1 = 1.0\n")
    for cmd in (
        ["analyze"],
        ["montecarlo", "--runs", "2", "--no-progress"],
        ["simulate", "--controller", "adrc", "--out", str(tmp_path / "res")],
    ):
        proc = _cli([*cmd, "--gains", str(bad)])
        assert proc.returncode == 2 and f"gains file {bad}" in proc.stderr, proc.stderr
    assert not (tmp_path / "res").exists()


def test_tune_is_deterministic_and_keeps_its_constraint():
    """Two short tunes with the same seeds give the same gains; the result meets what it reports."""
    runs = [tune("adrc", seeds=1, max_iter=3, heldout_runs=0, progress=False) for _ in range(2)]
    assert runs[0].gains == runs[1].gains and runs[0].objective == runs[1].objective
    r = runs[0]
    a = pvtol.analyze("adrc", gains_override=r.gains)
    # sigma_achieved is the tuner's spectral abscissa (complex Schur form of the AD Jacobian at Newton's hover),
    # max_real analyze's (eigvals of the symbolic linearization): two backward-stable computations on matrices
    # equal to rounding, so within twice the abscissa's conditioning bound (tests/conditioning.py: 1.5e-6
    # at these gains). Measured under the OpenBLAS kernels SkylakeX, Haswell, Prescott: 1.3e-10, 4.6e-9,
    # 1.7e-9 apart (and 2.9e-9 on an AMD EPYC); the tuned gains themselves move by 1e-8 relative between
    # kernels (the tuner's iterates go through LAPACK), so the bound is taken at the gains reached.
    bound = analyze_abscissa_bound("adrc", gains_override=r.gains)
    assert abs(a["max_real"] + r.sigma_achieved) <= 2 * bound
    assert abs(a["max_real"] + r.sigma) > 2 * bound  # feasibility is decided beyond the bound
    assert r.feasible == (a["max_real"] <= -r.sigma)


def test_gains_file_written_by_tune_has_the_gain_names_as_keys(tmp_path):
    """tune's file: every key of its tables is a gain's name of pvtol.gain_names, and it reads back as the result."""
    gen = pvtol.default_generated()
    r = tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False)
    path = tmp_path / "tuned.toml"
    r.save(path)
    import tomllib

    tables = tomllib.loads(path.read_text())
    keys = [key for table in tables.values() for key in table]
    assert keys == decision_gains(gen, "adrc") and set(keys) <= set(pvtol.gain_names("adrc"))
    assert load_gains(path) == r.gains


BOX_FILE = ROOT / "examples" / "tuning" / "adrc_box.toml"


def test_committed_box_design_is_stable_at_every_vertex():
    """The committed box design: analyze at every vertex of m_p in [0.15, 0.6], l_p in [0.35, 0.75], model nominal.

    The file is committed: its absence is a failure (a missing artefact), not a reason to skip."""
    assert BOX_FILE.is_file(), f"{BOX_FILE} is missing: it is committed (docs/tuning.md)"
    g = load_gains(BOX_FILE)
    for m_p in (0.15, 0.6):
        for l_p in (0.35, 0.75):
            a = pvtol.analyze("adrc", parameters={"m_p": m_p, "l_p": l_p}, model_parameters={}, gains_override=g)
            assert a["stable"] and a["max_real"] <= -0.2, (m_p, l_p, a["max_real"])


# -- the verdict: feasible only where the loop tuned for holds ------------------------------------------------
#: a vehicle that no gains of the scheme fly: 100 Hz, 50 ms motors and a 3 N m torque limit; every run diverges
DOOMED = {"sample_period": 0.01, "actuator_lag": 0.05, "limits": {"u2_max": 3.0}}


def test_every_run_diverging_is_not_feasible_and_says_why():
    """The gains of this tune keep the linear constraint, yet every run of the objective and of the held-out check
    diverges: NOT feasible, each cause named (the old tuner reported the margin alone: 'feasible')."""
    r = tune("adrc", seeds=2, max_iter=3, heldout_runs=8, progress=False, horizon=10.0, **DOOMED)
    assert not r.feasible and r.message.startswith("NOT feasible: ")
    assert "objective runs diverge" in r.message and "held-out Monte Carlo: 8 of 8 runs diverge" in r.message
    assert r.checks["heldout_diverged"] == 8 and r.checks["objective_runs_diverged"] == 2
    assert "sampled-data loop" in r.constraint_loop and "lag tau = 0.05" in r.constraint_loop


def test_the_objective_keeps_a_slope_where_every_run_diverges():
    """Where every run diverges, the objective is DEAD_RUN (2 - the fraction flown) plus the integrals until the fall
    scaled to the horizon: its gradient is not zero, and it is the central difference of the objective where the
    runs fall at the same step (the part that does not jump)."""
    from pvtol.studies.tuning.tune import DEAD_RUN, TuneProblem

    pr = TuneProblem("adrc", seeds=2, max_iter=1, heldout_runs=0, shorthand={"horizon": 10.0, **DOOMED})
    z = pr.z0
    J, g, dead = pr.obj(z, True)
    assert dead == 2 and J > DEAD_RUN and np.linalg.norm(g) > 0
    d = g / np.linalg.norm(g)
    h = 1e-6
    up, down = pr.obj(z + h * d, False), pr.obj(z - h * d, False)
    out = [pr.runset.evaluate(pr.k_of(z + s * h * d)) for s in (1, -1)]
    assert np.array_equal(out[0][:, 2], out[1][:, 2])  # the same fall: the difference is the slope's
    assert (up[0] - down[0]) / (2 * h) == pytest.approx(g @ d, rel=1e-4)


def test_a_feasible_tune_says_what_holds_and_the_sampled_constraint_is_analyze():
    r = tune("adrc", seeds=1, max_iter=2, heldout_runs=8, progress=False, sample_period=0.02, horizon=25.0, sigma=0.1)
    assert r.feasible and r.message.startswith("feasible: ") and r.checks["heldout_diverged"] == 0
    a = pvtol.analyze("adrc", sample_period=0.02, gains_override=r.gains)
    # the tuner's true value is analyze's equivalent abscissa of the sampled loop (the same matrix and eigvals)
    assert r.eigen["tuned"]["max_real"][0] == pytest.approx(a["equivalent_abscissa"], abs=1e-9)
    assert -r.sigma_achieved == pytest.approx(a["equivalent_abscissa"], abs=1e-9)


def test_a_200_hz_tune_at_its_own_step():
    """dt = T_s = 5 ms: the scenario's step (the old tuner ran at design.toml's dt = 10 ms and refused T_s = 5 ms)."""
    r = tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False, dt=0.005, sample_period=0.005, horizon=2.0)
    assert r.scenario.dt == 0.005 and r.implementation.sample_period == 0.005 and r.message
    with pytest.raises(ValueError, match=r"sample_period = 0\.005 is not a multiple of dt = 0\.01"):
        tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False, sample_period=0.005)


def test_cli_infeasible_exits_1_and_writes_no_gains_unless_asked(tmp_path):
    out = tmp_path / "g.toml"
    flags = [
        "tune",
        "--seeds",
        "1",
        "--max-iter",
        "1",
        "--heldout-runs",
        "8",
        "--no-progress",
        "--horizon",
        "10",
        "--sample-period",
        "0.01",
        "--actuator-lag",
        "0.05",
        "--limit",
        "u2_max=3",
        "--gains-out",
        str(out),
    ]
    proc = _cli(flags)
    assert proc.returncode == 1 and not out.exists(), proc.stderr
    assert "NOT feasible" in proc.stderr and "no gains file written (--allow-infeasible writes it)" in proc.stderr
    proc = _cli([*flags, "--allow-infeasible"])
    assert proc.returncode == 1 and out.is_file() and "NOT feasible" in out.read_text()
    proc = _cli(["tune", "--sample-period", "0.005", "--no-progress"])
    assert proc.returncode == 2 and "not a multiple of dt = 0.01" in proc.stderr and "--dt" in proc.stderr


@pytest.mark.parametrize("impl", [None, pvtol.Implementation(sample_period=0.02, actuator_lag=0.02)])
def test_compiled_tuning_functions_are_the_vm(impl):
    """The compiled J and gradient of a run are the CasADi VM's (the continuous and the sampled loop): the sampled
    loop's compiled J once read 0 (every run diverged at t = 0) on an AVX-512 build (TUNE_CFLAGS)."""
    from pvtol.studies.tuning.tune import TuneProblem

    pr = TuneProblem("adrc", seeds=1, max_iter=1, heldout_runs=0, implementation=impl, shorthand={"horizon": 3.0})
    assert pr.runset.lib is not None, pr.runset.path
    k = pr.k_of(pr.z0)
    rs = pr.runset
    for role in ("J", "grad"):
        got = rs.evaluate(k, gradient=role == "grad")[0]
        fn = rs.fns[role]
        want = np.array(fn(rs.acc0, rs.t, rs.winds[0].T, rs.plants[0], rs.p_model, k, rs.dt[0], rs.w)).ravel()
        assert got[1] == 1 and want[1] == 1  # alive: the run flies
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12, err_msg=role)


def test_tune_result_repr_and_table():
    r = tune("adrc", seeds=1, max_iter=1, heldout_runs=0, progress=False, horizon=5.0)
    assert repr(r).startswith("TuneResult(adrc, 16 gains, 1 plant(s): ")
    df = r.to_dataframe()
    assert list(df.index) == list(r.gains) and df.loc["K_1", "tuned"] == r.gains["K_1"]
    assert df.attrs["units"]["omega_n_alpha"] == "rad/s" and df.attrs["message"] == r.message

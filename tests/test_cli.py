"""The command line's conventions (pvtol/interface/cli/) and what a new user tripped on (issue 23, sections 4
and 5)."""

from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tomllib
import warnings
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

import pvtol
from pvtol.core.deprecation import PvtolDeprecationWarning
from pvtol.interface import cli, figures
from pvtol.studies import analysis, simulation
from pvtol.studies.tuning.gains_file import gains_toml

ROOT = Path(__file__).resolve().parents[1]


def _subparsers(parser=None) -> dict:
    parser = parser or cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _run(args, capsys):
    """(exit status, stdout, stderr) of the command line in this process, argparse's own exits included."""
    try:
        code = cli.main(args)
    except SystemExit as exc:
        code = exc.code
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _gains_file(tmp_path, factor=1.05, name="g.toml"):
    """A gains file of adrc with every loop gain of design.toml times ``factor``, and those gains."""
    gen = pvtol.default_generated()
    names = pvtol.studies.tuning.decision_gains(gen, "adrc")
    k = pvtol.default_gains("adrc")
    g = {n: float(k[gen.controller("adrc")["gain_names"].index(n)]) * factor for n in names}
    path = tmp_path / name
    path.write_text(gains_toml(g, "adrc", gen))
    return path, pvtol.load_gains(path, "adrc")


# -- section 4: conventions ------------------------------------------------------------------------------
def test_version(capsys):
    code, out, _ = _run(["--version"], capsys)
    assert code == 0 and out.strip() == f"pvtol {version('pvtol')}"


def test_every_subcommand_has_a_description_and_a_help():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in action._choices_actions}
    subs = _subparsers(parser)
    assert {"simulate", "analyze", "margins", "montecarlo", "map", "tune", "sweep", "sweep-plot", "convergence"} <= set(
        subs
    )
    for name, p in subs.items():
        assert p.description and len(p.description) > 20, name
        assert helps.get(name), name


def test_out_is_a_directory_everywhere():
    """Every visible --out is a DIR; the old file spellings are hidden, deprecated aliases of --csv, --gains-out."""
    for name, p in _subparsers().items():
        for a in p._actions:
            if "--out" in a.option_strings and a.help != argparse.SUPPRESS:
                assert a.metavar == "DIR", (name, a.metavar)
    parser = cli.build_parser()
    assert parser.parse_args(["montecarlo", "--csv", "r.csv"]).csv == "r.csv"
    assert parser.parse_args(["convergence", "--csv", "c.csv"]).csv == "c.csv"
    assert parser.parse_args(["tune", "--gains-out", "t.toml"]).gains_out == "t.toml"


def test_json_and_no_progress_mean_the_same_everywhere():
    subs = _subparsers()
    json_commands = {n for n, p in subs.items() for a in p._actions if "--json" in a.option_strings}
    assert {"simulate", "analyze", "margins", "montecarlo", "tune", "convergence"} <= json_commands
    for name in json_commands:
        args = ["--axis", "m_p=0.2:0.3:2"] if name == "map" else []
        ns = cli.build_parser().parse_args([name, *args, "--json"])
        assert ns.json is True, name  # a flag: JSON on stdout, in every command
    for name in ("montecarlo", "map", "sweep", "tune"):
        args = ["--axis", "m_p=0.2:0.3:2"] if name == "map" else []
        assert cli.build_parser().parse_args([name, *args, "--no-progress"]).no_progress is True
    for name, p in subs.items():
        assert "--quiet" not in p.format_help(), name
    with pytest.warns(PvtolDeprecationWarning, match="--quiet is deprecated; use --no-progress"):
        assert cli.build_parser().parse_args(["tune", "--quiet"]).no_progress is True  # deprecated, still works
    with pytest.warns(PvtolDeprecationWarning, match=r"--gain NAME \(a gain to vary\) is deprecated; use --vary-gain"):
        args = cli.build_parser().parse_args(["tune", "--gain", "omega_n_alpha", "--gain", "K_1=2.0"])
    assert args.vary_gain == ["omega_n_alpha"] and args.gain_values == {"K_1": 2.0}  # NAME=VALUE is no old spelling


@pytest.mark.filterwarnings("default::pvtol.core.deprecation.PvtolDeprecationWarning")  # printed on stderr
def test_deprecated_spellings_still_work_and_say_so(tmp_path, capsys):
    out = tmp_path / "runs.csv"
    code, _, err = _run(["montecarlo", "--runs", "3", "--no-progress", "--out", str(out)], capsys)
    assert code == 0 and "--out is deprecated; use --csv FILE" in err
    assert len(list(csv.reader(out.open()))) == 4
    code, _, err = _run(["sweep", "--plot", str(tmp_path / "nothing")], capsys)
    assert code == 2 and "`pvtol sweep --plot DIR` is deprecated; use `pvtol sweep-plot DIR`" in err
    assert "not a sweep directory" in err


def test_margins_is_a_command_and_analyze_margins_still_works(capsys):
    code, out, _ = _run(["margins", "--json"], capsys)
    assert code == 0
    a = json.loads(out)
    code, out, _ = _run(["analyze", "--margins", "--json"], capsys)
    assert code == 0 and json.loads(out) == a
    assert (
        a["controller"] == "adrc"
        and a["provenance"]["manifest_sha256"] == pvtol.default_generated().manifest["manifest_sha256"]
    )
    code, _, err = _run(["margins", "--controller", "smc"], capsys)
    assert code == 2 and "smc" in err


def test_sweep_plot_takes_a_directory(capsys):
    sp = _subparsers()["sweep-plot"]
    assert "plots/" in sp.description
    code, _, err = _run(["sweep-plot"], capsys)
    assert code == 2 and "DIR" in err  # the directory is not optional


def test_tune_offers_only_the_tunable_controllers(capsys):
    from pvtol.studies.tuning.tune import tunable_controllers

    gen = pvtol.default_generated()
    tunable = tunable_controllers(gen)
    assert tunable and "smc" not in tunable and "smc-printed" not in tunable
    act = next(a for a in _subparsers()["tune"]._actions if "--controller" in a.option_strings)
    assert list(act.choices) == tunable
    code, _, err = _run(["tune", "--controller", "smc"], capsys)
    assert code == 2 and "invalid choice: 'smc'" in err


# -- section 5: gains per controller, variants --------------------------------------------------------
def test_gains_per_controller_overlaid_on_the_design(tmp_path, capsys, monkeypatch):
    path, g = _gains_file(tmp_path)
    drawn = []
    real = figures.write_figures
    monkeypatch.setattr(
        figures,
        "write_figures",
        lambda results, d, suffix="", labels=None: drawn.append(labels) or real(results, d, suffix, labels),
    )
    out = tmp_path / "res"
    code, table, err = _run(
        [
            "simulate",
            "--no-wind",
            "--horizon",
            "1",
            "--controllers",
            "adrc,smc",
            "--gains",
            f"adrc={path}",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert code == 0, err
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [r["variant"] for r in rows] == ["adrc", "smc", "adrc (g.toml)"]
    assert [r["gains"] for r in rows] == ["design.toml", "design.toml", str(path)]
    assert drawn == [["ADRC (proposed)", "sliding mode", "ADRC (gains: g.toml)"]]
    assert "adrc (g.toml)" in table
    tuned = json.loads((out / "no-wind" / "adrc_gains_g" / "metrics.json").read_text())
    ref = pvtol.simulate("adrc", horizon=1.0, gains_override=g)
    assert tuned["int_alpha_sq"] == ref.metrics["int_alpha_sq"]
    design = json.loads((out / "no-wind" / "adrc" / "metrics.json").read_text())
    assert design["int_alpha_sq"] == pvtol.simulate("adrc", horizon=1.0).metrics["int_alpha_sq"]
    assert design["int_alpha_sq"] != tuned["int_alpha_sq"]


def test_a_bare_gains_file_fits_or_is_refused_naming_name_eq_file(tmp_path, capsys):
    path, _ = _gains_file(tmp_path)
    code, _, err = _run(
        ["simulate", "--no-wind", "--horizon", "1", "--gains", str(path), "--out", str(tmp_path / "a")], capsys
    )
    assert code == 2 and "smc takes no gains file" in err and f"--gains adrc={path}" in err
    assert not (tmp_path / "a").exists()
    code, _, err = _run(
        [
            "simulate",
            "--no-wind",
            "--horizon",
            "1",
            "--controller",
            "adrc",
            "--gains",
            str(path),
            "--out",
            str(tmp_path / "b"),
        ],
        capsys,
    )
    assert code == 0, err
    rows = list(csv.DictReader((tmp_path / "b" / "metrics.csv").open()))
    assert [r["variant"] for r in rows] == ["adrc (g.toml)"]
    code, _, err = _run(["analyze", "--gains", f"smc={path}"], capsys)
    assert code == 2 and "runs adrc" in err


def test_label_of_tuned_gains_is_not_the_proposed_design():
    assert figures.label("adrc") == "ADRC (proposed)"
    assert figures.label("adrc", "tuned.toml") == "ADRC (gains: tuned.toml)"
    assert "proposed" not in figures.label("adrc", "tuned.toml")


# -- section 5: dt against RK4's stability region ------------------------------------------------------------
def test_rk4_stability_polynomial():
    R = analysis.rk4_amplification
    assert R(-2.78) < 1 < R(-2.79)  # the real-axis limit, 2.785
    assert R(2.82j) <= 1 < R(2.84j)  # the imaginary-axis limit, 2 sqrt 2
    assert R(0) == 1 and R(-1) < 1 and R(0.1) > 1


def test_simulate_refuses_a_dt_beyond_rk4_stability(capsys, tmp_path):
    with pytest.raises(ValueError, match=r"dt = 0\.3: RK4 is unstable .* adrc .*stability region") as err:
        pvtol.simulate("adrc", dt=0.3)
    bound = float(str(err.value).rsplit("dt < ", 1)[1])
    ev = np.array([complex(*e) for e in pvtol.analyze("adrc")["eigenvalues"]])
    assert (analysis.rk4_amplification(ev * bound * 0.999) <= 1).all()
    assert (analysis.rk4_amplification(ev * bound * 1.01) > 1).any()
    code, out, err = _run(["simulate", "--dt", "0.3", "--no-wind", "--out", str(tmp_path / "r")], capsys)
    assert code == 2 and "dt = 0.3" in err and "stability region" in err and "int_alpha_sq" not in out


def test_simulate_warns_where_rk4_is_inaccurate():
    rk4_bound = pvtol.default_generated().design["tuning"]["rk4_bound"]
    with pytest.warns(RuntimeWarning, match=rf"dt = 0\.05: max \|lambda\| dt = .* rk4_bound = {rk4_bound:g}"):
        pvtol.simulate("adrc", dt=0.05, horizon=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pvtol.simulate("adrc", horizon=1.0)  # the design's dt: no warning


def test_step_check_is_cached():
    simulation._hover_spectrum.cache_clear()
    simulation._step_verdict.cache_clear()
    pvtol.simulate("adrc", horizon=0.5)
    pvtol.simulate("adrc", horizon=0.5)
    pvtol.simulate("adrc", horizon=0.5, dt=0.005)
    assert simulation._hover_spectrum.cache_info().misses == 1  # eigenvalues once per (controller, p, pm, k)
    assert simulation._step_verdict.cache_info().hits == 1


# -- section 5: progress only on a terminal ----------------------------------------------------------------
def test_progress_not_written_to_a_redirected_stderr(tmp_path):
    err = tmp_path / "err.txt"
    with err.open("w") as fh:
        proc = subprocess.run(
            [sys.executable, "-m", "pvtol.interface.cli", "montecarlo", "--runs", "64"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=fh,
            text=True,
            timeout=300,
        )
    assert proc.returncode == 0 and "crosswind realisations" in proc.stdout
    text = err.read_text()
    assert "runs/s" not in text and "\r" not in text and "#" not in text, text


def test_progress_none_unless_no_progress(monkeypatch, tmp_path, capsys):
    """The CLI leaves the choice to the terminal test (progress=None), also for the sweep's tqdm bar."""
    seen = {}

    def fake_sweep(spec, out, scheduler=None, workers=None, progress="unset"):
        seen["progress"] = progress
        raise pvtol.studies.sweeps.SweepError("stop")

    monkeypatch.setattr(pvtol.studies.sweeps, "sweep", fake_sweep)
    spec = tmp_path / "s.toml"
    spec.write_text("")
    assert _run(["sweep", str(spec), "--out", str(tmp_path / "o")], capsys)[0] == 2 and seen["progress"] is None
    assert _run(["sweep", str(spec), "--out", str(tmp_path / "o"), "--no-progress"], capsys)[0] == 2
    assert seen["progress"] is False
    code, out, err = _run(
        ["map", "--axis", "m_p=0.3,0.32", "--index", "diverged", "--runs", "2", "--out", str(tmp_path / "m")], capsys
    )
    assert code == 0 and "/2 grid points" not in out + err and "\r" not in out + err


# -- section 5: the example sweep spec -----------------------------------------------------------------------
def test_sweep_example_is_a_valid_shipped_spec(tmp_path, capsys):
    from pvtol.studies.sweeps.spec import EXAMPLE_SPEC, load_spec

    code, out, _ = _run(["sweep", "--example"], capsys)
    assert code == 0 and out.startswith("#")
    spec = tmp_path / "spec.toml"
    spec.write_text(out)
    s = load_spec(spec, pvtol.default_generated())
    assert s.controllers == ["adrc", "smc"]
    assert out == (ROOT / "examples" / "sweep.toml").read_text() == EXAMPLE_SPEC.read_text()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "pvtol.studies.sweeps" in data["packages"] and data["package-data"]["pvtol.studies.sweeps"] == [
        "example.toml"
    ]
    assert EXAMPLE_SPEC.parent == Path(pvtol.studies.sweeps.__file__).parent


# -- section 5: tune says what happened ----------------------------------------------------------------------
def test_tune_says_when_the_start_already_meets_the_margin(capsys):
    from pvtol.studies.tuning import tune

    tune("adrc", seeds=1, max_iter=1, sigma=0.1, heldout_runs=0)
    err = capsys.readouterr().err
    assert "phase 1 skipped: the starting gains already meet the margin sigma = 0.1" in err
    tune("adrc", seeds=1, max_iter=1, sigma=0.115, heldout_runs=0)
    err = capsys.readouterr().err
    assert "no minimal change found" not in err and "no change of the gains met the margin" not in err
    assert "iterate 1 already meets the margin" in err and "phase 1 keeps iterate 1" in err


# -- section 5: provenance -------------------------------------------------------------------------------
def test_analyze_and_metrics_carry_their_provenance(tmp_path, capsys):
    gen = pvtol.default_generated()
    m = gen.manifest
    code, out, _ = _run(["analyze", "--json", "--parameter", "m_p=0.35"], capsys)
    prov = json.loads(out)["provenance"]
    assert code == 0 and {k: prov[k] for k in ("manifest_sha256", "assumptions_sha256", "design_sha256")} == {
        k: m[k] for k in ("manifest_sha256", "assumptions_sha256", "design_sha256")
    }
    assert prov["parameters"]["m_p"] == 0.35 and prov["model_parameters"]["m_p"] == 0.35
    assert list(prov["gains"].values()) == pvtol.default_gains("adrc", {"m_p": 0.35}).tolist()
    code, out, _ = _run(["analyze"], capsys)
    line = [s for s in out.splitlines() if s.startswith("provenance:")]
    assert len(line) == 1 and m["manifest_sha256"][:12] in line[0] and "gains adrc: design.toml" in line[0]
    path, g = _gains_file(tmp_path)
    out_dir = tmp_path / "res"
    code, out, _ = _run(
        [
            "simulate",
            "--no-wind",
            "--horizon",
            "1",
            "--controller",
            "adrc",
            "--gains",
            f"adrc={path}",
            "--out",
            str(out_dir),
        ],
        capsys,
    )
    assert code == 0
    met = json.loads((out_dir / "no-wind" / "adrc_gains_g" / "metrics.json").read_text())["provenance"]
    assert met["manifest_sha256"] == m["manifest_sha256"] and met["gains_file"] == str(path)
    assert all(met["gains"][n] == v for n, v in g.items())
    assert [s for s in out.splitlines() if s.startswith("provenance:")]
    assert {r["manifest_sha256"] for r in csv.DictReader((out_dir / "metrics.csv").open())} == {m["manifest_sha256"]}


# -- only the project's own input errors end as exit status 2 --------------------------------------------------
def test_a_bug_keeps_its_traceback_and_bad_input_is_one_line(monkeypatch, capsys):
    """A KeyError (or a ValueError of numpy) inside a command is a bug: it propagates with its traceback instead of
    exit 2 with a line that hides it; pvtol's InputError is one line and exit 2."""
    from pvtol.contract.errors import InputError
    from pvtol.interface.cli import analyze

    def boom(kind):
        def run(args):
            raise kind("nope")

        return run

    for kind in (KeyError, ValueError, RuntimeError):
        monkeypatch.setattr(analyze, "run", boom(kind))
        with pytest.raises(kind):
            cli.main(["analyze"])
    monkeypatch.setattr(analyze, "run", boom(InputError))
    assert cli.main(["analyze"]) == 2 and capsys.readouterr().err == "pvtol: error: nope\n"
    assert issubclass(InputError, ValueError)  # user code catching ValueError keeps working


def test_a_warning_is_one_line(monkeypatch, capsys):
    """A RuntimeWarning of a study reaches stderr as one line, not with its source line."""
    assert (
        cli.main(
            [
                "simulate",
                "--controller",
                "adrc",
                "--no-wind",
                "--dt",
                "0.05",
                "--horizon",
                "1",
                "--out",
                "/tmp/pvtol-warn",
            ]
        )
        == 0
    )
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "rk4_bound" in line]
    assert len(lines) == 1 and lines[0].startswith("pvtol: warning: dt = 0.05: max |lambda| dt"), err
    assert "warnings.warn" not in err and ".py:" not in err


def _help(command) -> dict:
    """{option: its help text} of a subcommand."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return {o: a.help for a in sub._actions for o in a.option_strings}


@pytest.mark.parametrize(
    "command",
    [
        "simulate",
        "analyze",
        "margins",
        "montecarlo",
        "map",
        "convergence",
        "tune",
        "sweep",
        "sweep-plot",
        "export",
        "vehicle",
    ],
)
def test_every_command_takes_no_progress_and_says_what_it_turns_off(command, capsys):
    h = _help(command)["--no-progress"]
    assert h.count("(") <= 1 and "by default" not in h or "whether or not" in h, h
    if command in ("simulate", "analyze", "margins", "convergence", "export", "sweep-plot"):
        assert "shows no progress" in h


def test_each_measurement_flag_has_its_own_help():
    h = _help("simulate")
    assert "noise" in h["--noise"] and "quantization step" in h["--quantization"] and "actuator limit" in h["--limit"]
    assert len({h["--noise"], h["--quantization"], h["--limit"]}) == 3
    export = _help("export")["--sample-period"]
    assert "any T_s > 0" in export and "multiple of" not in export  # 0.0033 is accepted: it says what holds


def test_simulate_gain_sets_the_gain_of_every_run_that_has_it(tmp_path, capsys):
    """`--gain K_1=2` on the default adrc and smc: adrc's runs take it, smc's (which has no K_1) run as they
    would; a name neither has is refused."""
    base = ["simulate", "--no-wind", "--horizon", "2.0", "--no-progress", "--json"]
    code, plain, err = _run([*base, "--out", str(tmp_path / "a")], capsys)
    assert code == 0, err
    code, tuned, err = _run([*base, "--out", str(tmp_path / "b"), "--gain", "K_1=2.0"], capsys)
    assert code == 0, err
    rows = {r["variant"]: r for r in json.loads(plain)["runs"]}
    rows_k = {r["variant"]: r for r in json.loads(tuned)["runs"]}
    assert rows_k["adrc"]["int_alpha_sq"] != rows["adrc"]["int_alpha_sq"]
    assert rows_k["smc"] == rows["smc"]
    code, _, err = _run([*base, "--out", str(tmp_path / "c"), "--gain", "nope=1"], capsys)
    assert code == 2 and "--gain nope: not a gain of adrc, smc" in err


def test_vehicle_flags_keep_the_study_step_and_reach_every_study(tmp_path, capsys, monkeypatch):
    """`pvtol vehicle --horizon 4` runs the study's dt (not design.toml's) in all three studies, with the
    --discretization base, and no bar where stderr is no terminal."""
    from pvtol.studies import vehicle

    seen = {}

    def record(name):
        def study(**kwargs):
            seen[name] = kwargs
            return []

        return study

    for name in ("flight_computer_study", "chattering_study", "bandwidth_study", "controller_choices_study"):
        monkeypatch.setattr(vehicle, name, record(name))
    monkeypatch.setattr(vehicle, "render", lambda *a: "")
    monkeypatch.setattr(vehicle, "render_choices", lambda *a: "")
    monkeypatch.setattr("pvtol.interface.figures.chattering_figure", lambda path, seed: path)
    code, _, err = _run(
        ["vehicle", "--horizon", "4.0", "--discretization", "zoh", "--out", str(tmp_path), "--runs", "1"], capsys
    )
    assert code == 0, err
    for name, kw in seen.items():
        assert kw["scenario"].dt == vehicle.DT and kw["scenario"].horizon == 4.0, name
        assert kw["implementation"].discretization == "zoh", name
    assert len(seen) == 4 and seen["flight_computer_study"]["progress"] is None
    # the rates, motors, limits and the controller's choices as flags
    seen.clear()
    code, _, err = _run(
        [
            "vehicle",
            "--out",
            str(tmp_path),
            "--runs",
            "1",
            "--rates",
            "100,250",
            "--motors",
            "0.02,0.03",
            "--choice-motors",
            "0.025",
            "--limit",
            "u2_max=12",
            "--estimator",
            "current",
        ],
        capsys,
    )
    assert code == 0, err
    fc, ch = seen["flight_computer_study"], seen["controller_choices_study"]
    assert fc["rates"] == (100.0, 250.0) and fc["motors"] == (0.02, 0.03) and fc["limits_override"] == {"u2_max": 12.0}
    assert ch["motors"] == (0.025,) and ch["rates"] == (100.0, 250.0)
    assert fc["implementation"].estimator == "current" and ch["implementation"].estimator == "current"
    code, _, err = _run(["vehicle", "--out", str(tmp_path), "--motors", "0.02"], capsys)
    assert code == 2 and "--motors" in err and "allowed: two motor lags" in err

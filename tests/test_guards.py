"""The runtime cannot be fooled: every guard of pvtol against bad buffers, stale artefacts and bad input.

Each test checks that the message names the argument or the file, the value
and, where ``make derive`` is the cure, says so.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, seed_cache

import pvtol
from pvtol.contract import rk4
from pvtol.core import validation
from pvtol.engines.compiled import CFunction
from pvtol.engines.select import default_backend
from pvtol.engines.vm import VirtualMachine

CLI = [sys.executable, "-m", "pvtol.interface.cli"]


@pytest.fixture(scope="module")
def compiled(gen):
    return default_backend(gen)


@pytest.fixture
def repo(tmp_path):
    """A copy of the runtime, derive/ and generated/, to be made stale without touching the repository."""
    for d in ("pvtol", "derive", "generated"):
        shutil.copytree(ROOT / d, tmp_path / d, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)  # marks a checkout: pvtol.derive is its derive/
    return tmp_path


def _run(args, cwd, env=None, **kw):
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = str(cwd)
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, **kw)


def _python(code, cwd, env=None):
    return _run([sys.executable, "-c", code], cwd, env)


# -- buffers -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name, bad",
    [("p", np.zeros(1)), ("p", np.zeros(5)), ("k", np.zeros(5)), ("k", np.zeros(23)), ("d", np.zeros((100, 2)))],
)
def test_cfunction_checks_sizes(compiled, name, bad):
    ev = compiled.evaluator("adrc", "trajectory")
    assert isinstance(ev, CFunction)
    n_xa = _n_xa("adrc")
    args = {
        "xa": np.zeros((101, n_xa)),
        "t": np.zeros(100),
        "d": np.zeros((100, 3)),
        "p": np.zeros(4),
        "p_model": np.zeros(4),
        "k": np.zeros(22),
        "dt": np.zeros(1),
    }
    args[name] = bad
    with pytest.raises(ValueError, match=rf"trajectory_adrc: {name} has shape"):
        ev.bind(list(args.values()), np.zeros((101, n_xa)))


def _n_xa(controller) -> int:
    """Entries of the closed loop's RK4 state with its index integrals (the trajectory's rows)."""
    info = pvtol.default_generated().controller(controller)
    return len(info["state_names"]) + len(info["index_names"])


def test_cfunction_checks_rows(compiled):
    ev = compiled.evaluator("adrc", "trajectory")
    buf = np.zeros((101, _n_xa("adrc")))
    ev.bind([buf, np.zeros(100), np.zeros((100, 3)), np.zeros(4), np.zeros(4), np.zeros(22), np.zeros(1)], buf)
    with pytest.raises(ValueError, match=r"t would use rows 50..149 of a buffer of 100 rows"):
        ev.run([0, 50, 0, 0, 0, 0, 0], 1)
    with pytest.raises(ValueError, match=r"xa_next would use rows 2..101 of a buffer of 101 rows"):
        ev.run([0, 0, 0, 0, 0, 0, 0], 2)


def test_vm_evaluator_checks_sizes(gen):
    ev = VirtualMachine(gen).evaluator("smc", "trajectory")
    with pytest.raises(ValueError, match=r"p has shape \(5,\)"):
        ev.bind(
            [
                np.zeros((101, _n_xa("smc"))),
                np.zeros(100),
                np.zeros((100, 3)),
                np.zeros(5),
                np.zeros(4),
                np.zeros(15),
                np.zeros(1),
            ],
            np.zeros((101, _n_xa("smc"))),
        )


def test_backend_of_another_generated_is_refused(changed_case, compiled):
    with pytest.raises(
        ValueError, match=r"backend compiled-c was built for .*generated.*, not for the generated/ in use"
    ):
        pvtol.simulate("adrc", generated=changed_case.gen, backend=compiled, horizon=0.1)
    with pytest.raises(ValueError, match="backend casadi-vm was built for"):
        pvtol.montecarlo("adrc", runs=1, generated=changed_case.gen, backend=VirtualMachine(pvtol.default_generated()))


# -- stale or edited artefacts -------------------------------------------------------------------
def test_edited_manifest_is_refused(tmp_path):
    copy = tmp_path / "generated"
    shutil.copytree(ROOT / "generated", copy)
    m = json.loads((copy / "manifest.json").read_text())
    m["controllers"]["adrc"]["gain_defaults"][0] = 30.0  # k_alpha_1
    (copy / "manifest.json").write_text(json.dumps(m, indent=2, sort_keys=True) + "\n")
    with pytest.raises(
        pvtol.GeneratedMismatchError,
        match=r"manifest.json differs from what `make derive` wrote.*"
        r"run `make derive`",
    ):
        pvtol.Generated(copy)
    (copy / "manifest.json").write_text("{not json")
    with pytest.raises(pvtol.GeneratedMismatchError, match="not valid JSON"):
        pvtol.Generated(copy)


def test_other_rk4_chunk_is_refused(monkeypatch):
    monkeypatch.setattr(rk4, "CHUNK", 50)
    with pytest.raises(
        pvtol.GeneratedMismatchError, match=r"CHUNK = 100, pvtol/contract/rk4.py now has 50: run `make derive`"
    ):
        pvtol.Generated(ROOT / "generated")


def test_changed_derive_source_is_refused_on_every_path(repo):
    """pvtol/contract/rk4.py with CHUNK = 50, or a comment more in a module of a derive/ subfolder, and no make derive:
    compiled, VM and Monte Carlo all refuse, saying what cures it."""
    path = repo / "pvtol" / "contract" / "rk4.py"
    path.write_text(path.read_text().replace("CHUNK = 100", "CHUNK = 50"))
    _check_refused_on_every_path(repo)
    path.write_text(path.read_text().replace("CHUNK = 50", "CHUNK = 100"))
    nested = repo / "derive" / "mechanics" / "lagrangian.py"
    nested.write_text(nested.read_text() + "\n# edited\n")
    _check_refused_on_every_path(repo)


def _check_refused_on_every_path(repo):
    code = (
        "import pvtol\n"
        "from pvtol.engines.vm import VirtualMachine\n"
        "for run in (lambda: pvtol.simulate('adrc', horizon=1.0), lambda: pvtol.montecarlo('adrc', runs=2),\n"
        "            lambda: VirtualMachine(pvtol.Generated('generated'))):\n"
        "    try:\n"
        "        run()\n"
        "    except pvtol.GeneratedMismatchError as exc:\n"
        "        print('refused:', exc)\n"
    )
    for backend in ("c", "vm"):
        proc = _python(code, repo, dict(os.environ, PVTOL_BACKEND=backend))
        assert proc.returncode == 0, proc.stderr
        lines = proc.stdout.strip().splitlines()
        assert len(lines) == 3 and all(x.startswith("refused:") for x in lines), proc.stdout
        assert all("other sources of the generator" in x and "run `make derive`" in x for x in lines), proc.stdout
    cli = _run([*CLI, "simulate", "--horizon", "1", "--out", str(repo / "res")], repo)
    assert cli.returncode == 2 and "Traceback" not in cli.stderr and "run `make derive`" in cli.stderr, cli.stderr


@pytest.mark.parametrize("how", ["default", "path", "relative path", "env"])
def test_repository_generated_is_checked_against_assumptions_however_named(repo, how):
    path = repo / "derive" / "assumptions.toml"
    path.write_text(path.read_text().replace("m_v = 0.9", "m_v = 1.0"))
    arg = {"default": "", "path": repr(str(repo / "generated")), "relative path": "'generated'", "env": ""}[how]
    env = dict(os.environ, PVTOL_GENERATED="generated") if how == "env" else None
    proc = _python(f"import pvtol\npvtol.Generated({arg})\n", repo, env)
    assert proc.returncode != 0
    assert "GeneratedMismatchError" in proc.stderr and "assumptions" in proc.stderr
    assert "run `make derive`" in proc.stderr


def test_default_generated_follows_pvtol_generated(changed_case, monkeypatch):
    first = pvtol.default_generated()
    monkeypatch.setenv("PVTOL_GENERATED", str(changed_case.gen.directory))
    other = pvtol.default_generated()
    assert other.directory == changed_case.gen.directory and other.parameter_names() != first.parameter_names()
    monkeypatch.delenv("PVTOL_GENERATED")
    assert pvtol.default_generated().directory == first.directory
    assert pvtol.default_generated() is pvtol.default_generated()  # cached while nothing changes


# -- compile cache -------------------------------------------------------------------------------
def test_corrupted_cache_entry_is_rebuilt(tmp_path):
    env = dict(os.environ, PVTOL_CACHE_DIR=str(tmp_path / "cache"), PVTOL_BACKEND="c")
    seed_cache(tmp_path / "cache")
    code = "import pvtol\nprint(pvtol.simulate('adrc', horizon=0.5).metrics['ise_e_alpha'])\n"
    first = _python(code, ROOT, env)
    assert first.returncode == 0, first.stderr
    lib = next((tmp_path / "cache").rglob("rk4_adrc.so"))
    lib.write_bytes(lib.read_bytes()[:1000])  # truncated: dlopen would say "file too short"
    again = _python(code, ROOT, env)
    assert again.returncode == 0, again.stderr
    assert again.stdout == first.stdout
    assert "does not match its checksum (corrupted); compiling it again" in again.stderr
    assert "compiling it again" not in first.stderr


def test_library_that_cannot_be_loaded_falls_back_to_the_vm(tmp_path):
    """A compiler whose output cannot be loaded: rebuilt once, then the VM, with a warning."""
    cc = tmp_path / "cc-broken"
    cc.write_text(
        '#!/bin/sh\nout=""\nprev=""\nfor a in "$@"; do [ "$prev" = -o ] && out="$a"; prev="$a"; done\n'
        '[ -n "$out" ] && printf "not an ELF file" > "$out"\nexit 0\n'
    )
    cc.chmod(0o755)
    env = dict(os.environ, PVTOL_CACHE_DIR=str(tmp_path / "cache"), PVTOL_CC=str(cc))
    env.pop("PVTOL_BACKEND", None)
    code = "import pvtol\nr = pvtol.simulate('adrc', horizon=0.5)\nprint(r.metrics['diverged'])\n"
    proc = _python(code, ROOT, env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"
    assert "cannot be loaded" in proc.stderr and "falling back to the CasADi virtual machine" in proc.stderr


# -- bad input -----------------------------------------------------------------------------------
BAD_SIMULATE = [
    (dict(gains_override={"sigma_1": 0.0}), "gains_override['sigma_1'] = 0.0; allowed: a number > 0"),
    (
        dict(gains_override={"r1_min_fraction": -0.1}),
        "gains_override['r1_min_fraction'] = -0.1; allowed: a number in (0, 1)",
    ),
    (dict(gains_override={"r1_min_fraction": 1.0}), "in (0, 1)"),
    (dict(gains_override={"epsilon_y": -0.7}), "gains_override['epsilon_y'] = -0.7"),
    (dict(gains_override={"omega_n_F3": 0}), "gains_override['omega_n_F3'] = 0"),
    (dict(gains_override={"c_2": 5.0}), "gain c_1 of adrc = 10.0; allowed: a number <= c_2 = 5.0"),
    (dict(gains_override={"A_ref": float("inf")}), "gains_override['A_ref'] = inf is not finite"),
    (dict(gains_override={"A_ref": "1.0"}), "gains_override['A_ref'] = '1.0' is not a number"),
    (dict(gains_override=[("A_ref", 1.0)]), "gains_override = [('A_ref', 1.0)]; allowed: a dict"),
    (
        dict(generated="generated"),
        "generated = 'generated' is not a pvtol.Generated; pass pvtol.Generated('generated')",
    ),
    (dict(backend="vm"), "backend = 'vm' is not a pvtol.engines.backend.Backend"),
    (dict(wind_seed=True), "wind_seed = True; allowed: None (no wind), an integer >= 0"),
    (dict(wind_seed=1.5), "wind_seed = 1.5"),
    (dict(wind_seed=-1), "wind_seed = -1"),
    (dict(wind_seed="1"), "wind_seed = '1'"),
    (dict(dt="0.01"), "dt = '0.01' is not a number"),
    (dict(horizon="30"), "horizon = '30' is not a number"),
    (dict(theta0="0.1"), "theta0 = '0.1' is not a number"),
    (dict(theta0=True), "theta0 = True is not a number"),
    (dict(parameters=[[0.9, 0.3], [0.5, 9.81]]), "allowed: a dict by name or a flat sequence of 4 numbers"),
    (dict(parameters=[0.9, 0.3, 0.5]), "a flat sequence of 4 numbers"),
    (dict(parameters=["0.9", 0.3, 0.5, 9.81]), "parameter m_v = '0.9' is not a number"),
    (dict(parameters="0.9 0.3 0.5 9.81"), "parameters = '0.9 0.3 0.5 9.81'"),
    (dict(parameters={"g": "9.81"}), "parameter g = '9.81' is not a number"),
    (dict(controller=3), "unknown controller 3; allowed: adrc"),
    (
        dict(dt=1e-6, horizon=30.0),
        f"dt = 1e-06 and horizon = 30.0 give 30000000 RK4 steps; at most {validation.MAX_STEPS} are allowed",
    ),
    (dict(dt=1e-4, horizon=100.0), "a run of adrc over 1000000 steps (dt = 0.0001, horizon = 100.0) needs about"),
    (dict(dt=1e-4, horizon=100.0), "MiB are allowed (pvtol.core.validation.MAX_RUN_BYTES)"),
]


@pytest.mark.parametrize("kwargs, words", BAD_SIMULATE, ids=[str(k) for k, _ in BAD_SIMULATE])
def test_simulate_bad_input(kwargs, words):
    with pytest.raises(ValueError) as exc:
        pvtol.simulate(**{"horizon": 0.5, **kwargs})
    assert words in str(exc.value)


def test_simulate_checks_a_scenario_once_and_shares_no_array(gen):
    """simulate checks its scenario and default inputs once (pvtol.studies.simulation._run_inputs, _default_inputs):
    bad input is refused on every call, a value of another type (True for 1) is checked as itself, and no
    result shares an array with those kept inputs or with another result."""
    for _ in range(2):  # a refusal is not kept
        with pytest.raises(ValueError, match="the pendulum must start above the horizontal"):
            pvtol.simulate(horizon=0.5, theta0=2.0)
    pvtol.simulate(horizon=0.5, theta0=1)
    with pytest.raises(ValueError, match="theta0 = True is not a number"):
        pvtol.simulate(horizon=0.5, theta0=True)
    a = pvtol.simulate(horizon=0.5, wind_seed=1)
    for arr in (a.t, a.x, a.parameters, a.model_parameters, a.wind):
        arr[...] = -1.0  # writable, and the next run is not changed by it
    b = pvtol.simulate(horizon=0.5, wind_seed=1)
    names = gen.parameter_names()
    ref = pvtol.simulate(
        horizon=0.5, wind_seed=1, parameters=dict(zip(names, gen.default_parameters().tolist())), gains_override={}
    )  # the path that checks everything on each call
    for f in ("t", "x", "u", "observer", "wind", "parameters", "model_parameters"):
        assert np.array_equal(getattr(b, f), getattr(ref, f)), f
    assert b.metrics == ref.metrics
    assert not np.shares_memory(b.parameters, b.model_parameters)


BAD_MONTECARLO = [
    (dict(threads=0), "threads = 0; allowed: an integer >= 1 or None"),
    (dict(threads=-1), "threads = -1"),
    (dict(threads=1.5), "threads = 1.5"),
    (dict(threads=True), "threads = True"),
    (dict(progress="yes"), "progress = 'yes'"),
    (dict(generated=str(ROOT / "generated")), "is not a pvtol.Generated"),
    (dict(backend="c"), "backend = 'c' is not a pvtol.engines.backend.Backend"),
    (dict(gains_override={"sigma_2": -1.0}), "gains_override['sigma_2'] = -1.0; allowed: a number > 0"),
    (dict(gains_override={"v_1": 0.0}, controller="smc"), "gains_override['v_1'] = 0.0"),
    (dict(dt="0.01"), "dt = '0.01' is not a number"),
    (dict(theta0="0.1"), "theta0 = '0.1'"),
    (dict(dt=1e-6, horizon=30.0), "RK4 steps; at most"),
    (dict(dt=1e-4, horizon=100.0, threads=2, chunk=64), "montecarlo: 2 thread(s) x chunk = 64 runs x 1000000 steps"),
]


@pytest.mark.parametrize("kwargs, words", BAD_MONTECARLO, ids=[str(k) for k, _ in BAD_MONTECARLO])
def test_montecarlo_bad_input(kwargs, words):
    with pytest.raises(ValueError) as exc:
        pvtol.montecarlo(**{"runs": 100, "horizon": 0.5, "progress": False, **kwargs})
    assert words in str(exc.value)


def test_thrust_floor_and_gain_rule_from_one_place(gen):
    """The runtime's gain rules are the manifest's, written by make derive from design.toml's schema."""
    from pvtol.contract.assumptions import DESIGN_SCHEMA, RULES

    info = gen.controller("adrc")
    rules = dict(zip(info["gain_names"], info["gain_rules"]))
    assert rules["r1_min_fraction"] == RULES[DESIGN_SCHEMA["thrust"]["r1_min_fraction"]] == "in (0, 1)"
    assert rules["sigma_1"] == "> 0" and rules["c_1"] == "<= c_2" and rules["A_ref"] == "finite"


# -- the command line ----------------------------------------------------------------------------
def _cli(args, env=None, cwd=ROOT):
    proc = _run([*CLI, *args], cwd, env, timeout=300)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


def test_cli_generated_mismatch(tmp_path):
    proc = _cli(["analyze"], dict(os.environ, PVTOL_GENERATED=str(tmp_path)))
    assert proc.returncode == 2 and "manifest.json not found" in proc.stderr, proc.stderr


def test_cli_compiler_unavailable(tmp_path):
    env = dict(os.environ, PVTOL_BACKEND="c", PVTOL_CC=str(tmp_path / "no-cc"), PVTOL_CACHE_DIR=str(tmp_path))
    proc = _cli(["simulate", "--horizon", "0.5", "--out", str(tmp_path / "res")], env)
    assert proc.returncode == 2 and "no C compiler" in proc.stderr and "no-cc" in proc.stderr, proc.stderr


def test_cli_simulate_out_on_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    proc = _cli(["simulate", "--horizon", "0.5", "--out", str(f)])
    assert proc.returncode == 2 and f"--out {f}: exists and is not a directory" in proc.stderr


def test_cli_out_below_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    proc = _cli(["montecarlo", "--runs", "3", "--no-progress", "--out", str(f / "runs.csv")])
    assert proc.returncode == 2 and f"--out {f / 'runs.csv'}: {f} is not a directory" in proc.stderr, proc.stderr
    proc = _cli(["simulate", "--horizon", "0.5", "--out", str(f / "res")])
    assert proc.returncode == 2 and f"{f} is not a directory" in proc.stderr, proc.stderr


def test_cli_montecarlo_out_on_a_directory_before_the_runs(tmp_path):
    proc = _cli(["montecarlo", "--runs", "100000", "--no-progress", "--out", str(tmp_path)])
    assert proc.returncode == 2 and f"--out {tmp_path}: is a directory" in proc.stderr
    assert "crosswind realisations" not in proc.stdout  # refused before any run


@pytest.mark.parametrize(
    "args, words",
    [
        (["simulate", "--dt", "1e-6"], "30000000 RK4 steps; at most 1000000"),
        (["simulate", "--theta0", "nan"], "argument --theta0: 'nan'; allowed: a number"),
        (["simulate", "--wind-seed", "-1"], "'-1' must be >= 0"),
        (["montecarlo", "--threads", "0"], "'0' must be >= 1"),
        (["simulate", "--controller", "pid"], "invalid choice: 'pid'"),
    ],
)
def test_cli_bad_input(tmp_path, args, words):
    proc = _cli([*args, *(["--out", str(tmp_path / "x")] if args[0] == "simulate" else [])])
    assert proc.returncode == 2 and words in proc.stderr, proc.stderr


def test_cli_help_names_design_defaults(gen):
    proc = _cli(["simulate", "--help"])
    text = " ".join(proc.stdout.split())
    sim = gen.design["simulation"]
    for key in ("theta0", "dt", "horizon"):
        assert f"default {sim[key]:g}, [simulation] {key} of derive/design.toml" in text, key
    for c in gen.controller_names():  # the manifest's controllers, whichever they are
        assert c in text


def test_derive_source_edited_during_a_session_is_seen(repo):
    """A derive/ source changed on disk after the first simulate: within SOURCES_RECHECK the next call refuses."""
    code = (
        "import time, pvtol\n"
        "pvtol.simulate('adrc', horizon=0.5)\n"
        "from pvtol.contract.assumptions import DERIVE_DIR\n"
        "path = DERIVE_DIR / 'control' / 'eso.py'\n"
        "text = open(path).read()\n"
        "open(path, 'w').write(text + '\\n# edited\\n')\n"
        "from pvtol.core.generated import SOURCES_RECHECK\n"
        "time.sleep(SOURCES_RECHECK + 0.1)\n"
        "try:\n"
        "    pvtol.simulate('adrc', horizon=0.5)\n"
        "    print('ran')\n"
        "except pvtol.GeneratedMismatchError as exc:\n"
        "    print('refused:', exc)\n"
    )
    proc = _python(code, repo)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("refused:") and "run `make derive`" in proc.stdout, proc.stdout

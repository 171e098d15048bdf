"""The public API over generated/, and its refusal to load a generated/ that does not match."""

import shutil

import casadi as ca
import numpy as np
import pytest
from conftest import ROOT

import pvtol


def test_public_api():
    names = pvtol.function_names()
    for n in (
        "plant_ode",
        "tangent_linearization",
        "full_linearization",
        "controllability",
        "flat_output",
        "flat_parametrization",
        "closed_loop_adrc",
        "closed_loop_smc",
    ):
        assert n in names
    assert pvtol.parameter_names() == ["m_v", "m_p", "l_p", "g"]
    np.testing.assert_array_equal(pvtol.default_parameters(), [0.9, 0.3, 0.5, 9.81])
    f = pvtol.load("plant_ode")
    assert isinstance(f, ca.Function)
    assert f.name_in() == ["x", "u", "d", "p"] and f.name_out() == ["xdot"]
    assert [f.size1_in(i) for i in range(4)] == [8, 2, 3, 4] and f.size1_out(0) == 8
    lin = pvtol.load("tangent_linearization")
    assert lin.name_in() == ["p"] and lin.name_out() == ["A", "B"]
    assert lin.size_out(0) == (6, 6) and lin.size_out(1) == (6, 2)
    full = pvtol.load("full_linearization")
    assert full.name_out() == ["A_L", "B_L"] and full.size_out(0) == (8, 8) and full.size_out(1) == (8, 2)
    with pytest.raises(KeyError, match="no generated function 'nope'"):
        pvtol.load("nope")


def test_manifest_names_match_the_closed_loops():
    """The runtime sizes buffers from the manifest's names (state, output, index, gain): each matches its loop."""
    gen = pvtol.default_generated()
    for c in gen.controller_names():
        info = gen.controller(c)
        for fn in (info["function"], info["matched_function"]):
            f = gen.load(fn)
            assert f.size1_in("x") == len(info["state_names"]), (c, fn)
            assert f.size1_out("y") == len(info["output_names"]), (c, fn)
            assert f.size1_out("L") == len(info["index_names"]), (c, fn)
            assert f.size1_in("k") == len(info["gain_names"]), (c, fn)


def test_hover_is_equilibrium():
    p = pvtol.default_parameters()
    u = [p[3] * (p[0] + p[1]), 0.0]
    xdot = np.array(pvtol.load("plant_ode")(np.zeros(8), u, np.zeros(3), p)).ravel()
    np.testing.assert_allclose(xdot, 0, atol=1e-14)


@pytest.fixture
def copy(tmp_path):
    shutil.copytree(ROOT / "generated", tmp_path / "generated")
    return tmp_path / "generated"


def test_refuses_mismatched_assumptions(tmp_path, copy):
    other = tmp_path / "assumptions.toml"
    other.write_text((ROOT / "derive" / "assumptions.toml").read_text().replace("m_v = 0.9", "m_v = 1.0"))
    with pytest.raises(pvtol.GeneratedMismatchError, match="run `make derive`"):
        pvtol.Generated(copy, assumptions=other)
    pvtol.Generated(copy, assumptions=ROOT / "derive" / "assumptions.toml")  # the matching file loads


def test_refuses_hand_edited_file(copy):
    path = copy / "plant_ode.py"
    path.write_text(path.read_text() + "\n# edited\n")
    with pytest.raises(pvtol.GeneratedMismatchError, match="plant_ode.py differs"):
        pvtol.Generated(copy).load("plant_ode")


def test_runtime_needs_no_sympy():
    """Every runtime module imports, and the main paths run, with sympy unimportable (as in the wheel)."""
    import subprocess
    import sys

    code = (
        "import sys, importlib, pkgutil\n"
        "sys.modules['sympy'] = None  # any `import sympy` now fails\n"
        "import pvtol\n"
        "skip = ('pvtol.derive', 'pvtol.generated', 'pvtol.__main__', 'pvtol.interface.cli.__main__')\n"
        "for m in pkgutil.walk_packages(pvtol.__path__[:1], 'pvtol.'):\n"
        "    if not m.name.startswith(skip):\n"
        "        importlib.import_module(m.name)\n"
        "pvtol.analyze('adrc', parameters={'m_p': 0.31}, model_parameters={})\n"
        "pvtol.statespace('closed_loop_adrc')\n"
        "pvtol.stability_map('adrc', {'m_p': [0.3, 0.31]}, vary='plant', crossings=False)\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-2000:]


def test_import_and_simulate_leave_the_heavy_libraries_unloaded():
    """import pvtol and a simulation load neither python-control (1.6 s of import: margins and state space only)
    nor matplotlib, pandas or sympy: what every CLI command and sweep worker starts with."""
    import subprocess
    import sys

    heavy = ("control", "matplotlib", "pandas", "sympy", "scipy.signal")
    code = (
        "import sys, pvtol\n"
        "pvtol.simulate('adrc', wind_seed=1, horizon=0.5)\n"
        f"print([m for m in {heavy!r} if m in sys.modules])\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1] == "[]"


def test_every_runtime_subpackage_ships():
    """pyproject.toml lists every package under pvtol/ (the wheel would lack an unlisted one)."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        "pvtol." + ".".join(p.parent.relative_to(root / "pvtol").parts) if p.parent != root / "pvtol" else "pvtol"
        for p in (root / "pvtol").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found <= listed, f"not in pyproject.toml's packages: {sorted(found - listed)}"


def test_the_package_maps_nothing_of_the_checkout_but_what_the_wheel_ships():
    """In a checkout ``pvtol.bench``, ``pvtol.tests`` and ``pvtol.docs`` do not import (the package once searched
    the repository root), and the symbolic stage has one name in the tests: ``derive``."""
    import importlib.util
    import subprocess
    import sys

    import pvtol

    assert len(pvtol.__path__) == 1 and pvtol.__path__[0].endswith("pvtol")
    for name in ("pvtol.bench", "pvtol.tests", "pvtol.docs", "pvtol.examples"):
        assert importlib.util.find_spec(name) is None, name
    code = "import derive, pvtol, sys; print(sorted(m for m in sys.modules if m.startswith('pvtol.derive')))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stderr

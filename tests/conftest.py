"""Shared fixtures: the default generated/ (``gen``), the default derivation and one under changed assumptions.

``case`` runs a test twice: on the committed generated/ with the default
assumptions, and on a generated/ derived (by ``python -m derive``, in a
temporary directory) from an assumptions file with a pendulum inertia, another
vehicle inertia, other masses and i_p moved to the ``[parameters]`` table.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import pvtol
from derive.mechanics.model import derive_model
from pvtol.contract.assumptions import load_assumptions, load_design

ROOT = Path(__file__).resolve().parent.parent

CHANGED_ASSUMPTIONS = """\
[fixed]
i_v = 0.05     # vehicle inertia (kg m^2)

[parameters]
m_v = 1.1
m_p = 0.2
l_p = 0.6
g = 9.81
i_p = 0.004    # the pendulum has inertia, and it is a runtime parameter

[rotors]
moment_arm = 1.0
"""


@dataclass
class Case:
    name: str
    md: object  # derive.mechanics.model.ModelDerivation
    gen: pvtol.Generated
    assumptions: object
    design: dict

    @property
    def p(self) -> np.ndarray:
        return self.gen.default_parameters()

    def numeric(self) -> dict:
        """{sympy parameter symbol: default value}."""
        return dict(zip(self.md.p, self.p))


def run_derive(assumptions: Path, out: Path, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "derive", "--assumptions", str(assumptions), "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=env,
    )


@pytest.fixture(scope="session")
def gen() -> pvtol.Generated:
    """The default generated/ (the repository's, or $PVTOL_GENERATED's): the one most tests run on."""
    return pvtol.default_generated()


@pytest.fixture(scope="session")
def default_case() -> Case:
    a = load_assumptions()
    return Case("default", derive_model(a), pvtol.default_generated(), a, load_design())


@pytest.fixture(scope="session")
def changed_case(tmp_path_factory) -> Case:
    d = tmp_path_factory.mktemp("changed")
    path = d / "assumptions.toml"
    path.write_text(CHANGED_ASSUMPTIONS)
    proc = run_derive(path, d / "generated")
    assert proc.returncode == 0, proc.stderr
    a = load_assumptions(path)
    return Case("changed", derive_model(a), pvtol.Generated(d / "generated", assumptions=path), a, load_design())


@pytest.fixture(scope="session", params=["default", "changed"])
def case(request) -> Case:
    return request.getfixturevalue(f"{request.param}_case")


#: The xdist group of the tests on the changed assumptions (``changed_case``, ``case[changed]``): they run on one
#: worker, which derives those assumptions once (``python -m derive``, about 21 s, and derive_model, 6 s), not on
#: each. Every other test is grouped with the tests of its file (as ``--dist loadfile``): ``--dist loadgroup``.
CHANGED_GROUP = "changed-assumptions"

#: Tests of the changed assumptions that ``make test`` leaves to ``make test-slow``: that group runs on one
#: worker, the suite's longest chain. Every emitted function against sympy (39 s) stays in ``make test`` on the
#: default assumptions; on the changed ones the closed loop is still checked (test_closed_loop.py).
SLOW_ON_CHANGED = ("test_emitted_equal_sympy",)


def pytest_collection_modifyitems(config, items):
    # before the deselection of ``-m 'not slow'`` (a conftest's hook runs ahead of pytest's own)
    for item in items:
        callspec = getattr(item, "callspec", None)
        if item.originalname in SLOW_ON_CHANGED and callspec is not None and callspec.params.get("case") == "changed":
            item.add_marker(pytest.mark.slow)
    for item in items:
        callspec = getattr(item, "callspec", None)
        changed = "changed_case" in item.fixturenames or (
            callspec is not None and callspec.params.get("case") == "changed"
        )
        item.add_marker(pytest.mark.xdist_group(CHANGED_GROUP if changed else item.nodeid.split("::")[0]))


def seed_cache(dest, skip=()):
    """This machine's cached closed-loop libraries (compiled there first if missing), copied into ``dest``.

    A run with ``PVTOL_CACHE_DIR=dest`` then finds every library (its key: the source, compiler, flags and
    machine) and compiles none: a test of one entry need not compile the twelve. ``skip``: names of libraries
    (``rk4_smc.so``) left out. Returns the copied libraries' paths.
    """
    from pvtol.core.controllers import compiled_entry
    from pvtol.engines.toolchain import compile_source

    gen = pvtol.default_generated()
    copied = []
    for c in gen.controller_names():
        for matched in (False, True):
            lib = compile_source(gen.path(compiled_entry(gen, c, matched)["source"]))
            if lib.name in skip:
                continue
            target = dest / lib.parent.name
            target.mkdir(parents=True, exist_ok=True)
            for f in (lib, lib.with_name(lib.name + ".sha256")):
                shutil.copy2(f, target / f.name)
            copied.append(target / lib.name)
    return copied

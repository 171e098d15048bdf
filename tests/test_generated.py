"""generated/ is exactly what `make derive` writes: byte-stable across runs and hash seeds."""

import json
import os
import subprocess
import sys

import pytest
from conftest import ROOT

import derive

GEN = ROOT / "generated"


def _derive_into(out, seed):
    env = dict(os.environ, PYTHONHASHSEED=str(seed))
    proc = subprocess.run(
        [sys.executable, "-m", "derive", "--out", str(out)], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    return {p.name: p.read_bytes() for p in out.iterdir()}


@pytest.mark.parametrize("seed", [1, pytest.param(12345, marks=pytest.mark.slow)])  # a second hash seed: slow
def test_regeneration_is_byte_identical(tmp_path, seed):
    fresh = _derive_into(tmp_path / "gen", seed)
    committed = {p.name: p.read_bytes() for p in GEN.iterdir() if p.is_file()}
    assert sorted(fresh) == sorted(committed)
    for name in fresh:
        assert fresh[name] == committed[name], f"{name} differs from a fresh `make derive` (seed {seed})"


def test_headers_name_source_versions_and_hash():
    manifest = json.loads((GEN / "manifest.json").read_text())
    for info in manifest["functions"].values():
        head = (GEN / info["module"]).read_text().splitlines()[:2]
        assert "DO NOT EDIT" in head[0] and info["source"] in head[0]
        assert f"sympy {derive.PINNED['sympy']}" in head[1] and f"casadi {derive.PINNED['casadi']}" in head[1]
        assert manifest["assumptions_sha256"] in head[1]


def test_pins_match_pyproject():
    text = (ROOT / "pyproject.toml").read_text()
    for pkg, version in derive.PINNED.items():
        assert f'"{pkg}=={version}"' in text


def test_equations_report_lists_differences():
    text = (GEN / "EQUATIONS.md").read_text()
    assert "real error: opposite theta convention" in text
    assert "| (31) |" in text and "real sign error" in text
    assert "`adrc-printed`: largest real part" in text and "UNSTABLE" in text

"""Bad assumptions files stop `make derive` with a clear message and leave generated/ as it was."""

import hashlib
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from derive.assumptions import AssumptionsError, load_assumptions, load_design
from derive.writer import write_tree

from conftest import ROOT, run_derive

GOOD = {"fixed": {"i_p": "0", "i_v": "1"}, "parameters": {"m_v": "0.9", "m_p": "0.3", "l_p": "0.5", "g": "9.81"}}


def _toml(tables: dict) -> str:
    out = []
    for t, kv in tables.items():
        out.append(f"[{t}]")
        out += [f"{k} = {v}" for k, v in kv.items()]
    return "\n".join(out) + "\n"


def _variant(change):
    tables = {t: dict(kv) for t, kv in GOOD.items()}
    change(tables)
    return _toml(tables)


BAD = {
    "unknown key": (lambda t: t["parameters"].update(m_x="1.0"), ["'m_x'", "allowed keys"]),
    "unknown table": (lambda t: t.update(extra={"a": "1"}), ["[extra]", "allowed tables"]),
    "missing key": (lambda t: t["parameters"].pop("l_p"), ["l_p", "missing from both"]),
    "key in both": (lambda t: t["fixed"].update(m_v="1.0"), ["'m_v'", "both"]),
    "non-numeric": (lambda t: t["parameters"].update(g='"fast"'), ["g", "'fast'", "not a number"]),
    "non-finite": (lambda t: t["parameters"].update(m_p="nan"), ["m_p", "nan", "not finite"]),
    "infinite": (lambda t: t["parameters"].update(l_p="inf"), ["l_p", "inf", "not finite"]),
    "zero mass": (lambda t: t["parameters"].update(m_v="0.0"), ["m_v", "0.0", "> 0"]),
    "negative length": (lambda t: t["parameters"].update(l_p="-0.5"), ["l_p", "-0.5", "> 0"]),
    "negative g": (lambda t: t["parameters"].update(g="-9.81"), ["g", "-9.81", "> 0"]),
    "negative inertia": (lambda t: t["fixed"].update(i_p="-0.1"), ["i_p", "-0.1", ">= 0"]),
    "boolean": (lambda t: t["fixed"].update(i_v="true"), ["i_v", "True", "not a number"]),
}


@pytest.mark.parametrize("label", sorted(BAD))
def test_bad_assumptions_message(tmp_path, label):
    change, words = BAD[label]
    path = tmp_path / "a.toml"
    path.write_text(_variant(change))
    with pytest.raises(AssumptionsError) as exc:
        load_assumptions(path)
    for w in words:
        assert w in str(exc.value), (label, str(exc.value))


def _tree_hash(d: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(d.rglob("*")):
        if f.is_file():
            h.update(str(f.relative_to(d)).encode() + f.read_bytes())
    return h.hexdigest()


@pytest.fixture
def generated_copy(tmp_path):
    dst = tmp_path / "generated"
    shutil.copytree(ROOT / "generated", dst)
    return dst


def test_derive_fails_cleanly_and_leaves_generated(tmp_path, generated_copy):
    before = _tree_hash(generated_copy)
    path = tmp_path / "bad.toml"
    path.write_text(_variant(BAD["negative length"][0]))
    proc = run_derive(path, generated_copy)
    assert proc.returncode != 0
    assert "l_p" in proc.stderr and "-0.5" in proc.stderr and "> 0" in proc.stderr
    assert _tree_hash(generated_copy) == before


def test_interrupted_derive_leaves_generated(tmp_path, generated_copy):
    before = _tree_hash(generated_copy)
    # a background job of a non-interactive shell starts with SIGINT ignored, and so would derive: restore it
    proc = subprocess.Popen([sys.executable, "-m", "derive", "--out", str(generated_copy)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(3.0)  # in the middle of the symbolic work
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode != 0, (proc.returncode, out, err[-2000:])
    assert _tree_hash(generated_copy) == before, err[-2000:]
    assert not list(tmp_path.glob(".generated.new-*")), err[-2000:]


def test_write_tree_failure_leaves_target(tmp_path):
    target = tmp_path / "out"
    write_tree(target, {"a.txt": b"old"})

    files = {"a.txt": b"new", "b/c.txt": object()}  # the second write fails
    with pytest.raises(TypeError):
        write_tree(target, files)
    assert (target / "a.txt").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_default_files_load():
    a = load_assumptions()
    assert list(a.parameters) == ["m_v", "m_p", "l_p", "g"]
    assert {k: float(v) for k, v in a.fixed.items()} == {"i_p": 0.0, "i_v": 1.0}
    d = load_design()
    assert d["flat_loop"]["K"] == [1.0, 3.0, 4.2, 3.0]


def test_bad_design_value(tmp_path):
    text = (ROOT / "derive" / "design.toml").read_text().replace("k_1 = 3.16", "k_1 = -3.16", 1)
    path = tmp_path / "design.toml"
    path.write_text(text)
    with pytest.raises(AssumptionsError, match=r"\[alpha_loop\] k_1 = -3.16; allowed: a number > 0"):
        load_design(path)

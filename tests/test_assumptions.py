"""Bad assumptions files stop `make derive` with a clear message and leave generated/ as it was."""

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, run_derive

import pvtol
from derive.emit.writer import write_tree
from pvtol.contract.assumptions import AssumptionsError, load_assumptions, load_design

GOOD = {
    "fixed": {"i_p": "0", "i_v": "1"},
    "parameters": {"m_v": "0.9", "m_p": "0.3", "l_p": "0.5", "g": "9.81"},
    "rotors": {"moment_arm": "1.0"},
}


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
    "no rotors": (lambda t: t.pop("rotors"), ["[rotors] is missing", "moment_arm"]),
    "zero moment arm": (lambda t: t["rotors"].update(moment_arm="0.0"), ["moment_arm", "0.0", "> 0"]),
    "unknown rotor key": (lambda t: t["rotors"].update(arm="1.0"), ["'arm'", "[rotors]", "moment_arm"]),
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


#: A derive run whose file writes are slowed and announced on stdout, so that the
#: test can interrupt it in the middle of writing generated/. With "naive", the
#: atomic writer is replaced by a delete-then-write one (the test of the test).
_SLOW_DERIVE = """
import pathlib, shutil, sys, time
import derive.pipeline
from derive.__main__ import main

real = pathlib.Path.write_bytes
where = pathlib.Path(sys.argv[-1]).resolve().parent  # the files of the tree, not derive's scratch files
count = 0
def slow(self, data):
    global count
    if where in pathlib.Path(self).resolve().parents:
        count += 1
        print("writing", count, flush=True)
        time.sleep(0.05)
    return real(self, data)
pathlib.Path.write_bytes = slow

def naive(target, files):
    target = pathlib.Path(target)
    shutil.rmtree(target, ignore_errors=True)
    for rel, data in sorted(files.items()):
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        (target / rel).write_bytes(data)
if sys.argv[1] == "naive":
    derive.pipeline.write_tree = naive
sys.exit(main(sys.argv[2:]))
"""

CHANGED = _variant(lambda t: t["parameters"].update(m_v="1.25", l_p="0.6"))


@pytest.fixture(scope="module")
def new_tree(tmp_path_factory):
    """What an uninterrupted derive from CHANGED writes (it differs from the committed tree)."""
    d = tmp_path_factory.mktemp("new")
    (d / "a.toml").write_text(CHANGED)
    proc = run_derive(d / "a.toml", d / "generated")
    assert proc.returncode == 0, proc.stderr
    assert _tree_hash(d / "generated") != _tree_hash(ROOT / "generated")
    return _tree_hash(d / "generated")


def _interrupt_while_writing(tmp_path, target, writer, after=8):
    """Run derive of CHANGED into ``target`` and SIGINT it after ``after`` files have been written."""
    (tmp_path / "a.toml").write_text(CHANGED)
    env = dict(os.environ, PYTHONHASHSEED="0")  # no re-exec: the patched writes stay in this process
    # a background job of a non-interactive shell starts with SIGINT ignored, and so would derive: restore it
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_DERIVE, writer, "--assumptions", str(tmp_path / "a.toml"), "--out", str(target)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 600  # a guard against a hang only: a loaded 2-core machine takes minutes
    for line in proc.stdout:
        if line.startswith("writing") and int(line.split()[1]) >= after:
            break
        assert time.monotonic() < deadline, "derive never started writing"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, err


def test_interrupted_derive_leaves_old_or_new_tree(tmp_path, generated_copy, new_tree):
    """Interrupted while its files are written, derive leaves the old tree or the new one, never a mix."""
    old = _tree_hash(generated_copy)
    code, err = _interrupt_while_writing(tmp_path, generated_copy, "atomic")
    assert code != 0, err[-2000:]
    assert "KeyboardInterrupt" in err, err[-2000:]  # it was interrupted, not finished
    assert _tree_hash(generated_copy) in (old, new_tree), err[-2000:]
    assert not list(tmp_path.glob(".generated.*")), err[-2000:]


@pytest.mark.slow  # the test of the test: in make test-slow
def test_interrupt_test_catches_a_naive_writer(tmp_path, generated_copy, new_tree):
    """The test of the test: a delete-then-write writer, interrupted the same way, leaves a mix."""
    old = _tree_hash(generated_copy)
    code, err = _interrupt_while_writing(tmp_path, generated_copy, "naive")
    assert code != 0 and "KeyboardInterrupt" in err, err[-2000:]
    assert _tree_hash(generated_copy) not in (old, new_tree)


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
    assert [d["flat_loop"][f"K_{i}"] for i in range(1, 5)] == [1.0, 3.0, 4.2, 3.0]


def test_design_keys_of_gains_are_the_gain_names():
    """Every scalar design.toml entry that feeds k is keyed by the gain's name (one name per gain)."""
    gen = pvtol.default_generated()
    for c in gen.controller_names():
        info = gen.controller(c)
        for name, src in zip(info["gain_names"], info["gain_sources"]):
            if src is not None and len(src) == 2:
                assert src[1] == name, (c, name, src)
    assert gen.design["reference"]["A_ref"] == 1.0 and "amplitude" not in gen.design["reference"]


def test_bad_design_value(tmp_path):
    text = (ROOT / "derive" / "design.toml").read_text().replace("k_alpha_1 = 3.16", "k_alpha_1 = -3.16", 1)
    path = tmp_path / "design.toml"
    path.write_text(text)
    with pytest.raises(AssumptionsError, match=r"\[alpha_loop\] k_alpha_1 = -3.16; allowed: a number > 0"):
        load_design(path)


@pytest.mark.parametrize(
    "table,new,old,message",
    [
        ("alpha_loop", "k_alpha_1 = ", "k_1 = ", "key 'k_1' in [alpha_loop] is the old spelling: it is now k_alpha_1"),
        (
            "height_loop",
            "epsilon_y = ",
            "epsilon = ",
            "key 'epsilon' in [height_loop] is the old spelling: it is now epsilon_y",
        ),
        (
            "reference",
            "A_ref = ",
            "amplitude = ",
            "key 'amplitude' in [reference] is the old spelling: it is now A_ref",
        ),
    ],
)
def test_design_in_the_old_spelling_is_refused_by_name(tmp_path, table, new, old, message):
    text = (ROOT / "derive" / "design.toml").read_text()
    assert new in text
    path = tmp_path / "design.toml"
    path.write_text(text.replace(new, old, 1))
    with pytest.raises(AssumptionsError) as err:
        load_design(path)
    assert message in str(err.value) and str(path) in str(err.value)


def test_assumption_and_design_files_parse_and_comment_every_entry():
    """Both files parse, and every entry of assumptions.toml and of design.toml's gain tables has a comment (its
    unit)."""
    load_assumptions()
    load_design()
    for name, tables in (
        ("assumptions.toml", ("fixed", "parameters", "rotors")),
        ("design.toml", ("alpha_loop", "height_loop", "flat_loop", "reference")),
    ):
        table = None
        for line in (ROOT / "derive" / name).read_text().splitlines():
            if line.startswith("["):
                table = line.split("]")[0][1:]
            elif table in tables and "=" in line and not line.startswith("#"):
                assert "#" in line, (name, line)

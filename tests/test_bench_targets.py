"""bench/targets.py: the targets of make bench evaluated on synthetic figures, and the page written from them."""

import argparse
import ast
import importlib.util
import json
import math
import re
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench"


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


T = _load("bench_targets_under_test", BENCH / "targets.py")


def figures(**changes):
    """A run's figures in which every target is met (each figure on the right side of its bound)."""
    f = {
        "machine": {
            "cpu": "x86_64 Test CPU",
            "cores": 2,
            "load": "1.0 / 1.5",
            "openblas": "Haswell, 2 threads (OpenBLAS 0.3.27)",
            "compiler": "cc: gcc 12",
            "cflags": "-O3",
            "python": "3.11.2",
            "packages": "numpy 2.0, scipy 1.14, casadi 3.8.2",
            "platform": "Linux 6.1",
        }
    }
    for t in T.TARGETS:
        good = t.bound * 2 if t.op in (">=", ">") else t.bound / 2
        node = f
        *parents, leaf = t.figure.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = good
    for i, (key, _) in enumerate(T.PATHS):
        f[key] = 0.25 / (i + 1)
    f.update(changes)
    return f


def by_name(results):
    return {r.target.figure: r for r in results}


def test_every_target_is_met_on_figures_beyond_its_bounds_and_missed_on_the_wrong_side():
    assert all(r.met for r in T.evaluate(figures()))
    for t in T.TARGETS:
        wrong = t.bound / 2 if t.op in (">=", ">") else t.bound * 2 + 1
        f = figures()
        node = f
        *parents, leaf = t.figure.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = wrong
        res = by_name(T.evaluate(f))
        assert res[t.figure].met is False and res[t.figure].status == "missed", t.name
        assert sum(r.met is False for r in res.values()) == 1


def test_a_bound_itself_meets_an_inclusive_target_and_misses_a_strict_one():
    res = by_name(
        T.evaluate(
            figures(
                simulate_over_trajectory={"ratio": 1.3}, montecarlo_per_run_us_1_thread={"seeded": {"outside_us": 10.0}}
            )
        )
    )
    assert res["simulate_over_trajectory.ratio"].met is True  # <= 1.3
    assert res["montecarlo_per_run_us_1_thread.seeded.outside_us"].met is False  # < 10


@pytest.mark.parametrize("value", [None, math.nan, math.inf, "1.2", True, [1.2]])
def test_a_missing_or_unusable_figure_is_not_measured_not_missed(value):
    f = figures(sweep_ratio=value)
    if value is None:
        del f["sweep_ratio"]
    r = by_name(T.evaluate(f))["sweep_ratio"]
    assert (r.figure, r.met, r.status) == (None, None, "not measured")
    assert T.shown(r)[0] == "not measured"


def test_a_missing_parent_of_a_nested_figure_is_not_measured():
    f = figures()
    del f["montecarlo_peak_mib"]
    f["simulate_over_trajectory"] = 1.2  # not a dict: its .ratio is missing
    res = by_name(T.evaluate(f))
    assert res["montecarlo_peak_mib.100000"].status == "not measured"
    assert res["simulate_over_trajectory.ratio"].status == "not measured"


def test_a_figure_that_rounds_onto_its_bound_is_shown_with_the_decimals_that_tell_them_apart():
    res = by_name(
        T.evaluate(
            figures(
                kernel_lanes_over_batch=0.8996, montecarlo_floor_share=0.8998, simulate_over_trajectory={"ratio": 1.27}
            )
        )
    )
    assert T.shown(res["kernel_lanes_over_batch"]) == ("0.8996×", "≥ 0.90×")
    assert T.shown(res["montecarlo_floor_share"]) == ("89.98 %", "≥ 90 %")
    assert T.shown(res["simulate_over_trajectory.ratio"]) == ("1.27×", "≤ 1.30×")


def test_the_summary_names_each_missed_and_each_not_measured_target():
    f = figures(sweep_ratio=0.87)
    del f["tune_box_s"]
    res = T.evaluate(f)
    text = T.summary(res)
    n = len(T.TARGETS)
    assert text == (
        f"{n - 2} of {n - 1} measured targets met. MISSED: sweep over Monte Carlo. "
        "Not measured: a whole pvtol tune of adrc over the box."
    )
    assert "MISSED" in T.targets_text(res).splitlines()[1 + [t.figure for t in T.TARGETS].index("sweep_ratio")]


def test_a_target_with_an_unknown_comparison_is_refused_by_name():
    with pytest.raises(ValueError, match="'=~'.*one of"):
        T.Target("x", "x", "=~", 1, "", 0, "", "")


def _table_rows(page):
    return [ln for ln in page.splitlines() if ln.startswith("|")]


def test_the_page_has_the_targets_machine_date_and_measured_tables():
    f = figures(sweep_ratio=0.87, compiled_simulate_s=1.5e-3, naive_loop_s=3.0)
    del f["tune_box_s"]
    page = T.render_page(f, date="2026-12-20", mode="full")
    assert page.startswith("# Performance\n")
    for heading in ("## The targets", "## This run", "## Measured", "### Monte Carlo and studies"):
        assert f"\n{heading}\n" in page
    assert "Run on 2026-12-20, `make bench`" in page
    assert "| CPU | x86_64 Test CPU |" in page
    assert "| OpenBLAS (core type, threads) | Haswell, 2 threads (OpenBLAS 0.3.27) |" in page
    rows = {ln.split(" | ")[0][2:]: ln for ln in _table_rows(page)}
    assert rows["sweep over Monte Carlo"].endswith("| 0.87× | ≥ 0.90× | **missed** |")
    assert rows["a whole `pvtol tune` of `adrc` over the box"].endswith("| not measured | ≤ 600 s | not measured |")
    assert rows["`pvtol.simulate` over the bare compiled trajectory"].endswith("| met |")
    assert rows["Python loop over plant, observer and controller functions (VM)"] == (
        "| Python loop over plant, observer and controller functions (VM) | 3000.00 ms | 2000.0× |"
    )
    for t in T.TARGETS:  # every target's meaning, with its bound
        assert f"- **{t.name}** ({T.shown(T.Result(t, None, None))[1]}; {t.origin}): {t.means}" in page
    assert "MISSED: sweep over Monte Carlo" in page


def test_the_page_of_a_run_without_figures_has_the_same_layout_every_figure_not_measured():
    full = T.render_page(figures(), date="2026-12-20", mode="full")
    empty = T.render_page({}, date="2026-12-20", mode="quick")
    assert "`bench/bench.py --quick`" in empty
    labels = lambda page: [ln.split(" | ")[0] for ln in _table_rows(page)]  # noqa: E731
    assert labels(full) == labels(empty)
    assert [ln for ln in full.splitlines() if ln.startswith("#")] == [
        ln for ln in empty.splitlines() if ln.startswith("#")
    ]
    for ln in _table_rows(empty):
        cells = [c.strip() for c in ln.strip("|").split(" | ")]
        if len(cells) == 4 and cells[0] in {t.name for t in T.TARGETS}:
            assert cells[1] == "not measured" and cells[3] == "not measured"
    assert "0 of 0 measured targets met. Not measured: compiled simulate over the numpy reference; " in empty


def test_two_runs_pages_differ_only_in_their_figures():
    a = T.render_page(figures(), date="2026-12-20", mode="full")
    b = T.render_page(figures(sweep_ratio=0.95, compiled_simulate_s=2e-3), date="2026-12-20", mode="full")
    diff = [(x, y) for x, y in zip(a.splitlines(), b.splitlines()) if x != y]
    assert len(a.splitlines()) == len(b.splitlines()) and diff
    for x, y in diff:
        assert re.sub(r"[\d.,]+", "#", x) == re.sub(r"[\d.,]+", "#", y)


def test_a_cell_with_a_pipe_is_escaped():
    table = T.markdown_table(["a", "b"], [["x|y", "1"]])
    assert table.splitlines()[2] == "| x\\|y | 1 |"


def test_a_mode_that_is_not_known_is_refused_by_name():
    with pytest.raises(ValueError, match="'fast'.*full.*quick"):
        T.render_page({}, date="2026-12-20", mode="fast")


def _written_keys():
    """The figure keys bench.py writes: its string constants, and its f-strings as patterns."""
    tree = ast.parse((BENCH / "bench.py").read_text())
    exact, patterns = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            patterns.append("".join(re.escape(v.value) if isinstance(v, ast.Constant) else r"\w+" for v in node.values))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            exact.add(node.value)
    return exact, patterns


def test_every_target_reads_a_figure_that_bench_py_writes():
    exact, patterns = _written_keys()
    for t in T.TARGETS:
        for part in t.figure.split("."):
            if part.isdigit():
                continue  # a run count, written as str(big)
            assert part in exact or any(re.fullmatch(p, part) for p in patterns), (t.name, part)


def test_bench_finish_writes_the_page_and_the_figures_and_fails_only_when_strict(tmp_path, capsys):
    bench = _load("bench_under_test", BENCH / "bench.py")
    f = figures(sweep_ratio=0.5, machine=bench.machine_info())
    assert set(f["machine"]) == {
        "cpu",
        "cores",
        "load",
        "openblas",
        "compiler",
        "cflags",
        "python",
        "packages",
        "platform",
    }
    args = argparse.Namespace(
        json=str(tmp_path / "r" / "bench.json"), out=str(tmp_path / "d" / "performance.md"), quick=False, strict=False
    )
    assert bench.finish(dict(f), args) == 0
    page = (tmp_path / "d" / "performance.md").read_text()
    assert "| sweep over Monte Carlo | 0.50× | ≥ 0.90× | **missed** |" in page
    saved = json.loads((tmp_path / "r" / "bench.json").read_text())
    assert {r["name"]: r["status"] for r in saved["targets"]}["sweep over Monte Carlo"] == "missed"
    assert "MISSED: sweep over Monte Carlo" in capsys.readouterr().out
    args.strict = True
    assert bench.finish(dict(f), args) == 1
    assert bench.finish(figures(), args) == 0


def _project_names_used(path):
    """(module, name, line) of every pvtol or derive name ``path`` imports or reads off an imported module."""
    tree = ast.parse(path.read_text())
    aliases, used = {}, []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in ("pvtol", "derive"):
            for a in node.names:
                used.append((node.module, a.name, node.lineno))
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] in ("pvtol", "derive"):
                    top = a.name.split(".")[0]
                    aliases[a.asname or top] = a.name if a.asname else top
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            used.append((aliases[node.value.id], node.attr, node.lineno))
    return used


@pytest.mark.parametrize("script", sorted(p.name for p in BENCH.glob("*.py")))
def test_bench_scripts_use_names_that_exist(script):
    """make bench runs only in its own target: a name the tree no longer has must fail here, in the suite."""
    import importlib

    missing = []
    for module, name, line in _project_names_used(BENCH / script):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError:
            continue  # ``from pvtol.engines import wind``: the name is itself a submodule, checked below
        if not hasattr(mod, name):
            try:
                importlib.import_module(f"{module}.{name}")
            except ModuleNotFoundError:
                missing.append(f"bench/{script}:{line}: {module}.{name}")
    assert not missing, missing

"""The layers of docs/architecture.md, enforced on the import graph of pvtol/ and derive/.

Every import is read from the source (module level and inside functions alike, since a lazy import is
still a dependency), resolved to the module it names, and checked: each module imports only its own
layer or the layers below it, the runtime imports nothing of the symbolic stage, the symbolic stage
nothing of the runtime but the contract, no module of the package imports its root, and the graph has
no circle. One kind of import is apart, the hand-off of a result's ``plot`` method to the figures of the
interface (python-control's ``FrequencyResponseData.plot`` hands off to ``freqplot`` so): allowed only in a
method named ``plot`` of a studies module, only of ``pvtol.interface.figures``, and nothing else of the
runtime draws (no module outside the interface imports matplotlib).
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: (package prefix, layer): a module's layer is that of the longest prefix it starts with
RUNTIME = [
    ("pvtol.contract", 0),
    ("pvtol.core", 1),
    ("pvtol.engines", 2),
    ("pvtol.studies", 3),
    ("pvtol.interface", 4),
    ("pvtol", 5),
]
SYMBOLIC = [("derive.mechanics", 1), ("derive.emit", 2), ("derive.control", 3), ("derive.paper", 4), ("derive", 5)]
#: the modules of the symbolic stage outside its layer folders: the package, its entry point, the pipeline
DERIVE_TOP = {"derive", "derive.__main__", "derive.pipeline"}
#: the modules of the runtime outside its layer folders
PVTOL_TOP = {"pvtol", "pvtol.__main__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict:
    """{module name: (path, is package)} of every Python file of pvtol/ and derive/."""
    out = {}
    for top in ("pvtol", "derive"):
        for path in sorted((ROOT / top).rglob("*.py")):
            if "__pycache__" not in path.parts:
                out[_module_name(path)] = (path, path.name == "__init__.py")
    return out


def _canonical(name: str) -> str:
    """``pvtol.derive.X`` is the wheel's name of ``derive.X``."""
    return name[len("pvtol.") :] if name == "pvtol.derive" or name.startswith("pvtol.derive.") else name


#: where a result's plot method hands off to the interface: (the importing layer's prefix, the imported prefix)
HAND_OFF = ("pvtol.studies", "pvtol.interface.figures")


def _plot_methods(tree) -> set:
    """The ids of the import nodes inside a method named ``plot`` (a function named plot in a class)."""
    out = set()
    for cls in ast.walk(tree):
        if isinstance(cls, ast.ClassDef):
            for fn in cls.body:
                if isinstance(fn, ast.FunctionDef) and fn.name == "plot":
                    out.update(id(n) for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom)))
    return out


def imports(modules: dict, hand_offs: dict | None = None) -> dict:
    """{module: {(imported module, line)}} for the imports that name a module of pvtol/ or derive/.

    The plot hand-offs (``HAND_OFF``) go into ``hand_offs`` instead, where given.
    """
    graph = {}
    for name, (path, is_package) in modules.items():
        found = set()
        tree = ast.parse(path.read_text(), str(path))
        in_plot = _plot_methods(tree)
        for node in ast.walk(tree):
            if id(node) in in_plot and hand_offs is not None and name.startswith(HAND_OFF[0]):
                target = _resolve(name, is_package, node)
                if target.startswith(HAND_OFF[1]):
                    hand_offs.setdefault(name, set()).add((target, node.lineno))
                    continue
            if isinstance(node, ast.Import):
                for alias in node.names:
                    found.add((_canonical(alias.name), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[: len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module
                target = _canonical(target)
                subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules]
                if len(subs) < len(node.names):  # some names are attributes of ``target`` itself
                    found.add((target, node.lineno))
                found.update((sub, node.lineno) for sub in subs)
        graph[name] = {(t, line) for t, line in found if t in modules}
    return graph


def _resolve(name, is_package, node) -> str:
    """The module an import node names (its first name for a plain import)."""
    if isinstance(node, ast.Import):
        return _canonical(node.names[0].name)
    if node.level:
        base = name.split(".") if is_package else name.split(".")[:-1]
        base = base[: len(base) - node.level + 1]
        return ".".join(base + ([node.module] if node.module else []))
    return _canonical(node.module)


def layer(name: str):
    table = RUNTIME if name.startswith("pvtol") else SYMBOLIC
    for prefix, level in table:
        if name == prefix or name.startswith(prefix + "."):
            return level
    return None


MODULES = _modules()
HAND_OFFS: dict = {}
GRAPH = imports(MODULES, HAND_OFFS)


def test_every_module_sits_in_a_layer():
    loose = [m for m in MODULES if m.startswith("derive") and m not in DERIVE_TOP and layer(m) == 5]
    loose += [m for m in MODULES if m.startswith("pvtol") and m not in PVTOL_TOP and layer(m) == 5]
    assert not loose, f"modules outside the layer folders: {loose}"


def _violations(graph) -> list:
    bad = []
    for mod, targets in sorted(graph.items()):
        for target, line in sorted(targets):
            where = f"{mod} (line {line}) imports {target}"
            if mod.startswith("pvtol") and target.startswith("derive"):
                bad.append(f"{where}: the runtime imports nothing of the symbolic stage")
            elif mod.startswith("derive") and target.startswith("pvtol") and not target.startswith("pvtol.contract"):
                bad.append(f"{where}: the symbolic stage imports only the contract of the runtime")
            elif target == "pvtol" and mod not in PVTOL_TOP:
                bad.append(f"{where}: no module of the package imports its root")
            elif mod.startswith(target.split(".")[0]) and layer(target) > layer(mod):
                bad.append(f"{where}: an upward import (layer {layer(mod)} -> {layer(target)})")
    return bad


def _cycles(graph) -> list:
    """The strongly connected components of more than one module (Tarjan)."""
    edges = {m: sorted({t for t, _ in ts if t != m}) for m, ts in graph.items()}
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def test_imports_point_down_the_layers():
    assert _violations(GRAPH) == []


def test_the_import_graph_has_no_circle():
    assert _cycles(GRAPH) == []


def test_contract_imports_nothing_of_sympy_or_the_layers_above():
    for mod in (m for m in MODULES if m.startswith("pvtol.contract")):
        tree = ast.parse(MODULES[mod][0].read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {
            n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and not n.level
        }
        assert "sympy" not in names, f"{mod} imports sympy"
        assert all(t.startswith("pvtol.contract") for t, _ in GRAPH[mod]), f"{mod}: {GRAPH[mod]}"


@pytest.mark.parametrize(
    "graph, expected",
    [
        ({"pvtol.core.gains": {("pvtol.engines.backend", 3)}, "pvtol.engines.backend": set()}, "upward"),
        (
            {"pvtol.engines.batch": {("derive.emit.batch_kernels", 1)}, "derive.emit.batch_kernels": set()},
            "nothing of the symbolic stage",
        ),
        ({"derive.control.eso": {("pvtol.core.gains", 1)}, "pvtol.core.gains": set()}, "only the contract"),
        ({"pvtol.studies.analysis": {("pvtol", 1)}, "pvtol": set()}, "imports its root"),
        ({"derive.mechanics.model": {("derive.control.eso", 2)}, "derive.control.eso": set()}, "upward"),
    ],
)
def test_the_checks_catch_each_kind_of_violation(graph, expected):
    bad = _violations(graph)
    assert len(bad) == 1 and expected in bad[0], bad


def test_the_cycle_check_catches_a_circle():
    graph = {"a": {("b", 1)}, "b": {("c", 1)}, "c": {("a", 1)}, "d": {("a", 1)}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_plot_hand_offs_go_to_the_figures_only():
    """The hand-offs exist (every result that draws has one) and go to modules of pvtol.interface.figures."""
    assert set(HAND_OFFS) >= {
        "pvtol.studies.map_grid",
        "pvtol.studies.margins",
        "pvtol.studies.simulation",
        "pvtol.studies.tuning.tune",
    }, HAND_OFFS
    for mod, targets in HAND_OFFS.items():
        for target, line in targets:
            assert target in MODULES and target.startswith(HAND_OFF[1]), f"{mod} (line {line}) hands off to {target}"


def test_only_the_interface_draws():
    """No module outside pvtol/interface/ imports matplotlib (python-control, which the studies use for margins,
    imports it itself: that is the library's, not a drawing of pvtol's)."""
    bad = []
    for name, (path, _) in MODULES.items():
        if name.startswith("pvtol.interface") or not name.startswith("pvtol"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and not node.level
                else []
            )
            bad += [f"{name} (line {node.lineno}) imports {n}" for n in names if n.split(".")[0] == "matplotlib"]
    assert bad == []


def _page_rows() -> dict:
    """{folder: the names in backticks of its row's 'what lives there'} of docs/architecture.md's layer tables."""
    import re

    rows: dict = {}
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and cells[1].startswith("`") and cells[1].endswith("/`"):
            folder = cells[1].strip("`").rstrip("/")
            rows.setdefault(folder, set()).update(re.findall(r"`([^`]+)`", cells[2]))
    return rows


def test_every_module_is_on_the_architecture_page():
    """Every module of pvtol/ and derive/ is named in the row of its folder on docs/architecture.md (the page
    cannot drift from the tree: a new module, a renamed or a moved one fails here)."""
    rows = _page_rows()
    missing = []
    for name, (path, is_package) in sorted(MODULES.items()):
        folder = path.parent.relative_to(ROOT).as_posix()
        stem = "__init__" if is_package else path.stem
        if is_package and folder != "pvtol" and folder != "derive":
            continue  # a sub-package's __init__ (its row names its modules)
        if folder not in rows:
            missing.append(f"{name}: no row for {folder}/")
        elif stem not in rows[folder]:
            missing.append(f"{name}: not named in the row of {folder}/")
    assert not missing, "docs/architecture.md: " + "; ".join(missing)

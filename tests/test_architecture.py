"""The layers of docs/architecture.md, enforced on the import graph of pvtol/ and derive/.

Every import is read from the source (module level and inside functions alike, since a lazy import is
still a dependency), resolved to the module it names, and checked: each module imports only its own
layer or the layers below it, the runtime imports nothing of the symbolic stage, the symbolic stage
nothing of the runtime but the contract, no module of the package imports its root, and the graph has
no circle.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: (package prefix, layer): a module's layer is that of the longest prefix it starts with
RUNTIME = [("pvtol.contract", 0), ("pvtol.core", 1), ("pvtol.engines", 2), ("pvtol.studies", 3),
           ("pvtol.interface", 4), ("pvtol", 5)]
SYMBOLIC = [("derive.mechanics", 1), ("derive.emit", 2), ("derive.control", 3), ("derive.paper", 4),
            ("derive", 5)]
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
    return name[len("pvtol."):] if name == "pvtol.derive" or name.startswith("pvtol.derive.") else name


def imports(modules: dict) -> dict:
    """{module: {(imported module, line)}} for the imports that name a module of pvtol/ or derive/."""
    graph = {}
    for name, (path, is_package) in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    found.add((_canonical(alias.name), node.lineno))
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[:len(base) - node.level + 1]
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


def layer(name: str):
    table = RUNTIME if name.startswith("pvtol") else SYMBOLIC
    for prefix, level in table:
        if name == prefix or name.startswith(prefix + "."):
            return level
    return None


MODULES = _modules()
GRAPH = imports(MODULES)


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
        names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
                  and not n.level}
        assert "sympy" not in names, f"{mod} imports sympy"
        assert all(t.startswith("pvtol.contract") for t, _ in GRAPH[mod]), f"{mod}: {GRAPH[mod]}"


@pytest.mark.parametrize("graph, expected", [
    ({"pvtol.core.gains": {("pvtol.engines.backend", 3)}, "pvtol.engines.backend": set()}, "upward"),
    ({"pvtol.engines.batch": {("derive.emit.batch_kernels", 1)}, "derive.emit.batch_kernels": set()},
     "nothing of the symbolic stage"),
    ({"derive.control.eso": {("pvtol.core.gains", 1)}, "pvtol.core.gains": set()}, "only the contract"),
    ({"pvtol.studies.analysis": {("pvtol", 1)}, "pvtol": set()}, "imports its root"),
    ({"derive.mechanics.model": {("derive.control.eso", 2)}, "derive.control.eso": set()}, "upward"),
])
def test_the_checks_catch_each_kind_of_violation(graph, expected):
    bad = _violations(graph)
    assert len(bad) == 1 and expected in bad[0], bad


def test_the_cycle_check_catches_a_circle():
    graph = {"a": {("b", 1)}, "b": {("c", 1)}, "c": {("a", 1)}, "d": {("a", 1)}}
    assert _cycles(graph) == [["a", "b", "c"]]

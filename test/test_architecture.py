"""Layers that point down: docs/ARCHITECTURE.md's declared order, checked on every import.

Every module of the package (and every launch file) belongs to one layer of the fenced
``layers`` block of docs/ARCHITECTURE.md (the longest declared prefix of its dotted name).
An import, at module level or inside a function (the whole AST is walked), may only name
its own layer or one declared before it; no two modules may import each other, directly or
in a circle; and no module below ``cli`` starts the CLI in a subprocess.
"""

from __future__ import annotations

import ast
import os
import re
from collections import defaultdict

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "agv_graph_control"
DOC = os.path.join(REPO, "docs", "ARCHITECTURE.md")

#: Violations known when the check was written, each with why it is still there: an import,
#: keyed by (the importer's layer, the module imported), or a CLI subprocess, keyed by (file,
#: "subprocess: ..."). The test fails when one of them is gone (remove it here) as well as on
#: any violation not listed.
PENDING: dict = {}  # empty since the config readers moved to nodes/ and the campaign runs nodes.runner


def declared_layers() -> list[str]:
    """The layer order of docs/ARCHITECTURE.md (its fenced ``layers`` block), bottom first."""
    text = open(DOC, encoding="utf-8").read()
    m = re.search(r"^```layers\n(.*?)^```", text, re.M | re.S)
    assert m, "docs/ARCHITECTURE.md has no ```layers block"
    names = [n.strip() for n in re.split(r"<", " ".join(m.group(1).split()))]
    assert all(re.fullmatch(r"[a-z_][a-z0-9_]*(\.[a-z_][a-z0-9_]*)*", n) for n in names), names
    assert len(set(names)) == len(names), f"a layer is declared twice: {names}"
    return names


def _modules() -> dict[str, str]:
    """Dotted module name -> path, for the package and the launch files."""
    mods = {}
    for folder, dirs, files in os.walk(os.path.join(REPO, PKG)):
        dirs[:] = [d for d in dirs if d != "__pycache__"]
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                parts = os.path.relpath(path, REPO)[:-3].split(os.sep)
                mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    launch = os.path.join(REPO, "launch")
    for f in sorted(os.listdir(launch)):
        if f.endswith(".py"):
            mods[f"launch.{f[:-3]}"] = os.path.join(launch, f)
    return mods


def layer_of(module: str, layers: list[str]) -> str | None:
    """The declared layer a module belongs to: the longest declared prefix of its name."""
    name = module[len(PKG) + 1:] if module.startswith(PKG + ".") else module
    best = None
    for layer in layers:
        if name == layer or name.startswith(layer + "."):
            if best is None or len(layer) > len(best):
                best = layer
    return best


def _resolve(name: str, mods) -> str | None:
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def import_edges(mods) -> list[tuple[str, str, int, str]]:
    """(importer, imported module, line, the name as written) for every import of the package."""
    edges = []
    for mod, path in mods.items():
        is_pkg = path.endswith("__init__.py")
        tree = ast.parse(open(path, encoding="utf-8").read(), path)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
                    pkg = pkg[:len(pkg) - (node.level - 1)]
                    base = ".".join(pkg + ([base] if base else []))
                names = [base] + [f"{base}.{a.name}" for a in node.names]
            else:
                continue
            for n in names:
                if n != PKG and n.startswith(PKG + "."):
                    target = _resolve(n, mods)
                    if target and target != mod:
                        edges.append((mod, target, node.lineno, n))
    return edges


def _cli_subprocesses(path: str) -> list[tuple[int, str]]:
    """Places where a module starts the CLI: ``-m agv_graph_control.cli...`` or the ``agv`` executable."""
    found = []
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read(), path)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and re.fullmatch(rf"{PKG}\.cli(\.\w+)*", node.value):
            found.append((node.lineno, node.value))
        elif isinstance(node, (ast.List, ast.Tuple)) and node.elts and isinstance(node.elts[0], ast.Constant) \
                and node.elts[0].value == "agv":
            found.append((node.lineno, "agv"))
    return sorted(found)


def _rel(path: str) -> str:
    return os.path.relpath(path, REPO).replace(os.sep, "/")


def test_the_declared_order_names_every_module():
    layers = declared_layers()
    mods = _modules()
    missing = sorted(m for m in mods if m != PKG and layer_of(m, layers) is None)
    assert not missing, f"modules in no declared layer (add them to docs/ARCHITECTURE.md): {missing}"


def _violations() -> list[tuple[tuple[str, str], str]]:
    layers = declared_layers()
    rank = {layer: i for i, layer in enumerate(layers)}
    mods = _modules()
    out = []
    for src, dst, line, name in import_edges(mods):
        if src == PKG:
            continue
        a, b = layer_of(src, layers), layer_of(dst, layers)
        if a is None or b is None:  # reported by test_the_declared_order_names_every_module
            continue
        if a != b and rank[b] > rank[a]:
            out.append(((a, dst),
                        f"{_rel(mods[src])}:{line} imports {name} ({b}), above its own layer {a}"))
    cli = rank["cli"]
    for mod, path in mods.items():
        if mod != PKG and layer_of(mod, layers) is not None and rank[layer_of(mod, layers)] < cli:
            for line, what in _cli_subprocesses(path):
                out.append(((_rel(path), f"subprocess: {what}"),
                            f"{_rel(path)}:{line} starts the CLI ({what!r}) from below the cli layer"))
    return out


@pytest.mark.slow
def test_every_import_points_down_the_declared_order():
    """Module-level and function-level imports alike, and no CLI started from below it."""
    found = _violations()
    new = [msg for key, msg in found if key not in PENDING]
    assert not new, "imports against docs/ARCHITECTURE.md's layer order:\n" + "\n".join(new)
    gone = sorted(set(PENDING) - {key for key, _ in found})
    assert not gone, f"fixed, so remove them from PENDING: {gone}"


@pytest.mark.slow
def test_no_module_imports_itself_through_a_circle():
    """No cycle among modules (function-level imports included): Tarjan's strongly connected components."""
    mods = _modules()
    graph = defaultdict(set)
    for src, dst, _, _ in import_edges(mods):
        graph[src].add(dst)
        # Importing pkg.mod runs pkg/__init__ first (unless the importer is inside pkg).
        parent = dst.rpartition(".")[0]
        if parent in mods and parent != PKG and not src.startswith(parent + "."):
            graph[src].add(parent)
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                cycles.append(sorted(comp))

    for v in sorted(mods):
        if v not in index:
            visit(v)
    assert not cycles, f"modules that import each other: {cycles}"


@pytest.mark.parametrize("src, expected", [
    ("import agv_graph_control.cli.run as r\n", ["agv_graph_control.cli.run"]),
    ("def f():\n    from agv_graph_control.nodes import topics\n", ["agv_graph_control.nodes.topics"]),
    ("from ..cli import run\n", ["agv_graph_control.cli", "agv_graph_control.cli.run"]),
])
def test_the_checker_sees_module_and_function_level_and_relative_imports(tmp_path, src, expected):
    """The walk finds every import form (a checker that misses them would pass anything)."""
    mods = {}
    for name, text in (("grammar.m", src), ("cli.__init__", ""), ("cli.run", ""), ("nodes.topics", "")):
        path = tmp_path / f"{name.replace('.', '_')}.py"
        path.write_text(text)
        mods[f"{PKG}.{name.removesuffix('.__init__')}"] = str(path)
    edges = [e for e in import_edges(mods) if e[0] == f"{PKG}.grammar.m"]
    assert sorted(target for _, target, _, _ in edges) == expected
    assert {layer_of(t, ["grammar", "nodes", "cli"]) for _, t, _, _ in edges} <= {"nodes", "cli"}


def test_the_checker_sees_a_cli_subprocess(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("import sys\ncmd = [sys.executable, '-m', 'agv_graph_control.cli.main', 'run']\n"
                    "other = ['agv', 'run']\n")
    assert _cli_subprocesses(str(path)) == [(2, "agv_graph_control.cli.main"), (3, "agv")]

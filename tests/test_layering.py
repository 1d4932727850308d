"""The layers of docs/architecture.md, read off the import graph (``ast``, no import is run).

From the bottom: the run contract (``demval.contract``: NumPy and the standard library only);
the case schema (``demval.case``) and the results file (``demval.results``) on it; the engines
(``refdem``, ``yadebridge``) on those; the resolution of a case (``demval.resolve``, ``lab``,
``sample``, ``shearbox``), which knows no engine; ``demval.engines``, the only module that reaches
the engine drivers; the orchestration (CLI, runs, studies, ``validation``) on top. Inside ``yade``
the runner (``yadebridge/runner/``) has NumPy and the standard library only.

Checked: the forbidden edges below are absent, there is no import cycle, and first-party imports
sit at module level except in the CLI and the engine registry (and refdem's optional compiled
kernels, imported when a compiled pass is asked for, since Numba is optional). Each rule is shown
to fail on a planted edge (tests/planted_source.py, ``layering_*``).
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from planted_source import SOURCE_BUGS, planted_copy

TOP = Path(__file__).resolve().parent.parent
PACKAGES = ("demval", "refdem", "yadebridge", "validation", "bench")
CONTRACT = "demval.contract"
#: code that runs inside ``yade`` (run by path: stdlib, NumPy and YADE's own modules)
RUNNER = ("yadebridge.runner",)
RUNNER_EXTERNAL = ("numpy", "yade", "minieigen")
#: modules that may import first-party code inside functions (what they load is the user's choice)
LAZY_MODULES = ("demval.cli", "demval.engines")
#: targets any module may import inside a function: the optional Numba kernels
LAZY_TARGETS = ("refdem.compiled",)
#: the engine drivers (a run of an engine), reached only through demval.engines (and bench, which times them)
DRIVERS = ("refdem.run", "refdem.runner", "refdem.integrators_rk4", "yadebridge.bridge", "yadebridge.process")
#: the case-to-run layer: it knows no engine
RESOLUTION = ("demval.resolve", "demval.lab", "demval.sample", "demval.shearbox")


def within(name: str, prefixes) -> bool:
    prefixes = (prefixes,) if isinstance(prefixes, str) else prefixes
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def type_checking_nodes(tree) -> set[int]:
    out = set()
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            out.update(id(n) for n in ast.walk(node))
    return out


def imports(root: Path):
    """{module: [(target, lineno, at_module_level)]} over :data:`PACKAGES` under ``root``; a target
    is the imported module (``from a.b import c`` names ``a.b.c`` when that is a module), external
    ones by their dotted name."""
    paths = {module_name(root, p): p for pkg in PACKAGES for p in (root / pkg).rglob("*.py")}
    out = {}
    for mod, path in paths.items():
        tree = ast.parse(path.read_text(), str(path))
        skip = type_checking_nodes(tree)
        top = {id(n) for n in tree.body}
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        found = []
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                found += [(a.name, node.lineno, id(node) in top) for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module != "__future__":
                base = node.module or ""
                if node.level:
                    up = package.split(".")
                    up = up[:len(up) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                for a in node.names:
                    target = f"{base}.{a.name}" if f"{base}.{a.name}" in paths else base
                    found.append((target, node.lineno, id(node) in top))
        out[mod] = found
    return out


def first_party(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def forbidden(mod: str, target: str) -> str | None:
    """Why the edge ``mod -> target`` breaks the layering, or None."""
    if within(mod, CONTRACT) and not within(target, CONTRACT):
        return "the contract imports nothing of ours but itself"
    if within(mod, "demval.case") and not within(target, ("demval.case", CONTRACT)):
        return "the case schema stands on the contract only"
    if mod == "demval.results" and not within(target, CONTRACT):
        return "the results file stands on the contract only"
    if within(mod, ("refdem", "yadebridge")) and within(target, "demval") and not within(target, (CONTRACT, "demval.results")):
        return "an engine imports demval's contract and results file only"
    if within(mod, ("refdem", "yadebridge")) and within(target, "validation"):
        return "an engine knows nothing of validation"
    if within(mod, RESOLUTION) and within(target, ("refdem", "yadebridge", "validation", "demval.engines", "demval.runs")):
        return "the resolution of a case knows no engine and no orchestration"
    if within(mod, ("demval", "validation")) and mod not in ("demval.engines", "demval.cli") and within(target, ("refdem", "yadebridge")):
        return "only demval.engines reaches the engines"
    if mod == "demval.cli" and within(target, "refdem"):
        return "the CLI reaches refdem through demval.engines"
    if within(target, DRIVERS) and not within(mod, ("demval.engines", "bench")) and not within(mod, ("refdem", "yadebridge")):
        return "the engine drivers are reached through demval.engines"
    return None


def external_ok(mod: str, target: str) -> bool:
    """The contract and the runner import the standard library and NumPy only."""
    top = target.split(".")[0]
    allowed = RUNNER_EXTERNAL if within(mod, RUNNER) else ("numpy",)
    return top in sys.stdlib_module_names or top in allowed or (within(mod, CONTRACT) and within(target, CONTRACT))


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def violations(root: Path) -> list[str]:
    """Every break of the layering under ``root`` (empty: the layers hold)."""
    found = imports(root)
    out = []
    graph = {m: set() for m in found}
    for mod, edges in found.items():
        for target, line, at_top in edges:
            where = f"{mod}:{line} -> {target}"
            if first_party(target):
                if target != mod and target in found:
                    graph[mod].add(target)
                why = forbidden(mod, target)
                if why:
                    out.append(f"{where}: {why}")
                if not at_top and mod not in LAZY_MODULES and not within(target, LAZY_TARGETS):
                    out.append(f"{where}: a first-party import inside a function (module level, please)")
            elif (within(mod, CONTRACT) or within(mod, RUNNER)) and not external_ok(mod, target):
                out.append(f"{where}: {'the contract' if within(mod, CONTRACT) else 'the runner'} "
                           "imports the standard library and NumPy only")
    out += [f"import cycle: {' -> '.join(c)}" for c in cycles(graph)]
    return out


def test_the_layers_hold():
    assert violations(TOP) == []


def test_the_import_graph_is_read_whole():
    """The checks see the edges they guard (a reader that sees nothing passes everything)."""
    found = imports(TOP)
    edges = {(m, t) for m, es in found.items() for t, _, _ in es}
    assert ("refdem.run", "refdem.runner") in edges and ("demval.lab", "demval.resolve") in edges
    assert ("refdem.scene", "demval.contract.materials") in edges
    assert any(m == "demval.engines" and t == "refdem.run" and not top for m, es in found.items() for t, _, top in es)
    assert ("yadebridge.runner.measures", "numpy") in edges
    assert any(m.startswith("yadebridge.runner.") and t.startswith("yade.") for m, t in edges)


LAYERING_BUGS = sorted(b for b in SOURCE_BUGS if b.startswith("layering_"))


@pytest.mark.parametrize("bug", LAYERING_BUGS)
def test_a_planted_edge_is_caught(tmp_path, bug):
    copy = planted_copy(bug, tmp_path / "copy")
    found = violations(copy)
    assert found, f"{bug} ({SOURCE_BUGS[bug][2]}) went unnoticed"
    assert all(SOURCE_BUGS[bug][0].removesuffix(".py").replace("/", ".") in v or "cycle" in v for v in found), found

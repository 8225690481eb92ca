"""The package's import graph: no circles, and the layers of DESIGN.md.

Every ``import`` and ``from ... import`` of every module counts, including those inside
functions, so a circle cannot hide in a late import.
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "sphlab"
CORE = {"grid", "neighbors", "physics", "integrate", "kernels", "simd", "boundaries", "steps",
        "geometry"}
OUTPUT = {"io", "analysis", "plotting", "movie", "report"}


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in SRC.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level
                                                       + 1] + ([base] if base else []))
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for t in targets:
                if t in modules and t != name:
                    deps.add(t)
        graph[name] = deps
    # the package's lazy __init__ names modules as strings (PEP 562), not imports
    return graph


def find_cycle(graph):
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for d in sorted(graph[n]):
            if d == n.rsplit(".", 1)[0]:  # a submodule may import its package's __init__
                continue
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                found = visit(d)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_no_import_circle():
    cycle = find_cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def test_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def _top(name):
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


@pytest.mark.parametrize("layer, forbidden", [
    (CORE, {"config", "spec", "load", "plan", "simulation", "runner", "cli", "scenarios"}
     | OUTPUT),
    ({"io", "analysis", "plotting", "movie", "report"}, CORE | {"simulation", "plan"}),
])
def test_layers(layer, forbidden):
    graph = import_graph()
    bad = [(m, d) for m, deps in graph.items() if _top(m) in layer
           for d in deps if _top(d) in forbidden]
    assert not bad, bad


def test_scenarios_import_no_private_config_name():
    for path in (SRC / "scenarios").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sphlab"):
                private = [a.name for a in node.names if a.name.startswith("_")
                           and not (node.module or "").startswith("sphlab.scenarios")]
                assert not private, (path.name, private)

"""The package's layering: each subpackage imports only the ones its docstring allows, and no
module imports itself back through others (a circle), counting the imports made inside
functions too. Read from the source with ``ast``; nothing is imported."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "locust_mjx"
# the subpackages in order; each may import constants and those before it (core and robot sit
# side by side: robot imports core, never the reverse)
ALLOWED = {
    "constants": set(),
    "core": {"constants"},
    "robot": {"constants", "core"},
    "env": {"constants", "core", "robot"},
    "learn": {"constants", "core", "robot", "env"},
    "evaluate": {"constants", "core", "robot", "env", "learn"},
    "run": {"constants", "core", "robot", "env", "learn", "evaluate"},
    "bench": {"constants", "core", "robot", "env", "learn", "evaluate", "run"},
    "export": {"learn"},  # the short command name of learn.export
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """module -> the locust_mjx modules it imports (a name imported from a package counts as
    its submodule where it is one)."""
    modules = {module_name(p): p for p in ROOT.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("locust_mjx"):
                for alias in node.names:
                    sub = f"{node.module}.{alias.name}"
                    deps.add(sub if sub in modules else node.module)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("locust_mjx")}
        graph[name] = deps - {name}
    return graph


def layer(module: str) -> str:
    return module.split(".")[1] if "." in module else ""


def test_every_subpackage_imports_only_the_layers_below_it():
    graph = import_graph()
    assert set(map(layer, graph)) - {""} == set(ALLOWED), "a subpackage is missing from ALLOWED"
    wrong = sorted(f"{m} imports {d}" for m, deps in graph.items() for d in deps
                   if layer(m) and layer(d) != layer(m) and layer(d) not in ALLOWED[layer(m)])
    assert not wrong, "\n".join(wrong)


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt in graph and not state.get(nxt):
                found = visit(nxt, path + [nxt])
                if found:
                    return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if not state.get(start):
            found = visit(start, [start])
            if found:
                return found
    return None


def test_no_module_imports_itself_through_others():
    assert find_circle(import_graph()) is None


@pytest.mark.parametrize("graph, circle", [
    ({"a": {"b"}, "b": {"c"}, "c": {"a"}}, ["a", "b", "c", "a"]),
    ({"a": {"b"}, "b": {"c"}, "c": set()}, None),
])
def test_the_circle_finder_finds_a_planted_circle(graph, circle):
    assert find_circle(graph) == circle

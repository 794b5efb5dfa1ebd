"""The layering docs/architecture.md and the README describe, checked on the tree: every import of a
hapticlog module (at the top of a file or inside a function, so none can dodge the rule) goes to its
own layer or one below it, and no hapticlog modules import each other in a circle."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# top to bottom: a package may import from its own layer and the layers below it
LAYERS = [
    {"cli"},
    {"study"},
    {"viz", "replay"},
    {"train"},
    {"record"},
    {"outputs", "scale"},
    {"dataset", "mcap"},
    {"robots"},
    {"", "errors", "workspace", "episode", "sponges", "limits", "plausibility", "lerobot_version"},
]
LAYER_OF = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The hapticlog modules `path` imports, wherever in the file."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}  # `from hapticlog.x import y` (a module y)
    return {name for name in found if name == "hapticlog" or name.startswith("hapticlog.")}


@functools.cache
def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in (ROOT / "hapticlog").rglob("*.py")}
    return {mod: {m for m in _imports(path) if m in files and m != mod} for mod, path in files.items()}


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1].removesuffix(".py") if len(parts) > 1 else ""


def test_every_package_has_a_layer():
    assert {_package(m) for m in _graph()} <= set(LAYER_OF)


def _upward(graph: dict[str, set[str]]) -> list[str]:
    return [
        f"{mod} -> {dep}"
        for mod, deps in graph.items()
        for dep in deps
        if LAYER_OF[_package(dep)] < LAYER_OF[_package(mod)]
    ]


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components: each of more than one module is a cycle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_imports_run_down_the_layers():
    assert _upward(_graph()) == []


def test_no_modules_import_each_other_in_a_circle():
    assert _cycles(_graph()) == []


def test_the_checks_find_an_upward_import_and_a_cycle(tmp_path):
    """The rules can fail: a robot importing the recorder inside a function is upward, and three
    modules importing round in a circle are one cycle."""
    a = tmp_path / "a.py"
    a.write_text("def f():\n    from hapticlog.record.exploration import explore\n")
    assert _imports(a) == {"hapticlog.record.exploration", "hapticlog.record.exploration.explore"}
    assert _upward({"hapticlog.robots.x": {"hapticlog.record.exploration"}}) == [
        "hapticlog.robots.x -> hapticlog.record.exploration"
    ]
    ring = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(ring) == [["a", "b", "c"]]

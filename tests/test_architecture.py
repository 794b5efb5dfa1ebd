"""The layering docs/architecture.md and the README describe, checked on the tree: every import of a
hapticlog module (at the top of a file or inside a function, so none can dodge the rule) goes to its
own layer or one below it, and no hapticlog modules import each other in a circle; nor do the
modules of the LeRobot plugin packages beside it (policies/*/src/*, plugins/*/src/*), relative
imports and imports inside functions included."""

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
    {"", "errors", "log", "workspace", "episode", "sponges", "limits", "plausibility", "lerobot_version"},
]
LAYER_OF = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, roots: tuple[str, ...] = ("hapticlog",), package: str = "") -> set[str]:
    """The modules under `roots` that `path` imports, wherever in the file; relative imports
    (`from .x import y`) resolved against `package`, the package `path`'s module is in."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and (node.level == 0 or package):
            base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
            module = ".".join([*base, *([node.module] if node.module else [])])
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names}  # `from hapticlog.x import y` (a module y)
    return {name for name in found if any(name == r or name.startswith(f"{r}.") for r in roots)}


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


# The two studies, each a sub-package of study/; what both use sits directly in study/.
STUDIES = ("hapticlog.study.registered", "hapticlog.study.previous")


def _between_studies(graph: dict[str, set[str]]) -> list[str]:
    def study_of(module: str) -> str | None:
        return next((s for s in STUDIES if module == s or module.startswith(f"{s}.")), None)

    return [
        f"{mod} -> {dep}"
        for mod, deps in graph.items()
        for dep in deps
        if study_of(mod) and study_of(dep) and study_of(mod) != study_of(dep)
    ]


def test_the_two_studies_do_not_import_each_other():
    graph = _graph()
    assert {s for s in STUDIES if any(m.startswith(f"{s}.") for m in graph)} == set(STUDIES)  # both are seen
    assert _between_studies(graph) == []


# The LeRobot plugin packages beside hapticlog, each its own distribution with a src layout.
PLUGIN_PACKAGES = tuple(
    sorted(p for p in [*ROOT.glob("policies/*/src/*"), *ROOT.glob("plugins/*/src/*")] if (p / "__init__.py").is_file())
)


def _package_graph(package_dirs: tuple[Path, ...]) -> dict[str, set[str]]:
    """module -> the modules of these packages it imports (absolute or relative, anywhere in it)."""
    files: dict[str, tuple[Path, str]] = {}
    for top in package_dirs:
        for path in top.rglob("*.py"):
            parts = path.relative_to(top.parent).with_suffix("").parts
            module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            files[module] = (path, module if parts[-1] == "__init__" else module.rpartition(".")[0])
    roots = tuple(sorted({top.name for top in package_dirs}))
    return {
        mod: {m for m in _imports(path, roots, package) if m in files and m != mod}
        for mod, (path, package) in files.items()
    }


@functools.cache
def _plugin_graph() -> dict[str, set[str]]:
    """The plugin packages' modules and hapticlog's, in one graph: a circle through both counts too."""
    return _package_graph((ROOT / "hapticlog", *PLUGIN_PACKAGES))


def test_the_plugin_packages_and_their_relative_imports_are_seen():
    graph = _plugin_graph()
    assert {m.split(".")[0] for m in graph} >= {
        "hapticlog",
        "lerobot_policy_haptic_lfd",
        "lerobot_robot_hapticlog",
        "lerobot_teleoperator_hapticlog",
    }
    policy = "lerobot_policy_haptic_lfd"
    assert f"{policy}.configuration_haptic_lfd" in graph[f"{policy}.modeling_haptic_lfd"]  # `from .configuration...`
    assert f"{policy}.processor_haptic_lfd" in graph["hapticlog.train.checkpoints"]  # hapticlog into a plugin
    assert graph["hapticlog.record.recorder"] == _graph()["hapticlog.record.recorder"] != set()  # as its own check


def test_no_plugin_modules_import_each_other_in_a_circle():
    assert _cycles(_plugin_graph()) == []


def test_the_plugin_check_finds_a_cycle_through_an_import_inside_a_function(tmp_path):
    """As the policy's modeling and checkpoint modules once did: one imports the other at the top,
    the other imports it back inside a function; relative imports both."""
    pkg = tmp_path / "src" / "pkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .modeling import Policy\n")
    (pkg / "modeling.py").write_text("from .checkpoint import read\n\nclass Policy: ...\n")
    (pkg / "checkpoint.py").write_text("def read():\n    from .modeling import Policy\n    return Policy\n")
    (pkg / "leaf.py").write_text("from pkg import checkpoint\n")
    graph = _package_graph((pkg,))
    assert graph == {
        "pkg": {"pkg.modeling"},
        "pkg.modeling": {"pkg.checkpoint"},
        "pkg.checkpoint": {"pkg.modeling"},
        "pkg.leaf": {"pkg", "pkg.checkpoint"},
    }
    assert _cycles(graph) == [["pkg.checkpoint", "pkg.modeling"]]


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
    shared = "hapticlog.study.config"
    studies = {
        "hapticlog.study.previous.x": {shared, "hapticlog.study.registered.y"},
        "hapticlog.study.registered.y": {shared},
    }
    assert _between_studies(studies) == ["hapticlog.study.previous.x -> hapticlog.study.registered.y"]

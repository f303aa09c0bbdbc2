"""The package's layers (docs/escp.md, "The module map"): each module imports only its own layer
and the ones below it, so that data and dependencies flow one way and a reader knows where a
change belongs. Imports inside functions count; those under `if TYPE_CHECKING:` do not. And no
two modules import each other, for types either."""

import ast
from pathlib import Path

import pytest

import escp

# bottom to top; a module of a layer may import its own layer and those listed before it
LAYERS = (
    "errors",
    "envs",
    "core",
    "objectives",
    "learner",
    "records",
    "evaluation",
    "training",
    "algos",
    "runs",
    "report",
    "plugins",
    "bench",
    "cli",
    "__init__",  # `import escp`: the public names
)
PACKAGE = Path(escp.__file__).parent


def _layer(module: str) -> str:
    """'escp.core.nets' -> 'core'; 'escp' -> '__init__'."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text())
    type_only = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)
        for n in ast.walk(node)
    }
    found = []
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "escp"]
        elif isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "escp":
            if node.module == "escp":  # `from escp import envs`: the named submodules
                found += [(node.lineno, f"escp.{a.name}") for a in node.names]
            else:
                found.append((node.lineno, node.module))
    return found


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(("escp", *parts[: -1 if parts[-1] == "__init__" else None]))


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_belongs_to_a_layer():
    layers = {_layer(_module_name(p)) for p in _modules()}
    assert layers <= set(LAYERS), f"a layer docs/escp.md does not place: {layers - set(LAYERS)}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_module_imports_only_its_own_layer_and_those_below(path):
    own = _layer(_module_name(path))
    upward = [
        f"line {line}: {module}"
        for line, module in _imports(path)
        if LAYERS.index(_layer(module)) > LAYERS.index(own)
    ]
    assert not upward, f"{own} imports a layer above it: {upward}"


def test_the_check_sees_an_upward_import(tmp_path):
    """The test above can fail: a core module that reaches the registry is caught."""
    module = tmp_path / "nets.py"
    module.write_text("from escp.algos import ALGOS\n\ndef f():\n    from escp.runs import train\n")
    assert [m for _, m in _imports(module)] == ["escp.algos", "escp.runs"]
    assert all(LAYERS.index(_layer(m)) > LAYERS.index("core") for _, m in _imports(module))


def _edges(path: Path, modules: set[str]) -> set[str]:
    """The package's modules that `path` imports, those under TYPE_CHECKING included (`from
    escp.envs import params` names the module escp.envs.params, where it is one)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module in modules:
            named = {f"{node.module}.{a.name}" for a in node.names}
            found |= named & modules
            if named - modules:  # a name of the package's __init__ itself
                found.add(node.module)
    return found


def _circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Each circle of imports, found by a depth-first walk (a path back to a module on it)."""
    circles, done = [], set()

    def walk(module: str, path: list[str]) -> None:
        for target in sorted(graph.get(module, ())):
            if target in path:
                circles.append([*path[path.index(target) :], target])
            elif target not in done:
                walk(target, [*path, target])
        done.add(module)

    for module in sorted(graph):
        if module not in done:
            walk(module, [module])
    return circles


def test_no_two_modules_import_each_other_even_for_types():
    """A circle of imports, even one under TYPE_CHECKING, means two files that only make sense
    together: each knows the other by a Protocol of its own instead (loop.py's `Record`,
    callbacks.py's `Loop`, runs/folder.py's `Seat`). A package's `__init__` gathering its
    modules' names is not a circle unless one of them imports it back."""
    modules = {_module_name(p): p for p in _modules()}
    graph = {name: _edges(path, set(modules)) - {name} for name, path in modules.items()}
    assert _circles(graph) == []


def test_the_circle_check_sees_a_circle(tmp_path):
    module = tmp_path / "loop.py"
    module.write_text(
        "from typing import TYPE_CHECKING\n"
        "from escp.envs import suites, make\n"
        "if TYPE_CHECKING:\n    from escp.training.callbacks import Loop\n"
        "def f():\n    import escp.core.nets\n"
    )
    modules = {"escp.envs", "escp.envs.suites", "escp.training.callbacks", "escp.core.nets"}
    assert _edges(module, modules) == modules  # for types and inside functions too
    graph = {"escp.a": {"escp.b"}, "escp.b": {"escp.c"}, "escp.c": {"escp.a"}, "escp.d": set()}
    assert _circles(graph) == [["escp.a", "escp.b", "escp.c", "escp.a"]]
    assert _circles({"escp.a": {"escp.b"}, "escp.b": set()}) == []

"""The package's layers (docs/escp.md, "The module map"): each module imports only its own layer
and the ones below it, so that data and dependencies flow one way and a reader knows where a
change belongs. Imports inside functions count; those under `if TYPE_CHECKING:` do not."""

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


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_belongs_to_a_layer():
    layers = {
        _layer(".".join(("escp", *p.relative_to(PACKAGE).with_suffix("").parts)))
        for p in _modules()
    }
    assert layers <= set(LAYERS), f"a layer docs/escp.md does not place: {layers - set(LAYERS)}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_module_imports_only_its_own_layer_and_those_below(path):
    own = _layer(".".join(("escp", *path.relative_to(PACKAGE).with_suffix("").parts)))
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

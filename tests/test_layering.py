"""Import rules the layer contract (`lint-imports`, run by `make lint`) cannot see by itself.

The contract in pyproject.toml reads `import` statements. Two habits would slip past it: importing
another module's private names, and loading a package module by a string, which hides the
dependency from the graph. Both are checked here on the source tree, statement by statement.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli"

# Known exceptions, each to be dropped when the code it names is restructured.
PRIVATE_IMPORTS_PENDING = {
    ("retarget/safety.py", "dexemg_cli.retarget.solver", "_QP"),
    ("teleop/export.py", "dexemg_cli.model.inference", "_context_for"),
}
# String imports of the package's own modules. The device registry loads one module per source
# scheme on demand and the CLI discovers its command modules; both stay inside their package.
STRING_IMPORTS_ALLOWED = {"devices/registry.py", "cli.py"}
STRING_IMPORTS_PENDING = {
    ("teleop/outputs.py", "dexemg_cli.sim.robot"),  # teleop must not depend on sim
    ("teleop/runner.py", "dexemg_cli.retarget.safety"),
}


def test_every_top_level_module_has_a_layer() -> None:
    """A new package or module outside the layer list would escape the contract."""
    config = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    listed = {name.strip().removeprefix("dexemg_cli.") for layer in layers
              for name in layer.replace(":", "|").split("|")}
    present = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    present |= {p.name for p in SRC.iterdir() if (p / "__init__.py").exists()}
    assert present - listed == set()


def _modules() -> list[tuple[str, ast.Module]]:
    return [(p.relative_to(SRC).as_posix(), ast.parse(p.read_text(), str(p)))
            for p in sorted(SRC.rglob("*.py"))]


def _module_name(rel: str) -> str:
    parts = rel.removesuffix(".py").split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["dexemg_cli", *parts])


def private_imports(rel: str, tree: ast.Module) -> set[tuple[str, str, str]]:
    """(file, module, name) for each `from dexemg_cli.X import _name` of another module."""
    own = _module_name(rel)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("dexemg_cli"):
            for alias in node.names:
                private = alias.name.startswith("_") and not alias.name.startswith("__")
                if private and node.module != own:
                    found.add((rel, node.module, alias.name))
    return found


def string_imports(rel: str, tree: ast.Module) -> set[tuple[str, str]]:
    """(file, module) for each `import_module("dexemg_cli…")` / `__import__("dexemg_cli…")`."""
    found = set()
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and node.args):
            continue
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
        arg = node.args[0]
        if (name in ("import_module", "__import__") and isinstance(arg, ast.Constant)
                and isinstance(arg.value, str) and arg.value.startswith("dexemg_cli")):
            found.add((rel, arg.value))
    return found


def test_no_module_imports_another_modules_private_names() -> None:
    found = set().union(*(private_imports(rel, tree) for rel, tree in _modules()))
    assert found - PRIVATE_IMPORTS_PENDING == set()


def test_no_string_imports_hide_a_dependency() -> None:
    found = set().union(*(string_imports(rel, tree) for rel, tree in _modules()
                          if rel not in STRING_IMPORTS_ALLOWED))
    assert found - STRING_IMPORTS_PENDING == set()


@pytest.mark.parametrize("source, expected", [
    ("from dexemg_cli.retarget.solver import _QP, Retargeter\n",
     {("a/b.py", "dexemg_cli.retarget.solver", "_QP")}),
    ("from dexemg_cli import __version__\n", set()),
    ("from dexemg_cli.a.b import _own\n", set()),  # a module's own names (a/b.py is a.b)
])
def test_private_import_check_sees_private_names(source: str, expected: set) -> None:
    assert private_imports("a/b.py", ast.parse(source)) == expected


def test_string_import_check_sees_importlib_calls() -> None:
    source = ("import importlib\nm = importlib.import_module('dexemg_cli.sim.robot')\n"
              "n = importlib.import_module('json')\n")
    assert string_imports("x.py", ast.parse(source)) == {("x.py", "dexemg_cli.sim.robot")}

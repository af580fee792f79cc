"""Import rules, one enforcer per rule, each with an exact allowlist.

The contract in pyproject.toml (`lint-imports`, run by `make lint`) reads `import` statements.
Loading a module by a string (`importlib.import_module("dexemg_cli…")`, `__import__`, a module
name kept in a table) hides the dependency from it, and so does importing another module's
private names. So each rule is checked here on the source tree as well, statement by statement,
with string imports counted as imports:

1. layers: a module imports only its own package and the layers below it (siblings of one layer
   not each other), in pyproject.toml's order;
2. terminal libraries: library packages never import typer or rich;
3. private names: no `from dexemg_cli.X import _name` of another module;
4. dynamic imports: every `import_module` / `__import__` call is one of the few listed.

Each allowlist must match what is found exactly: a new exception fails, and so does a listed
one that the code no longer has (so the list cannot grow stale and hide a new one).
"""

from __future__ import annotations

import ast
import functools
import re
import tomllib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli"
CONFIG = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text())["tool"]["importlinter"]

# 1. (file, module) imports against the layer order. hands/imported.py reads wave22's shipped
# retargeting configs as package data of `retarget` (importlib.resources), a hands → retarget
# dependency the contract cannot see; to go when those configs move below hands.
LAYER_EXCEPTIONS = {("hands/imported.py", "dexemg_cli.retarget.configs")}
# 2. (file, library): the live teleop panel is a terminal view beside the loop it watches.
TERMINAL_EXCEPTIONS = {("teleop/panel.py", "rich")}
# 3. (file, module, name)
PRIVATE_IMPORTS_ALLOWED: set[tuple[str, str, str]] = set()
# 4. (file, the call's argument as written): the device registry loads one module per source
# scheme on demand (its table is checked by rule 1), the CLI discovers its command modules,
# `lazy.py` resolves package re-exports, and the CLI finds click beside typer.
DYNAMIC_IMPORTS_ALLOWED = {
    ("cli.py", "'click'"),
    ("cli.py", "f'{commands.__name__}.{_name}'"),
    ("devices/registry.py", "module_name"),
    ("lazy.py", "f'{package}.{table[name]}'"),
}

_MODULE_NAME = re.compile(r"dexemg_cli(\.\w+)+(:\w+)?")


def layers() -> list[set[str]]:
    """The layer contract, top to bottom, as sets of top-level names (`sim`, `cli`, …)."""
    contract = next(c for c in CONFIG["contracts"] if c["type"] == "layers")["layers"]
    return [{n.strip().removeprefix("dexemg_cli.") for n in layer.split("|")}
            for layer in contract]


LAYERS = layers()
LAYER_OF = {name: i for i, layer in enumerate(LAYERS) for name in layer}


def test_every_top_level_module_has_a_layer() -> None:
    """A new package or module outside the layer list would escape the contract."""
    present = {p.stem for p in SRC.glob("*.py") if p.stem != "__init__"}
    present |= {p.name for p in SRC.iterdir() if (p / "__init__.py").exists()}
    assert present - set(LAYER_OF) == set()


@functools.cache
def _modules() -> tuple[tuple[str, ast.Module], ...]:
    """Every source file, parsed once for the whole module (the trees are only read)."""
    return tuple((p.relative_to(SRC).as_posix(), ast.parse(p.read_text(), str(p)))
            for p in sorted(SRC.rglob("*.py")))


def _module_name(rel: str) -> str:
    parts = rel.removesuffix(".py").split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(["dexemg_cli", *parts])


def _top(module: str) -> str:
    """`dexemg_cli.sim.robot` → `sim`; the root package itself → `dexemg_cli`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def _absolute(rel: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    package = _module_name(rel).split(".")
    if not rel.endswith("__init__.py"):
        package = package[:-1]
    base = package[:len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _is_dynamic_import(node: ast.AST) -> bool:
    if not (isinstance(node, ast.Call) and node.args):
        return False
    func = node.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
    return name in ("import_module", "__import__")


def imports(rel: str, tree: ast.Module) -> set[tuple[str, str]]:
    """(file, module) for every module a file depends on: `import` and `from … import`
    statements anywhere (functions and TYPE_CHECKING blocks included; `from dexemg_cli import
    sim` is `dexemg_cli.sim`), relative imports resolved, and every string that names a module
    (`"dexemg_cli.sim.robot"`, `"dexemg_cli.devices.lsl:open_lsl"`), which is how a string
    import names its target. An import_module/__import__ of a constant adds its argument."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {(rel, a.name) for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            module = _absolute(rel, node)
            found.add((rel, module))
            if module == "dexemg_cli":
                found |= {(rel, f"dexemg_cli.{a.name}") for a in node.names
                          if (SRC / a.name).is_dir() or (SRC / f"{a.name}.py").is_file()}
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and _MODULE_NAME.fullmatch(node.value):
            found.add((rel, node.value.split(":")[0]))
        elif _is_dynamic_import(node):
            arg = node.args[0]  # type: ignore[attr-defined]
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                found.add((rel, arg.value))
    return found


def layer_violations(rel: str, tree: ast.Module) -> set[tuple[str, str]]:
    """(file, module) for each import of the package that points up or sideways."""
    own = _top(_module_name(rel))
    out = set()
    for _, module in imports(rel, tree):
        if not module.startswith("dexemg_cli."):
            continue
        target = _top(module)
        if target == own or own == "dexemg_cli":
            continue
        if LAYER_OF[own] >= LAYER_OF.get(target, -1):
            out.add((rel, module))
    return out


def terminal_imports(rel: str, tree: ast.Module) -> set[tuple[str, str]]:
    """(file, library) for each import of typer or rich from a library package."""
    contract = next(c for c in CONFIG["contracts"] if c["type"] == "forbidden")
    library = {m.removeprefix("dexemg_cli.") for m in contract["source_modules"]}
    forbidden = set(contract["forbidden_modules"])
    if _top(_module_name(rel)) not in library:
        return set()
    return {(rel, module.split(".")[0]) for _, module in imports(rel, tree)
            if module.split(".")[0] in forbidden}


def private_imports(rel: str, tree: ast.Module) -> set[tuple[str, str, str]]:
    """(file, module, name) for each `from dexemg_cli.X import _name` of another module."""
    own = _module_name(rel)
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            module = _absolute(rel, node)
            if not module.startswith("dexemg_cli") or module == own:
                continue
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    found.add((rel, module, alias.name))
    return found


def dynamic_imports(rel: str, tree: ast.Module) -> set[tuple[str, str]]:
    """(file, argument as written) for each import_module / __import__ call."""
    return {(rel, ast.unparse(node.args[0])) for node in ast.walk(tree)  # type: ignore[attr-defined]
            if _is_dynamic_import(node)}


@functools.cache
def _all(check) -> frozenset:
    """`check` over every source file (each check is a pure function of the file's tree)."""
    return frozenset().union(*(check(rel, tree) for rel, tree in _modules()))


def test_imports_follow_the_layers() -> None:
    assert _all(layer_violations) == LAYER_EXCEPTIONS


def test_library_packages_do_not_talk_to_the_terminal() -> None:
    assert _all(terminal_imports) == TERMINAL_EXCEPTIONS
    contract = next(c for c in CONFIG["contracts"] if c["type"] == "forbidden")
    ignored = {tuple(s.split(" -> ")) for s in contract.get("ignored_imports", [])}
    assert ignored == {(_module_name(f), lib) for f, lib in TERMINAL_EXCEPTIONS}


def test_no_module_imports_another_modules_private_names() -> None:
    assert _all(private_imports) == PRIVATE_IMPORTS_ALLOWED


def test_dynamic_imports_are_the_listed_ones() -> None:
    assert _all(dynamic_imports) == DYNAMIC_IMPORTS_ALLOWED


# ------------------------------------------------- each enforcer sees what it is there for
TELEOP_TO_SIM = [
    "import dexemg_cli.sim.robot\n",
    "from dexemg_cli.sim.robot import SimRobot\n",
    "from dexemg_cli.sim import robot\n",
    "from dexemg_cli import sim\n",
    "from ..sim import robot\n",
    "def f():\n    from dexemg_cli.sim.robot import SimRobot\n",
    "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import dexemg_cli.sim\n",
    "import importlib\nrobot = importlib.import_module('dexemg_cli.sim.robot')\n",
    "robot = __import__('dexemg_cli.sim.robot')\n",
    "from importlib import import_module as load\nrobot = load('dexemg_cli.sim.robot')\n",
    "TARGETS = {'sim': 'dexemg_cli.sim.robot:SimRobot'}\n",
]


@pytest.mark.parametrize("source", TELEOP_TO_SIM)
def test_an_injected_teleop_to_sim_import_fails_the_layer_rule(source: str) -> None:
    found = _all(layer_violations) | layer_violations("teleop/injected.py", ast.parse(source))
    assert found != LAYER_EXCEPTIONS
    assert {f for f, _ in found - LAYER_EXCEPTIONS} == {"teleop/injected.py"}


@pytest.mark.parametrize("rel, source", [
    ("sim/x.py", "import dexemg_cli.teleop.loop\n"),  # down: allowed
    ("teleop/x.py", "from dexemg_cli.teleop import safety\n"),  # own package
    ("teleop/x.py", "from . import safety\n"),
    ("teleop/x.py", "NOTE = 'see dexemg_cli.sim.robot for an output'\n"),  # prose, not a name
])
def test_the_layer_rule_lets_downward_imports_through(rel: str, source: str) -> None:
    assert layer_violations(rel, ast.parse(source)) == set()


def test_retarget_and_devices_are_siblings_not_each_others() -> None:
    tree = ast.parse("import dexemg_cli.devices.base\n")
    assert layer_violations("retarget/x.py", tree) == {("retarget/x.py", "dexemg_cli.devices.base")}


@pytest.mark.parametrize("source", [
    "import rich\n", "from rich.table import Table\n", "import typer\n",
    "import importlib\nimportlib.import_module('rich.console')\n",
])
def test_the_terminal_rule_sees_typer_and_rich(source: str) -> None:
    assert terminal_imports("evaluate/x.py", ast.parse(source)) != set()
    assert terminal_imports("commands/x.py", ast.parse(source)) == set()


@pytest.mark.parametrize("source, expected", [
    ("from dexemg_cli.retarget.solver import _QP, Retargeter\n",
     {("a/b.py", "dexemg_cli.retarget.solver", "_QP")}),
    ("from ..retarget.solver import _QP\n", {("a/b.py", "dexemg_cli.retarget.solver", "_QP")}),
    ("from dexemg_cli import __version__\n", set()),
    ("from dexemg_cli.a.b import _own\n", set()),  # a module's own names (a/b.py is a.b)
])
def test_private_import_check_sees_private_names(source: str, expected: set) -> None:
    assert private_imports("a/b.py", ast.parse(source)) == expected


def test_an_injected_dynamic_import_is_not_on_the_list() -> None:
    source = ("import importlib\nname = 'sim'\n"
              "m = importlib.import_module('dexemg_cli.' + name + '.robot')\n")
    assert dynamic_imports("teleop/x.py", ast.parse(source)) == {
        ("teleop/x.py", "'dexemg_cli.' + name + '.robot'")}

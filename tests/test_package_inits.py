"""One `__init__.py` style for every package.

A package's `__init__.py` is its docstring (what the package holds, which module to import for
what) and, where it offers names at package level, `__all__` listing exactly those names,
imported from the package's own modules: eagerly, or through `dexemg_cli.lazy.lazy_exports`
where importing them would load a heavy library (torch, the MCAP writer) that the package's
light users must not pay for. Nothing else: no hand-written `__getattr__`, no logic. The one
exception is `sim`, which must choose MuJoCo's OpenGL backend before any module imports mujoco.
"""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli"
PACKAGES = sorted(p.parent for p in SRC.rglob("__init__.py"))
LOGIC_ALLOWED = {"sim"}  # the OpenGL backend choice, before mujoco is first imported


def _rel(package: Path) -> str:
    return package.relative_to(SRC.parent).as_posix()


def _is_type_checking(node: ast.stmt) -> bool:
    return isinstance(node, ast.If) and isinstance(node.test, ast.Name) \
        and node.test.id == "TYPE_CHECKING"


def init_style(package: str, tree: ast.Module) -> tuple[list[str], set[str], set[str], set[str]]:
    """(faults, eager names, lazy names, TYPE_CHECKING names) of one package `__init__`."""
    faults: list[str] = []
    eager: set[str] = set()
    lazy: set[str] = set()
    typed: set[str] = set()
    all_names: list[str] | None = None
    body = tree.body
    if not (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)):
        faults.append("no docstring")
    for node in body[1:]:
        if isinstance(node, ast.ImportFrom) and node.module in ("__future__", "typing",
                                                                 "dexemg_cli.lazy"):
            continue
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(package + "."):
            eager |= {a.asname or a.name for a in node.names}
        elif _is_type_checking(node):
            for sub in node.body:  # type: ignore[attr-defined]
                if isinstance(sub, ast.ImportFrom) and (sub.module or "").startswith(package):
                    typed |= {a.asname or a.name for a in sub.names}
                else:
                    faults.append(f"line {sub.lineno}: only imports under TYPE_CHECKING")
        elif isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] \
                == ["__all__"]:
            all_names = list(ast.literal_eval(node.value))
        elif isinstance(node, ast.Assign) and isinstance(node.value, ast.Call) \
                and getattr(node.value.func, "id", "") == "lazy_exports":
            lazy |= set(ast.literal_eval(node.value.args[1]))
        elif isinstance(node, ast.Assign) and [getattr(t, "id", None) for t in node.targets] \
                == ["__version__"] and package == "dexemg_cli":
            continue
        else:
            faults.append(f"line {node.lineno}: {type(node).__name__} in a package __init__")
    exported = eager | lazy
    if exported and all_names is None:
        faults.append("re-exports without __all__")
    if all_names is not None and set(all_names) != exported:
        faults.append(f"__all__ differs from the re-exports: {sorted(set(all_names) ^ exported)}")
    if lazy - typed:
        faults.append(f"lazy names the type checker cannot see: {sorted(lazy - typed)}")
    return faults, eager, lazy, typed


@pytest.mark.parametrize("package", PACKAGES, ids=_rel)
def test_package_init_follows_the_one_style(package: Path) -> None:
    name = ".".join(package.relative_to(SRC.parent).parts)
    tree = ast.parse((package / "__init__.py").read_text())
    faults, *_ = init_style(name, tree)
    if package.name in LOGIC_ALLOWED:
        faults = [f for f in faults if "in a package __init__" not in f]
    assert faults == []


@pytest.mark.parametrize("package", PACKAGES, ids=_rel)
def test_every_exported_name_resolves(package: Path) -> None:
    module = importlib.import_module(".".join(package.relative_to(SRC.parent).parts))
    for name in getattr(module, "__all__", []):
        assert getattr(module, name) is not None, name
        assert name in dir(module), name


@pytest.mark.parametrize("source, fault", [
    ('"""Doc."""\ndef __getattr__(name):\n    raise AttributeError(name)\n', "FunctionDef"),
    ('"""Doc."""\nfrom dexemg_cli.pkg.mod import A, B\n__all__ = ["A"]\n', "__all__ differs"),
    ('"""Doc."""\nfrom dexemg_cli.pkg.mod import A\n', "without __all__"),
    ("from dexemg_cli.pkg.mod import A\n__all__ = ['A']\n", "no docstring"),
    ('"""Doc."""\n__all__ = ["A"]\n__getattr__, __dir__ = lazy_exports(__name__, {"A": "mod"})\n',
     "cannot see"),
])
def test_the_style_check_sees_each_fault(source: str, fault: str) -> None:
    faults, *_ = init_style("dexemg_cli.pkg", ast.parse(source))
    assert any(fault in f for f in faults), faults


def test_lazy_packages_load_nothing_heavy_on_import() -> None:
    """The reason the lazy re-exports exist: `import dexemg_cli.model` loads no torch, and
    `import dexemg_cli.session` no writer, until a lazy name is used."""
    watched = "('torch', 'dexemg_cli.session.writer')"
    probe = "\n".join([
        "import json, sys",
        "import dexemg_cli.model, dexemg_cli.session",
        f"before = sorted(m for m in {watched} if m in sys.modules)",
        "from dexemg_cli.session import SessionWriter",
        "from dexemg_cli.model import ModelConfig",
        f"after = sorted(m for m in {watched} if m in sys.modules)",
        "print(json.dumps([before, after, SessionWriter.__module__, ModelConfig.__module__]))",
    ])
    env_path = str(SRC.parent)
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, env={"PYTHONPATH": env_path, "PATH": "/usr/bin:/bin"})
    before, after, writer_module, config_module = json.loads(out.stdout.strip().splitlines()[-1])
    assert before == []
    assert "dexemg_cli.session.writer" in after
    assert writer_module == "dexemg_cli.session.writer"
    assert config_module == "dexemg_cli.model.config"

"""docs/architecture.md against the code, so the map cannot drift from the territory.

Every file it names exists (and every `file.py:name` names something defined there), its layer
table lists the layers of the import contract in pyproject.toml in the same order, and its
contract table lists exactly the `typing.Protocol` classes of the package, each where it is
defined.
"""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "dexemg_cli"
DOC = ROOT / "docs" / "architecture.md"
REPO_FOLDERS = ("tests/", "benchmarks/", "docs/", "src/")
PATH = re.compile(r"^[A-Za-z_][\w.-]*(/[\w.-]+)*\.(py|json|toml|md)(:[A-Za-z_]\w*)?$")


def _code_spans(text: str) -> list[str]:
    return re.findall(r"`([^`\n]+)`", text)


def named_paths(text: str) -> set[str]:
    """The repository files a text names in code spans: a path with a folder, or a .py file
    (a bare `metrics.json` is an output's name, not a file of the repository)."""
    found = set()
    for span in _code_spans(text):
        word = span.split()[0]
        if PATH.match(word) and ("/" in word or word.split(":")[0].endswith(".py")):
            found.add(word)
    return found


def resolve(name: str) -> Path:
    """A path under tests/, benchmarks/, docs/ or src/ is the repository's; any other is the
    package's (`teleop/loop.py` is src/dexemg_cli/teleop/loop.py)."""
    path = name.split(":")[0]
    return ROOT / path if path.startswith(REPO_FOLDERS) else SRC / path


def defines(path: Path, name: str) -> bool:
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) \
                and node.name == name:
            return True
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, ast.AnnAssign) else [])
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return True
    return False


def _table(text: str, header_start: str) -> list[list[str]]:
    """The rows (cells, `\\|` kept inside a cell) of the markdown table whose header begins
    with `header_start`."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(header_start))
    rows = []
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", ln.strip().strip("|"))
        rows.append([c.strip() for c in cells])
    return rows


def protocols() -> dict[str, str]:
    """Protocol class name → the file (relative to the package) that defines it."""
    found = {}
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and any(
                    getattr(b, "id", getattr(b, "attr", None)) == "Protocol" for b in node.bases):
                found[node.name] = path.relative_to(SRC).as_posix()
    return found


def test_every_file_the_doc_names_exists() -> None:
    text = DOC.read_text()
    names = named_paths(text)
    assert len(names) > 20  # the doc names its files in code spans; a parse that found none
    missing = sorted(n for n in names if not resolve(n).is_file())
    assert missing == []
    undefined = sorted(n for n in names if ":" in n and not defines(resolve(n), n.split(":")[1]))
    assert undefined == []


def test_the_layer_table_is_the_import_contract() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = next(c for c in config["contracts"] if c["type"] == "layers")["layers"]
    contract = [sorted(n.strip().removeprefix("dexemg_cli.") for n in layer.split("|"))
                for layer in layers]
    rows = _table(DOC.read_text(), "| layer (top to bottom) |")
    documented = [sorted(re.findall(r"`([\w.]+)`", row[1])) for row in rows]
    assert documented == contract


def test_the_contract_table_lists_every_protocol_where_it_lives() -> None:
    rows = _table(DOC.read_text(), "| protocol | where |")
    documented = {row[0].strip("`"): row[1].strip("`") for row in rows}
    assert documented == protocols()
    assert len(documented) >= 13


@pytest.mark.parametrize("text, expected", [
    ("see `teleop/loop.py` and `sim/bench.py:play`, not `metrics.json`",
     {"teleop/loop.py", "sim/bench.py:play"}),
    ("`benchmarks/cli/cli_startup.py --runs 15` and `io_utils.py`",
     {"benchmarks/cli/cli_startup.py", "io_utils.py"}),
])
def test_named_paths_finds_files_in_code_spans(text: str, expected: set[str]) -> None:
    assert named_paths(text) == expected


def test_a_wrong_name_is_caught(tmp_path: Path) -> None:
    assert not resolve("teleop/no_such_module.py").is_file()
    assert not defines(SRC / "sim" / "bench.py", "no_such_function")
    assert defines(SRC / "sim" / "bench.py", "play")

"""Start-up cost of the CLI: building the app and printing help loads no heavy library.

Each check runs in a fresh interpreter, since this test process has long since imported them.
Wall-clock figures live in benchmarks/cli/cli_startup.py; here only which modules get loaded.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("torch", "matplotlib", "pinocchio", "mujoco", "coal", "osqp", "h5py", "pylsl", "bleak",
         "scipy", "viser")

_PROBE = """
import json, sys
import typer
from typer.testing import CliRunner
import dexemg_cli.cli as cli

group = typer.main.get_command(cli.app)
runner = CliRunner()
outputs = []
for argv in json.loads(sys.argv[1]):
    result = runner.invoke(cli.app, argv)
    outputs.append([argv, result.exit_code, result.output[-300:]])
heavy = sorted({m.split(".")[0] for m in sys.modules} & set(json.loads(sys.argv[2])))
print(json.dumps({"commands": sorted(group.commands), "runs": outputs, "heavy": heavy}))
"""


def _probe(argvs: list[list[str]]) -> dict:
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argvs), json.dumps(HEAVY)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_import_and_build_app_loads_no_heavy_library() -> None:
    probe = _probe([])
    assert {"record", "retarget", "train", "eval", "teleop", "sim", "info", "doctor"} <= set(
        probe["commands"])
    assert probe["heavy"] == []


def test_help_of_every_command_loads_no_heavy_library() -> None:
    commands = _probe([])["commands"]
    argvs = [["--help"]] + [[name, "--help"] for name in commands]
    argvs += [["sim", sub, "--help"] for sub in ("bench", "view", "render", "show")]
    argvs += [["hand", "show", "--help"], ["teleop", "export", "--help"]]
    probe = _probe(argvs)
    for argv, code, tail in probe["runs"]:
        assert code == 0, (argv, tail)
    assert probe["heavy"] == []


@pytest.mark.parametrize("command", ["info", "doctor"])
def test_reading_a_session_loads_no_heavy_library(command: str, small_session: Path) -> None:
    probe = _probe([[command, str(small_session)]])
    (_, code, tail), = probe["runs"]
    assert code == 0, tail
    assert probe["heavy"] == []

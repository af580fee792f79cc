"""teleop's dependencies point one way: it talks to the RobotOutput protocol, never imports
the simulator (which provides an output) or the command layer, and uses no other package's
private names. An output written only against the protocol drives the loop."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.robot_output import RobotOutput, check_command
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import write_checkpoint, write_session

TELEOP = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli" / "teleop"
FORBIDDEN = ("dexemg_cli.sim", "dexemg_cli.commands", "dexemg_cli.cli")


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, names) for every import in a file, string `import_module` calls included."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.module, [a.name for a in node.names]))
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant)):
            out.append((str(node.args[0].value), []))
    return out


def test_teleop_imports_neither_the_simulator_nor_private_names():
    files = sorted(TELEOP.glob("*.py"))
    assert len(files) > 5
    for path in files:
        for module, names in _imports(path):
            assert not module.startswith(FORBIDDEN), f"{path.name} imports {module}"
            if module.startswith("dexemg_cli.") and not module.startswith("dexemg_cli.teleop"):
                private = [n for n in names if n.startswith("_")]
                assert not private, f"{path.name} imports private {private} from {module}"


def test_importing_every_teleop_module_loads_no_simulator():
    code = ("import sys, pkgutil, importlib, dexemg_cli.teleop as t\n"
            "for m in pkgutil.iter_modules(t.__path__): importlib.import_module(t.__name__ + '.' + m.name)\n"  # noqa: E501
            "print(sorted(k for k in sys.modules if k.startswith('dexemg_cli.sim')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True)
    assert result.stdout.strip() == "[]"


class _Minimal:
    """A new output written only against the RobotOutput protocol."""

    def __init__(self) -> None:
        self.sent: list[np.ndarray] = []
        self.closed = False

    def send(self, t_ns, joint_names, positions_rad, T_world_hand) -> None:
        check_command(joint_names, positions_rad, T_world_hand)
        self.sent.append(np.array(positions_rad))

    def close(self) -> None:
        self.closed = True


def test_an_output_written_against_the_protocol_drives_the_loop(tmp_path):
    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    out: RobotOutput = _Minimal()
    opts = TeleopOptions(model=ckpt, emg=f"replay:{session}",
                         config=load_config(safety__collision_check=False))
    opened = []

    def open_robot(joint_names, rate_hz):
        opened.append((tuple(joint_names), rate_hz))
        return out

    loop = build_loop(opts, clock=SimulatedClock(), open_robot=open_robot)
    summary = loop.run()
    assert opened == [(loop.joint_names, 50.0)]
    assert len(out.sent) == summary.ticks > 40

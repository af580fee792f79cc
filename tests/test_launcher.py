"""The `dexemg` entry point's fast path for `info` and `doctor`: same results as through typer.

Each command line runs in fresh interpreters twice — through the launcher (`python -m
dexemg_cli`, what the console script runs) and forced through typer (`python -m
dexemg_cli.cli`) — and must print the same bytes on both streams with the same exit code.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dexemg_cli.launcher import InspectCall, match_inspection


def _run(module: str, argv: list[str], cwd: Path) -> tuple[int, str, str]:
    env = dict(os.environ, COLUMNS="100", TERM="dumb")
    proc = subprocess.run([sys.executable, "-m", module, *argv], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120)
    return proc.returncode, proc.stdout, proc.stderr


@pytest.fixture
def sessions(small_session: Path) -> dict[str, Path]:
    corrupt = small_session.with_name("corrupt.mcap")
    data = bytearray(small_session.read_bytes())
    data[len(data) // 2: len(data) // 2 + 64] = bytes(64)  # a chunk's bytes, so its CRC fails
    corrupt.write_bytes(bytes(data))
    truncated = small_session.with_name("truncated.mcap")
    truncated.write_bytes(small_session.read_bytes()[: len(data) // 3])
    notes = small_session.with_name("notes.txt")
    notes.write_text("not a session\n")
    return {"ok": small_session, "corrupt": corrupt, "truncated": truncated, "notes": notes,
            "missing": small_session.with_name("missing.mcap")}


CASES = [
    ["info", "{ok}"],
    ["info", "--json", "{ok}"],
    ["info", "{ok}", "{ok}", "--json"],
    ["-q", "info", "{ok}"],
    ["--quiet", "info", "--json", "{ok}"],
    ["info", "{missing}"],
    ["info", "{notes}"],
    ["info", "{truncated}"],
    ["info", "{ok}", "{corrupt}"],
    ["doctor", "{ok}"],
    ["-q", "doctor", "{ok}"],
    ["doctor", "{corrupt}"],
    ["doctor", "{truncated}"],
    ["doctor", "{missing}"],
    ["doctor", "{notes}"],
]


@pytest.mark.parametrize("template", CASES, ids=lambda c: " ".join(c))
def test_fast_path_prints_what_typer_prints(template: list[str], sessions: dict[str, Path],
                                            tmp_path: Path) -> None:
    argv = [a.format(**{k: str(v) for k, v in sessions.items()}) for a in template]
    assert match_inspection(argv) is not None
    fast = _run("dexemg_cli", argv, tmp_path)
    typer_path = _run("dexemg_cli.cli", argv, tmp_path)
    assert fast == typer_path
    assert "Traceback" not in fast[2]
    if fast[0] != 0:
        assert fast[0] == 2 and len(fast[2].strip().splitlines()) >= 1


def test_fast_path_loads_neither_typer_nor_pydantic(small_session: Path) -> None:
    probe = (
        "import json, sys\n"
        "from dexemg_cli.launcher import match_inspection, run_inspection\n"
        "code = run_inspection(match_inspection(sys.argv[1:]))\n"
        "loaded = sorted({m.split('.')[0] for m in sys.modules} & {'typer', 'click', 'pydantic',"
        " 'torch', 'matplotlib', 'pinocchio', 'mujoco', 'coal', 'scipy'})\n"
        "print(json.dumps([code, loaded]))\n"
    )
    for argv in (["info", str(small_session)], ["doctor", str(small_session)]):
        out = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                             check=True, timeout=120)
        assert json.loads(out.stdout.strip().splitlines()[-1]) == [0, []], argv


@pytest.mark.parametrize("argv", [
    [], ["--help"], ["info"], ["info", "--help"], ["info", "a.mcap", "--help"],
    ["info", "-"], ["info", ""], ["info", "--", "a.mcap"], ["doctor", "a.mcap", "--recover"],
    ["doctor", "a.mcap", "b.mcap"], ["doctor", "--json", "a.mcap"], ["doctor"],
    ["--version", "info", "a.mcap"], ["record", "a.mcap"], ["info", "a.mcap", "-o", "x"],
    ["-x", "info", "a.mcap"],
])
def test_every_other_command_line_goes_through_typer(argv: list[str]) -> None:
    assert match_inspection(argv) is None


def test_global_flags_and_json_are_read_wherever_typer_accepts_them() -> None:
    assert match_inspection(["-v", "-q", "info", "a.mcap", "--json", "b.mcap"]) == InspectCall(
        "info", (Path("a.mcap"), Path("b.mcap")), as_json=True, quiet=True, verbose=True)
    assert match_inspection(["doctor", "a.mcap"]) == InspectCall("doctor", (Path("a.mcap"),))

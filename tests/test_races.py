"""Two processes writing one output: exactly one succeeds, the other says so in one line.

One test per kind of output: a file, a folder (report, run folder, with and without --force)
and an MCAP session/log. In the helper tests the first writer holds the output until the
second has tried, so they overlap every time; the command tests start two real `dexemg`
processes at once.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from dexemg_cli.hands import wave22
from dexemg_cli.io_utils import lock_path
from dexemg_cli.session import Session
from tests._emg_sessions import make_session
from tests.conftest import write_small_session
from tests.teleop_support import small_config, write_checkpoint

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = {**os.environ, "PYTHONPATH": str(SRC), "NO_COLOR": "1", "COLUMNS": "400"}

# A writer that holds its output open until the test creates the file `release`.
_HELPER_WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from dexemg_cli.errors import DexemgError
    from dexemg_cli import io_utils
    kind, path, tag, force = sys.argv[1], Path(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
    release = path.parent / "release"

    def hold():
        deadline = time.monotonic() + 60
        while not release.exists() and time.monotonic() < deadline:
            time.sleep(0.02)

    try:
        if kind == "file":
            with io_utils.atomic_output(path, force) as tmp:
                tmp.write_text(tag)
                hold()
        else:
            with io_utils.atomic_output_folder(path, force) as tmp:
                for i in range(3):
                    (tmp / f"part{i}.txt").write_text(tag)
                    if i == 1:
                        hold()
    except DexemgError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
""")


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(args, cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _finish(procs: list[subprocess.Popen]) -> list[tuple[int, str]]:
    out = []
    for p in procs:
        _, err = p.communicate(timeout=240)
        out.append((p.returncode, err))
    return out


def _one_winner(results: list[tuple[int, str]]) -> int:
    """Index of the one run that succeeded; the other failed with one line, exit 2."""
    codes = [rc for rc, _ in results]
    assert sorted(codes) == [0, 2], results
    loser = results[codes.index(2)][1]
    lines = [ln for ln in loser.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert len(errors) == 1 and "Traceback" not in loser, loser
    assert "another process is writing" in errors[0] or "already" in errors[0], errors[0]
    return codes.index(0)


def _no_leftovers(folder: Path, *keep: str) -> None:
    """Nothing but the outputs: no temporary, no lock file, no partial."""
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(keep), names


def _overlapping_writers(kind: str, target: Path, force: bool) -> list[tuple[int, str]]:
    """A starts and takes the output; B starts while A still writes; then A may finish."""
    def writer(tag: str) -> subprocess.Popen:
        return _start([sys.executable, "-c", _HELPER_WRITER, kind, str(target), tag,
                       "1" if force else "0"], target.parent)

    first = writer("A")
    deadline = time.monotonic() + 60
    while not lock_path(target).exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    second = writer("B")
    second_result = _finish([second])
    (target.parent / "release").write_text("")
    results = _finish([first]) + second_result
    (target.parent / "release").unlink()
    return results


@pytest.mark.parametrize("kind", ["file", "folder"])
def test_two_writers_of_one_output_without_force(kind: str, tmp_path: Path) -> None:
    target = tmp_path / ("out.txt" if kind == "file" else "report")
    results = _overlapping_writers(kind, target, force=False)
    assert _one_winner(results) == 0  # the first holds it; the second is refused
    assert "another process is writing" in results[1][1]
    texts = ([target.read_text()] if kind == "file"
             else [p.read_text() for p in sorted(target.iterdir())])
    assert texts == ["A"] * (1 if kind == "file" else 3)
    _no_leftovers(tmp_path, target.name)


def test_two_forced_folder_writers_never_mix(tmp_path: Path) -> None:
    target = tmp_path / "run"
    target.mkdir()
    (target / "part0.txt").write_text("old")  # an earlier output, replaced only at the end
    results = _overlapping_writers("folder", target, force=True)
    assert _one_winner(results) == 0  # overlapping: the second is refused, not merged
    assert [p.read_text() for p in sorted(target.iterdir())] == ["A"] * 3
    _no_leftovers(tmp_path, "run")


# ----------------------------------------------------------------- the commands themselves
@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inputs")
    return {
        "raw": write_small_session(root / "raw.mcap", seconds=1.0),
        "labelled": make_session(root / "lab.mcap", seed=0, duration_s=3.0,
                                 joint_names=tuple(wave22.joint_names("right"))),
        # a 200-sample window: half the recurrence for `teleop export` to trace and time in
        # each racer, half the EMG per frame for each `eval`
        "ckpt": write_checkpoint(root / "model.pt", config=small_config(window_samples=200)),
    }


def _dexemg(*args: object) -> list[str]:
    return [sys.executable, "-m", "dexemg_cli", *map(str, args)]


def test_two_eval_reports_into_one_folder(inputs: dict[str, Path], tmp_path: Path) -> None:
    report = tmp_path / "report"
    procs = [_start(_dexemg("eval", inputs["labelled"], "--model", inputs["ckpt"],
                            "--allow-unsegmented", "-o", report), tmp_path) for _ in range(2)]
    _one_winner(_finish(procs))
    metrics = json.loads((report / "metrics.json").read_text())
    assert (report / "report.html").read_text().rstrip().endswith("</html>")
    assert sorted(metrics["figures"].values()) == sorted(p.name for p in report.glob("*.png"))
    _no_leftovers(tmp_path, "report")


def test_two_forced_training_runs_into_one_folder(inputs: dict[str, Path],
                                                  tmp_path: Path) -> None:
    """A mean and a ridge run, both --force: the folder holds one of them, whole."""
    from dexemg_cli.model import load_checkpoint

    run = tmp_path / "run"
    procs = [_start(_dexemg("train", inputs["labelled"], "--model", kind, "--force",
                            "--out", run), tmp_path) for kind in ("mean", "ridge")]
    results = _finish(procs)
    assert all(rc in (0, 2) for rc, _ in results) and 0 in [rc for rc, _ in results], results
    best, last = (load_checkpoint(run / name) for name in ("best.pt", "last.pt"))
    assert best.kind == last.kind and best.info == last.info  # one run's files, not a mix
    _no_leftovers(tmp_path, "run")


@pytest.mark.parametrize("command", ["retarget", "teleop --log", "teleop export"])
def test_two_writers_of_one_file(command: str, inputs: dict[str, Path],
                                 tmp_path: Path) -> None:
    target = tmp_path / {"retarget": "out.mcap", "teleop --log": "log.mcap",
                         "teleop export": "m.ts"}[command]
    args = {
        "retarget": _dexemg("retarget", inputs["raw"], "-o", target),
        "teleop --log": _dexemg("teleop", "--model", inputs["ckpt"], "--emg",
                                f"replay:{inputs['raw']}", "--no-panel", "--log", target),
        "teleop export": _dexemg("teleop", "export", inputs["ckpt"], "--ticks", "20",
                                 "--keep-slower", "-o", target),
    }[command]
    _one_winner(_finish([_start(args, tmp_path) for _ in range(2)]))
    if target.suffix == ".mcap":
        with Session(target) as s:
            s.check_data_crc()
            assert s.has_topic("/emg/raw")
    else:
        import torch

        with pytest.warns(DeprecationWarning):
            torch.jit.load(str(target))
    _no_leftovers(tmp_path, target.name)

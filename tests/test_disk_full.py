"""A full disk, for real, under every command that writes.

Each command runs in a child process whose file-size limit (`RLIMIT_FSIZE`, set before the
command starts) is far below its output: the kernel then refuses the write that would pass
it (EFBIG, with SIGXFSZ ignored), exactly where a full disk refuses with ENOSPC. Nothing in
the command is mocked. Every case: exit 2, one `error:` line naming the reason, no traceback,
nothing left in the output folder (a recording keeps only its own `.partial`), inputs
unchanged. The last test feeds ENOSPC itself through the file objects the writers use.
"""

from __future__ import annotations

import errno
import hashlib
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from dexemg_cli.hands import wave22
from tests._emg_sessions import make_session
from tests.conftest import write_small_session
from tests.teleop_support import small_config, write_checkpoint
from tests.test_importer import write_emg2pose_file

SRC = Path(__file__).resolve().parents[1] / "src"
LIMIT_BYTES = 4096  # every command's output passes this somewhere
TOO_LARGE = os.strerror(errno.EFBIG)  # "File too large"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    import dataclasses
    import shutil

    from typer.testing import CliRunner

    from dexemg_cli.cli import app
    from dexemg_cli.model import load_checkpoint, save_checkpoint

    root = tmp_path_factory.mktemp("inputs")
    raw = write_small_session(root / "raw.mcap", seconds=1.0)
    # a 200-sample window: half the recurrence for `teleop export` to trace and time
    ckpt = write_checkpoint(root / "model.pt", config=small_config(window_samples=200))
    current = load_checkpoint(ckpt)  # a checkpoint from before hand fingerprints
    legacy = save_checkpoint(dataclasses.replace(
        current, info=dataclasses.replace(current.info, hand=None)),
        root / "legacy.pt")
    log = root / "log.mcap"  # a teleop log, what the exports take
    r = CliRunner().invoke(app, ["teleop", "--model", str(ckpt), "--emg", f"replay:{raw}",
                                 "--duration", "0.5s", "--no-panel", "--log", str(log)])
    assert r.exit_code == 0, r.output
    urdf = root / "quad16.urdf"
    shutil.copy(Path(__file__).parent / "data" / "quad16.urdf", urdf)
    return {
        "raw": raw,
        "labelled": make_session(root / "lab.mcap", seed=0, duration_s=3.0,
                                 joint_names=tuple(wave22.joint_names("right"))),
        "ckpt": ckpt,
        "legacy": legacy,
        "log": log,
        "urdf": urdf,
        "hdf5": write_emg2pose_file(root / "rec.hdf5", seconds=0.5, fail=slice(0, 0)),
        "root": root,
    }


def _limit_file_size() -> None:
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a kill; kept across exec
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT_BYTES, LIMIT_BYTES))


def run_limited(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """`dexemg ARGS` in a child process that cannot write a file past LIMIT_BYTES."""
    env = {"MUJOCO_GL": "egl", **os.environ, "PYTHONPATH": str(SRC), "NO_COLOR": "1",
           "COLUMNS": "400"}
    return subprocess.run([sys.executable, "-m", "dexemg_cli", *map(str, args)], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=240,
                          preexec_fn=_limit_file_size)


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            if p.is_file() else "dir" for p in sorted(folder.rglob("*"))}


def error_line(result: subprocess.CompletedProcess) -> str:
    """The one `error:` line of a failed run (and no traceback)."""
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and len(errors) == 1, result.stderr
    assert lines[-1] == errors[0], result.stderr
    assert "None" not in errors[0], errors[0]
    return errors[0]


# command → (arguments with {out} for the output folder, what a failure may leave there)
CASES = {
    "record": (["record", "--duration", "1s", "-o", "{out}/rec.mcap"], {"rec.mcap.partial"}),
    "retarget": (["retarget", "{raw}", "-o", "{out}/r.mcap"], set()),
    "train": (["train", "{labelled}", "--model", "mean", "--out", "{out}/run"], set()),
    "train emg2pose": (["train", "{labelled}", "--epochs", "1", "--out", "{out}/run"], set()),
    "calibrate": (["calibrate", "{labelled}", "--model", "{ckpt}", "--epochs", "1",
                   "-o", "{out}/cal"], set()),
    "calibrate --emg-only": (["calibrate", "{labelled}", "--model", "{ckpt}", "--emg-only",
                              "-o", "{out}/cal"], set()),
    "eval -o": (["eval", "{labelled}", "--model", "{ckpt}", "--allow-unsegmented",
                 "-o", "{out}/report"], set()),
    "eval --write-predictions": (["eval", "{labelled}", "--model", "{ckpt}",
                                  "--allow-unsegmented", "--write-predictions",
                                  "{out}/pred.mcap"], set()),
    "teleop --log": (["teleop", "--model", "{ckpt}", "--emg", "replay:{raw}", "--no-panel",
                      "--log", "{out}/log.mcap"], {"log.mcap.partial"}),
    "teleop export": (["teleop", "export", "{ckpt}", "--ticks", "20", "--keep-slower",
                       "-o", "{out}/m.ts"], set()),
    "import emg2pose": (["import", "emg2pose", "{hdf5}", "-o", "{out}"], set()),
    # one oracle trial; the glove row (seconds of teleop loop) would only add a row
    "sim bench": (["sim", "bench", "--trials", "1", "--conditions", "trained",
                   "--categories", "cylinder", "--no-glove", "-o", "{out}/bench"], set()),
    "doctor --recover": (["doctor", "--recover", "{raw}", "-o", "{out}/rec.mcap"], set()),
    "sim render png": (["sim", "render", "-o", "{out}/r.png"], set()),
    # small frames (~35 kB of GIF): the writer is what is tested, not 140 frames of 640×480
    "sim render gif": (["sim", "render", "--width", "64", "--height", "48", "--fps", "4",
                        "-o", "{out}/r.gif"], set()),
    "export ros2": (["export", "ros2", "{log}", "-o", "{out}/bag.mcap"], set()),
    "export lerobot": (["export", "lerobot", "{log}", "-o", "{out}/dataset"], set()),
    "model convert": (["model", "convert", "{legacy}", "-o", "{out}/new.pt"], set()),
    "hand import": (["hand", "import", "{urdf}", "-o", "{out}/hand"], set()),
    "hand export": (["hand", "export", "wave22", "--urdf", "{out}/w.urdf", "--mjcf",
                     "{out}/w.xml"], set()),
}


@pytest.mark.parametrize("command", list(CASES))
def test_disk_full(command: str, inputs: dict[str, Path], tmp_path: Path) -> None:
    template, may_leave = CASES[command]
    out = tmp_path / "out"
    out.mkdir()
    names = {k: str(v) for k, v in inputs.items()} | {"out": str(out)}
    args = [a.format(**names) for a in template]
    before = snapshot(inputs["root"])
    result = run_limited(args, tmp_path)
    if "rendering unavailable" in result.stderr:
        pytest.skip("no offscreen OpenGL here (set MUJOCO_GL to egl or osmesa)")
    line = error_line(result)
    assert TOO_LARGE in line, line
    assert set(snapshot(out)) <= may_leave, f"left behind: {sorted(snapshot(out))}"
    assert snapshot(inputs["root"]) == before, "an input changed"
    if snapshot(out):
        assert "--recover" in line, line  # a recording says where its data so far is


# ------------------------------------------------- ENOSPC itself, through the file objects
class _FullDisk:
    """Files opened for writing accept `left` bytes in all, then refuse with ENOSPC."""

    def __init__(self, budget: int) -> None:
        self.left = budget


@pytest.fixture
def full_disk(monkeypatch: pytest.MonkeyPatch):
    import builtins
    import io

    disk = _FullDisk(1000)
    real_open = builtins.open

    class Writable(io.FileIO):
        def write(self, data):
            n = len(memoryview(data).cast("B"))
            if n > disk.left:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            disk.left -= n
            return super().write(data)

    def open_(file, mode="r", *args, **kwargs):
        if any(c in mode for c in "wax+") and "b" in mode and not args and not kwargs:
            return Writable(file, mode.replace("b", ""))
        return real_open(file, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", open_)
    return disk


def test_enospc_in_the_output_helpers(full_disk, tmp_path: Path) -> None:
    """The file and folder helpers under a real ENOSPC: one line with the reason, no temp,
    no lock file, the output folder as it was."""
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.io_utils import atomic_output_folder, write_buffered

    with pytest.raises(DexemgError, match="No space left on device; free some space") as e:
        write_buffered(tmp_path / "m.pt", lambda f: f.write(b"x" * 5000))
    assert str(tmp_path / "m.pt") in str(e.value)
    with pytest.raises(DexemgError, match="No space left on device") as e:
        with atomic_output_folder(tmp_path / "report") as tmp, open(tmp / "a.bin", "wb") as f:
            f.write(b"y" * 800)
            f.write(b"y" * 800)
    assert str(tmp_path / "report") in str(e.value) and ".tmp" not in str(e.value)
    assert list(tmp_path.iterdir()) == []

"""The one output rule (io_utils): temporary name, lock, rename when complete, --force only at
the rename, no missing parents created, and every command that writes follows it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import (
    atomic_output,
    atomic_output_folder,
    atomic_outputs,
    lock_path,
    output_lock,
    temp_path,
    write_text_atomic,
)
from tests.conftest import write_small_session
from tests.teleop_support import write_checkpoint

runner = CliRunner()


def test_a_file_appears_only_when_complete_and_force_replaces_only_at_the_rename(
        tmp_path: Path) -> None:
    out = tmp_path / "m.pt"
    out.write_text("old")
    with atomic_output(out, force=True) as tmp:
        assert tmp.name == ".m.pt.tmp.pt" and tmp.parent == tmp_path
        tmp.write_text("new")
        assert out.read_text() == "old"  # the old output stands until the end
        assert lock_path(out).exists()
    assert out.read_text() == "new" and sorted(os.listdir(tmp_path)) == ["m.pt"]


def test_a_failed_block_leaves_nothing(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), atomic_output(tmp_path / "a.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    with pytest.raises(RuntimeError), atomic_output_folder(tmp_path / "rep") as tmp:
        (tmp / "metrics.json").write_text("{}")
        raise RuntimeError("boom")
    with pytest.raises(RuntimeError), atomic_outputs([tmp_path / "b.json",
                                                      tmp_path / "b.md"]) as tmps:
        tmps[0].write_text("{}")
        raise RuntimeError("boom")
    assert os.listdir(tmp_path) == []


def test_a_second_writer_is_refused_at_once(tmp_path: Path) -> None:
    out = tmp_path / "report"
    script = ("import sys; from dexemg_cli.io_utils import output_lock\n"
              "try:\n  with output_lock(sys.argv[1]): pass\n"
              "except Exception as e: print(e); sys.exit(2)\n")
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    with output_lock(out):
        r = subprocess.run([sys.executable, "-c", script, str(out)], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "another process is writing" in r.stdout, r
    assert not lock_path(out).exists()
    r = subprocess.run([sys.executable, "-c", script, str(out)], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r  # free again


def test_a_lock_file_left_by_a_killed_writer_does_not_block(tmp_path: Path) -> None:
    out = tmp_path / "a.txt"
    lock_path(out).write_text("")  # kill -9 leaves the file; the kernel dropped the lock
    temp_path(out).write_text("half")  # and its temporary
    write_text_atomic(out, "whole")
    assert sorted(os.listdir(tmp_path)) == ["a.txt"] and out.read_text() == "whole"


def test_folders_the_rule_never_replaces(tmp_path: Path) -> None:
    def is_report(p: Path) -> bool:
        return (p / "metrics.json").is_file()

    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    with pytest.raises(DexemgError, match="not a report"):
        with atomic_output_folder(mine, force=True, owned=is_report, what="report"):
            pass
    assert (mine / "thesis.tex").read_text() == "years of work"
    empty = tmp_path / "empty"
    empty.mkdir()
    with atomic_output_folder(empty, owned=is_report, what="report") as tmp:
        (tmp / "metrics.json").write_text("{}")
    with pytest.raises(DexemgError, match="already holds a report; pass --force"):
        with atomic_output_folder(empty, owned=is_report, what="report"):
            pass
    with atomic_output_folder(empty, force=True, owned=is_report, what="report") as tmp:
        (tmp / "metrics.json").write_text('{"new": 1}')
        assert (empty / "metrics.json").read_text() == "{}"  # replaced only at the end
    assert (empty / "metrics.json").read_text() == '{"new": 1}'
    assert sorted(os.listdir(tmp_path)) == ["empty", "notes"]


# --------------------------------------------------- one rule for missing parent folders
@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("inputs")
    return {"session": write_small_session(root / "s.mcap", seconds=1.0),
            "ckpt": write_checkpoint(root / "model.pt")}


MISSING_PARENT = {
    "record": lambda i, o: ["record", "--duration", "1s", "-o", o / "x.mcap"],
    "retarget": lambda i, o: ["retarget", i["session"], "-o", o / "x.mcap"],
    "train": lambda i, o: ["train", i["session"], "--model", "mean", "--out", o / "run"],
    "calibrate": lambda i, o: ["calibrate", i["session"], "-m", i["ckpt"], "--emg-only",
                               "-o", o / "cal"],
    "eval -o": lambda i, o: ["eval", i["session"], "--model", i["ckpt"], "-o", o / "rep"],
    "eval --write-predictions": lambda i, o: ["eval", i["session"], "--model", i["ckpt"],
                                              "--write-predictions", o / "p.mcap"],
    "teleop --log": lambda i, o: ["teleop", "--model", i["ckpt"], "--emg",
                                  f"replay:{i['session']}", "--no-panel", "--log",
                                  o / "log.mcap"],
    "teleop export": lambda i, o: ["teleop", "export", i["ckpt"], "-o", o / "m.ts"],
    "sim bench": lambda i, o: ["sim", "bench", "--trials", "1", "-o", o / "bench"],
    "import emg2pose": lambda i, o: ["import", "emg2pose", i["session"], "-o", o / "imp"],
    "doctor --recover": lambda i, o: ["doctor", "--recover", i["session"], "-o",
                                      o / "r.mcap"],
}


@pytest.mark.parametrize("command", list(MISSING_PARENT))
def test_no_command_creates_missing_parent_folders(command: str, inputs: dict[str, Path],
                                                   tmp_path: Path) -> None:
    missing = tmp_path / "no" / "such"
    r = runner.invoke(app, [str(a) for a in MISSING_PARENT[command](inputs, missing)])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "does not exist" in lines[0], r.output
    assert str(missing) in lines[0] or str(missing.parent) in lines[0], lines[0]
    assert os.listdir(tmp_path) == []


def test_import_creates_its_own_output_folder(inputs: dict[str, Path],
                                                         tmp_path: Path) -> None:
    """The output itself may be new (a folder included); only its parent must exist."""
    from tests.test_importer import write_emg2pose_file

    h5 = write_emg2pose_file(tmp_path / "rec.hdf5", seconds=0.5, fail=slice(0, 0))
    r = runner.invoke(app, ["import", "emg2pose", str(h5), "-o", str(tmp_path / "imp")])
    assert r.exit_code == 0, r.output
    assert [p.suffix for p in (tmp_path / "imp").iterdir()] == [".mcap"]


# ------------------------------------------------------- the staged training-run folder
@pytest.fixture(scope="module")
def train_sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests._emg_sessions import make_session

    root = tmp_path_factory.mktemp("train")
    for seed in range(2):
        make_session(root / f"s{seed}.mcap", seed, duration_s=8.0)
    return root


class _StopAfterFirstEpoch:
    """A reporter that presses Ctrl-C once the first epoch is saved."""

    def loading(self, fraction: float) -> None: ...
    def epoch_start(self, epoch: int, epochs: int, batches: int) -> None: ...
    def batch(self, loss: float) -> None: ...

    def epoch_end(self, record: dict) -> None:
        raise KeyboardInterrupt


def test_ctrl_c_after_a_checkpoint_keeps_the_run_for_resume(train_sessions: Path,
                                                            tmp_path: Path) -> None:
    from dexemg_cli.train.loop import train
    from tests.test_train import _cfg

    cfg = _cfg(epochs=2, patience=0)
    with pytest.raises(KeyboardInterrupt):
        train([train_sessions], tmp_path / "run", cfg, device="cpu",
              reporter=_StopAfterFirstEpoch())
    assert (tmp_path / "run" / "train_state.pt").is_file()
    assert sorted(os.listdir(tmp_path)) == ["run"]  # no staging folder, no lock
    resumed = train([train_sessions], tmp_path / "run", cfg, device="cpu", resume=True)
    assert [h["epoch"] for h in resumed.history] == [1, 2]


def test_resume_finds_a_run_killed_before_it_was_published(train_sessions: Path,
                                                           tmp_path: Path) -> None:
    from dexemg_cli.train.loop import train
    from tests.test_train import _cfg

    cfg = _cfg(epochs=2, patience=0)
    train([train_sessions], tmp_path / "done", cfg, device="cpu", epochs=1)
    (tmp_path / "done").rename(temp_path(tmp_path / "run"))  # what kill -9 mid-run leaves
    with pytest.raises(DexemgError, match="killed before it finished.*--resume"):
        train([train_sessions], tmp_path / "run", cfg, device="cpu")  # never deleted unasked
    resumed = train([train_sessions], tmp_path / "run", cfg, device="cpu", resume=True,
                    epochs=2)
    assert [h["epoch"] for h in resumed.history] == [1, 2]
    assert resumed.best_path == tmp_path / "run" / "best.pt" and resumed.best_path.is_file()
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_predictions_for_several_sessions_are_all_or_nothing(tmp_path: Path) -> None:
    from dexemg_cli.hands import wave22
    from tests._emg_sessions import make_session

    names = tuple(wave22.joint_names("right"))
    a = make_session(tmp_path / "a.mcap", 0, duration_s=3.0, joint_names=names)
    b = make_session(tmp_path / "b.mcap", 1, duration_s=3.0, joint_names=names)
    ckpt = write_checkpoint(tmp_path / "model.pt")
    out = tmp_path / "pred"
    out.mkdir()
    (out / "b.pred.mcap").mkdir()  # the second copy cannot be written
    r = runner.invoke(app, ["eval", str(a), str(b), "--model", str(ckpt),
                            "--allow-unsegmented", "--write-predictions", str(out)])
    assert r.exit_code == 2 and "is a folder" in r.output, r.output
    assert sorted(p.name for p in out.iterdir()) == ["b.pred.mcap"]  # a's copy went too

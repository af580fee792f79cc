"""The bad-input matrix: each class of bad input, per command, gives one line and exit code 2.

Every case also checks that the inputs are byte-for-byte unchanged and that nothing was left
behind in the folders involved (no `.partial`, no empty run folder, no half report).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session
from tests.conftest import write_small_session
from tests.teleop_support import write_checkpoint
from tests.test_importer import write_emg2pose_file

runner = CliRunner()


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Real inputs shared by the matrix: a session, a checkpoint, an emg2pose file."""
    root = tmp_path_factory.mktemp("inputs")
    return {
        "session": write_small_session(root / "s.mcap", seconds=1.0),
        "ckpt": write_checkpoint(root / "model.pt"),
        "hdf5": write_emg2pose_file(root / "rec.hdf5", seconds=0.5, fail=slice(0, 0)),
        "root": root,
    }


@pytest.fixture
def readonly_dir(tmp_path: Path) -> Iterator[Path]:
    """A folder where files cannot be created. As root, chmod does not stop writes, so use
    /sys, where even root gets EACCES."""
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            yield ro
        finally:
            ro.chmod(0o755)
        return
    try:
        with tempfile.TemporaryFile(dir="/sys"):
            pytest.skip("/sys is writable here; no read-only folder to test with")
    except OSError:
        pass
    yield Path("/sys")


def _snapshot(*folders: Path) -> dict[str, str]:
    """Every file under `folders` with its SHA-256 (folders themselves listed too)."""
    out = {}
    for folder in folders:
        for p in sorted(folder.rglob("*")):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def _one_line_error(args: list[str], watched: list[Path], needle: str = "") -> str:
    """Run the CLI; assert exit 2, one `error:` line, no traceback, nothing changed."""
    before = _snapshot(*watched)
    result = runner.invoke(app, [str(a) for a in args])
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    assert "Traceback" not in result.output
    assert needle in lines[0], lines[0]
    assert _snapshot(*watched) == before, "the command changed or left files behind"
    return lines[0]


# ------------------------------------------------------------------ read-only output folder
READ_ONLY_CASES = {
    "record": lambda i, ro: ["record", "--duration", "1s", "-o", ro / "x.mcap"],
    "retarget": lambda i, ro: ["retarget", i["session"], "-o", ro / "x.mcap"],
    "train": lambda i, ro: ["train", i["session"], "--model", "mean", "--out", ro / "run"],
    "eval": lambda i, ro: ["eval", i["session"], "--model", i["ckpt"], "-o", ro / "report"],
    "teleop --log": lambda i, ro: ["teleop", "--model", i["ckpt"], "--emg",
                                   f"replay:{i['session']}", "--log", ro / "log.mcap"],
    "teleop export": lambda i, ro: ["teleop", "export", i["ckpt"], "-o", ro / "m.ts"],
    "sim bench": lambda i, ro: ["sim", "bench", "--trials", "1", "-o", ro / "bench"],
    "doctor --recover": lambda i, ro: ["doctor", "--recover", i["session"], "-o",
                                       ro / "r.mcap"],
    "import": lambda i, ro: ["import", "emg2pose", i["hdf5"], "-o", ro],
}


@pytest.mark.parametrize("command", list(READ_ONLY_CASES))
def test_read_only_output_folder(command: str, inputs: dict[str, Path],
                                 readonly_dir: Path) -> None:
    args = READ_ONLY_CASES[command](inputs, readonly_dir)
    watched = [inputs["root"]] + ([readonly_dir] if readonly_dir != Path("/sys") else [])
    line = _one_line_error(args, watched)
    assert str(readonly_dir) in line and ("denied" in line or "read-only" in line.lower()
                                          or "No such file" in line), line


# ------------------------------------------------------------- a folder where a file goes
def test_doctor_on_a_folder(tmp_path: Path) -> None:
    folder = tmp_path / "d.mcap"
    folder.mkdir()
    _one_line_error(["doctor", folder], [tmp_path], "is a folder")
    _one_line_error(["info", folder], [tmp_path], "is a folder")


@pytest.mark.parametrize("command", ["record", "retarget", "doctor --recover", "teleop --log"])
def test_folder_as_output_file_even_with_force(command: str, inputs: dict[str, Path],
                                               tmp_path: Path) -> None:
    target = tmp_path / "out.mcap"
    (target / "keep").mkdir(parents=True)  # a folder with something in it
    args = {
        "record": ["record", "--force", "--duration", "1s", "-o", target],
        "retarget": ["retarget", inputs["session"], "--force", "-o", target],
        "doctor --recover": ["doctor", "--recover", inputs["session"], "--force", "-o", target],
        "teleop --log": ["teleop", "--model", inputs["ckpt"], "--emg",
                         f"replay:{inputs['session']}", "--log", target, "--force"],
    }[command]
    _one_line_error(args, [tmp_path, inputs["root"]], "is a folder")


def test_train_out_is_an_existing_file(inputs: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.write_text("notes\n")
    _one_line_error(["train", inputs["session"], "--model", "mean", "--out", out],
                    [tmp_path, inputs["root"]], "is a file")


@pytest.mark.parametrize("command", ["doctor --recover", "record", "retarget"])
def test_missing_output_folder(command: str, inputs: dict[str, Path], tmp_path: Path) -> None:
    target = tmp_path / "nonexistent" / "r.mcap"
    args = {
        "doctor --recover": ["doctor", "--recover", inputs["session"], "-o", target],
        "record": ["record", "--duration", "1s", "-o", target],
        "retarget": ["retarget", inputs["session"], "-o", target],
    }[command]
    _one_line_error(args, [tmp_path, inputs["root"]], "does not exist")


# -------------------------------------------------------------------- damaged inputs
def _corrupt_emg_chunk(src: Path, dst: Path) -> Path:
    """A copy of `src` with one byte flipped inside the compressed data of an /emg/raw chunk."""
    data = bytearray(src.read_bytes())
    with Session(src) as s:
        emg_id = s._channel("/emg/raw").id
        chunk = next(c for c in s._summary.chunk_indexes if emg_id in c.message_index_offsets)
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    dst.write_bytes(bytes(data))
    return dst


def test_retarget_refuses_a_corrupt_session(small_session: Path, tmp_path: Path) -> None:
    bad = _corrupt_emg_chunk(small_session, tmp_path / "bad.mcap")
    line = _one_line_error(["retarget", bad, "-o", tmp_path / "out.mcap"], [tmp_path])
    assert "CRC" in line or "corrupt" in line, line


@pytest.mark.parametrize("command", ["info", "doctor", "teleop replay"])
def test_corrupt_chunk_is_one_line_naming_the_file(command: str, small_session: Path,
                                                   inputs: dict[str, Path],
                                                   tmp_path: Path) -> None:
    bad = _corrupt_emg_chunk(small_session, tmp_path / "bad.mcap")
    args = {"info": ["info", bad], "doctor": ["doctor", bad],
            "teleop replay": ["teleop", "--model", inputs["ckpt"], "--emg", f"replay:{bad}",
                              "--no-panel"]}[command]
    line = _one_line_error(args, [tmp_path, inputs["root"]])
    assert str(bad) in line and ("CRC" in line or "corrupt" in line), line


def test_raw_copy_checks_chunk_crcs(small_session: Path, tmp_path: Path) -> None:
    """The copy path itself (not only the up-front data CRC) rejects a bad chunk."""
    import struct

    from dexemg_cli.errors import DexemgError

    bad = _corrupt_emg_chunk(small_session, tmp_path / "bad.mcap")
    data = bytearray(bad.read_bytes())
    with Session(bad) as s:  # the file opens: its summary is intact
        _, summary_start, _ = s._footer()
    data[summary_start - 4:summary_start] = struct.pack("<I", 0)  # as if no data CRC
    bad.write_bytes(bytes(data))
    with Session(bad) as s, pytest.raises(DexemgError, match="CRC"):
        s.check_data_crc()  # passes: nothing to check against
        for _ in s.iter_raw():
            pass


def test_retarget_failing_mid_copy_leaves_no_partial(small_session: Path,
                                                     tmp_path: Path) -> None:
    """With no data CRC to refuse it up front, the corrupt chunk is met half way through
    writing the output; the half-written output is removed, not left as a .partial."""
    import struct

    bad = _corrupt_emg_chunk(small_session, tmp_path / "bad.mcap")
    data = bytearray(bad.read_bytes())
    with Session(bad) as s:
        _, summary_start, _ = s._footer()
    data[summary_start - 4:summary_start] = struct.pack("<I", 0)
    bad.write_bytes(bytes(data))
    line = _one_line_error(["retarget", bad, "-o", tmp_path / "out.mcap"], [tmp_path])
    assert "CRC" in line and str(bad) in line, line


def test_data_crc_covers_records_outside_chunks(small_session: Path, tmp_path: Path) -> None:
    """A flipped byte in the metadata record (not in any chunk) fails the data CRC."""
    from dexemg_cli.errors import DexemgError

    data = bytearray(small_session.read_bytes())
    at = data.index(b"session_id")  # inside the `session` metadata record
    data[at] ^= 0x01
    bad = tmp_path / "meta.mcap"
    bad.write_bytes(bytes(data))
    with Session(bad) as s, pytest.raises(DexemgError, match="data CRC"):
        s.check_data_crc()


@pytest.mark.parametrize("content", ["random", "checkpoint", "dict"])
def test_resume_from_a_foreign_train_state(content: str, inputs: dict[str, Path],
                                           tmp_path: Path) -> None:
    import torch

    run = tmp_path / "run"
    run.mkdir()
    state = run / "train_state.pt"
    if content == "random":
        state.write_bytes(os.urandom(4096))
    elif content == "checkpoint":
        state.write_bytes(inputs["ckpt"].read_bytes())  # weights, but not a training state
    else:
        torch.save({"epoch": "three"}, state)
    _one_line_error(["train", inputs["session"], "--resume", "--out", run],
                    [tmp_path, inputs["root"]], "training state")


def test_corrupt_window_export_beside_the_checkpoint(inputs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    ckpt = tmp_path / "model.pt"
    ckpt.write_bytes(inputs["ckpt"].read_bytes())
    (tmp_path / "model.pt.window.ts").write_bytes(os.urandom(2048))
    _one_line_error(["teleop", "--model", ckpt, "--emg", f"replay:{inputs['session']}",
                     "--mode", "window", "--duration", "0.2s", "--no-panel"],
                    [tmp_path, inputs["root"]], "window.ts")


# ------------------------------------------------------------------ option ranges
RANGE_CASES = [
    (["import", "emg2pose", "{hdf5}", "-o", "{tmp}", "--label-rate-hz", "0"], "--label-rate-hz"),
    (["import", "emg2pose", "{hdf5}", "-o", "{tmp}", "--label-rate-hz", "-100"],
     "--label-rate-hz"),
    (["import", "emg2pose", "{hdf5}", "-o", "{tmp}", "--label-rate-hz", "nan"],
     "--label-rate-hz"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--rate", "0.001"], "--rate"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--rate", "1e9"], "--rate"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--rate", "nan"], "--rate"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--smoothing", "nan"],
     "--smoothing"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--smoothing", "-1"],
     "--smoothing"),
    (["teleop", "--model", "{ckpt}", "--emg", "replay:{session}", "--threads", "100000"],
     "--threads"),
    (["teleop", "export", "{ckpt}", "--ticks", "5"], "--ticks"),
    (["sim", "bench", "--trials", "1e9"], "--trials"),
    (["sim", "bench", "--trials", "1000000000"], "--trials"),
    (["sim", "bench", "--trials", "0"], "--trials"),
    (["sim", "bench", "--jobs", "0"], "--jobs"),
    (["sim", "render", "-o", "{tmp}/x.png", "--width", "100000"], "--width"),
    (["sim", "render", "-o", "{tmp}/x.png", "--trial", "-1"], "--trial"),
    (["sim", "render", "-o", "{tmp}/x.png", "--at", "nan"], "--at"),
    (["sim", "render", "-o", "{tmp}/x.gif", "--until", "0"], "--until"),
    (["sim", "render", "-o", "{tmp}/x.gif", "--fps", "60", "--loop", "--model", "{ckpt}"],
     "--fps"),
    (["sim", "view", "--port", "70000"], "--port"),
    (["train", "{session}", "--out", "{tmp}/run", "--epochs", "0"], "--epochs"),
    (["record", "--duration", "-5s", "-o", "{tmp}/x.mcap"], "duration"),
    (["sim", "render", "-o", "{tmp}/x.png", "--seed", "-1"], "--seed must be in [0, 4294967295]"),
    (["sim", "render", "-o", "{tmp}/x.png", "--seed", "4294967296"], "--seed"),
    (["sim", "bench", "--trials", "1", "--seed", "-1"], "--seed must be in [0, 4294967295]"),
    (["sim", "view", "--seed", "-1"], "--seed must be in [0, 4294967295]"),
    (["record", "--duration", "1s", "-o", "{tmp}/x.mcap", "--seed", "-1"],
     "--seed must be in [0, 4294967295]"),
    (["train", "{session}", "--out", "{tmp}/run", "--seed", "-1"],
     "--seed must be in [0, 4294967295]"),
    (["calibrate", "{session}", "--model", "{ckpt}", "--out", "{tmp}/cal", "--epochs", "0"],
     "--epochs must be in [1, 100000]"),
    (["calibrate", "{session}", "--model", "{ckpt}", "--out", "{tmp}/cal", "--lr", "0"],
     "--lr must be in (0, 10]"),
    (["calibrate", "{session}", "--model", "{ckpt}", "--out", "{tmp}/cal", "--lr", "nan"],
     "--lr"),
    (["sim", "render", "-o", "{tmp}/x.png", "--category", "blob"],
     "unknown object category 'blob'"),
]


@pytest.mark.parametrize(("args", "option"), RANGE_CASES,
                         ids=[" ".join(a[:2]) + " " + a[-2] + "=" + a[-1] for a, _ in RANGE_CASES])
def test_option_out_of_range(args: list[str], option: str, inputs: dict[str, Path],
                             tmp_path: Path) -> None:
    values = {"hdf5": inputs["hdf5"], "ckpt": inputs["ckpt"], "session": inputs["session"],
              "tmp": tmp_path}
    filled = [a.format(**values) for a in args]
    _one_line_error(filled, [tmp_path, inputs["root"]], option)


def test_every_ranged_option_states_its_range_in_help() -> None:
    for command, option, text in (
        (["teleop"], "--rate", "1 to 1000"), (["teleop"], "--smoothing", "0 to 100"),
        (["sim", "bench"], "--trials", "1 to 1000"), (["import", "emg2pose"],
                                                      "--label-rate-hz", "at most 2000"),
        (["train"], "--epochs", "1 to 100000"), (["train"], "--seed", "0 to 4294967295"),
        (["sim", "bench"], "--seed", "0 to 4294967295"),
        (["sim", "render"], "--seed", "0 to 4294967295"),
        (["sim", "view"], "--seed", "0 to 4294967295"),
        (["record"], "--seed", "0 to 4294967295"),
        (["calibrate"], "--epochs", "1 to 100000"),
        (["calibrate"], "--lr", "above 0 and at most 10"),
    ):
        result = runner.invoke(app, [*command, "--help"], terminal_width=200)
        assert result.exit_code == 0
        flat = " ".join(result.output.replace("│", " ").split())
        assert option in flat and text in flat, (command, option)


# ------------------------------------------------------------------ leftovers
def test_failed_train_leaves_no_run_folder(tmp_path: Path) -> None:
    unlabelled = write_small_session(tmp_path / "unlabelled.mcap", seconds=1.0)
    run = tmp_path / "run"
    result = runner.invoke(app, ["train", str(unlabelled), "--model", "mean", "--out", str(run)])
    assert result.exit_code == 2, result.output
    assert not run.exists()


def test_failed_import_leaves_no_partial(tmp_path: Path) -> None:
    """A file that fails half way (after the session file was begun) leaves nothing."""
    import h5py
    import numpy as np

    src = write_emg2pose_file(tmp_path / "rec.hdf5", seconds=0.5, fail=slice(0, 0))
    with h5py.File(src, "r+") as f:  # a NaN EMG sample: the writer refuses it mid-file
        ts = f["emg2pose"]["timeseries"]
        row = ts[500]
        row["emg"][3] = np.nan
        ts[500] = row
    out = tmp_path / "out"
    out.mkdir()
    result = runner.invoke(app, ["import", "emg2pose", str(src), "-o", str(out)])
    assert result.exit_code == 2, result.output
    assert list(out.iterdir()) == []


def test_teleop_slow_rate_still_ends_at_duration(inputs: dict[str, Path]) -> None:
    """At 1 Hz the loop must not sleep a whole period past a 0.2 s --duration."""
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.teleop.runner import options_from_cli, run_teleop

    opts = options_from_cli(inputs["ckpt"], f"replay:{inputs['session']}", robot="none",
                            duration_s=0.2, rate_hz=1.0)
    clock = SimulatedClock()
    summary = run_teleop(opts, clock=clock)
    assert summary.duration_s == pytest.approx(0.2, abs=1e-6)


def test_render_width_above_the_scene_buffer_renders(tmp_path: Path) -> None:
    """Help says up to 4096: a frame wider and taller than the scene's 1280 × 960 offscreen
    buffer renders at the size asked for (in a fresh process, on whichever GL backend works)."""
    import subprocess
    import sys

    import numpy as np
    from PIL import Image

    from tests.render_support import render_env_or_skip

    env = render_env_or_skip()
    out = tmp_path / "wide.png"
    command = [sys.executable, "-c", "from dexemg_cli.cli import main; main()", "sim", "render",
               "--category", "sphere", "--width", "1296", "--height", "976", "-o", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    image = np.asarray(Image.open(out))
    assert image.shape == (976, 1296, 3) and image.std() > 5.0


# ------------------------------------------------------------------ found by the bad-input matrix
@pytest.mark.parametrize("content", [b"", b"\x82\x00 not xml \xff" * 20])
def test_eval_urdf_that_is_not_a_urdf_prints_nothing_but_the_error(
        content: bytes, tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """The C++ URDF parser wrote its own lines on stderr beside the error (three lines in
    all); they are caught, so the one line is all a user sees."""
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.evaluate.kinematics import UrdfForwardKinematics

    bad = tmp_path / "hand.urdf"
    bad.write_bytes(content)
    capfd.readouterr()
    with pytest.raises(DexemgError, match="cannot load URDF"):
        UrdfForwardKinematics(bad)
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == "", captured


@pytest.mark.parametrize(("extra", "needle"), [
    (["--no-rotation"], "--no-rotation belongs to --emg-only"),
    (["--emg-only", "--limit", "1s"], "--limit cuts the labelled recording"),
])
def test_calibrate_refuses_options_of_the_other_mode(extra: list[str], needle: str,
                                                     inputs: dict[str, Path],
                                                     tmp_path: Path) -> None:
    """`--no-rotation` without `--emg-only` fine-tuned anyway (exit 0, the option ignored);
    `--limit` with `--emg-only` was ignored too."""
    _one_line_error(["calibrate", inputs["session"], "--model", inputs["ckpt"],
                     "--out", tmp_path / "cal", *extra], [tmp_path, inputs["root"]], needle)


@pytest.mark.parametrize("extra", [["--duration", "1s"], ["--seed", "3", "--user", "2"],
                                   ["--hand", "left"], ["--source", "devices"]])
def test_record_preset_refuses_one_session_options(extra: list[str], tmp_path: Path) -> None:
    """`--preset benchmark --duration 1s --seed 3` wrote the whole fixed set (97 MB), the
    options silently ignored; `--source synthetic` stays accepted (the set is synthetic)."""
    line = _one_line_error(["record", "--preset", "benchmark", *extra, "-o", tmp_path / "bench"],
                           [tmp_path], "--preset writes its fixed set")
    assert extra[0] in line

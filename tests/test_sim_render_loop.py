"""`dexemg sim render --loop`: a short EMG-in-the-loop trial as a GIF, the oracle-vs-EMG still
at the grasp instant, and bad inputs refused in one line before anything is simulated."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from tests.render_support import render_env_or_skip

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MODEL = ROOT / "sample_data" / "emg2pose-synthetic.pt"
runner = CliRunner()


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
def test_render_loop_writes_an_animated_gif_and_the_side_by_side_still(tmp_path: Path) -> None:
    """A fresh process (MuJoCo fixes its GL backend at first import); tiny frames, 4 fps, and
    the EMG trial cut just after the grasp instant (--until), so it stays a few CPU seconds."""
    from PIL import Image

    gif, still = tmp_path / "loop.gif", tmp_path / "vs.png"
    command = [sys.executable, "-c", "from dexemg_cli.cli import main; main()", "sim", "render",
               "--model", str(SAMPLE_MODEL), "--loop", "--object", "ball_65mm", "--trial", "1",
               "--width", "48", "--height", "32", "--fps", "4", "--until", "2.5",
               "-o", str(gif), "--still", str(still)]
    env = render_env_or_skip()  # the backend that renders here (EGL, OSMesa or a display)
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "stopped at 2.5 s" in done.stdout and "oracle success" in done.stdout

    with Image.open(gif) as animation:
        assert animation.format == "GIF" and animation.is_animated
        assert animation.n_frames == 11  # 0, 0.25, ..., 2.5 s
        assert animation.size == (48, 32)
    with Image.open(still) as image:
        assert image.format == "PNG" and image.size == (2 * 48, 32)
        pixels = np.asarray(image.convert("RGB"))
    assert pixels[:, :48].std() > 5.0 and pixels[:, 48:].std() > 5.0  # two scenes, not blank
    # (refusing to overwrite either file: the bad-input cases below)


def _bad_joint_checkpoint(path: Path, names: tuple[str, ...]) -> Path:
    """A real checkpoint whose outputs are other joints than the simulated hand's."""
    import torch

    from dexemg_cli.model import Checkpoint, save_checkpoint
    from dexemg_cli.model.checkpoint import build_module
    from tests.teleop_support import small_config

    torch.manual_seed(0)
    cfg = small_config(joints=len(names))
    rest = np.zeros(len(names))
    ckpt = Checkpoint(kind="emg2pose", config=cfg, joint_names=names,
                      emg_mean=np.zeros(cfg.channels), emg_std=np.full(cfg.channels, 40.0),
                      rest_pose_rad=rest, module=build_module(cfg, rest))
    return save_checkpoint(ckpt, path)


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("render_inputs")
    _bad_joint_checkpoint(root / "human.pt", ("thumb_cmc_flex", "index_mcp_flex"))
    _bad_joint_checkpoint(root / "other_hand.pt", ("right_j1", "right_j2"))
    _bad_joint_checkpoint(root / "left.pt", ("left_j1", "left_j2"))
    (root / "junk.pt").write_bytes(b"not a checkpoint at all")
    return {"root": root}


BAD_CASES = {
    "missing checkpoint": (["--model", "{root}/none.pt", "--loop"], "does not exist"),
    "damaged checkpoint": (["--model", "{root}/junk.pt", "--loop"], "junk.pt"),
    "human joints": (["--model", "{root}/human.pt", "--loop"], "not wave22 robot joints"),
    "another hand": (["--model", "{root}/other_hand.pt", "--loop"], "another hand's labels"),
    "left hand": (["--model", "{root}/left.pt", "--loop"], "left hand"),
    "unknown object": (["--model", "{model}", "--loop", "--object", "teapot"],
                       "unknown object 'teapot'"),
    "output exists": (["--model", "{model}", "--loop", "-o", "{out}/taken.gif"],
                      "already exists"),
    "still exists": (["--model", "{model}", "--loop", "--still", "{out}/taken.png"],
                     "already exists"),
    "bad extension": (["--model", "{model}", "--loop", "-o", "{out}/x.jpg"], ".mp4 / .gif"),
    "bad still extension": (["--model", "{model}", "--loop", "--still", "{out}/s.gif"],
                            "--still as a .png"),
    "still with a png": (["--model", "{model}", "--loop", "-o", "{out}/x.png", "--still",
                          "{out}/s.png"], "video --output"),
    "still cut before the grasp": (["--model", "{model}", "--loop", "--until", "1", "--still",
                                    "{out}/s.png"], "--until 1 s stops before it"),
    "loop without model": (["--loop"], "--loop needs --model"),
    "model without loop": (["--model", "{model}"], "--model needs --loop"),
    "open loop without loop": (["--open-loop"], "--open-loop needs --loop"),
    "still without loop": (["--still", "{out}/s.png"], "--still needs --loop"),
    "loop fps above the loop rate": (["--model", "{model}", "--loop", "--fps", "60"], "--fps"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_render_loop_bad_input_is_one_line(case: str, inputs: dict[str, Path],
                                           tmp_path: Path) -> None:
    args, needle = BAD_CASES[case]
    (tmp_path / "taken.gif").write_bytes(b"GIF89a keep me")
    (tmp_path / "taken.png").write_bytes(b"keep me too")
    values = {"root": inputs["root"], "model": SAMPLE_MODEL, "out": tmp_path}
    filled = [a.format(**values) for a in args]
    if "-o" not in filled:
        filled += ["-o", str(tmp_path / "new.gif")]
    before = _snapshot(tmp_path), _snapshot(inputs["root"])
    result = runner.invoke(app, ["sim", "render", *filled])
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    assert needle in lines[0], lines[0]
    assert "Traceback" not in result.output
    assert (_snapshot(tmp_path), _snapshot(inputs["root"])) == before


@pytest.mark.parametrize("loop", [False, True], ids=["oracle", "loop"])
def test_mp4_without_its_encoder_is_refused_before_the_trial(loop: bool, tmp_path: Path,
                                                             monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # `import` raises ImportError
    args = ["--model", str(SAMPLE_MODEL), "--loop"] if loop else []
    result = runner.invoke(app, ["sim", "render", *args, "-o", str(tmp_path / "x.mp4")])
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert result.exit_code == 2 and len(lines) == 1 and "sim extra" in lines[0], result.output
    assert list(tmp_path.iterdir()) == []


def test_render_help_explains_the_loop_options() -> None:
    result = runner.invoke(app, ["sim", "render", "--help"], terminal_width=200)
    assert result.exit_code == 0
    flat = " ".join(result.output.replace("│", " ").split())
    for text in ("--loop", "--open-loop", "--still", "--until", "--model",
                 "side by side at the grasp instant"):
        assert text in flat, text

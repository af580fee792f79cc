"""Camera video in `dexemg export lerobot`: the dataset opened by LeRobot's own
`LeRobotDataset` (video feature, fps, per-episode timestamps in its file), every frame decoded
by PyAV and compared with a fresh offscreen render of the same scene state.

`lerobot-dataset` cannot decode video here (no torchcodec; torchvision 0.28 has no
VideoReader), so its reader checks the metadata and PyAV, the library it reads video
metadata with, decodes the frames. Rendering runs in a child process on whichever GL backend
works (tests/render_support.py): MuJoCo fixes its backend at first import.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session
from dexemg_cli.sim.episode import SCENE_STATE_TOPIC, qpos_names, replay_scene
from tests.export_fixtures import write_replayable_episode, write_sim_episode, write_teleop_log
from tests.lerobot_reader import lerobot_dataset_class
from tests.render_support import render_env_or_skip

av = pytest.importorskip("av", reason="the export extra (PyAV) is not installed")
pytest.importorskip("pyarrow", reason="the export extra is not installed")
ROOT = Path(__file__).resolve().parents[1]
KEY = "observation.images.side"
WIDTH, HEIGHT = 96, 64  # not square: a swapped width and height shows
runner = CliRunner()

# In the child: the export through the CLI, then each episode rendered again frame by frame
# (the references), saved for the test to compare with the decoded video.
_CHILD = """
import sys
import numpy as np
from typer.testing import CliRunner
from dexemg_cli.cli import app
from dexemg_cli.export.frames import episode_frames
from dexemg_cli.export.source import load_source
from dexemg_cli.export.video import VideoOptions
from dexemg_cli.sim.episode import render_frames
episodes, out, refs = sys.argv[1:4]
done = CliRunner().invoke(app, ["export", "lerobot", episodes, "-o", out, "--camera", "side",
                                "--camera-size", "96x64"])
print(done.output)
if done.exit_code:
    sys.exit(done.exit_code)
arrays = {}
for name in ("a", "b"):
    src = load_source(f"{episodes}/{name}.mcap")
    frames = episode_frames(src, 50, 10)
    arrays[name] = np.stack(list(render_frames(src, frames.t_ns,
                                               VideoOptions("side", 96, 64))))
np.savez(refs, **arrays)
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, dict, dict]:
    env = render_env_or_skip()
    tmp = tmp_path_factory.mktemp("video")
    episodes = tmp / "episodes"
    episodes.mkdir()
    a = write_replayable_episode(episodes / "a.mcap", seconds=1.0, category="cylinder")
    b = write_replayable_episode(episodes / "b.mcap", seconds=0.6, category="deformable")
    env = {**env, "PYTHONPATH": f"{ROOT / 'src'}:{ROOT}"}
    done = subprocess.run([sys.executable, "-c", _CHILD, str(episodes), str(tmp / "ds"),
                           str(tmp / "refs.npz")], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    refs = dict(np.load(tmp / "refs.npz"))
    return tmp / "ds", {"a": a, "b": b}, refs


def _decode(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of an MP4 (n, h, w, 3) and its time (s), in order."""
    with av.open(str(path)) as container:
        frames = [(float(f.time), f.to_ndarray(format="rgb24"))
                  for f in container.decode(video=0)]
    return np.array([t for t, _ in frames]), np.stack([f for _, f in frames])


def test_lerobot_opens_the_video_feature(exported) -> None:
    root, sources, _ = exported
    ds = lerobot_dataset_class()("dexemg/teleop", root=root)
    assert ds.meta.video_keys == [KEY] and ds.fps == 50
    feature = ds.features[KEY]
    assert feature["dtype"] == "video" and tuple(feature["shape"]) == (HEIGHT, WIDTH, 3)
    lengths = [sources["a"]["n"], sources["b"]["n"]]
    assert ds.num_frames == sum(lengths)
    eps = ds.meta.episodes
    assert [eps[i][f"videos/{KEY}/from_timestamp"] for i in range(2)] == \
        pytest.approx([0.0, lengths[0] / 50])
    assert [eps[i][f"videos/{KEY}/to_timestamp"] for i in range(2)] == \
        pytest.approx([lengths[0] / 50, sum(lengths) / 50])
    video = root / ds.meta.get_video_file_path(1, KEY)
    assert video == root / f"videos/{KEY}/chunk-000/file-000.mp4"
    from ledataset.datasets.video_utils import get_video_info

    assert get_video_info(video) == feature["info"]  # what LeRobot itself reads from the file
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["video_path"] == ("videos/{video_key}/chunk-{chunk_index:03d}/"
                                  "file-{file_index:03d}.mp4")


def test_every_frame_decodes_and_matches_the_render(exported) -> None:
    root, sources, refs = exported
    times, decoded = _decode(root / f"videos/{KEY}/chunk-000/file-000.mp4")
    lengths = [sources["a"]["n"], sources["b"]["n"]]
    assert len(decoded) == sum(lengths) and decoded.shape[1:] == (HEIGHT, WIDTH, 3)
    np.testing.assert_allclose(times, np.arange(len(times)) / 50, atol=1e-6)
    starts = [0, lengths[0]]

    def diff(x: np.ndarray, y: np.ndarray) -> float:
        return float(np.abs(x.astype(np.int16) - y.astype(np.int16)).mean())

    for name, start, n in zip(("a", "b"), starts, lengths, strict=True):
        ref = refs[name]
        assert len(ref) == n
        got = decoded[start:start + n]
        error = [diff(g, r) for g, r in zip(got, ref, strict=True)]
        assert max(error) < 4.0, (name, max(error))  # H.264 at crf 18: ~2 grey levels
        # In order: the last frame is the last render's, not the first's (the hand moved).
        assert diff(got[-1], ref[0]) > diff(got[-1], ref[-1]) + 1.0
    # In the right episode: the cylinder's scene is not the sponge's.
    assert diff(decoded[0], refs["b"][0]) > diff(decoded[0], refs["a"][0]) + 1.0
    stats = json.loads((root / "meta" / "stats.json").read_text())[KEY]
    assert np.asarray(stats["mean"]).shape == (3, 1, 1)
    np.testing.assert_allclose(np.asarray(stats["mean"]).ravel(),
                               decoded.reshape(-1, 3).mean(0) / 255, atol=0.02)


def test_an_episode_records_the_scene_it_replays(tmp_path: Path) -> None:
    data = write_replayable_episode(tmp_path / "a.mcap", seconds=0.2)
    with Session(tmp_path / "a.mcap") as s:
        state = s.joint_positions(SCENE_STATE_TOPIC)
        record = s.metadata["episode"]["scene"]
    scene = replay_scene(record)
    assert state.names == qpos_names(scene.model)
    np.testing.assert_array_equal(state.positions_rad, data["qpos"])


def test_video_is_refused_for_a_teleop_log(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    out = runner.invoke(app, ["export", "lerobot", str(tmp_path / "log.mcap"), "-o",
                              str(tmp_path / "ds"), "--video"])
    assert out.exit_code == 2 and "--no-video" in out.output
    assert "Traceback" not in out.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.mcap"]


def test_episodes_without_scene_state_get_no_video_by_default(tmp_path: Path) -> None:
    write_sim_episode(tmp_path / "a.mcap")
    out = runner.invoke(app, ["export", "lerobot", str(tmp_path / "a.mcap"), "-o",
                              str(tmp_path / "ds")])
    assert out.exit_code == 0, out.output
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["video_path"] is None
    assert not any(v["dtype"] == "video" for v in info["features"].values())
    out = runner.invoke(app, ["export", "lerobot", str(tmp_path / "a.mcap"), "-o",
                              str(tmp_path / "ds2"), "--video"])
    assert out.exit_code == 2 and "older dexemg" in out.output


@pytest.mark.parametrize(("args", "words"), [
    (["--camera-size", "big"], "--camera-size"),
    (["--camera-size", "15"], "even"),
    (["--camera-size", "128x4000"], "16 to 1920"),
    (["--camera", "top"], "unknown camera"),
])
def test_bad_video_options(tmp_path: Path, args: list[str], words: str) -> None:
    write_sim_episode(tmp_path / "a.mcap")
    out = runner.invoke(app, ["export", "lerobot", str(tmp_path / "a.mcap"), "-o",
                              str(tmp_path / "ds"), *args])
    assert out.exit_code == 2 and words in out.output, out.output
    assert not (tmp_path / "ds").exists()

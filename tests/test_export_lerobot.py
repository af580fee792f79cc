"""`dexemg export lerobot`: the dataset opened by LeRobot's own `LeRobotDataset` (offline),
frame counts, fps, feature shapes and every value compared with the source episodes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.export.lerobot import export_lerobot
from tests.export_fixtures import EMG_HZ, write_sim_episode, write_teleop_log
from tests.lerobot_reader import lerobot_dataset_class

pytest.importorskip("pyarrow", reason="the export extra is not installed")
runner = CliRunner()


def _open(root: Path):
    return lerobot_dataset_class()("dexemg/teleop", root=root)


def _expected_emg(data: dict, t_ns: int, window: int) -> np.ndarray:
    """The `window` EMG samples at or before t_ns, zeros before the first."""
    emg = data["emg"]
    times = data["emg_t0_ns"] + (np.arange(len(emg)) * 1e9 / EMG_HZ).astype(np.int64)
    end = int(np.sum(times <= t_ns))
    out = np.zeros((window, emg.shape[1]), np.float32)
    rows = emg[max(0, end - window):end]
    out[window - len(rows):] = rows
    return out


def _column(ds, key: str) -> np.ndarray:
    return np.stack([np.asarray(ds[i][key]) for i in range(len(ds))])


def test_simulated_episodes_read_back_with_lerobot(tmp_path: Path) -> None:
    a = write_sim_episode(tmp_path / "a.mcap", seconds=2.0, seed=1, success=True,
                          task="grasp the mug")
    b = write_sim_episode(tmp_path / "b.mcap", seconds=1.2, seed=2, success=False,
                          task="pinch the marble")
    result = export_lerobot([tmp_path / "a.mcap", tmp_path / "b.mcap"], tmp_path / "ds")
    ds = _open(tmp_path / "ds")
    assert ds.fps == 50 and result.fps == 50
    assert ds.num_episodes == 2
    assert len(ds) == len(a["t_ns"]) + len(b["t_ns"]) == result.frames
    shapes = {k: tuple(v["shape"]) for k, v in ds.features.items()}
    assert shapes["observation.state"] == shapes["action"] == (22,)
    assert shapes["observation.emg"] == (10, 8)
    assert shapes["observation.wrist_pose"] == (7,)
    assert ds.features["action"]["names"] == list(a["names"])
    eps = ds.meta.episodes
    assert [eps[i]["length"] for i in range(2)] == [len(a["t_ns"]), len(b["t_ns"])]
    assert [eps[i]["dataset_from_index"] for i in range(2)] == [0, len(a["t_ns"])]
    assert [eps[i]["success"] for i in range(2)] == [True, False]
    assert [eps[i]["tasks"] for i in range(2)] == [["grasp the mug"], ["pinch the marble"]]
    offset = 0
    for e, data in enumerate((a, b)):
        n = len(data["t_ns"])
        for k in range(n):
            item = ds[offset + k]
            assert item["episode_index"].item() == e and item["frame_index"].item() == k
            assert item["timestamp"].item() == pytest.approx(k / 50, abs=1e-6)
            assert item["task"] == data["task"]
            np.testing.assert_array_equal(item["action"].numpy(),
                                          data["command"][k].astype(np.float32))
            np.testing.assert_array_equal(item["observation.state"].numpy(),
                                          data["measured"][k].astype(np.float32))
            pose = np.concatenate([data["wrist_p"][k], data["wrist_q"][k]]).astype(np.float32)
            np.testing.assert_array_equal(item["observation.wrist_pose"].numpy(), pose)
            np.testing.assert_array_equal(item["observation.emg"].numpy(),
                                          _expected_emg(data, int(data["t_ns"][k]), 10))
            last = k == n - 1
            assert item["next.done"].item() is last
            assert item["next.success"].item() is (last and data["success"])
        offset += n


def test_teleop_log_at_a_lower_fps_holds_the_latest_command(tmp_path: Path) -> None:
    data = write_teleop_log(tmp_path / "log.mcap", seconds=2.0)
    result = runner.invoke(app, ["export", "lerobot", str(tmp_path / "log.mcap"), "-o",
                                 str(tmp_path / "ds"), "--fps", "20", "--task", "free motion"])
    assert result.exit_code == 0, result.output
    ds = _open(tmp_path / "ds")
    t0, last = int(data["t_ns"][0]), int(data["t_ns"][-1])
    n = (last - t0) * 20 // 10**9 + 1
    assert ds.fps == 20 and len(ds) == n
    assert ds.features["observation.emg"]["shape"] == (25, 8)
    assert "next.success" not in ds.features  # a teleop log has no judge
    action = _column(ds, "action")
    state = _column(ds, "observation.state")
    for k in range(n):
        t = t0 + round(k * 1e9 / 20)
        i = int(np.sum(data["t_ns"] <= t)) - 1
        np.testing.assert_array_equal(action[k], data["command"][i].astype(np.float32))
        np.testing.assert_array_equal(ds[k]["observation.emg"].numpy(),
                                      _expected_emg(data, t, 25))
    # No joint sensor in a teleop log: the state is the previous frame's command.
    np.testing.assert_array_equal(state[1:], action[:-1])
    np.testing.assert_array_equal(state[0], action[0])
    assert ds[0]["task"] == "free motion"
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["dexemg"]["state_source"] == \
        "previous command"


def test_stats_match_the_frames(tmp_path: Path) -> None:
    write_sim_episode(tmp_path / "a.mcap")
    export_lerobot([tmp_path], tmp_path / "ds")  # a folder stands for its .mcap files
    ds = _open(tmp_path / "ds")
    action = _column(ds, "action").astype(np.float64)
    emg = _column(ds, "observation.emg").astype(np.float64).reshape(-1, 8)
    stats = ds.meta.stats
    np.testing.assert_allclose(stats["action"]["mean"], action.mean(0), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(stats["action"]["std"], action.std(0), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(stats["observation.emg"]["max"], emg.max(0))
    assert stats["action"]["count"].tolist() == [len(ds)]


def _fails(args: list[str]) -> str:
    result = runner.invoke(app, ["export", "lerobot", *args])
    assert result.exit_code == 2, result.output
    assert len(result.output.strip().splitlines()) == 1, result.output
    return result.output


def test_no_episodes(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    assert "no episodes" in _fails([str(tmp_path / "empty"), "-o", str(tmp_path / "ds")])
    assert not (tmp_path / "ds").exists()


def test_mixed_hands_are_refused(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "r.mcap", side="right")
    write_teleop_log(tmp_path / "l.mcap", side="left")
    out = _fails([str(tmp_path / "r.mcap"), str(tmp_path / "l.mcap"), "-o",
                  str(tmp_path / "ds")])
    assert "left hand" in out and "own dataset" in out
    assert not (tmp_path / "ds").exists() and not (tmp_path / "ds.partial").exists()


def _wave22_fingerprint(flip: str | None = None) -> dict:
    """wave22's right-hand fingerprint; flip: one joint whose axis turns the other way."""
    from dexemg_cli.hands.fingerprint import hand_fingerprint, make_fingerprint
    from dexemg_cli.hands.robot import load_robot

    fp = hand_fingerprint(load_robot("wave22", "right"))
    if flip is None:
        return fp
    joints = {n: dict(j) for n, j in fp["joints"].items()}
    joints[flip]["axis"] = [-a for a in joints[flip]["axis"]]
    return make_fingerprint(fp["name"], fp["side"], joints)


def test_same_joint_names_on_another_hand_are_refused(tmp_path: Path) -> None:
    """Joint names alone do not say which hand: a hand whose index abduction turns the other
    way has the same names and other poses."""
    write_teleop_log(tmp_path / "a.mcap", hand_fingerprint=_wave22_fingerprint())
    write_teleop_log(tmp_path / "b.mcap", seed=1,
                     hand_fingerprint=_wave22_fingerprint(flip="right_index_MCP_AA"))
    out = _fails([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "-o",
                  str(tmp_path / "ds")])
    assert "different joints" in out and "own dataset" in out
    assert not (tmp_path / "ds").exists() and not (tmp_path / "ds.partial").exists()


def test_the_dataset_names_its_hand_from_the_fingerprint(tmp_path: Path) -> None:
    fp = _wave22_fingerprint()
    write_teleop_log(tmp_path / "a.mcap", hand_fingerprint=fp)
    write_teleop_log(tmp_path / "b.mcap", seed=1, hand_fingerprint=fp)
    write_teleop_log(tmp_path / "old.mcap", seed=2)  # older log: no fingerprint, same names
    export_lerobot([tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "old.mcap"],
                   tmp_path / "ds")
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["robot_type"] == "wave22_right"
    assert info["dexemg"]["hand_fingerprint"]["digest"] == fp["digest"]


def test_existing_output_needs_force(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    args = [str(tmp_path / "log.mcap"), "-o", str(tmp_path / "ds")]
    assert runner.invoke(app, ["export", "lerobot", *args]).exit_code == 0
    before = (tmp_path / "ds" / "meta" / "info.json").read_bytes()
    assert "--force" in _fails(args + ["--fps", "10"])
    assert (tmp_path / "ds" / "meta" / "info.json").read_bytes() == before
    result = runner.invoke(app, ["export", "lerobot", *args, "--fps", "10", "--force"])
    assert result.exit_code == 0, result.output
    assert _open(tmp_path / "ds").fps == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "log.mcap"]


def test_force_never_replaces_a_folder_that_is_not_a_dataset(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    assert "not a LeRobot dataset" in _fails([str(tmp_path / "log.mcap"), "-o",
                                              str(tmp_path / "mine"), "--force"])
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"


def test_damaged_input_leaves_nothing(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "good.mcap")
    raw = (tmp_path / "good.mcap").read_bytes()
    (tmp_path / "bad.mcap").write_bytes(raw[: len(raw) // 3])
    out = _fails([str(tmp_path / "good.mcap"), str(tmp_path / "bad.mcap"), "-o",
                  str(tmp_path / "ds")])
    assert "bad.mcap" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap", "good.mcap"]


def test_bad_fps_is_refused(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    assert "--fps" in _fails([str(tmp_path / "log.mcap"), "-o", str(tmp_path / "ds"),
                              "--fps", "0"])


def test_a_missing_extra_is_one_line(tmp_path: Path, monkeypatch) -> None:
    import sys

    write_teleop_log(tmp_path / "log.mcap")
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if not installed
    out = _fails([str(tmp_path / "log.mcap"), "-o", str(tmp_path / "ds")])
    assert "export` extra" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.mcap"]


def test_episodes_with_and_without_a_wrist_pose_are_refused(tmp_path: Path) -> None:
    from dexemg_cli.hands.wave22 import joint_names
    from dexemg_cli.session import SessionWriter

    write_teleop_log(tmp_path / "a.mcap")
    names = joint_names("right")
    with SessionWriter(tmp_path / "b.mcap", {"hand_side": "right", "emg_sample_rate_hz": 500.0,
                                             "emg_channel_count": 8}) as w:
        for i in range(20):
            w.write_emg(10**18 + i * 20_000_000, np.zeros((10, 8), np.float32), 500.0)
            w.write_joint_positions("/teleop/command", 10**18 + i * 20_000_000, names,
                                    np.zeros(len(names)))
    out = _fails([str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "-o",
                  str(tmp_path / "ds")])
    assert "b.mcap has no wrist pose" in out
    assert not (tmp_path / "ds").exists()

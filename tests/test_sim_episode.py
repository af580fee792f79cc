"""`sim bench --loop --episodes`: each EMG trial saved as an episode file that the exports
take, with the simulator's measured joints and the judge's verdict."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session
from dexemg_cli.sim import bench
from dexemg_cli.sim.episode import episode_name, record_trial, task_text
from dexemg_cli.sim.loop_control import run_loop_benchmark
from dexemg_cli.sim.loop_spec import LoopBench

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_MODEL = ROOT / "sample_data" / "emg2pose-synthetic.pt"
runner = CliRunner()


@pytest.fixture(scope="module")
def episode(tmp_path_factory) -> tuple[Path, object, bench.TrialSetup]:
    folder = tmp_path_factory.mktemp("episodes")
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    result = record_trial(setup, LoopBench(model=SAMPLE_MODEL), "emg-closed", folder)
    return folder / episode_name("emg-closed", setup), result, setup


def test_episode_holds_the_trial(episode) -> None:
    path, result, setup = episode
    assert sorted(p.name for p in path.parent.iterdir()) == [path.name]  # no temporaries
    with Session(path) as s:
        ep = s.metadata["episode"]
        assert ep["success"] == result.result.success and ep["outcome"] == result.result.outcome
        assert ep["task"] == task_text(setup) and ep["category"] == "cylinder"
        command = s.joint_positions("/teleop/command")
        measured = s.joint_positions("/robot/joint_state")
        wrist = s.wrist_poses()
        t_emg, emg = s.emg()
    assert len(command.t_ns) == result.teleop.ticks
    np.testing.assert_array_equal(measured.t_ns, command.t_ns)
    assert measured.names == command.names
    # MuJoCo's servos track the commands: close, not equal.
    assert 0 < np.abs(measured.positions_rad - command.positions_rad).mean() < 0.2
    np.testing.assert_array_equal(wrist.t_ns, command.t_ns)
    np.testing.assert_allclose(np.linalg.norm(wrist.orientation_xyzw, axis=1), 1.0, atol=1e-9)
    assert 0.5 < wrist.position_m[:, 2].mean() < 1.5  # above the table, in the scene's world
    assert emg.shape[1] == 8 and len(t_emg) > 400 * (len(command.t_ns) / 50) * 0.9
    # The whole scene state, for rendering its video later (export.video): it fits the scene
    # rebuilt from the episode's record, and its wrist coordinates are the hand base's.
    from dexemg_cli.sim.episode import SCENE_STATE_TOPIC, qpos_names, replay_scene

    with Session(path) as s:
        state = s.joint_positions(SCENE_STATE_TOPIC)
        record = s.metadata["episode"]["scene"]
    np.testing.assert_array_equal(state.t_ns, command.t_ns)
    assert state.names == qpos_names(replay_scene(record).model)
    xyz = [state.names.index(f"wrist_free/p{c}") for c in "xyz"]
    # (the body pose MuJoCo computed at the start of the last physics step, 2 ms before qpos)
    np.testing.assert_allclose(state.positions_rad[:, xyz], wrist.position_m, atol=1e-3)


def test_episode_exports_to_both_formats(episode, tmp_path: Path) -> None:
    from tests.lerobot_reader import lerobot_dataset_class

    path, result, _ = episode
    out = runner.invoke(app, ["export", "lerobot", str(path.parent), "-o", str(tmp_path / "ds"),
                              "--no-video"])  # video: tests/test_export_video.py
    assert out.exit_code == 0, out.output
    ds = lerobot_dataset_class()("dexemg/teleop", root=tmp_path / "ds")
    assert ds.num_episodes == 1 and ds.fps == 50
    with Session(path) as s:
        measured = s.joint_positions("/robot/joint_state")
    assert len(ds) == len(measured.t_ns)
    last = ds[len(ds) - 1]
    assert last["next.success"].item() is bool(result.result.success)
    np.testing.assert_array_equal(last["observation.state"].numpy(),
                                  measured.positions_rad[-1].astype(np.float32))
    out = runner.invoke(app, ["export", "ros2", str(path), "-o", str(tmp_path / "bag.mcap")])
    assert out.exit_code == 0, out.output
    assert "/joint_states" in out.output


def test_cli_episodes_need_loop_and_a_free_folder(tmp_path: Path) -> None:
    result = runner.invoke(app, ["sim", "bench", "--episodes", str(tmp_path / "ep"),
                                 "--trials", "1"])
    assert result.exit_code == 2 and "--loop" in result.output
    (tmp_path / "ep").mkdir()
    (tmp_path / "ep" / "old.mcap").write_bytes(b"x")
    result = runner.invoke(app, ["sim", "bench", "--loop", "-m", str(SAMPLE_MODEL),
                                 "--episodes", str(tmp_path / "ep"), "--trials", "1"])
    assert result.exit_code == 2 and "--force" in result.output
    assert (tmp_path / "ep" / "old.mcap").read_bytes() == b"x"


def test_loop_benchmark_saves_every_trial(tmp_path: Path) -> None:
    config = bench.BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    spec = LoopBench(model=SAMPLE_MODEL, episodes=tmp_path)
    rows = run_loop_benchmark(config, spec, controls=("emg-open",))
    assert [p.name for p in tmp_path.iterdir()] == ["emg-open-trained-sphere-000.mcap"]
    with Session(tmp_path / "emg-open-trained-sphere-000.mcap") as s:
        assert s.metadata["episode"]["success"] == rows[0].result.success
        assert s.metadata["episode"]["control"] == "emg-open"

"""The MuJoCo world and the grasp benchmark: physics, metrics, seeds, rendering, CLI errors."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli import sim  # noqa: F401  (chooses the headless GL backend before mujoco loads)
from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.sim.bench import BenchConfig, BenchResult, run_benchmark, run_trial, trial_setup
from dexemg_cli.sim.objects import CATEGORIES, OBJECTS, SURFACE_ROLLING_M, get_object, objects_for
from dexemg_cli.sim.scene import (
    DEFAULT_TARGET_XY_M,
    HAND_PREFIX,
    TABLE_TOP_Z_M,
    Placement,
    SceneConfig,
    build_scene,
)
from dexemg_cli.sim.scripted import Oracle

runner = CliRunner()
NAMES = wave22.joint_names("right")


def test_scene_loads_and_steps() -> None:
    can = get_object("can_66mm")
    scene = build_scene(SceneConfig(objects=(Placement(can, (0.0, -0.1)),)))
    assert scene.joint_names == NAMES
    assert set(scene.actuator_ids) == set(NAMES)
    # servos are capped at the published efforts, joint by joint (looked up by name)
    efforts = dict(zip(NAMES, wave22.efforts("right"), strict=True))
    for name, actuator in scene.actuator_ids.items():
        assert scene.model.actuator_forcerange[actuator][1] == pytest.approx(efforts[name])
    scene.step(250)  # 0.5 s
    centre = scene.object_position()
    assert centre[2] == pytest.approx(TABLE_TOP_Z_M + can.half_height_m, abs=2e-3)
    assert scene.object_speed() < 1e-2
    assert not scene.hand_touches_object()


def test_hand_lowest_point_is_where_the_hand_meets_a_surface() -> None:
    """The hand's lowest point (what the operator watches come down at a set-down) equals the
    height at which MuJoCo's own distance query puts the nearest hand geom above the table, in
    open and closed postures with the hand tilted."""
    import mujoco

    from dexemg_cli.rotations import axis_rotation, matrix_to_quat_wxyz

    scene = build_scene(SceneConfig())
    m, d = scene.model, scene.data
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    wrist = m.body("wrist")
    free_adr = int(m.jnt_qposadr[wrist.jntadr[0]])
    hand_geoms = scene._hand_geom_ids()  # the order of hand_lowest_points_m
    fromto = np.zeros(6)
    for tilt_rad, closure in ((0.0, 0.0), (0.6, 0.5), (-0.9, 0.9), (np.pi, 0.3)):
        d.qpos[:] = m.qpos0
        for name in scene.joint_names:
            jid = m.joint(HAND_PREFIX + name).id
            lo, hi = m.jnt_range[jid]
            d.qpos[m.jnt_qposadr[jid]] = lo + closure * (hi - lo)
        d.qpos[free_adr:free_adr + 3] = (0.0, 0.0, TABLE_TOP_Z_M + 0.2)
        d.qpos[free_adr + 3:free_adr + 7] = matrix_to_quat_wxyz(axis_rotation("x", tilt_rad))
        mujoco.mj_forward(m, d)
        gaps = [mujoco.mj_geomDistance(m, d, g, table, 1.0, fromto) for g in hand_geoms]
        low = scene.hand_lowest_points_m()
        assert low[:, 2].min() == pytest.approx(TABLE_TOP_Z_M + min(gaps), abs=1e-4)
        for k, g in enumerate(hand_geoms):  # and where on a digit: the point nearest the table
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
                mujoco.mj_geomDistance(m, d, g, table, 1.0, fromto)
                np.testing.assert_allclose(low[k], fromto[:3], atol=1e-3)


def test_contact_with_a_soft_object_is_seen() -> None:
    setup = trial_setup(BenchConfig(), "trained", "deformable", 0)
    touching = []
    run_trial(setup, on_tick=lambda scene, t: touching.append((t, scene.hand_touches_object())))
    held = [touched for t, touched in touching if 2.0 <= t <= 3.0]  # lifted and carried
    before = [touched for t, touched in touching if t <= 0.5]  # hand far above
    assert all(held) and not any(before)


def test_hand_parts_touching_an_object_are_the_ones_in_contact_with_it() -> None:
    """Part by part, the same contacts as `hand_touches_object`: some part touches exactly when
    the hand does, and a held cylinder is touched by several digits, not by all of them."""
    setup = trial_setup(BenchConfig(), "trained", "cylinder", 0)
    seen = []

    def look(scene, t: float) -> None:
        parts = scene.hand_parts_touching()
        assert len(parts) == len(scene.hand_lowest_points_m())
        seen.append((t, scene.hand_touches_object(), parts.copy()))

    run_trial(setup, on_tick=look)
    assert all(parts.any() == touched for _, touched, parts in seen)
    carried = [parts for t, _, parts in seen if 2.0 <= t <= 3.0]
    assert all(2 <= parts.sum() < len(parts) for parts in carried)


def test_every_object_compiles_and_rests_on_the_table() -> None:
    placements = tuple(
        Placement(o, (-0.36 + 0.09 * (i % 8), 0.12 + 0.13 * (i // 8)))
        for i, o in enumerate(OBJECTS)
    )
    scene = build_scene(SceneConfig(objects=placements))
    scene.step(200)
    for i, obj in enumerate(OBJECTS):
        z = scene.object_position(i)[2]
        assert abs(z - (TABLE_TOP_Z_M + obj.half_height_m)) < 0.01, obj.name


def _pushed_rolling(obj_name: str, xy_m: tuple[float, float], speed_m_s: float,
                    seconds: float) -> tuple[float, float]:
    """(distance travelled in mm, speed left in mm/s) of a resting object set rolling along +x
    at `speed_m_s` (a sphere with the matching spin), after `seconds`."""
    obj = get_object(obj_name)
    scene = build_scene(SceneConfig(objects=(Placement(obj, xy_m),)))
    scene.step(300)  # settle
    start = scene.object_position().copy()
    dof = scene.model.joint(f"{scene.object_body_names[0]}_free").dofadr[0]
    scene.data.qvel[dof] = speed_m_s
    scene.data.qvel[dof + 4] = speed_m_s / obj.size_m[0]
    scene.step(int(round(seconds / scene.model.opt.timestep)))
    travelled = float(np.linalg.norm((scene.object_position() - start)[:2]))
    speed = float(np.linalg.norm(scene.data.qvel[dof:dof + 2]))
    return 1e3 * travelled, 1e3 * speed


@pytest.mark.parametrize(("name", "xy_m"), [("bead_22mm", (0.0, -0.1)),
                                            ("ball_65mm", (0.0, -0.1)),
                                            ("bead_22mm", DEFAULT_TARGET_XY_M)])
def test_a_sphere_set_rolling_on_the_table_or_tray_comes_to_rest(name, xy_m) -> None:
    """Rolling resistance where objects rest: a sphere pushed at 10 cm/s stops about where a
    rolling coefficient of 0.5 mm puts it (v^2 / (2 * 5/7 g mu / R): 16 mm for the 22 mm bead,
    46 mm for the 65 mm ball), where without it it rolled 300 mm in 3 s and went on."""
    radius_m = get_object(name).size_m[0]
    expected_mm = 1e3 * 0.1**2 / (2 * 5 / 7 * 9.81 * SURFACE_ROLLING_M / radius_m)
    travelled_mm, speed_mm_s = _pushed_rolling(name, xy_m, 0.1, 3.0)
    assert speed_mm_s < 1.0
    assert 0.7 * expected_mm < travelled_mm < 1.3 * expected_mm


def test_rolling_resistance_changes_only_the_object_surface_contacts() -> None:
    """The pair contacts keep MuJoCo's own mix of the two geoms (sliding friction, solver
    softness) and add rolling; a flat-faced object and a hand touching an object keep their
    contacts (condim 3 and 4)."""
    obj = get_object("ball_65mm")
    scene = build_scene(SceneConfig(objects=(Placement(obj, (0.0, -0.1)),)))
    scene.step(100)
    names = [(scene.model.geom(c.geom1).name, scene.model.geom(c.geom2).name)
             for c in scene.data.contact]
    table = [c for c, n in zip(scene.data.contact, names, strict=True) if "table" in n]
    assert table, names
    for contact in table:
        assert contact.dim == 6
        np.testing.assert_allclose(contact.friction[[0, 1, 3, 4]],
                                   [1.0, 1.0, SURFACE_ROLLING_M, SURFACE_ROLLING_M])
        assert contact.friction[2] <= 1e-5
        np.testing.assert_allclose(contact.solref, [0.012, 1.0])
        np.testing.assert_allclose(contact.solimp[:3], [0.925, 0.97, 0.001])
    cube = build_scene(SceneConfig(objects=(Placement(get_object("die_16mm"), (0.0, -0.1)),)))
    cube.step(100)
    assert {int(c.dim) for c in cube.data.contact} == {3}  # flat faces do not roll
    setup = trial_setup(BenchConfig(), "trained", "sphere", 0)
    hand_dims = set()

    def look(scene, t: float) -> None:
        for c in scene.data.contact:
            bodies = {int(scene.model.geom_bodyid[c.geom1]), int(scene.model.geom_bodyid[c.geom2])}
            if bodies & scene.hand_body_ids and not bodies <= scene.hand_body_ids:
                hand_dims.add(int(c.dim))

    run_trial(setup, on_tick=look)
    assert hand_dims == {4}


def test_each_category_has_trained_and_unseen_objects() -> None:
    for category in CATEGORIES:
        trained, unseen = objects_for(category, "trained"), objects_for(category, "unseen")
        assert trained and unseen
        assert not {o.name for o in trained} & {o.name for o in unseen}


def test_oracle_grasps_and_places_a_cylinder() -> None:
    result = run_trial(trial_setup(BenchConfig(), "trained", "cylinder", 0))
    assert result.grasped and not result.dropped
    assert result.success, result
    assert result.max_lift_m > 0.05


def test_opening_the_hand_in_transport_is_a_drop() -> None:
    setup = trial_setup(BenchConfig(), "trained", "cylinder", 0)

    def let_go(script, t_s: float) -> np.ndarray:
        if t_s >= script.phase_starts_s[script.phase_names.index("transport")] + 0.2:
            return script.open_rad
        return script.oracle_fingers(t_s)

    result = run_trial(setup, let_go, controller="open")
    assert result.grasped
    assert result.dropped
    assert result.outcome == "drop" and not result.success


def test_a_hand_that_never_closes_misses() -> None:
    setup = trial_setup(BenchConfig(), "trained", "sphere", 0)
    result = run_trial(setup, lambda script, t: script.open_rad, controller="open")
    assert result.outcome == "miss" and not result.grasped


def test_seeds_make_trials_repeatable() -> None:
    a = trial_setup(BenchConfig(seed=3), "novel", "sphere", 2)
    b = trial_setup(BenchConfig(seed=3), "novel", "sphere", 2)
    c = trial_setup(BenchConfig(seed=4), "novel", "sphere", 2)
    assert a == b
    assert a.object_xy_m != c.object_xy_m
    assert len(a.clutter) == BenchConfig().clutter_count
    first, second = run_trial(a), run_trial(b)
    assert first.outcome == second.outcome
    assert first.final_distance_m == second.final_distance_m


def test_benchmark_table_counts(tmp_path: Path) -> None:
    from dexemg_cli.sim.bench_report import markdown, write_reports

    config = BenchConfig(trials=2, conditions=("trained",), categories=("sphere",))
    result = run_benchmark(config, {"oracle": Oracle()})
    cells = result.table()["oracle"]["trained"]
    assert cells["sphere"].trials == 2
    assert cells["overall"].successes == sum(t.success for t in result.trials)
    text = markdown(result)
    assert "Trained objects" in text and "sphere SR" in text
    paths = write_reports(result, tmp_path)
    assert paths["png"].stat().st_size > 1000
    with pytest.raises(DexemgError, match="already exists"):
        write_reports(result, tmp_path)


def test_drop_rate_is_drops_over_grasps() -> None:
    from dexemg_cli.sim.bench import TrialResult

    def trial(grasped: bool, dropped: bool, success: bool) -> TrialResult:
        return TrialResult("oracle", "trained", "tiny", "cube_20mm", 0, grasped, dropped,
                           success, "x", 0.0, 0.0, 1.0, 1.0)

    config = BenchConfig(trials=4, conditions=("trained",), categories=("tiny",))
    result = BenchResult(config, [trial(True, False, True), trial(True, True, False),
                                  trial(False, False, False), trial(True, False, True)])
    cell = result.table()["oracle"]["trained"]["tiny"]
    assert cell.success_rate == pytest.approx(0.5)
    assert cell.drop_rate == pytest.approx(1 / 3)


def test_sim_robot_follows_commands_by_name() -> None:
    from dexemg_cli.sim.robot import SimRobot

    robot = SimRobot(scene="empty")
    target = {"right_index_MCP_FE": 0.8, "right_thumb_CMC_FE": 0.5}
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.3]
    for k in range(100):  # 1 s at 100 Hz, names in a shuffled order
        robot.send(k * 10_000_000, list(target)[::-1], np.array(list(target.values())[::-1]), T)
    q = robot.joint_positions()
    assert q["right_index_MCP_FE"] == pytest.approx(0.8, abs=0.05)
    assert q["right_thumb_CMC_FE"] == pytest.approx(0.5, abs=0.05)
    assert robot.sim_time_s == pytest.approx(0.99, abs=0.02)
    wrist = robot.scene.data.body("wrist").xpos
    assert wrist[2] == pytest.approx(TABLE_TOP_Z_M + 0.3, abs=0.01)
    with pytest.raises(DexemgError, match="not a joint"):
        robot.send(2_000_000_000, ["right_wrist_flex"], np.array([0.1]), None)
    with pytest.raises(DexemgError, match="NaN"):
        robot.send(2_000_000_000, ["right_index_PIP"], np.array([np.nan]), None)
    robot.close()


def test_render_png_is_not_empty(tmp_path: Path) -> None:
    """Rendered in a fresh process: MuJoCo fixes its GL backend at first import, and another
    test module may already have imported it with the default (windowed) backend."""
    import subprocess
    import sys

    from tests.render_support import render_env_or_skip

    env = render_env_or_skip()  # the backend that renders here (EGL, OSMesa or a display)
    out = tmp_path / "frame.png"
    command = [sys.executable, "-c", "from dexemg_cli.cli import main; main()", "sim", "render",
               "--category", "sphere", "--width", "96", "--height", "72", "-o", str(out)]
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    from PIL import Image

    image = np.asarray(Image.open(out))
    assert image.shape == (72, 96, 3)
    assert image.std() > 5.0  # a scene, not a blank frame
    again = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert again.returncode == 2 and "already exists" in again.stdout + again.stderr


def test_cli_rejects_unknown_object_and_names(tmp_path: Path) -> None:
    r = runner.invoke(app, ["sim", "render", "--object", "teapot", "-o", str(tmp_path / "x.png")])
    assert r.exit_code == 2 and "unknown object 'teapot'" in r.output
    r = runner.invoke(app, ["sim", "bench", "--categories", "blobs", "--trials", "1"])
    assert r.exit_code == 2 and "unknown object category 'blobs'" in r.output
    r = runner.invoke(app, ["sim", "bench", "--conditions", "moon", "--trials", "1"])
    assert r.exit_code == 2 and "unknown condition 'moon'" in r.output
    r = runner.invoke(app, ["sim", "render", "-o", str(tmp_path / "x.jpg")])
    assert r.exit_code == 2 and ".png" in r.output
    r = runner.invoke(app, ["sim", "bench", "--latch", "--trials", "1"])
    assert r.exit_code == 2 and "--latch needs --loop" in r.output


def test_cli_rejects_bad_checkpoints(tmp_path: Path) -> None:
    r = runner.invoke(app, ["sim", "bench", "--model", str(tmp_path / "none.pt"), "--trials", "1"])
    assert r.exit_code == 2 and "none.pt" in r.output
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    r = runner.invoke(app, ["sim", "bench", "--model", str(junk), "--trials", "1"])
    assert r.exit_code == 2 and "error" in r.output
    assert "Traceback" not in r.output


def test_cli_bench_prints_the_table() -> None:
    r = runner.invoke(app, ["sim", "bench", "--trials", "1", "--conditions", "trained",
                            "--categories", "sphere"])
    assert r.exit_code == 0, r.output
    assert "Trained objects" in r.output and "oracle" in r.output


def test_bench_report_has_a_crush_column_for_fragile_objects() -> None:
    from dexemg_cli.sim.bench import BenchResult, TrialResult
    from dexemg_cli.sim.bench_report import markdown

    config = BenchConfig(trials=2, conditions=("trained",), categories=("fragile", "sphere"))
    result = BenchResult(config)
    for cat, crushed in (("fragile", True), ("fragile", False), ("sphere", False),
                         ("sphere", False)):
        result.trials.append(TrialResult("oracle", "trained", cat, "x", 0, True, False,
                                         not crushed, "crushed" if crushed else "success",
                                         0.0, 0.1, 5.6, 1.0, crushed=crushed))
    md = markdown(result)
    assert "fragile crush" in md and "sphere crush" not in md
    assert "50% [9–91]" in md  # 1 of 2 crushed, with its Wilson interval
    cell = result.to_json()["table"]["oracle"]["trained"]["fragile"]
    assert cell["crushes"] == 1 and cell["crush_rate"] == 0.5


def _labelled_grasp_session(path: Path, category: str = "sphere") -> tuple[Path, np.ndarray]:
    """EMG, retargeted labels and one fully annotated grasp trial (all six phases)."""
    from dexemg_cli.session import SessionWriter

    t0 = 1_700_000_000_000_000_000
    rng = np.random.default_rng(0)
    lower, upper = wave22.joint_limits("right")
    seconds = 8.0
    with SessionWriter(path, {"session_id": "simtest", "hand_side": "right", "source": "test",
                              "emg_sample_rate_hz": 500.0, "emg_channel_count": 8}) as w:
        for i in range(int(seconds * 50)):
            w.write_emg(t0 + i * 20_000_000, rng.normal(0, 40, (10, 8)).astype(np.float32),
                        500.0)
        t = t0 + np.arange(int(seconds * 90), dtype=np.int64) * 11_111_111
        s = 0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, len(t)))
        labels = lower + (upper - lower) * (0.2 + 0.5 * s[:, None])
        w.write_joint_targets_batch(t, list(NAMES), labels, np.zeros(len(t)),
                                    np.zeros(len(t), bool), np.zeros(len(t), bool))
        edges = np.linspace(1.0, 7.0, 7)
        for k, phase in enumerate(("reach", "grasp", "lift", "transport", "place", "release")):
            w.write_segment(t0 + int(edges[k] * 1e9), t0 + int(edges[k + 1] * 1e9), "grasp",
                            category, 0, phase)
    return path, labels


def test_emg_control_replays_the_model_error(tmp_path: Path) -> None:
    from dexemg_cli.sim.emg import build_error_bank

    session, labels = _labelled_grasp_session(tmp_path / "grasp.mcap")
    lower, upper = wave22.joint_limits("right")
    mean_pose = (lower + upper) / 2
    ckpt = _mean_checkpoint(tmp_path / "mean.pt")
    bank = build_error_bank(ckpt, NAMES, session_path=session)
    assert set(bank.trials) == {"sphere"}
    trial = bank.trials["sphere"][0]
    # a constant-pose model's error is the mean pose minus the label, frame by frame
    assert np.all(np.abs(trial.error_rad.mean(axis=0)) > 0)
    assert bank.mae_rad == pytest.approx(np.mean(np.abs(mean_pose - labels)), rel=0.1)
    setup = trial_setup(BenchConfig(), "trained", "sphere", 0)
    source = bank.source_for("sphere", 0)
    result = run_trial(setup, source, controller="emg")
    assert result.controller == "emg"
    with pytest.raises(DexemgError, match="no grasp trial of category 'tiny'"):
        bank.source_for("tiny", 0)


def _mean_checkpoint(path: Path) -> Path:
    from dexemg_cli.model import Checkpoint, ModelConfig, save_checkpoint
    from dexemg_cli.model.hand import wave22_fingerprint

    lower, upper = wave22.joint_limits("right")
    mean_pose = (lower + upper) / 2
    return save_checkpoint(
        Checkpoint("mean", ModelConfig(), NAMES, np.zeros(8), np.full(8, 40.0), mean_pose,
                   baseline={"mean_pose_rad": mean_pose},
                   info={"hand": wave22_fingerprint("right")}), path)  # as `train` records it


def test_emg_session_without_labels_is_a_clear_error(tmp_path: Path, small_session: Path) -> None:
    ckpt = _mean_checkpoint(tmp_path / "mean.pt")
    r = runner.invoke(app, ["sim", "bench", "--model", str(ckpt),
                            "--emg-session", str(small_session), "--trials", "1"])
    assert r.exit_code == 2
    assert "no /robot/joint_targets" in r.output and "dexemg retarget" in r.output


def test_config_validation() -> None:
    with pytest.raises(DexemgError, match="at least 1"):
        BenchConfig(trials=0)
    with pytest.raises(DexemgError):
        dataclasses.replace(BenchConfig(), categories=())


def test_error_bank_draws_each_round_with_its_own_donning_and_noise() -> None:
    """The bank's synthetic rounds: each its own seed (same draw → same seed), the preset's
    rotation kept, and one round holds a complete grasp trial of every category."""
    from dexemg_cli.sim.emg import grasp_config
    from dexemg_cli.sim.objects import PUBLISHED_CATEGORIES
    from dexemg_cli.synth.engine import SynthEngine

    configs = [grasp_config(1, 0, 3, draw) for draw in (0, 1)]
    assert configs[0].seed != configs[1].seed
    assert grasp_config(1, 0, 3, 0) == configs[0]
    assert grasp_config(1, 0, 3).seed is None  # the session's own draw
    engines = [SynthEngine(c) for c in configs]
    assert {e.setup.armband_rotation_deg for e in engines} == {17.5}
    assert engines[0].setup.longitudinal_shift_mm != engines[1].setup.longitudinal_shift_mm
    engines[0].motion.extend_until(configs[0].duration_s)  # the protocol's timeline
    end_ns = engines[0].start_ns + int(configs[0].duration_s * 1e9)
    complete = {}
    for _start, stop, seg in engines[0].segments(end_ns, end_ns):
        if seg.label == "grasp" and stop <= end_ns:
            complete.setdefault(seg.object_category, set()).add(seg.phase)
    phases = {"reach", "grasp", "lift", "transport", "place", "release"}
    assert {c for c, got in complete.items() if got >= phases} == set(PUBLISHED_CATEGORIES)


def test_sim_robot_refuses_a_bad_command_with_the_outputs_check_before_applying_it() -> None:
    """SimRobot.send uses `teleop.robot_output.check_command`, like every other output: a
    malformed pose or a wrong-length command is refused before any joint target is set."""
    from dexemg_cli.sim.robot import SimRobot

    robot = SimRobot(scene="empty")
    before = robot.scene.data.ctrl.copy()
    bad_T = np.eye(4)
    bad_T[0, 3] = np.inf
    with pytest.raises(DexemgError, match="malformed hand base pose"):
        robot.send(0, ["right_index_PIP"], np.array([0.5]), bad_T)
    with pytest.raises(DexemgError, match="shape"):
        robot.send(0, ["right_index_PIP"], np.array([0.5, 0.1]), None)
    np.testing.assert_array_equal(robot.scene.data.ctrl, before)
    assert robot.commands == 0
    robot.close()

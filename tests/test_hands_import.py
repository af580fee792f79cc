"""`dexemg hand import`: a vendor URDF becomes a hand folder that retargets, projects and
simulates like wave22; the friction a new user hits is fixed (package paths, wrist orientation,
capsule fusion at exporter precision, progress in logs)."""

from __future__ import annotations

import re
import shutil
import tomllib
from dataclasses import replace
from pathlib import Path

import coal
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import robot as robot_module
from dexemg_cli.hands import wave22
from dexemg_cli.hands.anatomy import detect
from dexemg_cli.hands.imported import import_hand
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.hands.urdf import to_urdf
from dexemg_cli.retarget.config import load_config
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.session import Session
from dexemg_cli.teleop.projector import SafetyProjector
from tests.mesh_support import MeshJudge, mesh_hand, mesh_urdf  # noqa: F401
from tests.test_retarget_cli import _glove_session

runner = CliRunner()
DATA = Path(__file__).parent / "data"


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_import_writes_a_ready_hand_folder(mesh_urdf: Path, tmp_path: Path) -> None:  # noqa: F811
    out = tmp_path / "hand"
    r = runner.invoke(app, ["hand", "import", str(mesh_urdf), "-o", str(out), "--samples", "300"])
    assert r.exit_code == 0, r.output
    assert "22 / right" in r.output and "2 Default" in r.output
    for name in ("hand.toml", "hand.srdf", "proxies.json", "retarget-manus-25.toml",
                 "retarget-mediapipe-21.toml"):
        assert (out / name).is_file(), name
    assert not list(tmp_path.glob(".*partial"))
    cfg = tomllib.loads((out / "retarget-manus-25.toml").read_text())
    pairs = {p["human"]: p["robot"] for p in cfg["pairs"]}
    assert pairs["index_tip"] == "right_index_fingertip"
    assert pairs["thumb_distal"] == "right_thumb_distal"
    assert cfg["robot"]["wrist_in_base_rpy"] == [0.0, 0.0, 0.0]
    assert cfg["robot"]["wrist_in_base_xyz_m"] == [0.0, 0.0, 0.0]
    assert cfg["scale"]["robot_chain"][0] == "right_palm"
    again = runner.invoke(app, ["hand", "import", str(mesh_urdf), "-o", str(out)])
    assert again.exit_code == 2 and "--force" in again.output
    assert (out / "hand.toml").is_file()  # untouched
    forced = runner.invoke(app, ["hand", "import", str(mesh_urdf), "-o", str(out), "--force",
                                 "--samples", "100"])
    assert forced.exit_code == 0, forced.output
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "thesis.tex").write_text("years of work")
    r = runner.invoke(app, ["hand", "import", str(mesh_urdf), "-o", str(precious), "--force"])
    assert r.exit_code == 2 and "not an imported hand folder" in r.output
    assert (precious / "thesis.tex").read_text() == "years of work"
    show = runner.invoke(app, ["hand", "show", str(out)])
    assert show.exit_code == 0, show.output
    assert "right_thumb_CMC_FE" in show.output and "3.300" in show.output
    assert "17 mesh proxies" in show.output


def test_a_vendor_srdf_replaces_the_sampled_matrix(mesh_hand: Path, mesh_urdf: Path,  # noqa: F811
                                                   tmp_path: Path) -> None:
    from dexemg_cli.hands.acm import read_srdf

    srdf = tmp_path / "vendor.srdf"
    srdf.write_text((mesh_hand / "hand.srdf").read_text())
    out = tmp_path / "h"
    r = runner.invoke(app, ["hand", "import", str(mesh_urdf), "-o", str(out), "--srdf", str(srdf)])
    assert r.exit_code == 0, r.output
    assert "18 from SRDF" in r.output
    assert read_srdf(out / "hand.srdf") == read_srdf(srdf)
    assert load_robot(out).allowed_pairs == read_srdf(srdf)


def test_wrist_orientation_is_detected_and_can_be_overridden(tmp_path: Path) -> None:
    """quad16 (base x distal, z dorsal) reads as its documented rotation; a flag overrides."""
    a = detect(load_robot(DATA / "quad16.urdf"))
    np.testing.assert_allclose(a.wrist_in_base_rpy, [np.pi / 2, 0.0, np.pi / 2], atol=1e-9)
    assert [f.name for f in a.fingers] == ["thumb", "index", "middle", "ring"]
    assert [f.tip for f in a.fingers] == ["f0_tip", "f1_tip", "f2_tip", "f3_tip"]
    assert detect(load_robot("wave22", "left")).side == "left"
    out = tmp_path / "q"
    r = runner.invoke(app, ["hand", "import", str(DATA / "quad16.urdf"), "-o", str(out),
                            "--samples", "100", "--wrist-rpy", "0.1", "0.2", "0.3"])
    assert r.exit_code == 0, r.output
    assert "by geometry" in r.output and "(given)" in r.output
    cfg = tomllib.loads((out / "retarget-manus-25.toml").read_text())
    assert cfg["robot"]["wrist_in_base_rpy"] == [0.1, 0.2, 0.3]
    hand = tomllib.loads((out / "hand.toml").read_text())["hand"]
    np.testing.assert_allclose(hand["detected_wrist_in_base_rpy"], [np.pi / 2, 0, np.pi / 2])


def test_retarget_an_imported_mesh_hand_without_collisions(
        mesh_hand: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: F811
    from dexemg_cli.commands import retarget as retarget_command

    monkeypatch.setattr(retarget_command, "PROGRESS_AFTER_S", 0.0)  # as if the run were long
    src = _glove_session(tmp_path / "s.mcap", n=90)
    out = tmp_path / "out.mcap"
    r = runner.invoke(app, ["retarget", str(src), "-o", str(out), "--robot", str(mesh_hand)])
    assert r.exit_code == 0, r.output
    assert re.search(r"retarget: 90/90 frames \(100 %\)", r.output)  # progress without a TTY
    jt = Session(out).joint_targets()
    robot = load_robot(mesh_hand)
    assert jt.names == robot.joint_names
    judge = MeshJudge(robot)
    assert not any(judge(q) for q in jt.positions_rad)
    assert np.nanmedian(jt.residual_m) < 0.01
    left = _glove_session(tmp_path / "left.mcap", n=20, side="left")
    r = runner.invoke(app, ["retarget", str(left), "-o", str(tmp_path / "l.mcap"), "--robot",
                            str(mesh_hand)])
    assert r.exit_code == 2 and "left hand's session" in r.output
    assert not (tmp_path / "l.mcap").exists()


@pytest.mark.parametrize("proxy", ["auto", "convex"])
def test_emitted_frames_never_collide_on_the_original_meshes(
        mesh_hand: Path, mesh_urdf: Path, tmp_path: Path, proxy: str) -> None:  # noqa: F811
    """Targets that push fingertips through each other: the proxies keep every emitted pose
    free on the original meshes (minus allowed pairs), judged by pinocchio's own loop. Convex
    proxies take the branch-and-bound exact check, auto ones (mostly capsules) the C++ pass."""
    hand = mesh_hand
    if proxy != "auto":
        hand = tmp_path / "h"
        import_hand(mesh_urdf, hand, proxy=proxy, samples=300)
    rt = Retargeter(load_config(hand / "retarget-manus-25.toml"), use_cache=False)
    assert rt.collision.narrow == (proxy == "convex")
    robot = rt.robot
    judge = MeshJudge(robot)
    rng = np.random.default_rng(0)
    names = rt.frames
    base = robot.frame_positions(robot.neutral(), names)
    thumb, index = names.index("right_thumb_fingertip"), names.index("right_index_fingertip")
    middle = names.index("right_middle_fingertip")
    collided = 0
    for i in range(120):
        q = rng.uniform(robot.lower_rad, robot.upper_rad)
        targets = robot.frame_positions(q, names) if i % 3 else base.copy()
        if i % 3 == 0:  # thumb pushed 10 mm through the index tip, index into middle
            targets[thumb] = base[index] + 0.01 * (base[index] - base[thumb]) / np.linalg.norm(
                base[index] - base[thumb])
            targets[index] = base[middle]
        res = rt.solve_targets(targets, 1 / 90)
        collided += res.in_collision
        assert not judge(res.q_rad), judge.colliding_pairs(res.q_rad)
    assert collided > 0  # the stream did reach contact


def test_safety_projector_accepts_the_hand_folder(mesh_hand: Path) -> None:  # noqa: F811
    proj = SafetyProjector(robot=str(mesh_hand))
    robot = proj.robot
    q = robot.neutral()
    q[robot.joint_names.index("right_index_MCP_AA")] = 0.3491
    q[robot.joint_names.index("right_middle_MCP_AA")] = -0.3491
    assert proj.distance_m(q) < 0
    safe, changed = proj.project(q, robot.neutral())
    assert changed and proj.distance_m(safe) >= 0 and not MeshJudge(robot)(safe)


def test_package_paths_resolve_from_parent_folders_or_say_where_they_looked(
        mesh_urdf: Path, tmp_path: Path) -> None:  # noqa: F811
    # the URDF moved away from its package: the error lists every folder searched
    lone = tmp_path / "elsewhere" / "hand.urdf"
    lone.parent.mkdir()
    shutil.copy(mesh_urdf, lone)
    with pytest.raises(DexemgError) as e:
        load_robot(lone)
    msg = str(e.value)
    assert "Searched" in msg and str(lone.parent) in msg and "contains PKG" in msg
    r = runner.invoke(app, ["hand", "import", str(lone), "-o", str(tmp_path / "h")])
    assert r.exit_code == 2 and "Searched" in r.output and "Traceback" not in r.output
    # --package-dir: the folder above the package
    root = mesh_urdf.parents[2]
    r = runner.invoke(app, ["hand", "import", str(lone), "-o", str(tmp_path / "h"),
                            "--package-dir", str(root), "--samples", "100"])
    assert r.exit_code == 0, r.output
    assert load_robot(tmp_path / "h").n_joints == 22


def test_capsules_written_at_six_decimals_still_fuse(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Oblique capsules (irrational cylinder poses) exported at 6 decimals fuse back."""
    spec = wave22.spec("right")
    rng = np.random.default_rng(0)
    bodies = []
    for b in spec.bodies:
        geoms = tuple(
            replace(g, from_m=tuple(np.add(g.from_m, rng.uniform(-2e-3, 2e-3, 3))),
                    to_m=tuple(np.add(g.to_m, rng.uniform(-2e-3, 2e-3, 3))))
            if g.kind == "capsule" else g for g in b.geoms)
        bodies.append(replace(b, geoms=geoms))
    text = to_urdf(replace(spec, bodies=tuple(bodies)))
    rounded = re.sub(r"-?\d+\.\d+(?:e-?\d+)?", lambda m: f"{float(m.group()):.6f}", text)
    path = tmp_path / "oblique_6dp.urdf"
    path.write_text(rounded)
    robot = load_robot(path)
    assert len(robot.fused) == text.count("_cap0") == 15
    assert not any(isinstance(o.geometry, coal.Sphere)
                   for o in robot.collision_model.geometryObjects)
    # an absolute micrometre, the old rule, misses some of them
    monkeypatch.setattr(robot_module, "_FUSE_RELATIVE", 0.0)
    assert len(load_robot(path).fused) < 15


def test_wrong_wrist_orientation_warns_with_the_detected_one(mesh_hand: Path,  # noqa: F811
                                                             tmp_path: Path) -> None:
    cfg = (mesh_hand / "retarget-manus-25.toml").read_text().replace(
        "wrist_in_base_rpy = [0.0, 0.0, 0.0]", "wrist_in_base_rpy = [1.5708, 0.0, 0.0]")
    bad = mesh_hand.parent / "wrong-wrist.toml"
    bad.write_text(cfg.replace('hand = "."', f'hand = "{mesh_hand.name}"'))
    src = _glove_session(tmp_path / "s.mcap", n=60)
    r = runner.invoke(app, ["retarget", str(src), "-o", str(tmp_path / "o.mcap"),
                            "--config", str(bad)])
    assert r.exit_code == 0, r.output
    assert "implausible" in r.output and "suggest wrist_in_base_rpy = [0.0, 0.0, 0.0]" in r.output


def test_bad_imports_exit_2_with_one_line(tmp_path: Path) -> None:
    r = runner.invoke(app, ["hand", "import", str(tmp_path / "none.urdf"), "-o",
                            str(tmp_path / "h")])
    assert r.exit_code == 2 and "does not exist" in r.output
    r = runner.invoke(app, ["hand", "import", str(DATA / "quad16.urdf"), "-o",
                            str(tmp_path / "h"), "--proxy", "sphere"])
    assert r.exit_code == 2 and "--proxy" in r.output
    r = runner.invoke(app, ["hand", "import", str(DATA / "quad16.urdf"), "-o",
                            str(tmp_path / "h"), "--side", "middle"])
    assert r.exit_code == 2 and "right or left" in r.output
    with pytest.raises(DexemgError, match="not an imported hand"):
        load_robot(tmp_path)
    assert not (tmp_path / "h").exists()
    (tmp_path / "hand.toml").write_text('[hand]\nurdf = "x.urdf"\nside = "middle"\n')
    with pytest.raises(DexemgError, match="hand.side") as e:
        load_robot(tmp_path)
    assert "\n" not in str(e.value)


def test_simulator_builds_the_imported_hand_from_its_urdf(mesh_hand: Path) -> None:  # noqa: F811
    """MuJoCo's URDF compiler + our servos (efforts from the URDF) + proxies for contact."""
    import mujoco

    from dexemg_cli.sim.scene import HAND_PREFIX, SceneConfig, build_scene

    robot = load_robot(mesh_hand)
    scene = build_scene(SceneConfig(hand_mjcf=mesh_hand / "hand.xml"))
    assert set(scene.joint_names) == set(robot.joint_names)
    m = scene.model
    effort = {n: robot.model.effortLimit[robot.model.joints[robot.model.getJointId(n)].idx_v]
              for n in robot.joint_names}
    for n in robot.joint_names:
        assert m.actuator_forcerange[m.actuator(HAND_PREFIX + n).id][1] == pytest.approx(effort[n])
    hand_geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith(HAND_PREFIX)]
    assert len(hand_geoms) == len(robot.collision_model.geometryObjects)
    assert {int(m.geom_type[g]) for g in hand_geoms} <= {int(mujoco.mjtGeom.mjGEOM_CAPSULE),
                                                          int(mujoco.mjtGeom.mjGEOM_MESH)}
    # the servos drive the hand to a collision-free grasp-like pose
    q = robot.neutral()
    for k, n in enumerate(robot.joint_names):
        if n.endswith(("_PIP", "_DIP")):
            q[k] = 0.8
    scene.set_joint_targets(robot.joint_names, q)
    scene.step(500)
    measured = dict(zip(scene.joint_names, scene.joint_positions(), strict=True))
    err = [abs(measured[n] - q[k]) for k, n in enumerate(robot.joint_names)]
    assert max(err) < 0.05
    # kinematics agree with pinocchio at that pose
    mj = mujoco.MjModel.from_xml_path(str(mesh_hand / "hand.xml"))
    d = mujoco.MjData(mj)
    for k, n in enumerate(robot.joint_names):
        d.qpos[mj.jnt_qposadr[mj.joint(n).id]] = q[k]
    mujoco.mj_kinematics(mj, d)
    np.testing.assert_allclose(d.site("right_middle_fingertip").xpos,
                               robot.frame_positions(q, ["right_middle_fingertip"])[0], atol=1e-9)


def test_a_model_for_one_hand_refuses_to_drive_another(mesh_hand: Path) -> None:  # noqa: F811
    from dexemg_cli.hands.robot import require_same_joints

    imported = load_robot(mesh_hand)
    require_same_joints(wave22.joint_names("right"), imported)  # same joints: fine
    quad = load_robot(DATA / "quad16.urdf")
    with pytest.raises(DexemgError, match="trained on another hand's labels") as e:
        require_same_joints(wave22.joint_names("right"), quad, "checkpoint m.pt")
    assert "\n" not in str(e.value) and "'quad16'" in str(e.value)


def test_a_bare_mesh_urdf_with_designed_overlaps_points_to_hand_import(
        mesh_urdf: Path, tmp_path: Path) -> None:  # noqa: F811
    src = _glove_session(tmp_path / "s.mcap", n=20)
    cfg = tmp_path / "bare.toml"
    shipped = (DATA.parent.parent / "src/dexemg_cli/retarget/configs/wave22-manus-25.toml")
    cfg.write_text(shipped.read_text().replace('name = "wave22"', f'urdf = "{mesh_urdf}"')
                   .replace("{side}_palm_center", "{side}_palm"))
    r = runner.invoke(app, ["retarget", str(src), "-o", str(tmp_path / "o.mcap"),
                            "--config", str(cfg)])
    assert r.exit_code == 2 and "neutral pose" in r.output and "hand import" in r.output
    assert "right_palm_0" in r.output and "Traceback" not in r.output


def test_wrist_detection_recovers_an_arbitrary_mounting(tmp_path: Path) -> None:
    """wave22 under a base link turned by an arbitrary rotation: the detected wrist orientation
    is that rotation (the glove's wrist frame is wave22's palm frame)."""
    rpy = (0.3, -0.2, 0.5)
    text = wave22.urdf_path().read_text().replace(
        '<link name="right_palm">',
        '<link name="mount"/>\n  <joint name="mount_fixed" type="fixed">'
        f'<origin xyz="0.01 0.02 0.03" rpy="{rpy[0]} {rpy[1]} {rpy[2]}"/>'
        '<parent link="mount"/><child link="right_palm"/></joint>\n  <link name="right_palm">', 1)
    path = tmp_path / "mounted_right.urdf"
    path.write_text(text)
    a = detect(load_robot(path))
    np.testing.assert_allclose(a.wrist_in_base_rpy, rpy, atol=1e-6)
    np.testing.assert_allclose(a.wrist_in_base_xyz_m, (0.01, 0.02, 0.03), atol=1e-9)
    assert a.side == "right" and a.root == "right_palm"


def test_import_retarget_simulate_chain(mesh_hand: Path, tmp_path: Path) -> None:  # noqa: F811
    """The labels retargeted onto the imported hand drive its simulated twin."""
    from dexemg_cli.sim.scene import SceneConfig, build_scene

    src = _glove_session(tmp_path / "s.mcap", n=90)
    out = tmp_path / "labels.mcap"
    r = runner.invoke(app, ["retarget", str(src), "-o", str(out), "--robot", str(mesh_hand)])
    assert r.exit_code == 0, r.output
    jt = Session(out).joint_targets()
    scene = build_scene(SceneConfig(hand_mjcf=mesh_hand / "hand.xml"))
    for q in jt.positions_rad:  # 90 Hz labels, 2 ms physics steps
        scene.set_joint_targets(jt.names, q)
        scene.step(6)
    scene.step(250)  # settle on the last label
    measured = dict(zip(scene.joint_names, scene.joint_positions(), strict=True))
    err = np.array([measured[n] - jt.positions_rad[-1][k] for k, n in enumerate(jt.names)])
    assert np.abs(err).max() < 0.05


def test_fingers_are_found_below_a_wrist_joint_and_past_a_sensor(tmp_path: Path) -> None:
    """forearm → (wrist joint) → palm, with a camera link on the forearm: the palm is still
    the palm, and the wrist joint is no finger."""
    text = wave22.urdf_path().read_text().replace(
        '<link name="right_palm">',
        '<link name="forearm"/>\n  <link name="camera"/>\n'
        '  <joint name="camera_fixed" type="fixed"><origin xyz="0 0.05 -0.1" rpy="0 0 0"/>'
        '<parent link="forearm"/><child link="camera"/></joint>\n'
        '  <joint name="wrist_FE" type="revolute"><origin xyz="0 0 0.02" rpy="0 0 0"/>'
        '<parent link="forearm"/><child link="right_palm"/><axis xyz="1 0 0"/>'
        '<limit lower="-0.5" upper="0.5" effort="5" velocity="3"/></joint>\n'
        '  <link name="right_palm">', 1)
    path = tmp_path / "armed_right.urdf"
    path.write_text(text)
    a = detect(load_robot(path))
    assert a.root == "right_palm" and len(a.fingers) == 5
    assert a.fingers[0].tip == "right_thumb_fingertip"
    np.testing.assert_allclose(a.wrist_in_base_xyz_m, (0.0, 0.0, 0.02), atol=1e-9)
    np.testing.assert_allclose(a.wrist_in_base_rpy, (0.0, 0.0, 0.0), atol=1e-6)


def test_teleop_drives_the_imported_hand_in_the_simulator(mesh_hand: Path,  # noqa: F811
                                                         tmp_path: Path) -> None:
    """import → teleop --hand HAND_DIR --sim: the imported hand's limits, projector and MJCF;
    every command finite, within its limits and free on the original meshes."""
    from tests.teleop_support import write_checkpoint, write_session

    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "run.mcap"
    r = runner.invoke(app, ["teleop", "--sim", "--hand", str(mesh_hand), "--model", str(ckpt),
                            "--emg", f"replay:{session}", "--duration", "0.6s", "--no-panel",
                            "--log", str(log)])
    assert r.exit_code == 0, r.output
    meta = Session(log).metadata["teleop"]
    assert meta["hand"] == str(mesh_hand)
    cmd = Session(log).joint_positions("/teleop/command")
    robot = load_robot(mesh_hand)
    order = [cmd.names.index(n) for n in robot.joint_names]
    q = np.asarray(cmd.positions_rad)[:, order]
    assert len(q) > 10 and np.isfinite(q).all()
    assert (q >= robot.lower_rad - 1e-9).all() and (q <= robot.upper_rad + 1e-9).all()
    judge = MeshJudge(robot)
    assert not any(judge(row) for row in q)


def test_teleop_refuses_a_hand_the_model_was_not_trained_for(tmp_path: Path) -> None:
    from tests.teleop_support import write_checkpoint, write_session

    session = write_session(tmp_path / "s.mcap", duration_s=0.5)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    for hand, message in ((DATA / "quad16.urdf", "trained on another hand's labels"),
                          (tmp_path, "is not an imported hand"),
                          (tmp_path / "nope", "neither a built-in hand")):
        r = runner.invoke(app, ["teleop", "--hand", str(hand), "--model", str(ckpt),
                                "--emg", f"replay:{session}", "--duration", "0.2s",
                                "--no-panel"])
        assert r.exit_code == 2, r.output
        assert message in r.output and "Traceback" not in r.output

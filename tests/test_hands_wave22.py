"""The wave22 hand: shipped URDF/MJCF match the spec, in joints, limits, kinematics and size."""

from __future__ import annotations

import tomllib
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.hands.spec import forward_kinematics

# The hand's published joint table: lower, upper, effort.
_TABLE = {
    "thumb_CMC_FE": (-0.1745, 1.9199, 3.3),
    "thumb_CMC_AA": (-0.3491, 0.3491, 3.3),
    "thumb_MCP_FE": (-0.5236, 1.3963, 1.864),
    "thumb_MCP_AA": (-0.3491, 0.3491, 1.864),
    "thumb_IP": (0.0, 1.7453, 0.638),
    "pinky_CMC": (0.0, 0.2618, 0.53),
}
for _f in ("index", "middle", "ring", "pinky"):
    _TABLE[f"{_f}_MCP_FE"] = (-0.1745, 1.5708, 1.864)
    _TABLE[f"{_f}_MCP_AA"] = (-0.3491, 0.3491, 1.864)
    _TABLE[f"{_f}_PIP"] = (0.0, 1.7453, 0.638)
    _TABLE[f"{_f}_DIP"] = (0.0, 1.3963, 0.189)


def _random_q(side: str, n: int, seed: int = 0) -> np.ndarray:
    lo, hi = wave22.joint_limits(side)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, 22))


def test_shipped_files_are_what_the_spec_generates() -> None:
    for path, text in wave22.generated_files().items():
        stale = f"{path.name} is stale: run python -m dexemg_cli.hands.wave22"
        assert path.read_text() == text, stale


@pytest.mark.parametrize("side", ["right", "left"])
def test_joint_table_matches_published_layout(side: str) -> None:
    names = wave22.joint_names(side)
    assert len(names) == 22 and len(set(names)) == 22
    assert names[0] == f"{side}_thumb_CMC_FE" and names[5] == f"{side}_index_MCP_FE"
    assert names[17] == f"{side}_pinky_CMC" and names[-1] == f"{side}_pinky_DIP"
    lo, hi = wave22.joint_limits(side)
    eff = wave22.efforts(side)
    for i, n in enumerate(names):
        ref = _TABLE[n.removeprefix(f"{side}_")]
        assert (lo[i], hi[i], eff[i]) == pytest.approx(ref)


@pytest.mark.parametrize("side", ["right", "left"])
def test_urdf_forward_kinematics_matches_spec(side: str) -> None:
    robot = load_robot("wave22", side)
    spec = wave22.spec(side)
    frames = spec.frame_names()
    assert set(frames) <= set(robot.frames)
    data = robot.model.createData()
    for q in _random_q(side, 20, seed=1):
        pin.framesForwardKinematics(robot.model, data, robot.to_pin(q))
        ref = forward_kinematics(spec, dict(zip(robot.joint_names, q, strict=True)))
        for f in frames:
            got = data.oMf[robot.frame_id(f)].translation
            np.testing.assert_allclose(got, ref[f], atol=1e-9, err_msg=f)


@pytest.mark.parametrize("side", ["right", "left"])
def test_mjcf_matches_spec(side: str) -> None:
    m = mujoco.MjModel.from_xml_path(str(wave22.mjcf_path(side)))
    d = mujoco.MjData(m)
    names = wave22.joint_names(side)
    assert [m.actuator(i).name for i in range(m.nu)] == list(names)
    spec = wave22.spec(side)
    for i, n in enumerate(names):
        act = m.actuator(n)
        assert m.joint(act.trnid[0]).name == n
        assert act.forcerange[1] == pytest.approx(wave22.efforts(side)[i])
    for q in _random_q(side, 10, seed=2):
        for n, v in zip(names, q, strict=True):
            d.joint(n).qpos[0] = v
        mujoco.mj_kinematics(m, d)
        ref = forward_kinematics(spec, dict(zip(names, q, strict=True)))
        for f in spec.frame_names():
            np.testing.assert_allclose(d.site(f).xpos, ref[f], atol=1e-9, err_msg=f)


def test_size_and_mass_match_the_real_hand() -> None:
    robot = load_robot("wave22")
    p = robot.frame_positions(
        robot.neutral(), ["right_middle_fingertip", "right_index_MCP", "right_pinky_MCP"]
    )
    assert np.linalg.norm(p[0]) == pytest.approx(0.203, abs=0.002)
    assert np.linalg.norm(p[1] - p[2]) == pytest.approx(0.061, abs=0.002)
    mass = sum(robot.model.inertias[i].mass for i in range(robot.model.njoints))
    assert mass == pytest.approx(1.24, abs=0.03)


def test_left_hand_mirrors_the_right() -> None:
    q = _random_q("right", 1, seed=3)[0]
    right = load_robot("wave22", "right")
    left = load_robot("wave22", "left")
    fr = [f"right_{f}_fingertip" for f in ("thumb", "index", "pinky")]
    pr = right.frame_positions(q, fr)
    pl = left.frame_positions(q, [f.replace("right_", "left_") for f in fr])
    np.testing.assert_allclose(pl, pr * np.array([-1.0, 1.0, 1.0]), atol=1e-12)


def test_rest_pose_is_collision_free_in_mujoco() -> None:
    m = mujoco.MjModel.from_xml_path(str(wave22.mjcf_path()))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 0


def test_unknown_side_is_rejected() -> None:
    with pytest.raises(DexemgError, match="right.*left"):
        wave22.urdf_path("middle")


# --- positive joint directions agree with the vendor's hand ------------------------------------
_VENDOR_DIRECTIONS = Path(__file__).parent / "data" / "vendor_joint_directions.toml"


def _anatomical_axes(robot, side: str) -> dict[str, np.ndarray]:
    """Unit anatomical axes of a hand at q = 0, from its own frames (not its model axes).

    distal: wrist → middle MCP; ulnar: index MCP → pinky MCP, made orthogonal to distal;
    palmar: the palm normal, distal × ulnar on a right hand and ulnar × distal on a left one
    (a left hand is a right hand mirrored in space).
    """
    wrist, middle, index, pinky, thumb_cmc = robot.frame_positions(
        robot.neutral(),
        [f"{side}_{n}" for n in ("wrist", "middle_MCP", "index_MCP", "pinky_MCP", "thumb_CMC")],
    )
    distal = (middle - wrist) / np.linalg.norm(middle - wrist)
    ulnar = pinky - index
    ulnar = ulnar - distal * (ulnar @ distal)
    ulnar /= np.linalg.norm(ulnar)
    palmar = np.cross(distal, ulnar) if side == "right" else np.cross(ulnar, distal)
    # the frame is the anatomical one: the thumb's base lies on the palmar side of the palm
    assert (thumb_cmc - wrist) @ palmar > 0.005
    return {"distal": distal, "proximal": -distal, "ulnar": ulnar, "radial": -ulnar,
            "palmar": palmar, "dorsal": -palmar}


def _fingertip_of(joint: str) -> str:
    return joint.split("_", 1)[0] + "_fingertip"


@pytest.mark.parametrize("side", ["right", "left"])
def test_positive_directions_match_the_vendor_hand(side: str) -> None:
    """Each joint at +0.3 rad moves its fingertip the vendor's way, on both hands (pinocchio)."""
    table = tomllib.loads(_VENDOR_DIRECTIONS.read_text())
    angle, floor_m = table["test_angle_rad"], table["min_displacement_m"]
    robot = load_robot("wave22", side)
    axes = _anatomical_axes(robot, side)
    assert {n.removeprefix(f"{side}_") for n in robot.joint_names} == set(table["joints"])
    wrong = []
    for joint, directions in table["joints"].items():
        tip = [f"{side}_{_fingertip_of(joint)}"]
        q = robot.neutral()
        before = robot.frame_positions(q, tip)[0]
        q[robot.joint_names.index(f"{side}_{joint}")] = angle
        moved_m = robot.frame_positions(q, tip)[0] - before
        for d in directions:
            along_m = float(moved_m @ axes[d])
            if along_m < floor_m:
                wrong.append(f"{joint}: {along_m * 1000:+.1f} mm {d}")
    assert not wrong, "joints moving against the vendor's convention: " + "; ".join(wrong)


def _legacy_spec(side: str):
    """wave22 as it was before the convention change: the six abduction axes reversed."""
    from dataclasses import replace

    sp = wave22.spec(side)
    bodies = tuple(
        replace(b, joints=tuple(replace(j, axis=tuple(-a for a in j.axis)) if "_AA" in j.name
                                else j for j in b.joints))
        for b in sp.bodies)
    return replace(sp, bodies=bodies)


@pytest.mark.parametrize("side", ["right", "left"])
def test_retargeting_gives_the_old_labels_with_the_abduction_joints_negated(
        side: str, tmp_path: Path) -> None:
    """The same glove stream on today's wave22 and on the legacy one: same fingertips, the
    labels equal up to the sign of the six AA joints (the change is a relabelling)."""
    from dexemg_cli.hands.human import HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD, HumanHand
    from dexemg_cli.hands.urdf import to_urdf
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.pipeline import retarget_frames
    from dexemg_cli.retarget.solver import Retargeter

    urdf = tmp_path / f"legacy_{side}.urdf"
    urdf.write_text(to_urdf(_legacy_spec(side)))
    human = HumanHand(side=side)
    t = np.linspace(0.0, 1.0, 40)[:, None]
    lo, hi = HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD
    angles = lo + (hi - lo) * (0.5 + 0.3 * np.sin(2 * np.pi * t + np.arange(20)))
    keypoints = human.forward_kinematics(angles)
    t_ns = (t[:, 0] * 1e9).astype(np.int64)
    labels = {}
    for name, robot in (("today", load_robot("wave22", side)),
                        ("legacy", load_robot(str(urdf), side))):
        rt = Retargeter(load_config("wave22-manus-25"), side=side, robot=robot)
        rt.calibrate_scale(keypoints)
        frames = retarget_frames(rt, t_ns, keypoints, None)
        labels[name] = (frames.names, frames.positions_rad, robot)
    names, today, robot = labels["today"]
    legacy_names, legacy_q, legacy_robot = labels["legacy"]
    assert set(legacy_names) == set(names)  # a URDF hand keeps URDF order: compare by name
    old = legacy_q[:, [legacy_names.index(n) for n in names]]
    sign = np.array([-1.0 if "_AA" in n else 1.0 for n in names])
    np.testing.assert_allclose(today, old * sign, atol=1e-6)
    tips = [f"{side}_{f}_fingertip" for f in ("thumb", "index", "pinky")]
    for q_today, q_old in zip(today[::8], legacy_q[::8], strict=True):
        np.testing.assert_allclose(robot.frame_positions(q_today, tips),
                                   legacy_robot.frame_positions(q_old, tips), atol=1e-9)
    assert np.abs(today[:, sign < 0]).max() > 0.05  # the abduction joints did move

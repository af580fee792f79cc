"""Retarget configs: shipped ones load; bad configs and URDFs fail with a clear message."""

from __future__ import annotations

from pathlib import Path

import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.retarget.config import builtin_config_names, load_config, parse_config
from dexemg_cli.retarget.solver import Retargeter

DATA = Path(__file__).parent / "data"


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Collision-pair caches go to the test's own folder, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))

_MINIMAL = """
[robot]
name = "wave22"
[human]
skeleton = "manus-25"
[[pairs]]
human = "index_tip"
robot = "{side}_index_fingertip"
"""


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_configs_build_for_both_sides() -> None:
    assert {"wave22-manus-25", "wave22-mediapipe-21"} <= set(builtin_config_names())
    for name in ("wave22-manus-25", "wave22-mediapipe-21"):
        cfg = load_config(name)
        for side in ("right", "left"):
            rt = Retargeter(cfg, side=side)
            assert rt.frames[0].startswith(side)
            assert len(rt.frames) == 11


def test_unknown_robot_frame_lists_valid_frames(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, _MINIMAL.replace("index_fingertip", "index_nail")))
    with pytest.raises(DexemgError, match=r"no frame 'right_index_nail'.*right_index_fingertip"):
        Retargeter(cfg)


def test_unknown_keypoint_lists_valid_keypoints(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, _MINIMAL.replace('"index_tip"', '"index_nail"')))
    with pytest.raises(DexemgError, match=r"no keypoint 'index_nail'.*index_tip"):
        Retargeter(cfg)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_MINIMAL + "[solver]\nmax_iterations = 0\n",
         r"max_iterations = 0: expected an integer in \[1, "),
        (_MINIMAL + "[solver]\nmax_iteration = 3\n", "unknown key solver.max_iteration"),
        (_MINIMAL + "[collision]\nmargin_m = -1\n",
         r"margin_m = -1: expected a number in \[0, 0.05\]"),
        (_MINIMAL + "[collision]\nenabled = 1\n", "collision.enabled = 1: expected true or false"),
        (_MINIMAL + "[smoothing]\nalpha = 0\n", r"alpha = 0: expected a number in \(0, 1\]"),
        (_MINIMAL + "[scale]\nmode = \"auto\"\n",
         'mode = "auto": expected one of "fixed", "calibrate"'),
        (_MINIMAL + "[scale]\nmode = \"calibrate\"\n", "human_chain and robot_chain"),
        (_MINIMAL + "[extras]\n", "unknown key extras; valid keys here: pairs, robot"),
        (_MINIMAL.replace('robot = "{side}_index_fingertip"', ""),
         r"pairs\[0\].robot is missing: expected a non-em"),
        (_MINIMAL + "[[pairs]]\nhuman = \"a\"\nrobot = \"b\"\nweight = -1\n", "weight"),
        ("[robot]\nname = \"wave22\"\n", "at least one"),
        (_MINIMAL.replace("[robot]", "[robot]\nurdf = \"x.urdf\""), "either name or urdf"),
        (_MINIMAL + "[robot.extra]\n", "unknown key robot.extra"),
    ],
)
def test_bad_configs_are_rejected(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(DexemgError, match=message):
        load_config(_write(tmp_path, text))


def test_not_toml_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(DexemgError, match="not valid TOML"):
        load_config(_write(tmp_path, "[robot\nname="))
    with pytest.raises(DexemgError, match="neither a shipped config"):
        load_config(tmp_path / "nope.toml")


def test_config_urdf_is_resolved_beside_the_config(tmp_path: Path) -> None:
    cfg = load_config(DATA / "quad16-manus-25.toml")
    assert Path(cfg.robot) == DATA / "quad16.urdf"
    assert parse_config({"pairs": [{"human": "wrist", "robot": "x"}]}).robot == "wave22"


def test_bad_urdfs_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(DexemgError, match="neither a built-in hand"):
        load_robot(tmp_path / "missing.urdf")
    garbage = _write(tmp_path, "<robot name='x'><link name='a'>", "bad.urdf")
    with pytest.raises(DexemgError, match="cannot load URDF"):
        load_robot(garbage)
    cont = _write(tmp_path, """<robot name="c"><link name="a"/><link name="b"/>
      <joint name="spin" type="continuous"><parent link="a"/><child link="b"/>
      <axis xyz="0 0 1"/></joint></robot>""", "cont.urdf")
    with pytest.raises(DexemgError, match="only revolute and prismatic"):
        load_robot(cont)
    fixed = _write(tmp_path, """<robot name="f"><link name="a"/><link name="b"/>
      <joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>""",
                   "fixed.urdf")
    with pytest.raises(DexemgError, match="no movable joints"):
        load_robot(fixed)
    with pytest.raises(DexemgError, match="unknown robot|neither a built-in"):
        load_robot("wave23")


def test_joint_order_for_a_urdf_is_checked() -> None:
    quad = DATA / "quad16.urdf"
    with pytest.raises(DexemgError, match="has no joint"):
        load_robot(quad, joint_names=["j9_0"])
    with pytest.raises(DexemgError, match="must list every joint"):
        load_robot(quad, joint_names=["j0_0"])
    names = [f"j{f}_{k}" for f in (3, 2, 1, 0) for k in range(4)]
    robot = load_robot(quad, joint_names=names)
    assert robot.joint_names == tuple(names)


def test_collision_pairs_are_cached_per_model(tmp_path: Path) -> None:
    from dexemg_cli.retarget.collision import CollisionModel

    robot = load_robot("wave22")
    first = CollisionModel(robot, samples=300)
    files = list((tmp_path / "cache" / "dexemg" / "collision_pairs").glob("*.json"))
    assert len(files) == 1
    second = CollisionModel(robot, samples=300)
    assert (first.pairs.active == second.pairs.active).all()
    other = CollisionModel(load_robot(DATA / "quad16.urdf"), samples=300)
    assert len(list(files[0].parent.glob("*.json"))) == 2
    assert len(other.pairs.checked) != len(first.pairs.checked)

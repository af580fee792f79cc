"""Glove skeleton layouts: names, order, palm centre and the manus-25 → mediapipe-21 mapping."""

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import (
    MANUS25_TO_MEDIAPIPE21,
    SKELETONS,
    get_skeleton,
    manus25_to_mediapipe21,
    palm_center,
)


def test_manus25_order_matches_contract():
    names = SKELETONS["manus-25"].keypoint_names
    assert len(names) == 25
    assert names[:5] == ("wrist", "thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip")
    assert names[5:10] == (
        "index_metacarpal", "index_proximal", "index_intermediate", "index_distal", "index_tip"
    )
    assert names[-1] == "pinky_tip"
    assert len(set(names)) == 25


def test_mediapipe21_order():
    names = SKELETONS["mediapipe-21"].keypoint_names
    assert len(names) == 21
    assert names[0] == "wrist" and names[4] == "thumb_tip"
    assert names[5:9] == ("index_finger_mcp", "index_finger_pip", "index_finger_dip",
                          "index_finger_tip")
    assert names[17:] == ("pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip")


def test_bones_form_a_tree_rooted_at_the_wrist():
    for skel in SKELETONS.values():
        bones = skel.bones()
        assert len(bones) == len(skel) - 1
        for parent, child in bones:
            assert skel.index(parent) < skel.index(child)


def test_palm_center_is_mean_of_wrist_and_mcps():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(7, 25, 3))
    skel = SKELETONS["manus-25"]
    idx = skel.indices(["wrist", "index_proximal", "middle_proximal", "ring_proximal",
                        "pinky_proximal"])
    np.testing.assert_allclose(palm_center(pts), pts[:, idx].mean(axis=1))
    assert palm_center(pts[0]).shape == (3,)


def test_palm_center_rejects_other_layouts():
    with pytest.raises(DexemgError, match="25, 3"):
        palm_center(np.zeros((21, 3)))


def test_mapping_covers_every_mediapipe_landmark_once():
    media = SKELETONS["mediapipe-21"].keypoint_names
    assert sorted(MANUS25_TO_MEDIAPIPE21.values()) == sorted(media)
    assert set(MANUS25_TO_MEDIAPIPE21) <= set(SKELETONS["manus-25"].keypoint_names)


def test_manus_to_mediapipe_moves_points_by_name():
    pts = np.arange(25 * 3, dtype=float).reshape(25, 3)
    mp = manus25_to_mediapipe21(pts)
    manus, media = SKELETONS["manus-25"], SKELETONS["mediapipe-21"]
    for m_name, p_name in MANUS25_TO_MEDIAPIPE21.items():
        np.testing.assert_array_equal(mp[media.index(p_name)], pts[manus.index(m_name)])
    assert manus25_to_mediapipe21(np.zeros((4, 25, 3))).shape == (4, 21, 3)


def test_unknown_names_list_valid_ones():
    with pytest.raises(DexemgError, match="valid skeletons: manus-25, mediapipe-21"):
        get_skeleton("leap-22")
    with pytest.raises(DexemgError, match="valid keypoints: wrist"):
        SKELETONS["manus-25"].index("index_knuckle")


def test_finger_names_have_one_home():
    """FINGERS (thumb first) and NON_THUMB_FINGERS live in skeletons.py alone; every other
    module imports them, so two lists can never disagree on order or on the thumb."""
    import ast
    from pathlib import Path

    from dexemg_cli.hands.skeletons import FINGERS, NON_THUMB_FINGERS

    assert FINGERS == ("thumb", "index", "middle", "ring", "pinky")
    assert NON_THUMB_FINGERS == FINGERS[1:]
    src = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli"
    homes = set()
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            targets = [node.target] if isinstance(node, ast.AnnAssign) else (
                node.targets if isinstance(node, ast.Assign) else [])
            for target in targets:
                if isinstance(target, ast.Name) and target.id.lstrip("_") in (
                        "FINGERS", "NON_THUMB_FINGERS", "DIGITS"):
                    homes.add((path.relative_to(src).as_posix(), target.id))
    assert homes == {("hands/skeletons.py", "FINGERS"), ("hands/skeletons.py", "NON_THUMB_FINGERS"),
                     ("synth/motion.py", "_FINGERS")}

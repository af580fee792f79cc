"""emg2pose's landmark distance beside our keypoint distance, and the per-window aggregation
the published figures use."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.evaluate import metrics as M
from dexemg_cli.evaluate.kinematics import robot_forward_kinematics
from dexemg_cli.hands import wave22
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES

# The manus-25 points that stand for emg2pose's 17 landmarks (the palm centre is not one of
# them; it is fixed in the hand frame, so it adds a zero).
HUMAN_LANDMARKS = (
    [f"{f}_tip" for f in M.FINGERS] + ["thumb_proximal", "thumb_distal"]
    + [f"{f}_{j}" for f in M.FINGERS[1:] for j in ("intermediate", "distal")] + ["wrist"]
)


def _frames(pred, label, t_s=None, session=None, names=HUMAN_JOINT_NAMES):
    n = len(pred)
    t_ns = (np.arange(n) * 20_000_000 if t_s is None else np.asarray(t_s) * 1e9).astype(np.int64)
    return M.EvalFrames(t_ns, pred, label, np.ones(n, bool),
                        np.zeros(n, np.int32) if session is None else np.asarray(session, np.int32),
                        tuple(names), 50.0)


def test_landmark_distance_follows_emg2pose_s_definition() -> None:
    assert len(M.EMG2POSE_LANDMARKS) == 17
    rng = np.random.default_rng(3)
    label = rng.uniform(-0.2, 1.0, (40, 20))
    pred = label + rng.normal(0, 0.25, label.shape)
    fk = robot_forward_kinematics(HUMAN_JOINT_NAMES)
    d = M.keypoint_distances(_frames(pred, label), fk)
    per_point = d["per_point_mm"]
    static = [n for n, v in per_point.items() if v < 1e-9]
    assert len(static) == 10  # wrist, 5 metacarpals, 4 finger MCPs: keypoint_mm counts them
    expected = sum(per_point[n] for n in HUMAN_LANDMARKS) / 17
    assert d["landmark_mm"] == pytest.approx(expected, rel=1e-12)
    assert d["keypoint_mm"] == pytest.approx(np.mean(list(per_point.values())), rel=1e-12)
    assert d["landmark_mm"] > 1.3 * d["keypoint_mm"]  # fewer points that never move
    tips = [per_point[f"{f}_tip"] for f in M.FINGERS]
    assert d["fingertip_mm"] == pytest.approx(np.mean(tips), rel=1e-12)


def test_the_robot_hand_has_every_moving_landmark() -> None:
    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    rng = np.random.default_rng(0)
    label = rng.uniform(lower, upper, (6, len(names)))
    pred = rng.uniform(lower, upper, (6, len(names)))
    d = M.keypoint_distances(_frames(pred, label, names=names),
                             robot_forward_kinematics(names))
    assert np.isfinite(d["landmark_mm"]) and d["landmark_mm"] > 0
    assert d["per_point_mm"]["right_palm_center"] == pytest.approx(0.0, abs=1e-9)


def test_published_aggregation_is_a_mean_of_window_means() -> None:
    """Session 0: 12 s (two windows: 10 s and 2 s); session 1: 4 s. Errors differ per span."""
    fk = robot_forward_kinematics(HUMAN_JOINT_NAMES)
    t_s = np.concatenate([np.arange(0, 12, 0.5), np.arange(0, 4, 0.5)])
    session = np.concatenate([np.zeros(24), np.ones(8)])
    label = np.zeros((32, 20))
    pred = label.copy()
    k = HUMAN_JOINT_NAMES.index("INDEX_DIP_FE")
    pred[:20, k], pred[20:24, k], pred[24:, k] = 0.2, 0.6, 0.4
    d = M.keypoint_distances(_frames(pred, label, t_s, session), fk)
    w = d["per_window"]
    assert w["windows"] == 3 and w["window_s"] == 10.0
    one = {v: M.keypoint_distances(_frames(np.full((1, 20), 0.0) + np.eye(20)[k] * v,
                                           np.zeros((1, 20))), fk)["landmark_mm"]
           for v in (0.2, 0.6, 0.4)}
    assert w["landmark_mm"] == pytest.approx(np.mean([one[0.2], one[0.6], one[0.4]]), rel=1e-9)
    pooled = (20 * one[0.2] + 4 * one[0.6] + 8 * one[0.4]) / 32
    assert d["landmark_mm"] == pytest.approx(pooled, rel=1e-9)
    assert abs(w["landmark_mm"] - d["landmark_mm"]) > 0.1


def test_a_hand_without_the_landmarks_has_no_landmark_distance(tmp_path) -> None:
    from dexemg_cli.evaluate.kinematics import UrdfForwardKinematics
    from tests.test_metrics import URDF

    path = tmp_path / "finger.urdf"
    path.write_text(URDF)
    fk = UrdfForwardKinematics(path)
    n = 4
    d = M.keypoint_distances(_frames(np.full((n, 1), 0.3), np.zeros((n, 1)),
                                     names=("right_index_MCP_FE",)), fk)
    assert np.isnan(d["landmark_mm"]) and np.isfinite(d["fingertip_mm"])

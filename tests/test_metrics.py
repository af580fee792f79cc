"""Metric functions against hand-computed values (masks, empty subsets, shifts, FK)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.evaluate import metrics as M
from dexemg_cli.evaluate.kinematics import UrdfForwardKinematics
from dexemg_cli.session import Segment as Seg

NAMES = ("right_thumb_CMC_FE", "right_thumb_IP", "right_index_MCP_FE", "right_index_PIP",
         "right_index_DIP", "right_pinky_CMC")




def frames(pred, label, valid=None, rate_hz=50.0, segments=(), t_ns=None, session=None):
    pred = np.asarray(pred, dtype=np.float64)
    label = np.asarray(label, dtype=np.float64)
    n, j = pred.shape
    if t_ns is None:
        t_ns = (np.arange(n) * (1e9 / rate_hz)).astype(np.int64)
    return M.EvalFrames(
        t_ns=np.asarray(t_ns, dtype=np.int64),
        pred_rad=pred,
        label_rad=label,
        valid=np.ones(n, bool) if valid is None else np.asarray(valid, bool),
        session=np.zeros(n, np.int32) if session is None else np.asarray(session, np.int32),
        joint_names=NAMES[:j],
        frame_rate_hz=rate_hz,
        segments=(tuple(segments),),
    )


def test_joint_subsets_from_names():
    assert M.joint_finger("right_thumb_CMC_FE") == "thumb"
    assert M.joint_finger("INDEX_PIP_FE") == "index"
    assert M.joint_group("right_thumb_CMC_AA") == "proximal"
    assert M.joint_group("right_thumb_MCP_FE") == "mid"
    assert M.joint_group("THUMB_IP_FE") == "distal"
    assert M.joint_group("right_index_MCP_AA") == "proximal"
    assert M.joint_group("right_pinky_CMC") == "proximal"
    assert M.joint_group("MIDDLE_PIP_FE") == "mid"
    assert M.joint_group("right_ring_DIP") == "distal"
    assert M.joint_group("wrist_yaw") is None


def test_perfect_prediction_is_zero_and_offset_is_known():
    rng = np.random.default_rng(0)
    label = rng.uniform(0, 1, (200, 6))
    e = M.angle_errors(frames(label, label))
    assert e["mae_rad"] == 0.0
    assert all(v == 0.0 for v in e["per_joint_rad"].values())
    e = M.angle_errors(frames(label - 0.1, label))
    assert e["mae_rad"] == pytest.approx(0.1)
    assert e["mae_deg"] == pytest.approx(0.1 * 180 / math.pi)
    assert e["samples"] == 1200 and e["frames"] == 200


def test_per_joint_finger_group_hand_computed():
    label = np.zeros((4, 6))
    offsets = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    e = M.angle_errors(frames(label + offsets, label))
    assert e["per_joint_rad"]["right_index_PIP"] == pytest.approx(0.4)
    assert e["per_finger_rad"]["thumb"] == pytest.approx(0.15)
    assert e["per_finger_rad"]["index"] == pytest.approx(0.4)
    assert e["per_finger_rad"]["pinky"] == pytest.approx(0.6)
    # proximal: thumb CMC, index MCP, pinky CMC; mid: index PIP; distal: thumb IP, index DIP
    assert e["per_group_rad"]["proximal"] == pytest.approx((0.1 + 0.3 + 0.6) / 3)
    assert e["per_group_rad"]["mid"] == pytest.approx(0.4)
    assert e["per_group_rad"]["distal"] == pytest.approx((0.2 + 0.5) / 2)
    assert e["mae_rad"] == pytest.approx(offsets.mean())


def test_masks_exclude_invalid_frames_and_nan_samples():
    label = np.zeros((4, 2))
    pred = np.array([[1.0, 1.0], [0.5, 0.5], [9.0, 9.0], [0.2, np.nan]])
    e = M.angle_errors(frames(pred, label, valid=[True, True, False, True]))
    # samples: 1, 1, .5, .5, .2 (frame 2 invalid, NaN prediction sample dropped)
    assert e["samples"] == 5
    assert e["mae_rad"] == pytest.approx((1 + 1 + 0.5 + 0.5 + 0.2) / 5)
    assert e["per_joint_rad"]["right_thumb_IP"] == pytest.approx(1.5 / 2)
    assert e["nonfinite_predictions"] == 1
    label_nan = label.copy()
    label_nan[0, 0] = np.nan
    e = M.angle_errors(frames(pred, label_nan, valid=[True, True, False, True]))
    assert e["samples"] == 4


def test_empty_subsets_are_nan_not_errors():
    e = M.angle_errors(frames(np.ones((3, 2)), np.zeros((3, 2)), valid=[False] * 3))
    assert math.isnan(e["mae_rad"]) and e["samples"] == 0
    assert math.isnan(e["per_finger_rad"]["thumb"])
    with pytest.raises(DexemgError, match="no frame has a valid label"):
        M.compute_metrics(frames(np.ones((3, 2)), np.zeros((3, 2)), valid=[False] * 3))


def test_task_category_and_phase_masks():
    n = 100  # 2 s at 50 Hz, 20 ms per frame
    label = np.zeros((n, 2))
    pred = np.zeros((n, 2))
    pred[:50] = 0.1  # first second
    pred[50:] = 0.3
    segs = [
        Seg(0, 500_000_000, "grasp", "cylinder", 0, "reach"),  # frames 0..24
        Seg(500_000_000, 1_000_000_000, "grasp", "cylinder", 0, "lift"),  # 25..49
        Seg(1_000_000_000, 1_400_000_000, "rotate"),  # 50..69
        Seg(5_000_000_000, 6_000_000_000, "free"),  # after the data: empty
    ]
    t = M.task_errors(frames(pred, label, segments=segs))
    assert t["per_task"]["grasp"]["mae_rad"] == pytest.approx(0.1)
    assert t["per_task"]["grasp"]["frames"] == 50
    assert t["per_task"]["rotate"]["mae_rad"] == pytest.approx(0.3)
    assert t["per_task"]["rotate"]["frames"] == 20
    assert math.isnan(t["per_task"]["free"]["mae_rad"]) and t["per_task"]["free"]["frames"] == 0
    assert t["per_category"]["cylinder"]["mae_rad"] == pytest.approx(0.1)
    assert t["per_phase"]["lift"]["frames"] == 25
    mask = M.segment_frame_mask(frames(pred, label, segments=segs), label="rotate")
    assert mask.sum() == 20 and mask[50] and not mask[70]


def test_segments_apply_only_to_their_own_session():
    a = frames(np.full((10, 1), 0.1), np.zeros((10, 1)), segments=[Seg(0, 10**9, "grasp")])
    b = frames(np.full((10, 1), 0.5), np.zeros((10, 1)), segments=[])
    both = M.concat([a, b])
    assert both.session.tolist() == [0] * 10 + [1] * 10
    t = M.task_errors(both)
    assert t["per_task"]["grasp"]["frames"] == 10
    assert t["per_task"]["grasp"]["mae_rad"] == pytest.approx(0.1)
    assert M.angle_errors(both)["mae_rad"] == pytest.approx(0.3)


def test_smoothness_of_a_ramp_and_a_cubic():
    rate = 100.0
    t_s = np.arange(50) / rate
    label = np.stack([2.0 * t_s], axis=1)  # 2 rad/s, no jerk
    pred = np.stack([t_s**3], axis=1)  # jerk 6 rad/s^3 everywhere
    s = M.smoothness(frames(pred, label, rate_hz=rate))
    assert s["label_velocity_rad_s"] == pytest.approx(2.0)
    assert s["label_jerk_rad_s3"] == pytest.approx(0.0, abs=1e-6)
    assert s["pred_jerk_rad_s3"] == pytest.approx(6.0, rel=1e-6)
    # mean |d/dt t^3| over the first differences: ((0.49^3 - 0) / 0.49 s)
    assert s["pred_velocity_rad_s"] == pytest.approx(t_s[-1] ** 3 / t_s[-1], rel=1e-9)


def test_smoothness_skips_gaps_and_session_boundaries():
    rate = 50.0
    label = np.zeros((6, 1))
    pred = np.array([[0.0], [0.1], [0.2], [5.0], [5.1], [5.2]])
    t = (np.array([0, 1, 2, 10, 11, 12]) * 20_000_000).astype(np.int64)  # gap after frame 2
    s = M.smoothness(frames(pred, label, rate_hz=rate, t_ns=t))
    assert s["pred_velocity_rad_s"] == pytest.approx(0.1 * rate)
    assert math.isnan(s["pred_jerk_rad_s3"])  # no 4 evenly spaced frames
    t2 = (np.arange(6) * 20_000_000).astype(np.int64)
    s2 = M.smoothness(frames(pred, label, rate_hz=rate, t_ns=t2, session=[0, 0, 0, 1, 1, 1]))
    assert s2["pred_velocity_rad_s"] == pytest.approx(0.1 * rate)


def test_lag_recovers_a_known_delay():
    rate = 50.0
    t_s = np.arange(1000) / rate
    sig = np.stack([np.sin(2 * np.pi * 0.7 * t_s), np.cos(2 * np.pi * 0.3 * t_s)], axis=1)
    delay = 4  # frames = 80 ms
    pred = np.roll(sig, delay, axis=0)
    valid = np.ones(1000, bool)
    valid[:delay] = False
    r = M.lag(frames(pred, sig, valid=valid, rate_hz=rate), max_lag_ms=300)
    assert r["lag_ms"] == pytest.approx(80.0, abs=2.0)
    assert r["mae_at_lag_rad"] == pytest.approx(0.0, abs=1e-12)
    assert r["mae_at_zero_rad"] > 0.01
    early = M.lag(frames(np.roll(sig, -3, axis=0), sig, rate_hz=rate), max_lag_ms=300)
    assert early["lag_ms"] == pytest.approx(-60.0, abs=2.0)


def test_drift_per_minute_and_slope():
    rate = 10.0
    n = int(180 * rate)  # three minutes
    t_s = np.arange(n) / rate
    label = np.zeros((n, 1))
    pred = np.floor(t_s / 60.0)[:, None] * 0.1 + 0.05  # 0.05, 0.15, 0.25 per minute
    d = M.drift(frames(pred, label, rate_hz=rate))
    assert d["mae_rad"] == pytest.approx([0.05, 0.15, 0.25])
    assert d["slope_rad_per_min"] == pytest.approx(0.1)
    assert d["bin_start_s"] == [0.0, 60.0, 120.0]


def test_error_over_time_per_frame():
    pred = np.array([[0.1, 0.3], [0.0, 0.0], [1.0, 1.0]])
    e = M.error_over_time(frames(pred, np.zeros((3, 2)), valid=[True, True, False]))
    assert e[0] == pytest.approx(0.2) and e[1] == 0.0 and math.isnan(e[2])


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(DexemgError, match="must"):
        frames(np.zeros((3, 2)), np.zeros((4, 2)))


URDF = """<?xml version="1.0"?>
<robot name="finger">
  <link name="base"/>
  <link name="l1"/>
  <link name="right_index_fingertip"/>
  <link name="right_index_MCP"/>
  <joint name="right_index_MCP_FE" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="l1"/><child link="right_index_fingertip"/><origin xyz="0.1 0 0"/>
  </joint>
  <joint name="mcp_fixed" type="fixed">
    <parent link="base"/><child link="right_index_MCP"/><origin xyz="0 0 0"/>
  </joint>
</robot>
"""


def test_fingertip_distance_through_a_real_urdf(tmp_path):
    path = tmp_path / "finger.urdf"
    path.write_text(URDF)
    fk = UrdfForwardKinematics(path)
    assert fk.frame_names == ("right_index_fingertip", "right_index_MCP")
    theta = 0.3
    n = 5
    f = M.EvalFrames(
        t_ns=np.arange(n, dtype=np.int64) * 20_000_000,
        pred_rad=np.full((n, 1), theta),
        label_rad=np.zeros((n, 1)),
        valid=np.ones(n, bool),
        session=np.zeros(n, np.int32),
        joint_names=("right_index_MCP_FE",),
        frame_rate_hz=50.0,
    )
    d = M.keypoint_distances(f, fk)
    expected_mm = 2 * 0.1 * math.sin(theta / 2) * 1000
    assert d["fingertip_mm"] == pytest.approx(expected_mm, rel=1e-9)
    assert d["per_point_mm"]["right_index_MCP"] == pytest.approx(0.0, abs=1e-12)
    assert d["keypoint_mm"] == pytest.approx(expected_mm / 2, rel=1e-9)
    perfect = M.keypoint_distances(
        M.EvalFrames(f.t_ns, f.label_rad, f.label_rad, f.valid, f.session, f.joint_names, 50.0),
        fk,
    )
    assert perfect["fingertip_mm"] == 0.0
    with pytest.raises(DexemgError, match="no frame"):
        UrdfForwardKinematics(path, frame_names=["nope"])
    with pytest.raises(DexemgError, match="not found"):
        UrdfForwardKinematics(tmp_path / "missing.urdf")


def test_human_labels_use_the_human_hand_model():
    from dexemg_cli.evaluate.kinematics import robot_forward_kinematics
    from dexemg_cli.hands.human import HUMAN_JOINT_NAMES

    fk = robot_forward_kinematics(HUMAN_JOINT_NAMES)
    assert fk is not None and len(fk.frame_names) == 25
    n = 3
    label = np.zeros((n, 20))
    pred = label.copy()
    pred[:, HUMAN_JOINT_NAMES.index("INDEX_DIP_FE")] = 0.5  # only the index tip moves
    f = M.EvalFrames(np.arange(n, dtype=np.int64) * 20_000_000, pred, label, np.ones(n, bool),
                     np.zeros(n, np.int32), HUMAN_JOINT_NAMES, 50.0)
    d = M.keypoint_distances(f, fk)
    moved = {k for k, v in d["per_point_mm"].items() if v > 1e-9}
    assert moved == {"index_tip"}
    assert 5.0 < d["per_point_mm"]["index_tip"] < 15.0  # ~20 mm distal phalanx, 0.5 rad
    assert robot_forward_kinematics(("wrist_yaw",)) is None


def test_active_frames_exclude_rest_and_unlabelled_time():
    n = 10
    t = np.arange(n, dtype=np.int64) * 10**9
    label = np.zeros((n, 2))
    pred = np.zeros((n, 2))
    pred[:4] = 1.0  # wrong at rest only
    pred[4:7] = 0.5
    segs = (Seg(0, 4 * 10**9, "rest"), Seg(4 * 10**9, 6 * 10**9, "grasp"),
            Seg(6 * 10**9, 7 * 10**9, "free"))
    f = M.EvalFrames(t, pred, label, np.ones(n, bool), np.zeros(n, np.int32),
                     ("right_index_MCP", "right_index_PIP"), 1.0, (segs,))
    assert M.active_frame_mask(f).tolist() == [False] * 4 + [True] * 3 + [False] * 3
    m = M.compute_metrics(f)
    assert m["active"]["mae_rad"] == pytest.approx(0.5)
    assert m["active"]["frames"] == 3
    assert m["mae_rad"] == pytest.approx((4 * 1.0 + 3 * 0.5) / 10)  # all frames, incl. rest


def test_grasp_discrimination_of_hold_postures_against_their_targets():
    """Two categories held 0.2 rad apart (targets): a decoder that holds both alike scores 0,
    one that keeps half the separation 0.5, the reverse separation aligned −1; reach frames
    and other tasks do not count."""
    n = 150  # 3 s at 50 Hz
    label = np.zeros((n, 2))
    label[50:100] = [0.2, 0.0]  # cylinder hold
    label[100:150] = [0.0, 0.0]  # sphere hold
    segs = [
        Seg(0, 1_000_000_000, "grasp", "cylinder", 0, "reach"),  # frames 0..49: not a hold
        Seg(1_000_000_000, 2_000_000_000, "grasp", "cylinder", 0, "lift"),  # 50..99
        Seg(2_000_000_000, 3_000_000_000, "grasp", "sphere", 1, "transport"),  # 100..149
    ]
    same = np.full((n, 2), 0.05)
    half = label * 0.5 + 0.3
    half[:50] = 5.0  # reach: ignored
    reverse = label[::-1].copy()
    reverse[50:100] = 0.0
    reverse[100:150] = [0.2, 0.0]
    got = [M.grasp_discrimination(frames(p, label, segments=segs))
           for p in (same, half, reverse)]
    assert got[0]["categories"] == ["cylinder", "sphere"]
    assert got[0]["hold_frames"] == {"cylinder": 50, "sphere": 50}
    assert got[0]["pairs"]["cylinder/sphere"]["share"] == pytest.approx(0.0)
    assert got[1]["pairs"]["cylinder/sphere"]["target_distance_rad"] == pytest.approx(0.2)
    assert got[1]["mean_share"] == pytest.approx(0.5)
    assert got[1]["pairs"]["cylinder/sphere"]["aligned_share"] == pytest.approx(0.5)
    assert got[2]["pairs"]["cylinder/sphere"]["share"] == pytest.approx(1.0)
    assert got[2]["pairs"]["cylinder/sphere"]["aligned_share"] == pytest.approx(-1.0)
    assert M.grasp_discrimination(frames(same, label))["mean_share"] is None  # no segments

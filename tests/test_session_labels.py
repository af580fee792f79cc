"""The one label-alignment rule shared by training, evaluation and the simulator."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.session.labels import (
    MAX_LABEL_GAP_S,
    align_labels,
    label_validity,
    pose_frame_times,
)

LAB_T = np.array([0, 40_000_000, 80_000_000, 120_000_000], np.int64)
LAB = np.array([[0.0], [1.0], [2.0], [3.0]])


def test_pose_frames_end_each_block_of_samples() -> None:
    emg_t = np.arange(25, dtype=np.int64) * 2_000_000
    np.testing.assert_array_equal(pose_frame_times(emg_t, 10), [18_000_000, 38_000_000])


def test_interpolates_between_bracketing_labels_and_never_extrapolates() -> None:
    t = np.array([-1, 0, 18_000_000, 40_000_000, 119_000_000, 120_000_000, 121_000_000])
    a = align_labels(t, LAB_T, LAB)
    assert a.valid.tolist() == [False, True, True, True, True, True, False]
    assert a.labels_rad[:, 0] == pytest.approx([0.0, 0.0, 0.45, 1.0, 2.975, 3.0, 0.0])


def test_an_unusable_bracketing_label_masks_every_frame_it_touches() -> None:
    t = np.array([20, 40, 60, 80, 100, 110], np.int64) * 1_000_000
    usable = np.array([True, True, False, True])
    a = align_labels(t, LAB_T, LAB, usable)
    # 20 ms (0–40) usable; 40 ms is exact; 60–110 ms lean on the unusable label at 80 ms.
    assert a.valid.tolist() == [True, True, False, False, False, False]
    assert not a.labels_rad[~a.valid].any()  # masked frames carry 0, never NaN


def test_gaps_longer_than_the_limit_are_not_bridged() -> None:
    t = np.array([20, 60], np.int64) * 1_000_000
    assert not align_labels(t, LAB_T, LAB, max_gap_s=0.03).valid.any()
    assert align_labels(t, LAB_T, LAB, max_gap_s=0.04).valid.all()
    assert MAX_LABEL_GAP_S >= 0.04


def test_validity_of_samples_held_colliding_or_not_finite() -> None:
    q = np.array([[0.0, 1.0], [np.nan, 0.0], [0.1, 0.2], [0.3, 0.4]])
    held = np.array([False, False, True, False])
    coll = np.array([False, False, False, True])
    assert label_validity(q).tolist() == [True, False, True, True]
    assert label_validity(q, held, coll).tolist() == [True, False, False, False]
    a = align_labels(np.array([10_000_000]), LAB_T, np.array([[0.0], [np.nan], [1], [1]]))
    assert not a.valid.any() and np.isfinite(a.labels_rad).all()


def test_empty_inputs() -> None:
    a = align_labels(np.zeros(0, np.int64), LAB_T, LAB)
    assert a.labels_rad.shape == (0, 1) and a.valid.shape == (0,)
    b = align_labels(np.array([5]), np.zeros(0, np.int64), np.zeros((0, 2)))
    assert b.labels_rad.shape == (1, 2) and not b.valid.any()

"""The grasp trace's per-block discrimination (benchmarks/train/grasp_trace.py): each category's
hold means are taken over the trials of one block only, so a decoder that reproduces the
`grasp`-block holds but not the `objects`-block ones scores 1 on the first and less on the
second. Small frames built here; no session is generated."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks" / "train"))
import grasp_trace  # noqa: E402

from dexemg_cli.evaluate.metrics import EvalFrames  # noqa: E402
from dexemg_cli.session.reader import Segment  # noqa: E402

STEP_NS = 10_000_000  # 100 Hz


def _frames() -> EvalFrames:
    """Four one-second holds: cylinder and tiny from the grasp block (trials 0, 1) and from
    the objects block (trials 2, 3); the decoder is exact on the first two and holds the
    objects trials at half their intended difference."""
    targets = {0: [1.0, 0.0], 1: [0.0, 1.0], 2: [2.0, 0.0], 3: [0.0, 2.0]}
    decoded = {0: [1.0, 0.0], 1: [0.0, 1.0], 2: [1.5, 0.5], 3: [0.5, 1.5]}
    cats = {0: "cylinder", 1: "tiny", 2: "cylinder", 3: "tiny"}
    n_per = 100
    t = np.arange(4 * n_per, dtype=np.int64) * STEP_NS
    label = np.concatenate([np.tile(targets[k], (n_per, 1)) for k in range(4)])
    pred = np.concatenate([np.tile(decoded[k], (n_per, 1)) for k in range(4)])
    segs = tuple(Segment(int(t[k * n_per]), int(t[k * n_per + n_per - 1]) + STEP_NS, "grasp",
                         cats[k], k, "transport") for k in range(4))
    return EvalFrames(t_ns=t, pred_rad=pred, label_rad=label, valid=np.ones(len(t), bool),
                      session=np.zeros(len(t), np.int32), joint_names=("a", "b"),
                      frame_rate_hz=100.0, segments=(segs,))


def test_by_block_scores_each_block_on_its_own_trials() -> None:
    out = grasp_trace._by_block(_frames(), [{2, 3}])
    assert out["grasp_block"]["mean_share"] == 1.0
    assert out["grasp_block"]["mean_aligned_share"] == 1.0
    assert out["objects_block"]["mean_share"] == 0.5
    assert out["objects_block"]["mean_aligned_share"] == 0.5


def test_label_stage_measures_the_distance_between_blocks() -> None:
    out = grasp_trace.label_stage(_frames(), [{2, 3}])
    assert out["trials"] == {"cylinder": 2, "tiny": 2}
    assert out["objects_block_trials"] == {"cylinder": 1, "tiny": 1}
    assert out["grasp_vs_objects_block_rad"] == {"cylinder": 1.0, "tiny": 1.0}
    assert out["grasp_block_target_distance_rad"] == {"cylinder/tiny": round(np.sqrt(2), 4)}

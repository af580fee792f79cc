"""Grip-effort metrics: how well a decoder's effort output follows the effort label.

Effort is a share of the user's maximal grip in [0, 1], so its error is a plain MAE in that
unit (0.1 = a tenth of a maximal squeeze), and the Pearson correlation says whether decoded
effort rises and falls with the true one, whatever its scale. Both are computed overall and per
task (grasp, rotate, free: the segments `metrics.ACTIVE_TASKS` names) over frames whose effort
label exists and whose prediction is finite. A model without an effort output, or sessions
without the label, give `{"available": False, "reason": ...}` instead of numbers.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.evaluate.metrics import ACTIVE_TASKS, EvalFrames, segment_frame_mask

MIN_FRAMES_FOR_R = 3


def unavailable(reason: str) -> dict:
    """The metrics entry of a model or data set that cannot be scored for effort."""
    return {"available": False, "reason": reason}


def effort_summary(pred: np.ndarray, label: np.ndarray, ok: np.ndarray) -> dict:
    """MAE, Pearson r (None under `MIN_FRAMES_FOR_R` frames or for a constant series), frame
    count and both means of effort `pred` against `label` over the `ok` frames."""
    n = int(ok.sum())
    if n == 0:
        return {"mae": None, "pearson_r": None, "frames": 0}
    p, t = pred[ok], label[ok]
    r = None
    if n >= MIN_FRAMES_FOR_R and p.std() > 1e-12 and t.std() > 1e-12:
        r = float(np.corrcoef(p, t)[0, 1])
    return {"mae": float(np.abs(p - t).mean()), "pearson_r": r, "frames": n,
            "mean_label": float(t.mean()), "mean_pred": float(p.mean())}


def effort_metrics(frames: EvalFrames, pred: np.ndarray, label: np.ndarray,
                   valid: np.ndarray) -> dict:
    """MAE and Pearson r of effort `pred (n,)` against `label (n,)` over `valid (n,)` frames,
    overall and per active task of `frames`' segments."""
    pred = np.asarray(pred, np.float64)
    label = np.asarray(label, np.float64)
    ok = np.asarray(valid, bool) & np.isfinite(pred) & np.isfinite(label)
    out = {"available": True, **effort_summary(pred, label, ok), "per_task": {}}
    for task in ACTIVE_TASKS:
        task_ok = ok & segment_frame_mask(frames, label=task)
        out["per_task"][task] = effort_summary(pred, label, task_ok)
    return out

"""Labels at pose-frame times, and which of those frames may be scored or trained on.

Training, evaluation and the simulator's EMG error bank all compare a prediction made at some
time with the label at that time. Labels arrive at their own rate (the retargeter's, the
glove's), so they are linearly interpolated between the two label samples that bracket each
frame. A frame is *valid* only when

- a label sample lies at or before it and one at or after it (no extrapolation),
- those two samples are at most `max_gap_s` apart (a dropped-out stretch is not bridged),
- both samples are usable (`label_validity`: not held by the retargeter, not in collision,
  finite), and
- the interpolated value is finite.

Invalid frames carry 0 rad in the returned labels, so no NaN reaches a loss or a plot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_LABEL_GAP_S = 0.1  # default: longer gaps between bracketing labels are not interpolated
# A cued grip-effort hold is labelled from this long after its cue on: the subject's reaction
# (0.2–0.5 s), the force ramp and the electromechanical delay fall in the unlabelled start.
CUE_SETTLE_S = 1.0


@dataclass(frozen=True)
class AlignedLabels:
    """Labels at frame times: `labels_rad (m, J)` float64 and `valid (m,)` bool."""

    labels_rad: np.ndarray
    valid: np.ndarray


def pose_frame_times(emg_t_ns: np.ndarray, samples_per_frame: int) -> np.ndarray:
    """`(m,)` times of the pose frames: frame j is emitted after EMG sample (j+1)·p − 1.

    That is the grid every predictor (window, stream, ridge) uses, m = n // p.
    """
    m = emg_t_ns.shape[0] // samples_per_frame
    return np.asarray(emg_t_ns)[(np.arange(m) + 1) * samples_per_frame - 1]


def label_validity(positions_rad: np.ndarray, held: np.ndarray | None = None,
                   in_collision: np.ndarray | None = None) -> np.ndarray:
    """`(n,)` bool: label samples that are finite and neither held nor in collision.

    Pass `held` / `in_collision` as None to keep such samples (what to mask is a choice of the
    training configuration; evaluation follows the checkpoint's choice).
    """
    ok = np.all(np.isfinite(positions_rad), axis=1)
    if held is not None:
        ok &= ~np.asarray(held, bool)
    if in_collision is not None:
        ok &= ~np.asarray(in_collision, bool)
    return ok


def align_labels(frame_t_ns: np.ndarray, label_t_ns: np.ndarray, label_rad: np.ndarray,
                 label_valid: np.ndarray | None = None,
                 max_gap_s: float = MAX_LABEL_GAP_S) -> AlignedLabels:
    """Interpolate `label_rad (n, J)` at `label_t_ns (n,)` onto `frame_t_ns (m,)`.

    `label_t_ns` must be increasing; `label_valid (n,)` defaults to the finite samples.
    """
    frame_t_ns = np.asarray(frame_t_ns, np.int64)
    label_t_ns = np.asarray(label_t_ns, np.int64)
    label_rad = np.asarray(label_rad, np.float64)
    m, n = frame_t_ns.shape[0], label_t_ns.shape[0]
    if label_valid is None:
        label_valid = label_validity(label_rad)
    label_valid = np.asarray(label_valid, bool)
    out = np.zeros((m, label_rad.shape[1]), np.float64)
    if n == 0 or m == 0:
        return AlignedLabels(out, np.zeros(m, bool))
    hi = np.searchsorted(label_t_ns, frame_t_ns, side="left")
    exact = (hi < n) & (label_t_ns[np.minimum(hi, n - 1)] == frame_t_ns)
    lo = np.where(exact, hi, hi - 1)
    inside = (lo >= 0) & (hi < n)
    lo_c, hi_c = np.clip(lo, 0, n - 1), np.clip(hi, 0, n - 1)
    span_ns = (label_t_ns[hi_c] - label_t_ns[lo_c]).astype(np.float64)
    w = np.zeros(m)
    np.divide(frame_t_ns - label_t_ns[lo_c], span_ns, out=w, where=span_ns > 0)
    w = np.clip(w, 0.0, 1.0)[:, None]
    with np.errstate(invalid="ignore"):
        out[:] = (1.0 - w) * label_rad[lo_c] + w * label_rad[hi_c]
    finite = np.all(np.isfinite(out), axis=1)
    valid = (inside & (span_ns <= max_gap_s * 1e9) & label_valid[lo_c] & label_valid[hi_c]
             & finite)
    out[~valid] = 0.0
    return AlignedLabels(out, valid)


def cue_label_times(start_ns: int, end_ns: int, candidates_ns: np.ndarray,
                    settle_s: float = CUE_SETTLE_S) -> np.ndarray:
    """The `candidates_ns` (label-rate ticks) a cue [start_ns, end_ns) labels: its steady
    part, from `settle_s` after the cue on to its end. The unlabelled gap between cues is longer
    than the alignment's maximal gap, so transitions are masked, not interpolated."""
    t = np.asarray(candidates_ns, np.int64)
    return t[(t >= start_ns + int(settle_s * 1e9)) & (t < end_ns)]

"""Accuracy metrics over aligned predictions and labels (pure numpy, no files, no model).

Definitions follow the public emg2pose metrics so numbers are comparable: angle errors are a
pooled L1 over masked samples (a sample = one joint at one frame), subsets (finger, joint group,
task segment) pool over the samples they contain, and distances go through forward kinematics in
millimetres. docs/metrics.md states every metric exactly; keep the two in step.

Several sessions are evaluated together by concatenating their frames (`concat`); every
time-based metric (velocity, jerk, lag, drift) only pairs frames of the same session that are
one regular frame step apart, so session boundaries and gaps never leak into the numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import FINGERS

GROUPS = ("proximal", "mid", "distal")
RAD_TO_DEG = 180.0 / math.pi


class SegmentLike(Protocol):
    """A `/task/segment` annotation (dexemg_cli.session.Segment satisfies this)."""

    start_ns: int
    end_ns: int
    label: str
    object_category: str
    trial: int
    phase: str


class ForwardKinematics(Protocol):
    """Maps joint angles to named 3-D points; any hand model can implement it."""

    frame_names: tuple[str, ...]

    def positions_m(self, joint_names: Sequence[str], angles_rad: np.ndarray) -> np.ndarray:
        """(n, J) angles in `joint_names` order → (n, F, 3) positions in metres."""
        ...


@dataclass(frozen=True)
class EvalFrames:
    """Predictions and labels on one time grid (one or several sessions, concatenated).

    t_ns (n,) int64, increasing within a session; pred_rad, label_rad (n, J); valid (n,) bool
    marks frames whose label is usable; session (n,) int32 session index; segments[s] are the
    task annotations of session s; frame_rate_hz is the nominal rate of the grid.
    """

    t_ns: np.ndarray
    pred_rad: np.ndarray
    label_rad: np.ndarray
    valid: np.ndarray
    session: np.ndarray
    joint_names: tuple[str, ...]
    frame_rate_hz: float
    segments: tuple[tuple[SegmentLike, ...], ...] = ()

    def __post_init__(self) -> None:
        n = self.t_ns.shape[0]
        j = len(self.joint_names)
        if self.pred_rad.shape != (n, j) or self.label_rad.shape != (n, j):
            raise DexemgError(
                f"prediction {self.pred_rad.shape} and label {self.label_rad.shape} arrays must "
                f"both be ({n}, {j}) (frames, joints)"
            )
        if self.valid.shape != (n,) or self.session.shape != (n,):
            raise DexemgError("valid and session arrays must have one entry per frame")
        if not self.frame_rate_hz > 0:
            raise DexemgError(f"frame rate must be positive, got {self.frame_rate_hz}")

    @property
    def n_frames(self) -> int:
        return int(self.t_ns.shape[0])

    def sample_mask(self) -> np.ndarray:
        """(n, J) bool: a sample counts when its frame is valid and both values are finite."""
        return (
            self.valid[:, None] & np.isfinite(self.label_rad) & np.isfinite(self.pred_rad)
        )


def concat(parts: Sequence[EvalFrames]) -> EvalFrames:
    """Join the frames of several evaluations; session indices are renumbered to stay distinct."""
    if not parts:
        raise DexemgError("nothing to evaluate: no sessions")
    names = parts[0].joint_names
    for p in parts[1:]:
        if p.joint_names != names:
            raise DexemgError("sessions disagree on the joint set; evaluate them separately")
    segments: list[tuple[SegmentLike, ...]] = []
    sessions = []
    offset = 0
    for p in parts:
        n_sessions = max(len(p.segments), int(p.session.max()) + 1 if p.n_frames else 0, 1)
        sessions.append(p.session.astype(np.int32) + offset)
        segments.extend(tuple(p.segments) + ((),) * (n_sessions - len(p.segments)))
        offset += n_sessions
    return EvalFrames(
        t_ns=np.concatenate([p.t_ns for p in parts]).astype(np.int64),
        pred_rad=np.concatenate([p.pred_rad for p in parts]),
        label_rad=np.concatenate([p.label_rad for p in parts]),
        valid=np.concatenate([p.valid for p in parts]),
        session=np.concatenate(sessions),
        joint_names=names,
        frame_rate_hz=float(np.median([p.frame_rate_hz for p in parts])),
        segments=tuple(segments),
    )


# ----------------------------------------------------------------------------- joint subsets


def joint_finger(name: str) -> str | None:
    """The finger a joint belongs to, from its name (robot or emg2pose naming), or None."""
    tokens = name.lower().split("_")
    for finger in FINGERS:
        if finger in tokens:
            return finger
    return None


def joint_group(name: str) -> str | None:
    """proximal / mid / distal, by the joint's place along its finger.

    Thumb: CMC → proximal, MCP → mid, IP → distal. Other fingers: CMC and MCP → proximal,
    PIP → mid, DIP → distal. Works for `right_index_PIP` and for `INDEX_PIP_FE` alike.
    """
    tokens = name.lower().split("_")
    if "thumb" in tokens:
        table = {"cmc": "proximal", "mcp": "mid", "ip": "distal"}
    else:
        table = {"cmc": "proximal", "mcp": "proximal", "pip": "mid", "dip": "distal"}
    for token in tokens:
        if token in table:
            return table[token]
    return None


# ----------------------------------------------------------------------------- angle errors


def angle_errors(frames: EvalFrames, frame_mask: np.ndarray | None = None) -> dict:
    """Pooled angle MAE (rad and deg) with per-joint, per-finger and per-group breakdowns.

    frame_mask (n,) bool restricts the frames (a task segment, say); None keeps all.
    """
    mask = frames.sample_mask()
    if frame_mask is not None:
        mask &= frame_mask[:, None]
    err = np.abs(np.where(mask, frames.pred_rad - frames.label_rad, 0.0))
    sum_j = err.sum(axis=0)
    count_j = mask.sum(axis=0)
    total = int(count_j.sum())
    pooled = float(sum_j.sum() / total) if total else math.nan

    def subset(indices: list[int]) -> float:
        c = int(count_j[indices].sum())
        return float(sum_j[indices].sum() / c) if c else math.nan

    per_joint = {
        name: (float(sum_j[i] / count_j[i]) if count_j[i] else math.nan)
        for i, name in enumerate(frames.joint_names)
    }
    per_finger = {}
    for finger in FINGERS:
        idx = [i for i, n in enumerate(frames.joint_names) if joint_finger(n) == finger]
        if idx:
            per_finger[finger] = subset(idx)
    per_group = {}
    for group in GROUPS:
        idx = [i for i, n in enumerate(frames.joint_names) if joint_group(n) == group]
        if idx:
            per_group[group] = subset(idx)
    frames_used = int(mask.any(axis=1).sum())
    label_ok = frames.valid[:, None] & np.isfinite(frames.label_rad)
    if frame_mask is not None:
        label_ok &= frame_mask[:, None]
    nonfinite = int((label_ok & ~np.isfinite(frames.pred_rad)).sum())
    return {
        "mae_rad": pooled,
        "mae_deg": pooled * RAD_TO_DEG,
        "frames": frames_used,
        "samples": total,
        "nonfinite_predictions": nonfinite,
        "per_joint_rad": per_joint,
        "per_finger_rad": per_finger,
        "per_group_rad": per_group,
    }


def segment_frame_mask(
    frames: EvalFrames,
    label: str | None = None,
    category: str | None = None,
    phase: str | None = None,
) -> np.ndarray:
    """(n,) bool: frames inside any segment [start, end) matching all the given fields."""
    out = np.zeros(frames.n_frames, dtype=bool)
    for s, segs in enumerate(frames.segments):
        idx = np.flatnonzero(frames.session == s)
        if idx.size == 0:
            continue
        t = frames.t_ns[idx]
        for seg in segs:
            if label is not None and seg.label != label:
                continue
            if category is not None and seg.object_category != category:
                continue
            if phase is not None and seg.phase != phase:
                continue
            lo, hi = np.searchsorted(t, [seg.start_ns, seg.end_ns], side="left")
            out[idx[lo:hi]] = True
    return out


ACTIVE_TASKS = ("grasp", "rotate", "free")


def active_frame_mask(frames: EvalFrames) -> np.ndarray:
    """(n,) bool: frames of a grasp, rotate or free segment and of no rest segment.

    At rest a decoder that outputs the rest pose is trivially right, so figures that judge the
    decoder (headline MAE, comparisons with the ridge baseline) pool the active frames only.
    """
    active = np.zeros(frames.n_frames, dtype=bool)
    for task in ACTIVE_TASKS:
        active |= segment_frame_mask(frames, label=task)
    return active & ~segment_frame_mask(frames, label="rest")


def _summary(frames: EvalFrames, mask: np.ndarray) -> dict:
    e = angle_errors(frames, mask)
    return {
        "mae_rad": e["mae_rad"],
        "mae_deg": e["mae_deg"],
        "frames": e["frames"],
        "per_finger_rad": e["per_finger_rad"],
        "per_group_rad": e["per_group_rad"],
    }


def task_errors(frames: EvalFrames) -> dict:
    """Angle MAE per task label, per object category and per grasp phase.

    A frame belongs to a label (category, phase) when it lies in any segment carrying it; the
    sets may overlap (a frame of a grasp trial is in `grasp` and in its phase).
    """
    labels = sorted({seg.label for segs in frames.segments for seg in segs if seg.label})
    categories = sorted(
        {seg.object_category for segs in frames.segments for seg in segs if seg.object_category}
    )
    phases = sorted({seg.phase for segs in frames.segments for seg in segs if seg.phase})
    return {
        "per_task": {lb: _summary(frames, segment_frame_mask(frames, label=lb)) for lb in labels},
        "per_category": {
            c: _summary(frames, segment_frame_mask(frames, category=c)) for c in categories
        },
        "per_phase": {p: _summary(frames, segment_frame_mask(frames, phase=p)) for p in phases},
    }


# ----------------------------------------------------------------------------- grasp types

HOLD_PHASES = ("lift", "transport")  # the hand closed on the object, carrying it


def posture_discrimination(decoded_rad: dict[str, np.ndarray], target_rad: dict[str, np.ndarray]
                           ) -> dict:
    """How far apart a decoder holds two grasps, as a share of how far apart they are meant.

    decoded_rad / target_rad: category → mean hold posture (J,) decoded / intended. Per pair
    of categories: `share` = ‖decoded_a − decoded_b‖ / ‖target_a − target_b‖ (Euclidean over
    the joints, rad) and `aligned_share`, the decoded difference projected on the intended one
    (same denominator squared): a decoder that holds every object alike scores 0, one that
    reproduces the plans 1; a separation in the wrong direction shows as aligned < share.
    Pairs whose targets lie within 1 mrad of each other have no defined share (left out)."""
    cats = sorted(c for c in decoded_rad if c in target_rad)
    pairs: dict[str, dict] = {}
    for i, a in enumerate(cats):
        for b in cats[i + 1:]:
            dt = np.asarray(target_rad[a], float) - np.asarray(target_rad[b], float)
            dd = np.asarray(decoded_rad[a], float) - np.asarray(decoded_rad[b], float)
            norm = float(np.linalg.norm(dt))
            if not norm > 1e-3 or not np.all(np.isfinite(dd)):
                continue
            pairs[f"{a}/{b}"] = {"target_distance_rad": norm,
                                 "decoded_distance_rad": float(np.linalg.norm(dd)),
                                 "share": float(np.linalg.norm(dd)) / norm,
                                 "aligned_share": float(dd @ dt) / (norm * norm)}
    shares = [v["share"] for v in pairs.values()]
    return {"categories": cats, "pairs": pairs,
            "mean_share": float(np.mean(shares)) if shares else None,
            "min_share": float(np.min(shares)) if shares else None}


def grasp_discrimination(frames: EvalFrames) -> dict:
    """`posture_discrimination` of the mean decoded vs labelled posture over each category's
    hold frames (grasp trials, phases `HOLD_PHASES`), for every category that has some."""
    ok = frames.valid & np.isfinite(frames.pred_rad).all(1) & np.isfinite(frames.label_rad).all(1)
    categories = sorted({seg.object_category for segs in frames.segments for seg in segs
                         if seg.label == "grasp" and seg.object_category})
    decoded, target, counts = {}, {}, {}
    for c in categories:
        hold = np.zeros(frames.n_frames, dtype=bool)
        for phase in HOLD_PHASES:
            hold |= segment_frame_mask(frames, label="grasp", category=c, phase=phase)
        hold &= ok
        if hold.any():
            decoded[c] = frames.pred_rad[hold].mean(axis=0)
            target[c] = frames.label_rad[hold].mean(axis=0)
            counts[c] = int(hold.sum())
    return {**posture_discrimination(decoded, target), "hold_frames": counts}


# ----------------------------------------------------------------------------- time structure


def regular_steps(frames: EvalFrames, tolerance: float = 0.5) -> np.ndarray:
    """(n-1,) bool: frame i → i+1 is one nominal step (±tolerance of a step) in one session."""
    if frames.n_frames < 2:
        return np.zeros(0, dtype=bool)
    step_ns = 1e9 / frames.frame_rate_hz
    dt = np.diff(frames.t_ns).astype(np.float64)
    same = frames.session[1:] == frames.session[:-1]
    return same & (np.abs(dt - step_ns) <= tolerance * step_ns)


def run_ids(frames: EvalFrames) -> np.ndarray:
    """(n,) int: frames joined by regular steps share an id (a contiguous, evenly spaced run)."""
    steps = regular_steps(frames)
    return np.concatenate([[0], np.cumsum(~steps)]).astype(np.int64)


def smoothness(frames: EvalFrames) -> dict:
    """Mean absolute angular velocity (rad/s) and jerk (rad/s³), prediction vs label.

    Velocity from first differences of two consecutive frames, jerk from third differences of
    four, both at the nominal frame step; only windows whose frames are all valid and evenly
    spaced count, and the same windows are used for prediction and label.
    """
    n = frames.n_frames
    dt_s = 1.0 / frames.frame_rate_hz
    out = {
        "pred_velocity_rad_s": math.nan,
        "label_velocity_rad_s": math.nan,
        "pred_jerk_rad_s3": math.nan,
        "label_jerk_rad_s3": math.nan,
        "velocity_ratio": math.nan,
        "jerk_ratio": math.nan,
    }
    if n < 2:
        return out
    steps = regular_steps(frames)
    ok = frames.sample_mask()  # (n, J)
    pred = np.where(ok, frames.pred_rad, 0.0)
    label = np.where(ok, frames.label_rad, 0.0)

    vel_ok = steps[:, None] & ok[1:] & ok[:-1]
    if vel_ok.any():
        c = vel_ok.sum()
        out["pred_velocity_rad_s"] = float(np.abs(np.diff(pred, axis=0))[vel_ok].sum() / c / dt_s)
        out["label_velocity_rad_s"] = float(
            np.abs(np.diff(label, axis=0))[vel_ok].sum() / c / dt_s
        )
    if n >= 4:
        jerk_ok = (
            (steps[:-2] & steps[1:-1] & steps[2:])[:, None]
            & ok[:-3] & ok[1:-2] & ok[2:-1] & ok[3:]
        )
        if jerk_ok.any():
            c = jerk_ok.sum()
            scale = 1.0 / dt_s**3
            out["pred_jerk_rad_s3"] = float(
                np.abs(np.diff(pred, n=3, axis=0))[jerk_ok].sum() / c * scale
            )
            out["label_jerk_rad_s3"] = float(
                np.abs(np.diff(label, n=3, axis=0))[jerk_ok].sum() / c * scale
            )
    if out["label_velocity_rad_s"] > 0:
        out["velocity_ratio"] = out["pred_velocity_rad_s"] / out["label_velocity_rad_s"]
    if out["label_jerk_rad_s3"] > 0:
        out["jerk_ratio"] = out["pred_jerk_rad_s3"] / out["label_jerk_rad_s3"]
    return out


def lag(frames: EvalFrames, max_lag_ms: float = 500.0, flat_tolerance: float = 0.01) -> dict:
    """The time shift that best aligns prediction and label, in ms (positive = prediction late).

    For every whole-frame shift k in ±max_lag_ms, MAE(k) pools |pred[i+k] − label[i]| over the
    valid samples where frames i and i+k are in the same evenly spaced run; the best k is
    refined to sub-frame resolution by a parabola through MAE(k−1), MAE(k), MAE(k+1). When
    the curve is flat (max − min ≤ flat_tolerance × min) the lag is undefined (NaN);
    `at_limit` says the best shift is the edge of the search range.
    """
    rate = frames.frame_rate_hz
    k_max = max(1, int(round(max_lag_ms * rate / 1000.0)))
    mask = frames.sample_mask()
    pred_ok = np.isfinite(frames.pred_rad)
    runs = run_ids(frames)
    n = frames.n_frames
    shifts = np.arange(-k_max, k_max + 1)
    curve = np.full(shifts.size, np.nan)
    for j, k in enumerate(shifts.tolist()):
        if abs(k) >= n:
            continue
        if k >= 0:
            li, pi = slice(0, n - k), slice(k, n)
        else:
            li, pi = slice(-k, n), slice(0, n + k)
        m = mask[li] & pred_ok[pi] & (runs[li] == runs[pi])[:, None]
        c = m.sum()
        if c:
            diff = np.where(m, frames.pred_rad[pi] - frames.label_rad[li], 0.0)
            curve[j] = np.abs(diff).sum() / c
    if not np.isfinite(curve).any():
        return {"lag_ms": math.nan, "mae_at_lag_rad": math.nan, "mae_at_zero_rad": math.nan,
                "at_limit": False, "shifts_ms": [], "mae_curve_rad": []}
    finite = curve[np.isfinite(curve)]
    lo_v, hi_v = float(finite.min()), float(finite.max())
    if hi_v - lo_v <= flat_tolerance * max(lo_v, 1e-12):
        # Shifting changes nothing (a constant prediction, say): no lag is defined.
        return {"lag_ms": math.nan, "mae_at_lag_rad": lo_v, "mae_at_zero_rad": float(curve[k_max]),
                "at_limit": False, "shifts_ms": (shifts * 1000.0 / rate).tolist(),
                "mae_curve_rad": [float(v) for v in curve]}
    best = int(np.nanargmin(curve))
    offset = 0.0
    if 0 < best < shifts.size - 1 and np.isfinite(curve[best - 1 : best + 2]).all():
        a, b, c = curve[best - 1], curve[best], curve[best + 1]
        denom = a - 2 * b + c
        if denom > 0:
            offset = 0.5 * (a - c) / denom
    frame_ms = 1000.0 / rate
    return {
        "lag_ms": float((shifts[best] + offset) * frame_ms),
        "mae_at_lag_rad": float(curve[best]),
        "mae_at_zero_rad": float(curve[k_max]),
        "at_limit": bool(best in (0, shifts.size - 1)),
        "shifts_ms": (shifts * frame_ms).tolist(),
        "mae_curve_rad": [float(v) for v in curve],
    }


def drift(frames: EvalFrames, bin_s: float = 60.0) -> dict:
    """Angle MAE per time bin since each session's first frame (per minute by default).

    Bins pool samples over all sessions at the same elapsed time; the slope (rad per minute) is
    a least-squares line through the non-empty bins at their centres.
    """
    mask = frames.sample_mask()
    err = np.abs(np.where(mask, frames.pred_rad - frames.label_rad, 0.0)).sum(axis=1)
    cnt = mask.sum(axis=1)
    elapsed = np.zeros(frames.n_frames, dtype=np.float64)
    for s in np.unique(frames.session):
        sel = frames.session == s
        elapsed[sel] = (frames.t_ns[sel] - frames.t_ns[sel].min()) / 1e9
    if frames.n_frames == 0:
        return {"bin_s": bin_s, "bin_start_s": [], "mae_rad": [], "slope_rad_per_min": math.nan}
    bins = np.floor(elapsed / bin_s).astype(np.int64)
    nb = int(bins.max()) + 1
    s_err = np.bincount(bins, weights=err, minlength=nb)
    s_cnt = np.bincount(bins, weights=cnt, minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mae = np.where(s_cnt > 0, s_err / s_cnt, np.nan)
    good = np.isfinite(mae)
    slope = math.nan
    if good.sum() >= 2:
        centres_min = (np.arange(nb)[good] + 0.5) * bin_s / 60.0
        slope = float(np.polyfit(centres_min, mae[good], 1)[0])
    return {
        "bin_s": bin_s,
        "bin_start_s": (np.arange(nb) * bin_s).tolist(),
        "mae_rad": [float(v) for v in mae],
        "slope_rad_per_min": slope,
    }


def error_over_time(frames: EvalFrames) -> np.ndarray:
    """(n,) per-frame MAE over the joints (rad); NaN where the frame has no valid sample."""
    mask = frames.sample_mask()
    cnt = mask.sum(axis=1)
    err = np.abs(np.where(mask, frames.pred_rad - frames.label_rad, 0.0)).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, err / np.maximum(cnt, 1), np.nan)


# ----------------------------------------------------------------------------- distances


# emg2pose's landmark distance: the UmeTrack hand's 21 landmarks less the four finger MCP frames
# (which never move with the finger angles), i.e. 17 points. Each entry: the landmark and the
# point names that stand for it in the robot (wave22-style) and human (manus-25) naming.
EMG2POSE_LANDMARKS: tuple[tuple[str, tuple[str, ...]], ...] = tuple(
    [(f"{f}_tip", (f"{f}_fingertip", f"{f}_tip")) for f in FINGERS]
    + [("thumb_MCP", ("thumb_MCP", "thumb_proximal")), ("thumb_IP", ("thumb_IP", "thumb_distal"))]
    + [(f"{f}_{j}", (f"{f}_{j}", f"{f}_{human}")) for f in FINGERS[1:]
       for j, human in (("PIP", "intermediate"), ("DIP", "distal"))]
    + [("wrist", ("wrist",)), ("palm_center", ("palm_center",))]
)
STATIC_LANDMARKS = ("wrist", "palm_center")
"""Fixed in the hand frame: zero error by construction, yet counted in the mean as emg2pose does."""
PUBLISHED_WINDOW_S = 10.0


def _landmark_columns(names: Sequence[str]) -> list[int | None] | None:
    """FK point index per emg2pose landmark (None for a static one the model lacks), or None
    when a moving landmark has no point (the metric is then undefined for this hand)."""
    columns: list[int | None] = []
    for landmark, aliases in EMG2POSE_LANDMARKS:
        hit = next((i for i, n in enumerate(names)
                    if any(n == a or n.endswith("_" + a) for a in aliases)), None)
        if hit is None and landmark not in STATIC_LANDMARKS:
            return None
        columns.append(hit)
    return columns


def _window_means(per_frame: np.ndarray, t_ns: np.ndarray, session: np.ndarray,
                  window_s: float) -> np.ndarray:
    """Mean of `per_frame` within each consecutive `window_s` span of each session."""
    means = []
    for s in np.unique(session):
        sel = session == s
        elapsed_s = (t_ns[sel] - t_ns[sel].min()) / 1e9
        bins = np.floor(elapsed_s / window_s).astype(np.int64)
        values = per_frame[sel]
        for b in np.unique(bins):
            means.append(values[bins == b].mean())
    return np.asarray(means)


def keypoint_distances(
    frames: EvalFrames, fk: ForwardKinematics, max_frames: int | None = None,
    window_s: float = PUBLISHED_WINDOW_S,
) -> dict:
    """Euclidean distance (mm) between FK points of the prediction and of the label.

    Only frames whose every joint sample is valid count (FK needs a whole pose). With
    max_frames, an evenly strided subset of those frames is used (documented in the result).
    `fingertip_mm` pools the frames named `*fingertip*` / `*_tip`, `keypoint_mm` all frames,
    `landmark_mm` emg2pose's 17 landmarks (`EMG2POSE_LANDMARKS`). `per_window` gives fingertip
    and landmark distance as the mean of per-window means over `window_s` windows, the way the
    published emg2pose figures aggregate.
    """
    full = frames.sample_mask().all(axis=1)
    idx = np.flatnonzero(full)
    stride = 1
    if max_frames is not None and idx.size > max_frames:
        stride = int(math.ceil(idx.size / max_frames))
        idx = idx[::stride]
    names = tuple(fk.frame_names)
    result: dict[str, Any] = {
        "fingertip_mm": math.nan,
        "keypoint_mm": math.nan,
        "landmark_mm": math.nan,
        "per_point_mm": {n: math.nan for n in names},
        "per_window": {"fingertip_mm": math.nan, "landmark_mm": math.nan, "windows": 0,
                       "window_s": window_s},
        "frames": int(idx.size),
        "stride": stride,
    }
    if idx.size == 0 or not names:
        return result
    p_pred = fk.positions_m(frames.joint_names, frames.pred_rad[idx])
    p_label = fk.positions_m(frames.joint_names, frames.label_rad[idx])
    dist_mm = np.linalg.norm(p_pred - p_label, axis=-1) * 1000.0  # (m, F)
    per_point = dist_mm.mean(axis=0)
    tips = [i for i, n in enumerate(names) if "fingertip" in n or n.endswith("_tip")]
    result["per_point_mm"] = {n: float(per_point[i]) for i, n in enumerate(names)}
    result["keypoint_mm"] = float(dist_mm.mean())
    t_ns, session = frames.t_ns[idx], frames.session[idx]
    windowed = result["per_window"]
    if tips:
        tip_frame = dist_mm[:, tips].mean(axis=1)
        result["fingertip_mm"] = float(tip_frame.mean())
        windows = _window_means(tip_frame, t_ns, session, window_s)
        windowed["fingertip_mm"], windowed["windows"] = float(windows.mean()), len(windows)
    columns = _landmark_columns(names)
    if columns is not None:
        # A static landmark the model has no point for adds a zero: it sits still in both poses.
        moving = [c for c in columns if c is not None]
        landmark_frame = dist_mm[:, moving].sum(axis=1) / len(EMG2POSE_LANDMARKS)
        result["landmark_mm"] = float(landmark_frame.mean())
        windows = _window_means(landmark_frame, t_ns, session, window_s)
        windowed["landmark_mm"], windowed["windows"] = float(windows.mean()), len(windows)
    return result


# ----------------------------------------------------------------------------- everything


def compute_metrics(
    frames: EvalFrames,
    fk: ForwardKinematics | None = None,
    max_lag_ms: float = 500.0,
    drift_bin_s: float = 60.0,
    fk_max_frames: int | None = 20000,
) -> dict:
    """All metrics of one model over the given frames, as a JSON-able dict."""
    if not frames.sample_mask().any():
        raise DexemgError(
            "no frame has a valid label to compare against; label the session first "
            "(dexemg retarget) or check its /robot/joint_targets"
        )
    out = angle_errors(frames)
    out["active"] = _summary(frames, active_frame_mask(frames))
    out.update(task_errors(frames))
    out["grasp_discrimination"] = grasp_discrimination(frames)
    out["smoothness"] = smoothness(frames)
    out["lag"] = lag(frames, max_lag_ms=max_lag_ms)
    out["drift"] = drift(frames, bin_s=drift_bin_s)
    if fk is not None:
        out["distance"] = keypoint_distances(frames, fk, max_frames=fk_max_frames)
    return out

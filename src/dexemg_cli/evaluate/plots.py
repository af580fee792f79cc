"""Report figures (matplotlib, no pyplot state: each figure renders off-screen with Agg).

Every function takes plain arrays, writes one PNG and returns its path, so the report can embed
whatever was drawn and tests can draw from arrays they build.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from dexemg_cli.evaluate.metrics import RAD_TO_DEG, SegmentLike

# Joints shown in trajectory plots, by the end of their lower-cased name, in this order.
REPRESENTATIVE_JOINTS = (
    "thumb_cmc_fe", "index_mcp_fe", "index_pip", "middle_pip", "thumb_ip", "ring_mcp_fe",
)
PHASE_COLOURS = {
    "reach": "#dbe9f6", "grasp": "#fde0c5", "lift": "#e2f0d9", "transport": "#f3e1f5",
    "place": "#fff2b3", "release": "#e0e0e0",
}
MODEL_COLOURS = ("#c0392b", "#2471a3", "#229954", "#7d3c98", "#b9770e")
DPI = 110


@dataclass(frozen=True)
class SegmentSpan:
    """One task span to plot (a grasp trial or a rotation block) and its phases."""

    label: str
    object_category: str
    start_ns: int
    end_ns: int
    phases: tuple[tuple[int, int, str], ...]


def representative_joints(joint_names: Sequence[str], count: int = 4) -> list[int]:
    """Indices of the joints the trajectory figures show (thumb CMC FE, index MCP FE, …)."""
    lowered = [n.lower() for n in joint_names]
    chosen: list[int] = []
    for suffix in REPRESENTATIVE_JOINTS:
        for i, name in enumerate(lowered):
            if (name == suffix or name.endswith("_" + suffix) or name.endswith(suffix + "_fe")) \
                    and i not in chosen:
                chosen.append(i)
                break
        if len(chosen) == count:
            return chosen
    for i in range(len(joint_names)):
        if len(chosen) == count:
            break
        if i not in chosen:
            chosen.append(i)
    return chosen


def task_spans(segments: Sequence[SegmentLike], label: str) -> list[SegmentSpan]:
    """Spans of one task label: segments of one (label, category, trial) merged, with phases."""
    groups: dict[tuple[str, int], list[SegmentLike]] = {}
    for seg in segments:
        if seg.label == label:
            groups.setdefault((seg.object_category, seg.trial), []).append(seg)
    spans = []
    for (category, _trial), segs in groups.items():
        phases = tuple(
            sorted((s.start_ns, s.end_ns, s.phase) for s in segs if s.phase)
        )
        spans.append(SegmentSpan(label, category, min(s.start_ns for s in segs),
                                 max(s.end_ns for s in segs), phases))
    return sorted(spans, key=lambda s: s.start_ns)


def _save(fig: Figure, path: Path) -> Path:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)
    return path


def _shade_phases(ax, span: SegmentSpan, t0_ns: int) -> None:
    for start, end, phase in span.phases:
        ax.axvspan((start - t0_ns) / 1e9, (end - t0_ns) / 1e9,
                   color=PHASE_COLOURS.get(phase, "#eeeeee"), alpha=0.8, lw=0)


def _label_phases(ax, span: SegmentSpan) -> None:
    """Phase names above the top axis, centred on their shaded band."""
    for start, end, phase in span.phases:
        centre_s = ((start + end) / 2 - span.start_ns) / 1e9
        ax.annotate(phase, (centre_s, 1.0), xycoords=("data", "axes fraction"),
                    xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                    fontsize=7, color="#444444")


def plot_trajectories(
    path: Path,
    t_ns: np.ndarray,
    label_rad: np.ndarray,
    preds_rad: Mapping[str, np.ndarray],
    joint_names: Sequence[str],
    span: SegmentSpan,
    title: str,
) -> Path:
    """Predicted (solid) vs labelled (dashed) angles of representative joints over one span.

    t_ns (n,), label_rad (n, J), preds_rad: model name → (n, J); phases shaded.
    """
    joints = representative_joints(joint_names)
    fig = Figure(figsize=(9, 1.9 * len(joints) + 0.6))
    axes = fig.subplots(len(joints), 1, sharex=True, squeeze=False)[:, 0]
    t_s = (t_ns - span.start_ns) / 1e9
    for ax, j in zip(axes, joints, strict=True):
        _shade_phases(ax, span, span.start_ns)
        ax.plot(t_s, label_rad[:, j], "k--", lw=1.4, label="label")
        for k, (name, pred) in enumerate(preds_rad.items()):
            ax.plot(t_s, pred[:, j], color=MODEL_COLOURS[k % len(MODEL_COLOURS)],
                    lw=1.6 if k == 0 else 1.0, label=name)
        ax.set_ylabel(f"{joint_names[j]}\n(rad)", fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=1 + len(preds_rad))
    _label_phases(axes[0], span)
    axes[-1].set_xlabel("time in segment (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_emg(
    path: Path,
    t_ns: np.ndarray,
    samples_uV: np.ndarray,
    span: SegmentSpan,
    title: str,
) -> Path:
    """Every EMG channel over the same span, stacked, phases shaded. samples_uV (n, C)."""
    channels = samples_uV.shape[1] if samples_uV.ndim == 2 else 0
    fig = Figure(figsize=(9, 0.8 * max(channels, 1) + 1.0))
    axes = fig.subplots(max(channels, 1), 1, sharex=True, squeeze=False)[:, 0]
    t_s = (t_ns - span.start_ns) / 1e9
    for c, ax in enumerate(axes):
        _shade_phases(ax, span, span.start_ns)
        if channels:
            ax.plot(t_s, samples_uV[:, c], lw=0.4, color="#1f3b57")
        ax.set_ylabel(f"ch{c + 1}\n(µV)", fontsize=7)
        ax.tick_params(labelsize=7)
    _label_phases(axes[0], span)
    axes[-1].set_xlabel("time in segment (s)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_per_joint_error(
    path: Path, per_joint_rad: Mapping[str, Mapping[str, float]], joint_names: Sequence[str]
) -> Path:
    """Per-joint MAE (degrees) as grouped bars, one colour per model."""
    models = list(per_joint_rad)
    fig = Figure(figsize=(max(8, 0.45 * len(joint_names) + 2), 4.2))
    ax = fig.subplots()
    x = np.arange(len(joint_names))
    width = 0.8 / max(len(models), 1)
    for k, model in enumerate(models):
        vals = [per_joint_rad[model].get(n, math.nan) * RAD_TO_DEG for n in joint_names]
        ax.bar(x + (k - (len(models) - 1) / 2) * width, vals, width,
               color=MODEL_COLOURS[k % len(MODEL_COLOURS)], label=model)
    ax.set_xticks(x, [n.removeprefix("right_").removeprefix("left_") for n in joint_names],
                  rotation=70, fontsize=7)
    ax.set_ylabel("MAE (deg)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Angle error per joint")
    fig.tight_layout()
    return _save(fig, path)


def plot_error_by_task(
    path: Path,
    per_task_rad: Mapping[str, Mapping[str, float]],
    per_category_rad: Mapping[str, Mapping[str, float]],
) -> Path:
    """MAE (degrees) per task label (left) and per object category (right), per model."""
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    for ax, data, title in ((axes[0], per_task_rad, "by task"),
                            (axes[1], per_category_rad, "by object category")):
        models = list(data)
        keys = sorted({k for m in models for k in data[m]})
        x = np.arange(len(keys))
        width = 0.8 / max(len(models), 1)
        for k, model in enumerate(models):
            vals = [data[model].get(key, math.nan) * RAD_TO_DEG for key in keys]
            ax.bar(x + (k - (len(models) - 1) / 2) * width, vals, width,
                   color=MODEL_COLOURS[k % len(MODEL_COLOURS)], label=model)
        ax.set_xticks(x, keys, fontsize=8)
        ax.set_ylabel("MAE (deg)")
        ax.set_title(f"Angle error {title}")
        ax.grid(axis="y", alpha=0.3)
        if not keys:
            ax.text(0.5, 0.5, "no segments", ha="center", transform=ax.transAxes)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_error_over_time(
    path: Path,
    t_s: np.ndarray,
    errors_rad: Mapping[str, np.ndarray],
    smooth_s: float = 2.0,
) -> Path:
    """Per-frame MAE over elapsed time (s), smoothed by a centred moving mean of smooth_s.

    t_s (n,) elapsed seconds; errors_rad: model name → (n,) per-frame MAE (NaN = no label).
    """
    fig = Figure(figsize=(10, 3.6))
    ax = fig.subplots()
    if t_s.size > 1:
        dt = float(np.median(np.diff(t_s))) or 1.0
        width = max(1, int(round(smooth_s / dt)))
        kernel = np.ones(width)
        for k, (name, err) in enumerate(errors_rad.items()):
            ok = np.isfinite(err)
            num = np.convolve(np.where(ok, err, 0.0), kernel, mode="same")
            den = np.convolve(ok.astype(float), kernel, mode="same")
            with np.errstate(invalid="ignore", divide="ignore"):
                smooth = np.where(den > 0, num / den, np.nan)
            ax.plot(t_s, smooth * RAD_TO_DEG, color=MODEL_COLOURS[k % len(MODEL_COLOURS)],
                    lw=1.0, label=name)
    ax.set_xlabel("elapsed time (s)")
    ax.set_ylabel(f"MAE (deg), {smooth_s:g} s mean")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Error over time")
    fig.tight_layout()
    return _save(fig, path)


def plot_effort(path: Path, t_s: np.ndarray, label: np.ndarray,
                decoded: Mapping[str, np.ndarray], title: str) -> Path:
    """Decoded against labelled grip effort over time: t_s (n,) elapsed seconds, label (n,)
    (NaN = no label), decoded: model name → (n,) effort, all in [0, 1] of the maximal grip."""
    fig = Figure(figsize=(10, 3.4))
    ax = fig.subplots()
    ax.plot(t_s, label, color="#222222", lw=1.4, label="label")
    for k, (name, values) in enumerate(decoded.items()):
        ax.plot(t_s, values, color=MODEL_COLOURS[k % len(MODEL_COLOURS)], lw=1.0, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("grip effort (share of max)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)

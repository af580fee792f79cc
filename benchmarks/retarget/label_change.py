"""How much a retarget config change moves the training labels: the same glove stream retargeted
by two configs, frame by frame.

Why: a change to the retargeter's defaults changes every model's labels, so the sample models
must be retrained when it is more than noise. This script synthesises benchmark-preset sessions
(default: user 0 session 0, a training session, and user 3 session 0, the held-out user the
simulator's EMG rows decode), retargets each with the `--before` config and the `--after`
config (default: the config as shipped before the pinky's own wrap squeeze, and today's), and
reports the share of frames whose largest joint change passes 1 mrad, the size of that change,
the joints it moves most, and the same per protocol block (rest, rotate, free, and the grasps
of each object category).

    .venv/bin/python benchmarks/retarget/label_change.py          # about 1 min
    .venv/bin/python benchmarks/retarget/label_change.py --before A.toml --after B.toml

Writes benchmarks/results/retarget/label_change.json and prints a Markdown table.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

BEFORE = common.BENCHMARKS / "sim" / "configs" / "wave22-manus-25.uniform_squeeze.toml"
AFTER = "wave22-manus-25"
MOVED_RAD = 1e-3


def _block_of(t_ns: np.ndarray, segments) -> np.ndarray:
    """Each frame's protocol block: the segment's label, and its object category when it has
    one (`grasp/cylinder`); '' outside any segment."""
    out = np.full(len(t_ns), "", dtype=object)
    for s in segments:
        name = f"{s.label}/{s.object_category}" if s.object_category else s.label
        out[(t_ns >= s.start_ns) & (t_ns < s.end_ns)] = name
    return out


def _summary(change_rad: np.ndarray, joint_names: list[str]) -> dict:
    """Largest-joint change statistics of frames (n, J) of |after − before| (zeros where no
    frame moved)."""
    largest = change_rad.max(axis=1)
    moved = largest > MOVED_RAD
    shown = change_rad[moved] if moved.any() else np.zeros((1, len(joint_names)))
    shown_largest = largest[moved] if moved.any() else np.zeros(1)
    joint_median = np.median(shown, axis=0)
    top = np.argsort(joint_median)[::-1][:5]
    return {
        "frames": int(len(largest)),
        "moved_share": round(float(moved.mean()), 4),
        "moved_largest_median_rad": round(float(np.median(shown_largest)), 4),
        "moved_largest_p95_rad": round(float(np.percentile(shown_largest, 95)), 4),
        "most_moved_joints": {joint_names[j]: round(float(joint_median[j]), 4) for j in top},
    }


def compare(keypoints, segments, side: str, before, after) -> dict:
    """Retarget one keypoint stream with both configs; the label change overall and per block."""
    from dexemg_cli.retarget.pipeline import retarget_frames
    from dexemg_cli.retarget.solver import Retargeter

    q = {}
    for tag, cfg in (("before", before), ("after", after)):
        rt = Retargeter(cfg, side=side)
        rt.calibrate_scale(keypoints.positions_m, keypoints.valid)
        frames = retarget_frames(rt, keypoints.t_ns, keypoints.positions_m.astype(np.float64),
                                 keypoints.valid)
        q[tag], names = frames.positions_rad, list(frames.names)
    change = np.abs(q["after"] - q["before"])
    blocks = _block_of(keypoints.t_ns, segments)
    per_block = {b: _summary(change[blocks == b], names)
                 for b in sorted(set(blocks)) if b and (blocks == b).any()}
    return {"all": _summary(change, names), "blocks": per_block}


def main() -> None:
    run = common.start()
    ap = common.parser(__doc__, "user 0 session 0 only")
    ap.add_argument("--before", default=str(BEFORE), help="retarget config (file or name)")
    ap.add_argument("--after", default=AFTER, help="retarget config (file or name)")
    ap.add_argument("--sessions", default="0:0,3:0", help="preset USER:SESSION list")
    args = common.parse(ap, quick={"sessions": "0:0"})
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.session import Session, SessionWriter
    from dexemg_cli.synth import generate, session_metadata
    from dexemg_cli.synth.preset import preset_configs

    before, after = load_config(args.before), load_config(args.after)
    configs = {(s.user, s.session): cfg for s, cfg in preset_configs()}
    wanted = [tuple(int(v) for v in item.split(":")) for item in args.sessions.split(",")]
    def named(source: str) -> str:  # a file in the project by its path, a shipped config by name
        return common.project_path(source) if Path(source).exists() else source

    doc: dict = {"benchmark": "label_change", "before": named(before.source),
                 "after": named(after.source), "moved_rad": MOVED_RAD, "sessions": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for user, session in wanted:
            path = Path(tmp) / f"u{user}_s{session}.mcap"
            with SessionWriter(path, metadata=session_metadata(configs[user, session])) as w:
                generate(configs[user, session], w)
            s = Session(path)
            doc["sessions"][f"u{user}_s{session}"] = compare(
                s.keypoints(), s.segments(), str(s.metadata.get("hand_side", "right")),
                before, after)
            s.close()
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         doc, run)
    print("| session | block | frames | moved > 1 mrad | largest change, median / p95 | "
          "most moved joints (median rad) |")
    print("|---|---|---:|---:|---|---|")
    for name, r in doc["sessions"].items():
        for block, b in {"all": r["all"], **r["blocks"]}.items():
            joints = ", ".join(f"{j} {v:.3f}" for j, v in list(b["most_moved_joints"].items())[:3])
            print(f"| {name} | {block} | {b['frames']} | {100 * b['moved_share']:.0f} % | "
                  f"{b['moved_largest_median_rad']:.3f} / {b['moved_largest_p95_rad']:.3f} rad | "
                  f"{joints} |")


if __name__ == "__main__":
    main()

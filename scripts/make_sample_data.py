"""Regenerate sample_data/sample_session.mcap: a short synthetic session with every task label.

    .venv/bin/python scripts/make_sample_data.py --force    # the shipped file, rerunnable
    .venv/bin/python scripts/make_sample_data.py [--out OUT.mcap] [--labels]

The session must show rest, in-hand rotation, free motion and at least one complete grasp trial
(all six phases) while staying under 2 MB, so the script searches a fixed, small set of synthetic
users and seeds for the program that covers all of that soonest, and records until one second
after the first grasp trial ends. The shipped file is a raw recording: it carries no
`/robot/joint_targets`, which `dexemg retarget` makes from its keypoints with the current hand
model, so a change to the hand (joint directions, limits) needs no new sample. `--labels` also
retargets it onto the built-in `wave22` hand (about 0.5 MB more, over the budget for the shipped
file). Written through a temporary file in the same folder and renamed, so an interrupted run
leaves the old file in place.
Deterministic: the same package version writes the same file.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session, SessionWriter
from dexemg_cli.synth import GRASP_PHASES, SynthConfig, generate, session_metadata
from dexemg_cli.synth.engine import SynthEngine

PROTOCOL = ("rotate", "free", "grasp")
MAX_BYTES = 2_000_000
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "sample_data" / "sample_session.mcap"


def shortest_covering_config() -> SynthConfig:
    """The (user, seed) whose program completes a grasp trial earliest, and its duration."""
    best: tuple[float, int, int] | None = None
    for user in range(4):
        for seed in range(30):
            engine = SynthEngine(SynthConfig(user=user, seed=seed, protocol=PROTOCOL))
            engine.motion.extend_until(60.0)
            release = next(s for s in engine.motion.segments if s.phase == GRASP_PHASES[-1])
            end_s = release.end_s + engine.delay_s + 1.0
            if best is None or end_s < best[0]:
                best = (end_s, user, seed)
    assert best is not None
    end_s, user, seed = best
    return SynthConfig(user=user, seed=seed, protocol=PROTOCOL, duration_s=round(end_s, 2))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    parser.add_argument("--labels", action="store_true",
                        help="also retarget onto wave22 (/robot/joint_targets)")
    args = parser.parse_args()
    if args.out.exists() and not args.force:
        print(f"error: {args.out} already exists; pass --force to regenerate it", file=sys.stderr)
        return 2
    cfg = shortest_covering_config()
    try:
        with tempfile.TemporaryDirectory(dir=args.out.parent, prefix=".sample-") as tmp:
            raw = Path(tmp) / "raw.mcap"
            with SessionWriter(raw, metadata=session_metadata(cfg)) as writer:
                generate(cfg, writer)
            done = raw
            if args.labels:
                from dexemg_cli.retarget.pipeline import retarget_session

                done = Path(tmp) / "labelled.mcap"
                retarget_session(raw, done)
            os.replace(done, args.out)
    except DexemgError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    session = Session(args.out)
    labels = {s.label for s in session.segments()}
    phases = {s.phase for s in session.segments() if s.label == "grasp"}
    size = args.out.stat().st_size
    problems = []
    wanted = set(PROTOCOL) | {"rest"}  # segment labels (an `objects` trial is a `grasp` one)
    if labels != wanted:
        problems.append(f"labels {sorted(labels)} do not cover {sorted(wanted)}")
    if not set(GRASP_PHASES) <= phases:
        problems.append(f"grasp phases {sorted(phases)} incomplete")
    if args.labels and not session.has_topic("/robot/joint_targets"):
        problems.append("no /robot/joint_targets labels")
    if size > MAX_BYTES and not args.labels:
        problems.append(f"{size / 1e6:.2f} MB is over the 2 MB budget")
    print(f"wrote {args.out}: user {cfg.user}, seed {cfg.effective_seed}, "
          f"{session.duration_s:.1f} s, {size / 1e6:.2f} MB, labels {sorted(labels)}")
    for p in problems:
        print(f"error: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())

"""Each finger's proportions on wave22 against the human hand, at the retargeter's one scale.

Why: the retargeter maps every human finger with one scale (set by the middle finger's chain,
`[scale] calibrate`), so a finger whose robot proportions differ from the human's is placed
short or long of where the robot's closes. This script measures, per finger, the wrist →
knuckle (MCP) distance and the knuckle → tip length of wave22's model at its neutral pose
against the human's, scaled: the simulator's operator hand (the glove row's) at the scale its
retargeter calibrates, and the shipped sample session's glove (median over frames).

    .venv/bin/python benchmarks/retarget/finger_proportions.py   # a few seconds

Writes benchmarks/results/retarget/finger_proportions.json and prints a Markdown table.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

FINGERS = ("index", "middle", "ring", "pinky")
SAMPLE_SESSION = common.ROOT / "sample_data" / "sample_session.mcap"


def _chains(finger: str, side: str) -> tuple[list[str], list[str]]:
    human = ["wrist", f"{finger}_proximal", f"{finger}_intermediate", f"{finger}_distal",
             f"{finger}_tip"]
    robot = [f"{side}_wrist", f"{side}_{finger}_MCP", f"{side}_{finger}_PIP",
             f"{side}_{finger}_DIP", f"{side}_{finger}_fingertip"]
    return human, robot


def proportions(retargeter, keypoints_m: np.ndarray) -> dict:
    """Per finger: robot and scaled human segment lengths (mm), and their differences.

    keypoints_m: (n, Nskel, 3) human frames; segments are medians over frames."""
    rows = {}
    for finger in FINGERS:
        human_chain, robot_chain = _chains(finger, retargeter.side)
        robot_xyz = retargeter.robot.frame_positions(retargeter.robot.neutral(), robot_chain)
        robot_mm = np.linalg.norm(np.diff(robot_xyz, axis=0), axis=1) * 1e3
        kp = keypoints_m[:, retargeter.skeleton.indices(human_chain)]
        human_mm = np.median(np.linalg.norm(np.diff(kp, axis=1), axis=2), axis=0)
        human_mm = human_mm * retargeter.scale * 1e3
        rows[finger] = {
            "robot_segments_mm": [round(float(v), 2) for v in robot_mm],
            "human_segments_scaled_mm": [round(float(v), 2) for v in human_mm],
            "knuckle_from_wrist_robot_minus_human_mm": round(float(robot_mm[0] - human_mm[0]), 2),
            "finger_length_robot_minus_human_mm": round(
                float(robot_mm[1:].sum() - human_mm[1:].sum()), 2),
        }
    return {"scale": round(float(retargeter.scale), 4), "fingers": rows}


def main() -> None:
    run = common.start()
    ap = common.parser(__doc__, "the same (it takes seconds)")
    args = common.parse(ap)
    from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.solver import Retargeter
    from dexemg_cli.session import Session
    from dexemg_cli.sim.intent import RETARGET_CONFIG, operator_hand, retargeter_for

    hand = operator_hand("right")
    sim_retargeter = retargeter_for(hand, RETARGET_CONFIG)
    neutral_kp = hand.forward_kinematics(np.zeros(len(HUMAN_JOINT_NAMES)))[None]
    session = Session(SAMPLE_SESSION)
    kp = session.keypoints()
    glove = Retargeter(load_config(f"wave22-{kp.skeleton}"), side="right")
    glove.calibrate_scale(kp.positions_m, kp.valid)
    ok = np.all(np.isfinite(kp.positions_m), axis=(1, 2)) & kp.valid.all(axis=1)
    doc = {"benchmark": "finger_proportions", "robot": "wave22",
           "humans": {"sim_operator": proportions(sim_retargeter, neutral_kp),
                      "sample_session": proportions(glove, kp.positions_m[ok])}}
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         doc, run)
    print("| human | finger | knuckle from wrist, robot − human | finger length, robot − human |")
    print("|---|---|---:|---:|")
    for name, h in doc["humans"].items():
        for finger, r in h["fingers"].items():
            print(f"| {name} (scale {h['scale']}) | {finger} | "
                  f"{r['knuckle_from_wrist_robot_minus_human_mm']:+.1f} mm | "
                  f"{r['finger_length_robot_minus_human_mm']:+.1f} mm |")


if __name__ == "__main__":
    main()

"""Mimic couplings in retargeting: what keeping them costs and what freeing them breaks.

The tests' vendor-style package with mimic joints (each finger's DIP = a·PIP + b) is imported
once; the same glove stream (a human hand opening and closing, with a wave of finger spread
and per-frame keypoint noise) is retargeted twice: with the couplings (the step QP solved in
the free joints, `retarget.coupling`) and with them dropped (every joint free, as the import
did before). Reports per-frame solve time (median, p99), the mean keypoint residual, the largest
coupling violation and frames in collision. Writes benchmarks/results/retarget/coupling_bench.json.

    .venv/bin/python benchmarks/retarget/coupling_bench.py [--frames 1200]
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # the vendor-style package writer lives with the tests; common
from benchmarks import common  # noqa: E402
from dexemg_cli.hands import human  # noqa: E402
from dexemg_cli.hands.coupling import coupler  # noqa: E402
from dexemg_cli.hands.human import HumanHand  # noqa: E402
from dexemg_cli.hands.imported import import_hand  # noqa: E402
from dexemg_cli.hands.robot import load_robot  # noqa: E402
from dexemg_cli.retarget.config import load_config  # noqa: E402
from dexemg_cli.retarget.solver import Retargeter  # noqa: E402
from tests.vendor_hand_support import write_vendor_package  # noqa: E402

RATE_HZ = 90.0


def glove_stream(frames: int, seed: int = 0) -> np.ndarray:
    """(frames, 25, 3) manus-25 keypoints: grasp/release cycles, spread wave, 1 mm noise."""
    t = np.arange(frames) / RATE_HZ
    s = 0.5 - 0.5 * np.cos(2 * np.pi * t / 2.5)
    angles = (human.HUMAN_REST_POSE_RAD[None] * (1 - s[:, None])
              + 0.8 * human.HUMAN_JOINT_UPPER_RAD[None] * s[:, None])
    names = human.HUMAN_JOINT_NAMES
    spread = [i for i, n in enumerate(names) if n.endswith("MCP_AA")]
    angles[:, spread] += 0.15 * np.sin(2 * np.pi * t / 1.7)[:, None]
    kp = HumanHand(side="right").forward_kinematics(human.clip_to_limits(angles))
    return kp + np.random.default_rng(seed).normal(0, 0.001, kp.shape)


def run(robot, config, keypoints: np.ndarray, judge) -> dict:
    """Retarget the stream on `robot`; `judge`: the hand's Coupler (used either way)."""
    rt = Retargeter(config, robot=robot, use_cache=False)
    rt.calibrate_scale(keypoints)
    c = judge
    ms, res, viol, coll = [], [], [], 0
    for kp in keypoints:
        t0 = time.perf_counter()
        r = rt.step(kp, None, 1 / RATE_HZ)
        ms.append((time.perf_counter() - t0) * 1e3)
        res.append(r.residual_m)
        viol.append(float(c.violation_rad(r.q_rad).max()))
        coll += r.in_collision
    ms = np.array(ms[10:])  # the first frames warm the QP structures
    return {"median_ms": round(float(np.median(ms)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "residual_mean_mm": round(float(np.nanmean(res)) * 1e3, 2),
            "max_coupling_violation_rad": float(max(viol)),
            "frames_reaching_contact": int(coll)}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "300 frames")
    ap.add_argument("--frames", type=int, default=1200)
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../coupling_bench.json)")
    args = common.parse(ap, {"frames": 300})
    with tempfile.TemporaryDirectory() as tmp:
        pkg = write_vendor_package(tmp, mimic=True)
        hand = Path(tmp) / "hand"
        import_hand(pkg.urdf, hand, samples=500)
        robot = load_robot(hand)
        judge = coupler(robot)
        config = load_config(hand / "retarget-manus-25.toml")
        kp = glove_stream(args.frames)
        rows = {"coupled": run(robot, config, kp, judge),
                "freed": run(dataclasses.replace(robot, couplings=()), config, kp, judge)}
    doc = {"benchmark": "coupling_bench", "frames": args.frames, "rate_hz": RATE_HZ,
           "couplings": len(robot.couplings), "joints": robot.n_joints,
           "cpu_count": os.cpu_count(), **rows}
    print(json.dumps(doc, indent=1))
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), doc, started, indent=1)



if __name__ == "__main__":
    main()

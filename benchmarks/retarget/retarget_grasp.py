"""Grasp-aware retargeting and temporal smoothness, against the retargeter without them.

A synthetic operator's session (`dexemg record --source synthetic`, protocol `grasp`: pinches of
tiny objects, power, tripod and lateral grasps) is retargeted several ways, frame-interleaved in
one process so CPU contention hits all alike:

- **before**: the shipped wave22-manus-25 config as it was, without fingertip-pair terms
  (`[grasp] enabled = false`) and with the old smoothness weight (`previous_frame_weight` 0.5);
- **pairs only**: pair terms on, the old smoothness weight (what the pair terms alone cost);
- **after**: the shipped config as it is (pair terms on, smoothness weight at its default);
- **weight W**: the shipped config with smoothness weight W (`--weights`).

Per variant: the robot thumb–index fingertip distance at human pinches (frames whose scaled
human thumb–index distance is below the pair terms' contact threshold, and the tiny-object
pinches of the protocol's grasp, lift and transport phases), the keypoint residual against the
noisy glove keypoints the solver sees and against the noise-free human keypoints the synthetic
operator made them from, the largest per-frame joint step (median over frames) beside the
glove's own (`/glove/joint_angles`), frames in collision (exact check on the emitted pose), and
ms per frame (median, p99; wall clock and thread CPU time). Then before and after on
retarget_bench's two noise-free streams (`--bench-frames`): the operator's motion program and
the contact poses that push fingertips through each other (residual, held or repaired frames,
CPU time).

    nice -n 10 .venv/bin/python benchmarks/retarget/retarget_grasp.py [--duration 40] [--user 0]
"""

from __future__ import annotations

import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dexemg_cli.hands.skeletons import get_skeleton
from dexemg_cli.retarget.config import RetargetConfig, load_config
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.session import Session
from dexemg_cli.synth import load_synth_config
from dexemg_cli.synth.engine import SynthEngine

sys.path.insert(0, str(Path(__file__).parent))
from retarget_bench import DT_S, contact_stream, human_stream  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

CONFIG = "wave22-manus-25"
OLD_PREVIOUS_FRAME_WEIGHT = 0.5  # the smoothness weight before this change


def record(out: Path, user: int, duration_s: float) -> None:
    """The synthetic operator, through the CLI as a user runs it."""
    cmd = [sys.executable, "-m", "dexemg_cli", "record", "--source", "synthetic", "--user",
           str(user), "--duration", f"{duration_s:g}s", "--protocol", "grasp", "-o", str(out)]
    subprocess.run(cmd, check=True, capture_output=True)


def clean_keypoints(user: int, duration_s: float, t_ns: np.ndarray) -> np.ndarray:
    """The noise-free human keypoints (n, 25, 3) behind the recorded frames: the same operator
    (same config as `record`), its motion evaluated at each glove frame's time."""
    cfg = load_synth_config(None, user=user, session=0, duration_s=duration_s,
                            protocol=("grasp",))
    eng = SynthEngine(cfg)
    k = np.round((t_ns - eng.start_ns) * cfg.glove_rate_hz / 1e9)
    kp = eng.hand.forward_kinematics(eng.motion.evaluate(k / cfg.glove_rate_hz - eng.delay_s)["q"])
    kp[:, 0] = 0.0  # the glove reports relative to its wrist node
    return kp


def _weight(cfg: RetargetConfig, weight: float) -> RetargetConfig:
    return dataclasses.replace(cfg, solver=dataclasses.replace(cfg.solver,
                                                               previous_frame_weight=weight))


def variants(weights: tuple[float, ...] = ()) -> dict[str, RetargetConfig]:
    after = load_config(CONFIG)
    before = dataclasses.replace(
        after, grasp=dataclasses.replace(after.grasp, enabled=False),
        solver=dataclasses.replace(after.solver,
                                   previous_frame_weight=OLD_PREVIOUS_FRAME_WEIGHT))
    pairs_only = dataclasses.replace(after, solver=before.solver)
    sweep = {f"weight {w:g}": _weight(after, w) for w in weights
             if w != after.solver.previous_frame_weight}
    return {"before": before, "pairs only": pairs_only, "after": after, **sweep}


def bench_streams(n_motion: int, n_contact: int) -> dict:
    """Before and after on retarget_bench's noise-free streams, frame-interleaved."""
    motion = human_stream(n_motion)
    cfgs = {k: v for k, v in variants().items() if k in ("before", "after")}
    rts = {k: Retargeter(c) for k, c in cfgs.items()}
    scale = rts["after"].calibrate_scale(motion)
    out = {}
    for stream, keypoints in (("motion", motion), ("contact", contact_stream(n_contact))):
        for rt in rts.values():
            rt.scale = scale
            rt.reset()
        targets = [rts["after"].targets_from_keypoints(k) for k in keypoints]
        res = {k: [] for k in rts}
        cpu = {k: [] for k in rts}
        flagged = dict.fromkeys(rts, 0)
        for t in targets:
            for k, rt in rts.items():
                c0 = time.thread_time()
                r = rt.solve_targets(t, DT_S)
                cpu[k].append((time.thread_time() - c0) * 1e3)
                res[k].append(r.residual_m * 1e3)
                flagged[k] += int(r.held or r.repaired)
        out[stream] = {"frames": len(targets), **{k: {
            "residual_median_mm": float(np.median(res[k])),
            "residual_p95_mm": float(np.percentile(res[k], 95)),
            "cpu_ms_median": float(np.median(cpu[k][1:])),
            "cpu_ms_p99": float(np.percentile(cpu[k][1:], 99)),
            "frames_held_or_repaired": flagged[k]} for k in rts}}
    return out


def run(user: int, duration_s: float, weights: tuple[float, ...] = ()) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "operator.mcap"
        record(path, user, duration_s)
        with Session(path) as s:
            kp = s.keypoints()
            glove_q = s.joint_angles().positions_rad
            segments = s.segments()
    keypoints = kp.positions_m.astype(np.float64)
    clean = clean_keypoints(user, duration_s, kp.t_ns)
    sk = get_skeleton(kp.skeleton)
    thumb, index = sk.index("thumb_tip"), sk.index("index_tip")
    tiny = np.zeros(len(kp.t_ns), bool)
    for seg in segments:
        if seg.object_category == "tiny" and seg.phase in ("grasp", "lift", "transport"):
            tiny |= (kp.t_ns >= seg.start_ns) & (kp.t_ns < seg.end_ns)

    cfgs = variants(weights)
    rts = {name: Retargeter(cfg) for name, cfg in cfgs.items()}
    for rt in rts.values():
        rt.calibrate_scale(keypoints, kp.valid)
    ref = rts["after"]
    n = len(kp.t_ns)
    nv = len(ref.joint_names)
    out = {name: {"q": np.zeros((n, nv)), "ms": np.zeros(n), "cpu": np.zeros(n),
                  "res": np.full(n, np.nan), "res_clean": np.full(n, np.nan),
                  "tip_clean": np.full(n, np.nan), "gap": np.full(n, np.nan),
                  "collide": np.zeros(n, bool), "missing": np.zeros(n, bool)} for name in rts}
    fids = [ref.robot.frame_id(f"right_{d}_fingertip") for d in ("thumb", "index")]
    tip_rows = [i for i, f in enumerate(ref.frames) if f.endswith("_fingertip")]
    prev_t: int | None = None
    for i in range(n):
        dt = None if prev_t is None else (int(kp.t_ns[i]) - prev_t) * 1e-9
        for name, rt in rts.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            r = rt.step(keypoints[i], kp.valid[i], dt)
            o = out[name]
            o["ms"][i] = (time.perf_counter() - t0) * 1e3
            o["cpu"][i] = (time.thread_time() - c0) * 1e3
            o["q"][i] = r.q_rad
            o["missing"][i] = r.missing
            if r.missing:
                continue
            o["res"][i] = r.residual_m
            q_pin = rt.robot.to_pin(r.q_rad)
            rt.kin.update(q_pin)
            p = rt.kin.points(rt.keypoints.joints, rt.keypoints.offsets)
            dist = np.linalg.norm(p - rt.targets_from_keypoints(clean[i]), axis=1)
            o["res_clean"][i] = dist.mean()
            o["tip_clean"][i] = dist[tip_rows].mean()
            tips = rt.robot.frame_positions(r.q_rad, [rt.robot.model.frames[f].name
                                                     for f in fids])
            o["gap"][i] = np.linalg.norm(tips[1] - tips[0])
            if rt.collision is not None:
                o["collide"][i] = rt.collision.exact_min_distance(rt.kin)[0] < 0
        if not out["after"]["missing"][i]:
            prev_t = int(kp.t_ns[i])
    human_gap = np.linalg.norm(keypoints[:, index] - keypoints[:, thumb], axis=1) * ref.scale
    pinch = (human_gap < ref.config.grasp.project_dist_m) & ~out["after"]["missing"]
    tiny &= ~out["after"]["missing"]
    glove_step = np.abs(np.diff(glove_q, axis=0)).max(axis=1)
    rows = {}
    for name, o in out.items():
        step = np.abs(np.diff(o["q"], axis=0)).max(axis=1)
        ms, cpu = o["ms"][1:], o["cpu"][1:]  # the cold first frame excluded
        rows[name] = {
            "pinch_gap_median_mm": float(np.median(o["gap"][pinch]) * 1e3),
            "pinch_gap_p90_mm": float(np.percentile(o["gap"][pinch], 90) * 1e3),
            "tiny_pinch_gap_median_mm": float(np.median(o["gap"][tiny]) * 1e3),
            "residual_median_mm": float(np.nanmedian(o["res"]) * 1e3),
            "residual_p95_mm": float(np.nanpercentile(o["res"], 95) * 1e3),
            "residual_clean_median_mm": float(np.nanmedian(o["res_clean"]) * 1e3),
            "residual_clean_p95_mm": float(np.nanpercentile(o["res_clean"], 95) * 1e3),
            "residual_outside_pinch_median_mm": float(np.nanmedian(o["res"][~pinch]) * 1e3),
            "residual_clean_outside_pinch_median_mm":
                float(np.nanmedian(o["res_clean"][~pinch]) * 1e3),
            "fingertip_residual_clean_median_mm": float(np.nanmedian(o["tip_clean"]) * 1e3),
            "fingertip_residual_clean_outside_pinch_median_mm":
                float(np.nanmedian(o["tip_clean"][~pinch]) * 1e3),
            "max_step_median_rad": float(np.median(step)),
            "max_step_p95_rad": float(np.percentile(step, 95)),
            "frames_in_collision": int(o["collide"].sum()),
            "ms_median": float(np.median(ms)),
            "ms_p99": float(np.percentile(ms, 99)),
            "cpu_ms_median": float(np.median(cpu)),
            "cpu_ms_p99": float(np.percentile(cpu, 99)),
        }
    b = rows["before"]
    return {
        "config": CONFIG,
        "user": user,
        "duration_s": duration_s,
        "frames": n,
        "pinch_frames": int(pinch.sum()),
        "tiny_pinch_frames": int(tiny.sum()),
        "scale": ref.scale,
        "human_pinch_gap_median_mm": float(np.median(human_gap[pinch]) * 1e3),
        "glove_max_step_median_rad": float(np.median(glove_step)),
        "grasp": dataclasses.asdict(ref.config.grasp),
        "previous_frame_weight": {k: c.solver.previous_frame_weight for k, c in cfgs.items()},
        "variants": rows,
        "time_over_before": {name: {k: r[k] / b[k] for k in
                                    ("ms_median", "ms_p99", "cpu_ms_median", "cpu_ms_p99")}
                             for name, r in rows.items() if name != "before"},
        "step_over_glove": {k: r["max_step_median_rad"] / float(np.median(glove_step))
                            for k, r in rows.items()},
        "loadavg": os.getloadavg()[0],
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
    }


def _table(result: dict) -> str:
    keys = ("pinch_gap_median_mm", "tiny_pinch_gap_median_mm", "residual_median_mm",
            "residual_clean_median_mm", "residual_outside_pinch_median_mm",
            "residual_clean_outside_pinch_median_mm", "fingertip_residual_clean_median_mm",
            "fingertip_residual_clean_outside_pinch_median_mm",
            "max_step_median_rad", "frames_in_collision", "ms_median", "ms_p99",
            "cpu_ms_median", "cpu_ms_p99")
    v = {k: r for k, r in result["variants"].items() if not k.startswith("weight ")}
    lines = [f"{result['frames']} frames, {result['pinch_frames']} at human pinches "
             f"(human gap median {result['human_pinch_gap_median_mm']:.1f} mm, scaled), glove "
             f"max step median {result['glove_max_step_median_rad']:.4f} rad",
             f"{'':48s}" + "".join(f"{name:>12s}" for name in v)]
    for k in keys:
        lines.append(f"{k:48s}" + "".join(f"{r[k]:12.4g}" for r in v.values()))
    for name, r in result["time_over_before"].items():
        lines.append(f"{name} / before: " + ", ".join(f"{k} {x:.2f}" for k, x in r.items()))
    for name, r in result["variants"].items():
        if name.startswith("weight ") or name == "after":
            lines.append(f"smoothness {name}: max step median {r['max_step_median_rad']:.4f} rad, "
                         f"clean residual outside pinches "
                         f"{r['residual_clean_outside_pinch_median_mm']:.2f} mm")
    for stream, r in result.get("bench_streams", {}).items():
        lines.append(f"{stream} stream ({r['frames']} frames): " + "; ".join(
            f"{k} residual {r[k]['residual_median_mm']:.2f}/{r[k]['residual_p95_mm']:.2f} mm, "
            f"CPU {r[k]['cpu_ms_median']:.3f}/{r[k]['cpu_ms_p99']:.3f} ms, "
            f"{r[k]['frames_held_or_repaired']} held or repaired" for k in ("before", "after")))
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "a 10 s session, one swept weight, no bench streams")
    ap.add_argument("--duration", type=float, default=40.0, help="session length, seconds")
    ap.add_argument("--user", type=int, default=0)
    ap.add_argument("--weights", default="500,700",
                    help="smoothness weights to sweep beside the default (comma-separated)")
    ap.add_argument("--bench-frames", default="600,480",
                    help="frames of retarget_bench's motion and contact streams (0,0: skip)")
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../retarget_grasp.json)")
    args = common.parse(ap, {"duration": 10.0, "weights": "500", "bench_frames": "0,0"})
    weights = tuple(float(w) for w in args.weights.split(",") if w.strip())
    result = run(args.user, args.duration, weights)
    n_motion, n_contact = (int(x) for x in args.bench_frames.split(","))
    if n_motion and n_contact:
        result["bench_streams"] = bench_streams(n_motion, n_contact)
    print(_table(result))
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()

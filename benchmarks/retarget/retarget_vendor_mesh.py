"""Retargeting on a vendor-like mesh hand: CPU time, held frames and smoothness, with peers.

The hand is `vendor_like.py`'s (dense meshes, convex proxies, fingers ~2 mm apart, fingertip
pads, a thenar bulge by the thumb), imported with `dexemg hand import` defaults. Two streams:

- **glove**: a synthetic operator's glove session (`dexemg record --source synthetic
  --protocol grasp`, 2 minutes by default), its keypoints scaled to the hand once;
- **contact**: retarget_bench's contact poses (pinches pushed 12 mm through the fingertips,
  crossed fingers, a fist into the palm), where every target is reachable only through contact.

On each, frame-interleaved on the same robot-frame targets: dexemg with collisions (the hand's
own config, OSQP), the same with `--solver daqp`, dexemg with collisions off (the residual
reference), pink (daqp) and
dex-retargeting (nlopt SLSQP) when installed. Per solver: CPU ms per frame
(`time.process_time`, median and p99, the cold first frame excluded), held and repaired frames,
the largest per-frame joint step (median over frames; on the glove stream beside the glove's
own joint angles'), the keypoint residual, and frames in collision judged on the URDF's original
meshes minus the hand's allowed pairs.

    nice -n 10 .venv/bin/python benchmarks/retarget/retarget_vendor_mesh.py [--duration 120]
        [--contact-frames 960] [--variant NAME] [--baseline REV]
        [--before benchmarks/results/retarget/retarget_vendor_mesh.json]

`--before FILE` copies an earlier run's per-solver figures (and its machine load) into the new
results as `before`, so that a change's results file carries the figures it replaced.
`--baseline REV` also runs the retargeter of an older commit of this repository (its package
extracted with `git archive` and imported under another name), interleaved in the same loop as
the row "dexemg REV (collisions)": a before/after on the same load.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from retarget_bench import DT_S, Pink, contact_stream  # noqa: E402
from retarget_mesh_bench import DexRetargeting  # noqa: E402
from vendor_like import geometry_statistics, write_vendor_like_package  # noqa: E402

from dexemg_cli.hands.acm import MeshJudge  # noqa: E402
from dexemg_cli.hands.imported import import_hand  # noqa: E402
from dexemg_cli.retarget.config import load_config  # noqa: E402
from dexemg_cli.retarget.solver import Retargeter  # noqa: E402
from dexemg_cli.session import Session  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402


def glove_session(duration_s: float, user: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keypoints (n, 25, 3), their validity (n, 25) and the glove's joint angles (n, J)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "operator.mcap"
        subprocess.run([sys.executable, "-m", "dexemg_cli", "record", "--source", "synthetic",
                        "--user", str(user), "--duration", f"{duration_s:g}s", "--protocol",
                        "grasp", "-o", str(path)], check=True, capture_output=True)
        with Session(path) as s:
            kp = s.keypoints()
            glove_q = s.joint_angles().positions_rad
    return kp.positions_m.astype(np.float64), np.asarray(kp.valid, bool), glove_q


class Ours:
    """dexemg on a config; counts held and repaired frames."""

    def __init__(self, config, name: str, qp_solver: str | None = None,
                 retargeter=Retargeter) -> None:
        self.rt = retargeter(config, qp_solver=qp_solver)
        self.name = name
        self.held = self.repaired = 0

    def solve(self, targets: np.ndarray) -> np.ndarray:
        r = self.rt.solve_targets(targets, DT_S)
        self.held += r.held
        self.repaired += r.repaired
        return r.q_rad


_BASELINE_PACKAGE = "dexemg_baseline"


def baseline_package(rev: str, dest: Path) -> str:
    """The package `dexemg_cli` of commit `rev`, extracted into dest and renamed (imports
    included) so that it imports beside this checkout's; returns the resolved commit."""
    root = Path(__file__).resolve().parents[2]
    commit = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=root,
                            check=True, capture_output=True, text=True).stdout.strip()
    tar = subprocess.run(["git", "archive", commit, "src/dexemg_cli"], cwd=root, check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(dest, filter="data")
    pkg = dest / _BASELINE_PACKAGE
    (dest / "src" / "dexemg_cli").rename(pkg)
    for f in pkg.rglob("*.py"):
        f.write_text(f.read_text().replace("dexemg_cli", _BASELINE_PACKAGE))
    sys.path.insert(0, str(dest))
    return commit


def _solvers(hand_dir: Path, scale: float, baseline: str | None = None
             ) -> tuple[list, list[str]]:
    cfg = load_config(hand_dir / "retarget-manus-25.toml")
    off = dataclasses.replace(cfg, collision=dataclasses.replace(cfg.collision, enabled=False))
    solvers: list = [Ours(cfg, "dexemg (collisions)"), Ours(off, "dexemg (no collisions)"),
                     Ours(cfg, "dexemg (collisions, --solver daqp)", qp_solver="daqp")]
    if baseline is not None:
        old_cfg = importlib.import_module(f"{_BASELINE_PACKAGE}.retarget.config")
        old_solver = importlib.import_module(f"{_BASELINE_PACKAGE}.retarget.solver")
        solvers.append(Ours(old_cfg.load_config(hand_dir / "retarget-manus-25.toml"),
                            f"dexemg {baseline[:10]} (collisions)",
                            retargeter=old_solver.Retargeter))
    for s in solvers:
        s.rt.scale = scale
    rt = solvers[0].rt
    missing = []
    try:
        weights = np.array([p.weight for p in rt.config.pairs])
        solvers.append(Pink(rt.robot, rt.frames, weights, rt.config.solver.max_velocity_rad_s))
    except ImportError:
        missing.append("pin-pink")
    try:
        solvers.append(DexRetargeting(rt.robot.urdf_path, rt.robot, rt.frames))
    except ImportError:
        missing.append("dex-retargeting")
    return solvers, missing


def run_stream(hand_dir: Path, scale: float, keypoints: np.ndarray, judge: MeshJudge,
               glove_q: np.ndarray | None = None, judge_every: int = 1,
               baseline: str | None = None) -> dict:
    """Every solver on the stream's targets, frame-interleaved; one row per solver.

    The mesh judge (milliseconds a frame on dense meshes) sees every frame dexemg emits with
    collisions on (either back-end), and every `judge_every`-th frame of the other rows."""
    solvers, missing = _solvers(hand_dir, scale, baseline)
    rt = solvers[0].rt
    targets = np.array([rt.targets_from_keypoints(k) for k in keypoints])
    n = len(targets)
    cpu = np.zeros((len(solvers), n))
    qs = np.zeros((len(solvers), n, rt.robot.n_joints))
    load0 = os.getloadavg()[0]
    for i in range(n):
        # the order rotates every frame: a solver that runs right after another one's working
        # set (dex-retargeting's nlopt, say) finds the caches cold, and measured ~15 % slower
        # in the first slot than in the fourth on the same code
        for k in range(len(solvers)):
            s = (i + k) % len(solvers)
            solver = solvers[s]
            c0 = time.process_time()
            qs[s, i] = solver.solve(targets[i])
            cpu[s, i] = time.process_time() - c0
    robot = rt.robot
    rows = []
    every = [1 if isinstance(sv, Ours) and sv.rt.collision is not None else judge_every
             for sv in solvers]
    for s, solver in enumerate(solvers):
        res = np.zeros(n)
        for i in range(n):
            p = robot.frame_positions(qs[s, i], list(rt.frames))
            res[i] = np.linalg.norm(p - targets[i], axis=1).mean()
        step = np.abs(np.diff(qs[s], axis=0)).max(axis=1)
        ms = cpu[s, 1:] * 1e3
        row = {"solver": solver.name, "cpu_ms_median": float(np.median(ms)),
               "cpu_ms_p99": float(np.percentile(ms, 99)), "cpu_ms_max": float(ms.max()),
               "residual_median_mm": float(np.median(res) * 1e3),
               "residual_p95_mm": float(np.percentile(res, 95) * 1e3),
               "max_step_median_rad": float(np.median(step)),
               "max_step_p95_rad": float(np.percentile(step, 95)),
               "frames_judged": len(qs[s][:: every[s]])}
        row["frames_in_collision_on_meshes"] = int(sum(judge(q) for q in qs[s][:: every[s]]))
        if isinstance(solver, Ours):
            row.update(frames_held=solver.held, frames_repaired=solver.repaired,
                       held_share=solver.held / n, qp_solver=solver.rt.qp.name)
        rows.append(row)
    out = {"frames": n, "solvers": rows, "peers_missing": missing,
           "loadavg": (load0, os.getloadavg()[0])}
    if glove_q is not None:
        glove_step = float(np.median(np.abs(np.diff(glove_q, axis=0)).max(axis=1)))
        out["glove_max_step_median_rad"] = glove_step
        for row in rows:
            row["step_over_glove"] = row["max_step_median_rad"] / glove_step
    off = rows[1]["residual_median_mm"]
    for row in rows:
        row["residual_over_collisions_off"] = row["residual_median_mm"] / off
    return out


def run(duration_s: float, contact_frames: int, samples: int, judge_every: int = 1,
        baseline_rev: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        baseline = (baseline_package(baseline_rev, root / "baseline")
                    if baseline_rev is not None else None)
        urdf = write_vendor_like_package(root)
        t0 = time.perf_counter()
        rep = import_hand(urdf, root / "hand", samples=samples)
        import_s = time.perf_counter() - t0
        hand = root / "hand"
        stats = geometry_statistics(urdf, hand)
        stats.update(import_s=import_s, allowed_pairs=rep.allowed, proxy_kinds=rep.proxy_kinds)
        keypoints, valid, glove_q = glove_session(duration_s)
        ok = valid.all(axis=1) & np.isfinite(keypoints).all(axis=(1, 2))
        scale = Retargeter(load_config(hand / "retarget-manus-25.toml")).calibrate_scale(
            keypoints, valid)
        judge = MeshJudge(Retargeter(load_config(hand / "retarget-manus-25.toml")).robot)
        streams = {
            "glove": {"duration_s": duration_s, "frames_dropped_invalid": int((~ok).sum()),
                      **run_stream(hand, scale, keypoints[ok], judge, glove_q[ok], judge_every,
                                   baseline)},
            "contact": run_stream(hand, scale, contact_stream(contact_frames), judge,
                                  judge_every=judge_every, baseline=baseline),
        }
    return {"hand": stats, "scale": scale, "streams": streams, "baseline_commit": baseline,
            "timer": "time.process_time per frame",
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "python": platform.python_version()}}


_BEFORE_FIELDS = ("cpu_ms_median", "cpu_ms_p99", "cpu_ms_max", "residual_median_mm",
                  "max_step_median_rad", "frames_in_collision_on_meshes", "frames_judged",
                  "frames_held", "held_share")


def before_block(path: Path) -> dict:
    """An earlier results file's per-solver figures and the machine load, by stream."""
    old = json.loads(path.read_text())
    return {"file": path.name, "streams": {
        name: {"frames": st["frames"], "loadavg": st.get("loadavg"),
               "solvers": [{k: s[k] for k in ("solver", *_BEFORE_FIELDS) if k in s}
                           for s in st["solvers"]]}
        for name, st in old["streams"].items()}}


def _table(r: dict) -> str:
    h = r["hand"]
    lines = [f"vendor-like hand: {h['links_with_meshes']} link meshes, {h['triangles_total']} "
             f"triangles ({h['triangles_per_link_min']}–{h['triangles_per_link_max']} per link), "
             f"proxies {h['proxy_kinds']}, import {h['import_s']:.1f} s",
             f"  neutral gaps on meshes (mm): {h['neutral_gap_on_meshes_mm']}",
             f"  neutral gaps on proxies (mm): {h['neutral_gap_on_proxies_mm']}"]
    head = (f"{'solver':32s} {'cpu med':>7s} {'cpu p99':>7s} {'res med':>7s} {'vs off':>6s} "
            f"{'step med':>8s} {'/glove':>6s} {'held':>6s} {'collide/judged':>14s}")
    for name, st in r["streams"].items():
        extra = (f", glove max step median {st['glove_max_step_median_rad']:.4f} rad"
                 if "glove_max_step_median_rad" in st else "")
        lines += ["", f"{name}: {st['frames']} frames{extra} (load {st['loadavg'][0]:.1f} → "
                  f"{st['loadavg'][1]:.1f})", head, "-" * len(head)]
        for s in st["solvers"]:
            held = f"{100 * s['held_share']:5.1f}%" if "held_share" in s else f"{'':6s}"
            ratio = f"{s['step_over_glove']:6.2f}" if "step_over_glove" in s else f"{'':6s}"
            lines.append(f"{s['solver']:32s} {s['cpu_ms_median']:7.3f} {s['cpu_ms_p99']:7.3f} "
                         f"{s['residual_median_mm']:7.2f} {s['residual_over_collisions_off']:6.3f} "
                         f"{s['max_step_median_rad']:8.4f} {ratio} {held} "
                         f"{s['frames_in_collision_on_meshes']:7d}/{s['frames_judged']}")
        if st["peers_missing"]:
            lines.append("peers not installed: " + ", ".join(st["peers_missing"]))
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "a 20 s session, 240 contact frames, 500 ACM samples, every "
                                "6th frame judged")
    ap.add_argument("--duration", type=float, default=120.0, help="glove session, seconds")
    ap.add_argument("--contact-frames", type=int, default=960)
    ap.add_argument("--samples", type=int, default=2000, help="import's ACM samples")
    ap.add_argument("--judge-every", type=int, default=1,
                    help="judge every N-th frame of the rows other than dexemg's on the meshes")
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../retarget_vendor_mesh.json)")
    ap.add_argument("--baseline", default=None, metavar="REV",
                    help="also run this commit's retargeter, interleaved (a before/after row)")
    ap.add_argument("--before", type=Path, default=None,
                    help="an earlier results file whose figures to keep beside the new ones")
    args = common.parse(ap, {"duration": 20.0, "contact_frames": 240, "samples": 500,
                             "judge_every": 6})
    before = before_block(args.before) if args.before is not None else None
    result = run(args.duration, args.contact_frames, args.samples, args.judge_every,
                 args.baseline)
    if before is not None:
        result["before"] = before
    print(_table(result))
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()

"""Mesh-hand benchmark: a vendor-style mesh URDF imported and retargeted, judged on its meshes.

The hand: wave22 exported as a ROS-style package with one STL per link (a few thousand
triangles each, `package://` paths, two pairs of non-adjacent links that overlap by design).
It is imported three times (`dexemg hand import --proxy auto|convex|capsule`); each import is
timed and its proxies measured (largest distance from a proxy's surface to its mesh).

The streams are retarget_bench's (synthetic operator motion, and contact poses that push
fingers through each other), the same robot-frame targets for every solver, frame-interleaved:

- dexemg on each imported hand with collisions on, and on the auto one with collisions off;
- dexemg on the built-in wave22 (capsule primitives): the baseline timing of the same run;
- pink and dex-retargeting on the mesh URDF (the `bench` extra), as in retarget_bench.

Every emitted frame is judged by pinocchio's own `computeCollisions` on the URDF's original
meshes, minus the hand's allowed pairs (its SRDF; the auto hand's for solvers without one).
Times are wall clock and thread CPU time; on a shared machine the wall-clock p99 mostly
measures preemption, the CPU p99 the solver.

    .venv/bin/python benchmarks/retarget/retarget_mesh_bench.py [--quick]
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

sys.path.insert(0, str(Path(__file__).parent))
from retarget_bench import (  # noqa: E402
    RATE_HZ,
    Dexemg,
    Pink,
    contact_stream,
    human_stream,
)

from dexemg_cli.hands import wave22  # noqa: E402
from dexemg_cli.hands.acm import MeshJudge  # noqa: E402
from dexemg_cli.hands.imported import import_hand  # noqa: E402
from dexemg_cli.hands.robot import Robot, load_robot, read_urdf  # noqa: E402
from dexemg_cli.hands.tessellate import write_mesh_package  # noqa: E402
from dexemg_cli.retarget.config import load_config  # noqa: E402
from dexemg_cli.retarget.solver import Retargeter  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

KINDS = ("auto", "convex", "capsule")


class Ours(Dexemg):
    """retarget_bench's dexemg solver, on a given config (an imported hand's)."""

    def __init__(self, config, name: str) -> None:
        self.rt = Retargeter(config)
        self.name = name
        self.flags = {"repaired": 0, "held": 0, "qp_failed": 0}


class DexRetargeting:
    """dex-retargeting's PositionOptimizer on a given URDF (kinematics only), warm started."""

    def __init__(self, urdf: Path, robot: Robot, frames: tuple[str, ...]) -> None:
        from dex_retargeting.optimizer import PositionOptimizer
        from dex_retargeting.robot_wrapper import RobotWrapper

        wrapper = RobotWrapper(str(urdf))
        self.opt = PositionOptimizer(wrapper, wrapper.dof_joint_names, list(frames),
                                     np.arange(len(frames)))
        limits = np.asarray(wrapper.joint_limits)
        self.opt.set_joint_limit(limits)
        self.lo, self.hi = limits[:, 0], limits[:, 1]
        self.order = np.array([wrapper.dof_joint_names.index(n) for n in robot.joint_names])
        self.last = np.clip(np.zeros(len(self.order)), self.lo, self.hi)
        self.name = "dex-retargeting (nlopt SLSQP)"

    def solve(self, targets: np.ndarray) -> np.ndarray:
        q = self.opt.retarget(targets.astype(np.float32), np.array([]), self.last)
        self.last = np.clip(q, self.lo, self.hi)
        return np.asarray(q, float)[self.order]


def _naive_vs_allowed(robot: Robot, n: int = 300) -> dict:
    """Share of random in-limit poses in collision on the meshes: all pairs vs minus allowed."""
    everything = dataclasses.replace(robot, allowed_pairs=frozenset())
    naive, judged = MeshJudge(everything), MeshJudge(robot)
    qs = np.random.default_rng(0).uniform(robot.lower_rad, robot.upper_rad, (n, robot.n_joints))
    return {"poses": n, "all_pairs_in_collision": float(np.mean([naive(q) for q in qs])),
            "minus_allowed_in_collision": float(np.mean([judged(q) for q in qs]))}


def import_all(root: Path, samples: int) -> tuple[Path, dict, dict]:
    urdf = write_mesh_package(wave22.spec("right"), root / "vendor")
    _, geom = read_urdf(urdf)
    tris = [o.geometry.num_tris for o in geom.geometryObjects]
    hands, rows = {}, {}
    for kind in KINDS:
        t0 = time.perf_counter()
        rep = import_hand(urdf, root / f"hand_{kind}", proxy=kind, samples=samples)
        seconds = time.perf_counter() - t0
        proxies = json.loads((root / f"hand_{kind}" / "proxies.json").read_text())["proxies"]
        gaps = np.array([p["gap_mm"] for p in proxies])
        verts = [len(p["vertices_m"]) for p in proxies if p["kind"] == "convex"]
        hands[kind] = root / f"hand_{kind}"
        rows[kind] = {
            "import_s": seconds, "proxy_kinds": rep.proxy_kinds,
            "proxy_gap_max_mm": float(gaps.max()), "proxy_gap_median_mm": float(np.median(gaps)),
            "convex_vertices_max": max(verts) if verts else 0,
            "allowed_pairs": rep.allowed, "never_in_contact_pairs": rep.never_pairs,
        }
    mesh = {"links_with_meshes": len(tris), "triangles_per_link_min": int(min(tris)),
            "triangles_per_link_max": int(max(tris)), "joints": 22}
    return urdf, hands, {"mesh": mesh, "imports": rows}


def run_stream(keypoints: np.ndarray, scale: float, urdf: Path, hands: dict) -> tuple[list, list]:
    cfgs = {k: load_config(hands[k] / "retarget-manus-25.toml") for k in KINDS}
    solvers: list = [Ours(cfgs[k], f"dexemg mesh, {k} proxies") for k in KINDS]
    off = dataclasses.replace(cfgs["auto"], collision=dataclasses.replace(
        cfgs["auto"].collision, enabled=False))
    solvers.append(Ours(off, "dexemg mesh, no collisions"))
    solvers.append(Ours(load_config("wave22-manus-25"), "dexemg wave22 primitives (baseline)"))
    for s in solvers:
        s.rt.scale = scale
    rt = solvers[0].rt
    robot = rt.robot
    missing = []
    weights = np.array([p.weight for p in rt.config.pairs])
    try:
        solvers.append(Pink(robot, rt.frames, weights, rt.config.solver.max_velocity_rad_s))
    except ImportError:
        missing.append("pin-pink")
    try:
        solvers.append(DexRetargeting(urdf, robot, rt.frames))
    except ImportError:
        missing.append("dex-retargeting")
    n = len(keypoints)
    targets = np.array([rt.targets_from_keypoints(k) for k in keypoints])
    # wave22's own config has the palm-centre pair; give it the same 10 targets as the others
    base = solvers[4].rt
    base_targets = np.array([base.targets_from_keypoints(k) for k in keypoints])
    times = np.zeros((len(solvers), n))
    cpu = np.zeros((len(solvers), n))
    qs = np.zeros((len(solvers), n, robot.n_joints))
    for i in range(n):
        for s, solver in enumerate(solvers):
            t = base_targets[i] if s == 4 else targets[i]
            t0, c0 = time.perf_counter(), time.thread_time()
            qs[s, i] = solver.solve(t)
            times[s, i] = time.perf_counter() - t0
            cpu[s, i] = time.thread_time() - c0
    judges = {k: MeshJudge(s.rt.robot) for k, s in zip(KINDS, solvers[:3], strict=True)}
    data = robot.model.createData()
    fids = [robot.frame_id(f) for f in rt.frames]
    rows = []
    for s, solver in enumerate(solvers):
        ms, cpu_ms = times[s, 1:] * 1e3, cpu[s, 1:] * 1e3
        row = {"solver": solver.name, "ms_median": float(np.median(ms)),
               "ms_p99": float(np.percentile(ms, 99)), "cpu_ms_median": float(np.median(cpu_ms)),
               "cpu_ms_p99": float(np.percentile(cpu_ms, 99))}
        if s != 4:  # the baseline runs on wave22's primitives, not on this file
            judge = judges[KINDS[s]] if s < 3 else judges["auto"]
            res = np.zeros(n)
            for i in range(n):
                pin.framesForwardKinematics(robot.model, data, robot.to_pin(qs[s, i]))
                p = np.array([data.oMf[f].translation for f in fids])
                res[i] = np.linalg.norm(p - targets[i], axis=1).mean()
            row.update(residual_median_mm=float(np.median(res) * 1e3),
                       residual_p95_mm=float(np.percentile(res, 95) * 1e3),
                       frames_in_collision_on_meshes=int(sum(judge(q) for q in qs[s])))
        if isinstance(solver, Ours):
            row.update(frames_repaired=solver.flags["repaired"], frames_held=solver.flags["held"],
                       frames_qp_failed=solver.flags["qp_failed"])
        rows.append(row)
    off_res = rows[3]["residual_median_mm"]
    for r in rows[:3]:
        r["residual_vs_collisions_off"] = r["residual_median_mm"] / off_res
    return rows, missing


def run(n_motion: int, n_contact: int, samples: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        urdf, hands, imports = import_all(root, samples)
        imports["naive_vs_allowed"] = _naive_vs_allowed(load_robot(hands["auto"]))
        motion = human_stream(n_motion)
        scale = Retargeter(load_config(hands["auto"] / "retarget-manus-25.toml")
                           ).calibrate_scale(motion)
        streams = {}
        missing: list[str] = []
        for name, kp in (("motion", motion), ("contact", contact_stream(n_contact))):
            load0 = os.getloadavg()[0]
            rows, missing = run_stream(kp, scale, urdf, hands)
            streams[name] = {"frames": len(kp), "solvers": rows,
                             "loadavg": (load0, os.getloadavg()[0])}
    return {"rate_hz": RATE_HZ, "scale": scale, **imports, "streams": streams,
            "peers_missing": missing,
            "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                        "python": platform.python_version()}}


def _table(r: dict) -> str:
    m = r["mesh"]
    lines = [f"mesh hand: {m['joints']} joints, {m['links_with_meshes']} link meshes of "
             f"{m['triangles_per_link_min']}–{m['triangles_per_link_max']} triangles"]
    for kind, row in r["imports"].items():
        lines.append(f"  import --proxy {kind:7s}: {row['import_s']:.2f} s, proxies "
                     f"{row['proxy_kinds']}, gap to mesh max {row['proxy_gap_max_mm']:.2f} mm "
                     f"(median {row['proxy_gap_median_mm']:.2f}), allowed {row['allowed_pairs']}")
    nv = r["naive_vs_allowed"]
    lines.append(f"  random poses in collision on the meshes: all pairs "
                 f"{100 * nv['all_pairs_in_collision']:.0f} %, minus allowed "
                 f"{100 * nv['minus_allowed_in_collision']:.0f} %")
    head = (f"{'solver':38s} {'ms med':>6s} {'ms p99':>6s} {'cpu med':>7s} {'cpu p99':>7s} "
            f"{'res med':>7s} {'res p95':>7s} {'vs off':>6s} {'collide':>7s}")
    for name, st in r["streams"].items():
        lines += ["", f"{name}: {st['frames']} frames (load {st['loadavg'][0]:.1f} → "
                  f"{st['loadavg'][1]:.1f})", head, "-" * len(head)]
        for s in st["solvers"]:
            res = (f"{s['residual_median_mm']:7.2f} {s['residual_p95_mm']:7.2f}"
                   if "residual_median_mm" in s else f"{'':7s} {'':7s}")
            ratio = f"{s['residual_vs_collisions_off']:6.3f}" if "residual_vs_collisions_off" \
                in s else f"{'':6s}"
            col = f"{s['frames_in_collision_on_meshes']:7d}" if \
                "frames_in_collision_on_meshes" in s else f"{'':7s}"
            lines.append(f"{s['solver']:38s} {s['ms_median']:6.3f} {s['ms_p99']:6.3f} "
                         f"{s['cpu_ms_median']:7.3f} {s['cpu_ms_p99']:7.3f} {res} {ratio} {col}")
    if r["peers_missing"]:
        lines.append("peers not installed: " + ", ".join(r["peers_missing"]))
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "600 + 480 frames, 500 ACM samples")
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../retarget_mesh_bench.json)")
    args = common.parse(ap)
    if args.quick:
        result = run(600, 480, 500)
    else:
        result = run(3000, 960, 2000)
    print(_table(result))
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()

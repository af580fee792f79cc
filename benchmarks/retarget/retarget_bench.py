"""Retargeting benchmark: this solver against pink and dex-retargeting on one human stream.

Stream: the synthetic operator's motion program (grasps incl. pinches of tiny objects, in-hand
rotation, free movement) for user 0, 90 Hz, through the human hand model → manus-25 keypoints →
the wave22-manus-25 config's 11 robot-frame targets (scale calibrated on the stream). Every
solver gets the same targets, the same URDF and the same joint limits:

- dexemg: this package's OSQP differential-IK with self-collision constraints (and without);
- dexemg with every other QP solver qpsolvers finds installed (daqp, proxqp, clarabel, piqp,
  ...) in place of the warm-started OSQP, collisions on: same terms, constraints and steps, so
  the rows show what the default back-end buys;
- pink: FrameTasks (position only) + a PostureTask, one `solve_ik` per frame (daqp), velocity
  limit set to the same 30 rad/s;
- dex-retargeting: its PositionOptimizer (nlopt SLSQP, Huber loss, regularisation toward the
  previous frame), warm started, joint limits as bounds.

Frames are solved interleaved (frame i by every solver, then frame i+1) so CPU contention from
other processes hits all solvers alike. Per solver: median / p99 ms per frame (the first,
cold-start frame excluded), median / p95 keypoint residual (mean distance over the 11 targets),
and frames in self-collision, checked by pinocchio's own collision loop over every
non-adjacent pair. Times are wall clock and thread CPU time (`time.thread_time`); on a shared
machine the wall-clock p99 mostly measures preemption, the CPU p99 the solver. The peers come
with the `bench` extra: `pip install -e .[bench]`.

    .venv/bin/python benchmarks/retarget/retarget_bench.py [--quick] [--frames N]
"""

from __future__ import annotations

import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from dexemg_cli.hands import wave22
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES, HUMAN_REST_POSE_RAD, HumanHand
from dexemg_cli.hands.skeletons import SKELETONS
from dexemg_cli.retarget.config import load_config
from dexemg_cli.retarget.qp import DEFAULT_QP_SOLVER, qp_solver_names
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.synth.motion import MotionProgram, sample_style

RATE_HZ = 90.0
DT_S = 1.0 / RATE_HZ
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402


def human_stream(n_frames: int, seed: int = 0) -> np.ndarray:
    """Keypoints (n, 25, 3) of user 0 doing grasps, pinches, rotations and free motion."""
    rng = np.random.default_rng(seed)
    hand = HumanHand.for_user(0)
    program = MotionProgram(("grasp", "rotate", "free"), hand,
                            sample_style(rng, HUMAN_REST_POSE_RAD), rng)
    t_s = np.arange(n_frames) / RATE_HZ + 1.0
    return hand.forward_kinematics(program.evaluate(t_s)["q"])


def _pose(**deg: float) -> np.ndarray:
    q = HUMAN_REST_POSE_RAD.copy()
    for name, value in deg.items():
        q[HUMAN_JOINT_NAMES.index(name)] = np.deg2rad(value)
    return q


def contact_stream(n_frames: int) -> np.ndarray:
    """Keypoints (n, 25, 3) that press fingers into each other: pinches pushed 12 mm through the
    index and the middle fingertip, crossed index and middle fingers, a fist into the palm.
    Angles go past the human limits on purpose; every target is only reachable through contact.
    """
    hand = HumanHand.for_user(0)
    skeleton = ("thumb_distal", "thumb_tip")
    thumb = [SKELETONS["manus-25"].index(k) for k in skeleton]
    tips = {"pinch": SKELETONS["manus-25"].index("index_tip"),
            "pinch middle": SKELETONS["manus-25"].index("middle_tip")}
    flex = {f"{f}_{j}": v for f in ("INDEX", "MIDDLE", "RING", "PINKY")
            for j, v in (("MCP_FE", 95.0), ("PIP_FE", 115.0), ("DIP_FE", 85.0))}
    poses = [
        ("pinch", _pose(THUMB_CMC_FE=35, THUMB_CMC_AA=45, THUMB_MCP_FE=25, THUMB_IP_FE=20,
                        INDEX_MCP_FE=45, INDEX_PIP_FE=55, INDEX_DIP_FE=25)),
        ("crossed", _pose(INDEX_MCP_AA=-30, MIDDLE_MCP_AA=25, INDEX_MCP_FE=10, MIDDLE_MCP_FE=10,
                          INDEX_PIP_FE=5, MIDDLE_PIP_FE=5)),
        ("fist", _pose(THUMB_CMC_FE=40, THUMB_CMC_AA=10, THUMB_MCP_FE=50, THUMB_IP_FE=60,
                       **{k.upper(): v for k, v in flex.items()})),
        ("pinch middle", _pose(THUMB_CMC_FE=45, THUMB_CMC_AA=50, THUMB_MCP_FE=30,
                               THUMB_IP_FE=25, MIDDLE_MCP_FE=50, MIDDLE_PIP_FE=60,
                               MIDDLE_DIP_FE=25)),
    ]
    rest = HUMAN_REST_POSE_RAD
    seg = 120  # frames per contact: 40 in, 40 held, 40 out
    out = np.empty((n_frames, 25, 3))
    for i in range(n_frames):
        name, pose = poses[(i // seg) % len(poses)]
        k = i % seg
        s = min(k, seg - k) / 40.0
        s = float(np.clip(s, 0.0, 1.0))
        s = s * s * s * (10 - 15 * s + 6 * s * s)  # minimum-jerk blend
        kp = hand.forward_kinematics(rest + s * (pose - rest))
        if name in tips:  # push the thumb 12 mm on through the other fingertip
            d = kp[tips[name]] - kp[thumb[1]]
            gap = np.linalg.norm(d)
            kp[thumb] += s * (gap + 0.012) * d / max(gap, 1e-9)
        out[i] = kp
    return out


class Dexemg:
    def __init__(self, collisions: bool, targets_frames: tuple[str, ...],
                 qp_solver: str = DEFAULT_QP_SOLVER) -> None:
        import dataclasses

        cfg = load_config("wave22-manus-25")
        if not collisions:
            cfg = dataclasses.replace(cfg, collision=dataclasses.replace(cfg.collision,
                                                                         enabled=False))
        self.rt = Retargeter(cfg, qp_solver=qp_solver)
        if qp_solver != DEFAULT_QP_SOLVER:
            self.name = f"dexemg ({qp_solver} via qpsolvers + coll.)"
        else:
            self.name = "dexemg (OSQP + collisions)" if collisions else "dexemg (no collisions)"
        self.flags = {"repaired": 0, "held": 0, "qp_failed": 0}

    def solve(self, targets: np.ndarray) -> np.ndarray:
        r = self.rt.solve_targets(targets, DT_S)
        self.flags["repaired"] += r.repaired
        self.flags["held"] += r.held
        self.flags["qp_failed"] += r.qp_failed
        return r.q_rad


class Pink:
    """pink differential IK, one QP per frame, on a copy of the model with unique frame names."""

    def __init__(self, robot, frames: tuple[str, ...], weights: np.ndarray, vmax: float) -> None:
        import pink
        from pink.tasks import FrameTask, PostureTask

        model = robot.model.copy()
        # pink looks frames up by name only; wave22 has link frames named like joints
        # (right_thumb_IP), so give every target frame an unambiguous operational alias.
        self.aliases = []
        for f in frames:
            fr = model.frames[robot.frame_id(f)]
            alias = f"{f}__target"
            model.addFrame(pin.Frame(alias, fr.parentJoint, fr.placement, pin.FrameType.OP_FRAME))
            self.aliases.append(alias)
        model.velocityLimit[:] = vmax
        self.robot = robot
        self.model = model
        self.config = pink.Configuration(model, model.createData(), pin.neutral(model))
        self.tasks = [FrameTask(a, position_cost=float(w), orientation_cost=0.0)
                      for a, w in zip(self.aliases, weights, strict=True)]
        self.posture = PostureTask(cost=1e-3)
        self.posture.set_target(pin.neutral(model))
        self.solve_ik = pink.solve_ik
        self.name = "pink (daqp, FrameTasks + posture)"

    def solve(self, targets: np.ndarray) -> np.ndarray:
        for task, t in zip(self.tasks, targets, strict=True):
            task.set_target(pin.SE3(np.eye(3), t))
        v = self.solve_ik(self.config, [*self.tasks, self.posture], DT_S, solver="daqp",
                          safety_break=False)
        self.config.integrate_inplace(v, DT_S)
        return self.robot.from_pin(self.config.q)


class DexRetargeting:
    """dex-retargeting's position optimiser with its defaults, warm started every frame."""

    def __init__(self, robot, frames: tuple[str, ...]) -> None:
        from dex_retargeting.optimizer import PositionOptimizer
        from dex_retargeting.robot_wrapper import RobotWrapper

        wrapper = RobotWrapper(str(wave22.urdf_path()))
        self.opt = PositionOptimizer(wrapper, wrapper.dof_joint_names, list(frames),
                                     np.arange(len(frames)))
        limits = np.asarray(wrapper.joint_limits)
        self.opt.set_joint_limit(limits)
        self.lo, self.hi = limits[:, 0], limits[:, 1]
        order = [wrapper.dof_joint_names.index(n) for n in robot.joint_names]
        self.order = np.array(order)
        self.last = np.clip(np.zeros(len(order)), self.lo, self.hi)
        self.name = "dex-retargeting (nlopt SLSQP)"

    def solve(self, targets: np.ndarray) -> np.ndarray:
        q = self.opt.retarget(targets.astype(np.float32), np.array([]), self.last)
        self.last = np.clip(q, self.lo, self.hi)
        return np.asarray(q, float)[self.order]


def _collision_checker(rt: Retargeter):
    robot = rt.robot
    geom = robot.collision_model.copy()
    geom.removeAllCollisionPairs()
    for a, b in rt.collision.pairs.checked:
        geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
    gdata = pin.GeometryData(geom)
    data = robot.model.createData()

    def colliding(q: np.ndarray) -> bool:
        return bool(pin.computeCollisions(robot.model, data, geom, gdata, robot.to_pin(q), False))

    return colliding


def _solvers(scale: float) -> tuple[list, list[str]]:
    """Fresh solvers (no state carried between streams) sharing one scale."""
    ours = Dexemg(True, ())
    rt = ours.rt
    rt.scale = scale
    plain = Dexemg(False, ())
    plain.rt.scale = scale
    solvers: list = [ours, plain]
    for name in qp_solver_names():
        if name != DEFAULT_QP_SOLVER:
            other = Dexemg(True, (), qp_solver=name)
            other.rt.scale = scale
            solvers.append(other)
    missing = []
    weights = np.array([p.weight for p in rt.config.pairs])
    try:
        solvers.append(Pink(rt.robot, rt.frames, weights, rt.config.solver.max_velocity_rad_s))
    except ImportError:
        missing.append("pin-pink")
    try:
        solvers.append(DexRetargeting(rt.robot, rt.frames))
    except ImportError:
        missing.append("dex-retargeting")
    return solvers, missing


def run_stream(keypoints: np.ndarray, scale: float) -> tuple[list[dict], list[str], tuple]:
    """Every solver on the same targets, frame-interleaved; one result row per solver."""
    solvers, missing = _solvers(scale)
    rt = solvers[0].rt
    robot = rt.robot
    n_frames = len(keypoints)
    targets = np.array([rt.targets_from_keypoints(k) for k in keypoints])
    colliding = _collision_checker(rt)
    lo, hi = robot.lower_rad, robot.upper_rad
    times = np.zeros((len(solvers), n_frames))
    cpu = np.zeros((len(solvers), n_frames))
    qs = np.zeros((len(solvers), n_frames, robot.n_joints))
    load_start = os.getloadavg()
    for i in range(n_frames):
        for s, solver in enumerate(solvers):
            t0, c0 = time.perf_counter(), time.thread_time()
            qs[s, i] = solver.solve(targets[i])
            times[s, i] = time.perf_counter() - t0
            cpu[s, i] = time.thread_time() - c0
    load = (load_start[0], os.getloadavg()[0])
    data = robot.model.createData()
    fids = [robot.frame_id(f) for f in rt.frames]
    rows = []
    for s, solver in enumerate(solvers):
        res = np.zeros(n_frames)
        col = np.zeros(n_frames, bool)
        for i in range(n_frames):
            pin.framesForwardKinematics(robot.model, data, robot.to_pin(qs[s, i]))
            p = np.array([data.oMf[f].translation for f in fids])
            res[i] = np.linalg.norm(p - targets[i], axis=1).mean()
            col[i] = colliding(qs[s, i])
        ms = times[s, 1:] * 1e3
        cpu_ms = cpu[s, 1:] * 1e3
        outside = int(np.sum(np.any((qs[s] < lo - 1e-6) | (qs[s] > hi + 1e-6), axis=1)))
        rows.append({
            "solver": solver.name,
            "ms_median": float(np.median(ms)),
            "ms_p99": float(np.percentile(ms, 99)),
            "cpu_ms_median": float(np.median(cpu_ms)),
            "cpu_ms_p99": float(np.percentile(cpu_ms, 99)),
            "residual_median_mm": float(np.median(res) * 1e3),
            "residual_p95_mm": float(np.percentile(res, 95) * 1e3),
            "frames_in_collision": int(col.sum()),
            "frames_outside_limits": outside,
            **({"frames_repaired": solver.flags["repaired"], "frames_held": solver.flags["held"],
                "frames_qp_failed": solver.flags["qp_failed"]}
               if isinstance(solver, Dexemg) else {}),
        })
    return rows, missing, load


def run(n_frames: int, n_contact: int) -> dict:
    motion = human_stream(n_frames)
    calib = Dexemg(True, ()).rt
    scale = calib.calibrate_scale(motion)
    streams = {}
    missing: list[str] = []
    for name, keypoints in (("motion", motion), ("contact", contact_stream(n_contact))):
        rows, missing, load = run_stream(keypoints, scale)
        streams[name] = {"frames": len(keypoints), "solvers": rows, "loadavg": load}
    return {
        "rate_hz": RATE_HZ,
        "targets": list(calib.frames),
        "scale": scale,
        "streams": streams,
        "peers_missing": missing,
        "qp_solvers": list(qp_solver_names()),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                    "python": platform.python_version()},
    }


def _table(result: dict) -> str:
    head = (f"{'solver':40s} {'ms med':>6s} {'ms p99':>6s} {'cpu med':>7s} {'cpu p99':>7s} "
            f"{'res med mm':>10s} {'res p95 mm':>10s} {'in collision':>12s} {'off limits':>10s}")
    lines = []
    for name, stream in result["streams"].items():
        lines += ["", f"{name} stream: {stream['frames']} frames at {result['rate_hz']:.0f} Hz "
                  f"(load average {stream['loadavg'][0]:.1f} → {stream['loadavg'][1]:.1f})",
                  head, "-" * len(head)]
        for r in stream["solvers"]:
            lines.append(
                f"{r['solver']:40s} {r['ms_median']:6.3f} {r['ms_p99']:6.3f} "
                f"{r['cpu_ms_median']:7.3f} {r['cpu_ms_p99']:7.3f} "
                f"{r['residual_median_mm']:10.2f} {r['residual_p95_mm']:10.2f} "
                f"{r['frames_in_collision']:12d} {r['frames_outside_limits']:10d}"
            )
        for r in stream["solvers"]:
            if "frames_held" in r:
                lines.append(f"  {r['solver']}: {r['frames_repaired']} frames repaired, "
                             f"{r['frames_held']} held at the last safe pose "
                             f"({r['frames_qp_failed']} for a failed QP)")
    lines.append(f"{result['machine']['cpus']} CPUs, {result['machine']['platform']}")
    if result["peers_missing"]:
        lines.append("peers not installed: " + ", ".join(result["peers_missing"])
                     + " (pip install -e .[bench])")
    return "\n".join(lines)


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "600 + 480 frames instead of 3000 + 960")
    ap.add_argument("--frames", type=int, default=None, help="frames of the motion stream")
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../retarget_bench.json)")
    args = common.parse(ap)
    n = args.frames or (600 if args.quick else 3000)
    result = run(n, 480 if args.quick else 960)
    print(_table(result))
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()

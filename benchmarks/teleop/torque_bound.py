"""The effort's grip-torque bound (`teleop.effort`, `[effort] torque_bound`): where its defaults
come from, and what it does to a grip that crushes and to one that lifts 2.3 kg.

    nice -n 10 .venv/bin/python benchmarks/teleop/torque_bound.py [--quick]

1. Free closing under the bound: in the empty simulated scene, every flexion joint of wave22
   is driven from straight with its command held at the floor's lead over its measured angle
   (`torque_floor` × `full_torque_lead_rad`, no damping lead); its steady closing speed and the
   lead per rad/s that speed implies (the servo's damping: what `damping_lead_s` compensates).
2. Grips in physics: the oracle's grasp of the trained egg over-closed by 0.3 rad (crushed
   without a bound) and its grasp of the trained 2.3 kg ball, each servo command held by the
   bound at a constant effort (0 = relaxed, 0.5, 1 = the user's maximal squeeze), for several
   damping leads: outcome, peak grip force (N) and whether the crush judge counted a crush.
   The loop rows (decoded EMG with the bound) are in benchmarks/sim/sim_force_objects.py and
   benchmarks/sim/sim_bench.py (`--effort --torque-bound`).

Writes benchmarks/results/teleop/torque_bound.json (torque_bound.quick.json with --quick).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

EFFORTS = (0.0, 0.5, 1.0)
DAMPING_LEADS_S = (0.0, 0.03, 0.05)


def log(message: str) -> None:
    print(f"[torque_bound {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def free_closing() -> dict:
    """Each flexion joint's steady closing speed with its command at the floor's lead."""
    from dexemg_cli.sim.robot import SimRobot
    from dexemg_cli.teleop.config import EffortConfig
    from dexemg_cli.teleop.effort import flexion_joints

    cfg = EffortConfig()
    lead_rad = cfg.torque_floor * cfg.full_torque_lead_rad
    robot = SimRobot(scene="empty", realtime=False, step_s=0.02)
    names = tuple(robot.scene.joint_names)
    ranges = np.array([robot.scene.model.jnt_range[robot.scene.model.joint(f"hand/{n}").id]
                       for n in names])
    joints = flexion_joints(names, ranges[:, 0], ranges[:, 1])
    out = {}
    for k, sign in zip(joints.index, joints.sign, strict=True):
        robot.send(0, names, np.zeros(len(names)), None)
        for _ in range(25):  # settle at straight
            robot.send(0, names, np.zeros(len(names)), None)
        angles = []
        for _ in range(25):  # 0.5 s at the bounded lead
            q = robot.measured_positions_rad(names)
            command = np.zeros(len(names))
            command[k] = q[k] + sign * lead_rad
            robot.send(0, names, command, None)
            angles.append(float(robot.measured_positions_rad(names)[k]))
        speed = abs(angles[-1] - angles[4]) / (0.02 * (len(angles) - 5))
        out[names[k]] = {"closing_rad_s": round(speed, 3),
                         "lead_per_speed_s": round(lead_rad / speed, 4) if speed else None}
    robot.close()
    return {"lead_rad": lead_rad, "joints": out}


def grip_trial(category: str, trial: int, effort: float | None, damping_lead_s: float) -> dict:
    """One oracle trial (egg over-closed by 0.3 rad, the heavy ball as planned), its servo
    commands held by the bound at `effort` (None: no bound)."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.bench_types import BenchConfig
    from dexemg_cli.teleop.config import EffortConfig
    from dexemg_cli.teleop.effort import EffortMapper

    config = BenchConfig(trials=1, categories=(category,))
    setup = bench.trial_setup(config, "trained", category, trial)
    peak = [0.0]
    installed: list[EffortMapper] = []

    def on_tick(scene, t_s: float) -> None:
        peak[0] = max(peak[0], scene.grip_force_n())
        if effort is None or installed:
            return
        names = tuple(scene.joint_names)
        ranges = np.array([scene.model.jnt_range[scene.model.joint(f"hand/{n}").id]
                           for n in names])
        mapper = EffortMapper(EffortConfig(smoothing_s=0.0, torque_bound=True,
                                           damping_lead_s=damping_lead_s),
                              names, ranges[:, 0], ranges[:, 1], bench.CONTROL_PERIOD_S)
        mapper.update(np.array([effort]))
        installed.append(mapper)
        send = scene.set_joint_targets

        def bounded_send(joint_names, positions_rad):
            send(joint_names, mapper.bound(np.asarray(positions_rad, float),
                                           scene.joint_positions_of(joint_names)).copy())

        scene.set_joint_targets = bounded_send

    delta = 0.3 if category == "fragile" else 0.0
    r = bench.run_trial(setup, bench.over_closed_fingers(delta), "probe", on_tick=on_tick)
    return {"trial": trial, "object": r.object_name, "outcome": r.outcome,
            "crushed": r.crushed, "peak_grip_n": round(peak[0], 1)}


def grips(trials: int) -> dict:
    out: dict = {}
    for category in ("fragile", "heavy"):
        rows = {"unbounded": [grip_trial(category, k, None, 0.0) for k in range(trials)]}
        for lead_s in DAMPING_LEADS_S:
            for effort in EFFORTS:
                rows[f"effort {effort:g}, damping lead {lead_s:g} s"] = [
                    grip_trial(category, k, effort, lead_s) for k in range(trials)]
        summary = {}
        for name, cell in rows.items():
            outcomes = [c["outcome"] for c in cell]
            summary[name] = {"success": outcomes.count("success"),
                             "crushed": sum(c["crushed"] for c in cell),
                             "trials": len(cell),
                             "peak_grip_n_median": float(np.median([c["peak_grip_n"]
                                                                    for c in cell]))}
            log(f"  {category} {name}: {summary[name]}")
        out[category] = {"summary": summary, "trials": rows}
    return out


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "2 trials per cell")
    parser.add_argument("--trials", type=int, default=4, help="trials per cell (default 4)")
    args = common.parse(parser, {"trials": 2})
    t0 = time.perf_counter()
    log("free closing under the bound")
    free = free_closing()
    for name, row in free["joints"].items():
        log(f"  {name}: {row}")
    log(f"grips, {args.trials} trials per cell")
    out = {"free_closing": free, "grips": grips(args.trials),
           "wall_s": round(time.perf_counter() - t0, 1)}
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()

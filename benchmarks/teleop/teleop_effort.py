"""Teleop's grip-effort mapping: what it costs per tick, and how much grip it gives in the sim.

    nice -n 10 .venv/bin/python benchmarks/teleop/teleop_effort.py [--quick] [--model CKPT] \
        [--wrap-closes distal|all]

1. Tick cost (the benchmarks/teleop/teleop_latency.py method: the real loop on a simulated clock, as
   fast as it goes, model update timed with perf_counter and thread_time): the shipped model
   streaming, wrapped so that it also reports an effort (a fake signal from the EMG amplitude:
   the effort head itself is the model's cost, measured with the model), with the mapping on
   and off (alternating, three rounds: the median of each is reported), collision projection
   on. The model update must stay within 2 ms p99 of CPU.
2. Grip in the sim: the perfect decoder's grasp (the operator's human intent retargeted by the
   real retargeter, as the glove row streams it) of a trained object per category, closed and
   lifted by the oracle's wrist path, with the effort mapping's closure for a constant effort
   added (the effort rising with the closure, as the operator's grip force does; the fingers
   are those the decoded pose puts in contact), clipped to the joint limits and projected out
   of self-collision by the safety layer's projector.
   Measured over the transport: the flexion servos' torque as a share of their full torque,
   the hand–object normal contact force, and whether the object was still held at the end.
   `--wrap-closes` picks which joints close in a wrap (`teleop.effort.wrap_closes`).

Writes benchmarks/results/teleop/teleop_effort.json (teleop_effort.quick.json with --quick).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import torch

from dexemg_cli.clock import SimulatedClock  # noqa: E402
from dexemg_cli.teleop.config import EffortConfig, load_config  # noqa: E402
from dexemg_cli.teleop.effort import EffortMapper  # noqa: E402
from dexemg_cli.teleop.outputs import NoneOutput  # noqa: E402
from dexemg_cli.teleop.projector import SafetyProjector  # noqa: E402
from dexemg_cli.teleop.runner import TeleopOptions, build_loop  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.teleop.teleop_latency import write_emg_session  # noqa: E402

SAMPLE_MODEL = common.ROOT / "sample_data" / "emg2pose-synthetic.pt"
CATEGORIES = "tiny,cylinder,sphere,irregular,deformable"
EFFORTS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


class WithEffort:
    """A real predictor plus a fake effort (EMG RMS over the push, scaled into [0, 1]), so the
    loop runs the mapping on every frame; the pose frames are the model's own."""

    def __init__(self, inner, full_scale_uV: float = 150.0) -> None:
        self.inner, self.full_scale_uV = inner, full_scale_uV
        self.effort: np.ndarray | None = None

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        frames = self.inner.push(emg_uV)
        rms = float(np.sqrt(np.mean(np.square(emg_uV)))) if len(emg_uV) else 0.0
        self.effort = np.full(len(frames), min(1.0, rms / self.full_scale_uV))
        return frames

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        self.inner.reset(theta0_rad)


def tick_cost(model: Path, session: Path, ticks: int, mapped: bool) -> dict:
    cfg = load_config(effort__enabled=mapped)
    opts = TeleopOptions(model=model, emg=f"replay:{session}", config=cfg)
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    loop.predictor = WithEffort(loop.predictor)
    summary = loop.run(max_ticks=ticks + 25)
    upd = summary.update_ns[25:] / 1e6
    cpu = summary.update_cpu_ns[25:] / 1e6
    effort = summary.effort or {}
    return {"effort_mapping": mapped, "ticks": int(len(upd)),
            "update_ms_p50": float(np.median(upd)), "update_ms_p99": float(np.percentile(upd, 99)),
            "update_cpu_ms_p99": float(np.percentile(cpu, 99)),
            "tick_ms_p50": summary.tick_ms_p50, "tick_ms_p99": summary.tick_ms_p99,
            "closing_ticks": effort.get("closing_ticks", 0),
            "collisions_rejected": summary.counters.collisions_rejected}


def mapping_cost(ticks: int) -> dict:
    """The mapping alone (update + apply) per tick on a grasp pose, µs."""
    from dexemg_cli.hands import wave22

    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    m = EffortMapper(EffortConfig(), names, lower, upper, 0.02)
    q = np.clip(np.full(len(names), 0.6), lower, upper)
    e = np.array([0.8])
    for _ in range(100):
        m.update(e)
        m.apply(q)
    t = np.empty(ticks)
    for i in range(ticks):
        t0 = time.perf_counter_ns()
        m.update(e)
        m.apply(q)
        t[i] = time.perf_counter_ns() - t0
    return {"ticks": ticks, "us_p50": float(np.median(t) / 1e3),
            "us_p99": float(np.percentile(t, 99) / 1e3)}


def _contact_force_n(scene) -> float:
    """Sum of the normal forces of every hand–object contact (N)."""
    model, data = scene.model, scene.data
    objects = scene._object_bodies(0)
    force = np.zeros(6)
    total = 0.0
    for i in range(data.ncon):
        c = data.contact[i]
        b0 = int(model.geom_bodyid[c.geom[0]]) if c.geom[0] >= 0 else -1
        b1 = int(model.geom_bodyid[c.geom[1]]) if c.geom[1] >= 0 else -1
        hand = b0 in scene.hand_body_ids or b1 in scene.hand_body_ids
        obj = b0 in objects or b1 in objects or (c.flex[0] >= 0 or c.flex[1] >= 0)
        if hand and obj:
            mujoco.mj_contactForce(model, data, i, force)
            total += abs(float(force[0]))
    return total


def grip_run(category: str, effort: float, wrap_closes: str = "distal") -> dict:
    """One trained object of `category`: the retargeted intent's grasp plus the mapping's
    closure for a constant `effort` (`wrap_closes`: which joints close in a wrap), lifted and
    carried along the oracle's wrist path."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.intent import operator_hand, retarget_plan

    setup = bench.trial_setup(bench.BenchConfig(), "trained", category, 0)
    scene = bench.build_trial_scene(setup)
    script = bench.script_for(setup, scene)
    names, plan_open, plan_closed = script.plan(scene.joint_names)
    open_q, closed_q = retarget_plan(plan_open, plan_closed, names, scene.hand, operator_hand())
    order = [scene.hand.joint_names.index(n) for n in scene.joint_names]
    open_q, closed_q = open_q[order], closed_q[order]
    lo, hi = scene.model.actuator_ctrlrange[[scene.actuator_ids[n]
                                             for n in scene.joint_names]].T
    mapper = EffortMapper(replace(EffortConfig(), smoothing_s=0.0, wrap_closes=wrap_closes),
                          scene.joint_names, lo, hi, bench.CONTROL_PERIOD_S)
    projector = SafetyProjector(scene.config.hand, scene.config.side)
    to_robot = [scene.joint_names.index(n) for n in projector.robot.joint_names]
    prev = open_q.copy()
    act = np.array([scene.actuator_ids[n] for n in scene.joint_names])
    full = np.abs(scene.model.actuator_forcerange[act, 1])
    bench.place_hand(scene, script)
    rest_z = float(scene.object_position()[2])
    samples = {"torque_share": [], "contact_n": []}
    flex = mapper.joints
    transport = script.phase_names.index("transport")

    def fingers(sc, t_s):
        """The decoded pose and effort of a perfect decoder (the operator's grip force rises
        with the closure), mapped, clipped to the limits and projected out of self-collision
        as the safety layer does."""
        c = sc.closure(t_s)
        mapper.update(np.array([effort * c]))
        q = np.clip(mapper.apply((1 - c) * open_q + c * closed_q), lo, hi)
        safe, _ = projector.project(q[to_robot], prev[to_robot])
        prev[to_robot] = safe
        return prev.copy()

    end_s = script.phase_starts_s[transport + 1] if transport + 1 < len(script.phase_names) \
        else script.duration_s
    risen = 0.0
    for t_s in bench.play(scene, script, fingers):
        i, _ = script.phase_at(t_s)
        if i == transport:
            contact = mapper.contact[flex.digit]
            joints = act[flex.index[contact]] if contact.any() else act[flex.index]
            torque = (np.abs(scene.data.actuator_force[joints])
                      / np.abs(scene.model.actuator_forcerange[joints, 1]))
            samples["torque_share"].append(float(torque.mean()))
            samples["contact_n"].append(_contact_force_n(scene))
        if t_s >= end_s:
            risen = float(scene.object_position()[2]) - rest_z
            break
    return {"category": category, "object": setup.obj.name, "effort": effort,
            "closure_rad": round(mapper.extra_rad, 4), "fingers": mapper.contact_names(),
            "servo_torque_share": round(float(np.mean(samples["torque_share"])), 4),
            "contact_force_n": round(float(np.mean(samples["contact_n"])), 3),
            "risen_m": round(risen, 4), "held": bool(risen >= bench.GRASPED_HEIGHT_M),
            "mass_kg": setup.obj.mass_kg, "full_torque_nm_mean": round(float(full.mean()), 4)}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "500 ticks, one round, two categories (tiny, cylinder)")
    ap.add_argument("--model", type=Path, default=SAMPLE_MODEL)
    ap.add_argument("--ticks", type=int, default=3000, help="teleop ticks per tick-cost run")
    ap.add_argument("--rounds", type=int, default=3, help="mapping off/on rounds")
    ap.add_argument("--categories", default=CATEGORIES, help="comma-separated, grip runs")
    ap.add_argument("--wrap-closes", choices=("distal", "all"), default="distal",
                    help="grip runs: which joints the mapping closes in a wrap")
    args = common.parse(ap, {"ticks": 500, "rounds": 1, "categories": "tiny,cylinder"})
    torch.set_num_threads(1)
    ticks, rounds = args.ticks, args.rounds

    with tempfile.TemporaryDirectory() as d:
        session = write_emg_session(Path(d) / "emg.mcap", ticks / 50 + 4)
        log(f"session written; load average {os.getloadavg()[0]:.2f}")
        # off and on alternate, so a load change on the shared machine hits both alike
        cost = [tick_cost(args.model, session, ticks, mapped)
                for _ in range(rounds) for mapped in (False, True)]
    for r in cost:
        log(f"mapping {'on ' if r['effort_mapping'] else 'off'}: update p99 "
            f"{r['update_ms_p99']:.3f} ms (cpu {r['update_cpu_ms_p99']:.3f}), tick p50/p99 "
            f"{r['tick_ms_p50']:.3f}/{r['tick_ms_p99']:.3f} ms")
    summary = {}
    for mapped in (False, True):
        rows = [r for r in cost if r["effort_mapping"] == mapped]
        summary["on" if mapped else "off"] = {
            k: float(np.median([r[k] for r in rows]))
            for k in ("update_ms_p50", "update_cpu_ms_p99", "tick_ms_p50", "tick_ms_p99")}
    alone = mapping_cost(20000)
    log(f"mapping alone: {alone['us_p50']:.1f} / {alone['us_p99']:.1f} µs p50 / p99")
    categories = [c.strip() for c in args.categories.split(",") if c.strip()]
    grip = []
    for cat in categories:
        for e in EFFORTS:
            grip.append(grip_run(cat, e, args.wrap_closes))
            g = grip[-1]
            log(f"{cat:10s} effort {e:.1f}: +{g['closure_rad']:.3f} rad, servo torque "
                f"{g['servo_torque_share']:.0%} of full, contact {g['contact_force_n']:.1f} N, "
                f"held {g['held']}")
    out = {"quick": args.quick, "model": common.project_path(args.model),
           "cores": len(os.sched_getaffinity(0)), "torch": torch.__version__,
           "config": {**{k: getattr(EffortConfig(), k) for k in
                         ("gain_rad", "baseline", "contact_closure", "smoothing_s")},
                      "wrap_closes": args.wrap_closes},
           "tick_cost": cost, "tick_cost_median_of_rounds": summary,
           "mapping_alone": alone, "grip": grip,
           "load_average_1min_at_end": os.getloadavg()[0],
           "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()

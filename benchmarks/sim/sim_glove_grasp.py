"""Why the glove row drops what the oracle holds: the two grasps compared finger by finger.

For each chosen grasp-benchmark cell (condition:category), the same trials are run twice: by
the oracle (the scripted plan on the robot) and by the glove row (the operator's human
posture, retargeted and streamed through the teleop loop). At the end of the grasp phase and
averaged over the lift and transport of the first attempt it records, per finger:
- contact force on the object (N, MuJoCo's normal force summed over the finger's links) and
  the share of ticks the finger touches the object;
- over-command (rad): commanded minus measured angle along the closing direction of the
  finger's flexion joints, summed over them: on position servos this *is* the grip (full
  effort at 0.15 rad per joint);
- command closure relative to the plan (rad, same sum: negative = less closed than the plan);
and per trial the outcome and when the object first slips (its offset in the wrist frame moves
the benchmark's drop distance, `sim.judges.SLIP_DISTANCE_M`, from where it sat when the
transport began). A free-space part gives the thumb–finger gaps of the plan's closed posture
and of the retargeted human intent held closed.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove_grasp.py            # 3 trials per cell
    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove_grasp.py --trials 5 \
        --cell trained:deformable --cell unseen:tiny

Writes benchmarks/results/sim/sim_glove_grasp.json (`--variant` names another run: a retarget
config change measured beside the default one).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

DEFAULT_CELLS = ("trained:deformable", "unseen:tiny", "unseen:irregular", "novel:tiny",
                 "novel:deformable", "trained:cylinder")
FINGERS = ("thumb", "index", "middle", "ring", "pinky")


def log(msg: str) -> None:
    print(f"[sim_glove_grasp {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def finger_bodies(scene) -> dict[str, frozenset[int]]:
    """finger → the hand bodies from its first link to its tip (the palm belongs to none)."""
    from dexemg_cli.sim.scene import HAND_PREFIX

    model = scene.model
    palm = model.body(HAND_PREFIX + scene.hand.palm_body).id
    out = {}
    for finger, frame in scene.hand.fingertips:
        body = int(model.site_bodyid[model.site(HAND_PREFIX + frame).id])
        chain = []
        while body > 0 and body != palm:
            chain.append(body)
            body = int(model.body_parentid[body])
        out[finger] = frozenset(chain)
    return out


def finger_joints(scene) -> dict[str, np.ndarray]:
    """finger → indices (into scene.joint_names) of its flexion joints (not ad/abduction)."""
    from dexemg_cli.sim.script import FINGER_JOINTS

    prefix = f"{scene.config.side}_"
    index = {n.removeprefix(prefix): i for i, n in enumerate(scene.joint_names)}
    return {f: np.array([index[j] for j in FINGER_JOINTS[f] if not j.endswith("_AA")])
            for f in FINGERS}


class GraspProbe:
    """An `on_tick` that records the grasp of the first attempt (see the module docstring)."""

    def __init__(self, scene, script):
        self.scene = scene
        self.script = script
        starts = dict(zip(script.phase_names, script.phase_starts_s, strict=True))
        self.lift_s, self.release_s = starts["lift"], starts["release"]
        self.transport_s = starts["transport"]
        self.bodies = finger_bodies(scene)
        self.joints = finger_joints(scene)
        closing = script.closed_rad - script.open_rad
        self.sign = np.sign(closing) * (np.abs(closing) > 0.1)
        self.object_bodies = scene._object_bodies(0)
        self.flex_id = _flex_id(scene)
        self.at_lift: dict | None = None
        self.hold: list[dict] = []
        self.ref: np.ndarray | None = None
        self.slip_s: float | None = None
        self._f6 = np.zeros(6)

    def __call__(self, scene, t_s: float) -> None:
        if t_s < self.lift_s or t_s >= self.release_s:
            return
        from dexemg_cli.sim.judges import SLIP_DISTANCE_M, in_wrist_frame

        row = self._sample()
        if self.at_lift is None:
            self.at_lift = row
        self.hold.append(row)
        in_wrist = in_wrist_frame(scene.data.body("wrist"), scene.object_position())
        if self.ref is None:
            if t_s >= self.transport_s:
                self.ref = in_wrist
        elif self.slip_s is None and np.linalg.norm(in_wrist - self.ref) >= SLIP_DISTANCE_M:
            self.slip_s = t_s - self.transport_s

    def _sample(self) -> dict:
        import mujoco

        scene = self.scene
        model, data = scene.model, scene.data
        force = dict.fromkeys(FINGERS, 0.0)
        force["palm"] = 0.0
        for i in range(data.ncon):
            c = data.contact[i]
            bodies = [int(model.geom_bodyid[g]) if g >= 0 else -1 for g in c.geom]
            on_obj = [b in self.object_bodies or (self.flex_id >= 0 and f == self.flex_id)
                      for b, f in zip(bodies, c.flex, strict=True)]
            hand_body = bodies[1] if on_obj[0] else bodies[0] if on_obj[1] else -1
            if hand_body < 0 or hand_body not in scene.hand_body_ids:
                continue
            mujoco.mj_contactForce(model, data, i, self._f6)
            finger = next((f for f, b in self.bodies.items() if hand_body in b), "palm")
            force[finger] += float(self._f6[0])
        ctrl = np.array([data.ctrl[scene.actuator_ids[n]] for n in scene.joint_names])
        q = scene.joint_positions()
        t_plan = self.lift_s  # the plan is fully closed from the lift on
        plan = self.script.oracle_fingers(t_plan)
        over = {f: float(np.sum(((ctrl - q) * self.sign)[j])) for f, j in self.joints.items()}
        rel = {f: float(np.sum(((ctrl - plan) * self.sign)[j])) for f, j in self.joints.items()}
        return {"force_n": force, "over_rad": over, "vs_plan_rad": rel}


def _flex_id(scene) -> int:
    import mujoco

    return mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_FLEX, scene.object_body_names[0])


def summarise(probe: GraspProbe) -> dict:
    """One trial's grasp: at the lift's start and averaged over the hold."""
    if not probe.hold:
        return {"held_ticks": 0}
    keys = ("force_n", "over_rad", "vs_plan_rad")
    mean = {k: {f: float(np.mean([r[k][f] for r in probe.hold])) for f in probe.hold[0][k]}
            for k in keys}
    touch = {f: float(np.mean([r["force_n"][f] > 0 for r in probe.hold]))
             for f in probe.hold[0]["force_n"]}
    return {"held_ticks": len(probe.hold), "at_lift": probe.at_lift, "hold_mean": mean,
            "touch_share": touch, "slip_after_transport_s": probe.slip_s}


def run_trial_pair(setup) -> dict:
    """Oracle and glove on one trial setup."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
    from dexemg_cli.sim.loop_trial import run_loop_trial

    out = {}
    for control in ("oracle", GLOVE):
        scene = bench.build_trial_scene(setup)
        script = bench.script_for(setup, scene)
        probe = GraspProbe(scene, script)
        if control == "oracle":
            result = bench.run_trial(setup, on_tick=_rebind(probe))
        else:
            spec = control_spec(LoopBench(), GLOVE)
            result = run_loop_trial(setup, spec, GLOVE, on_tick=_rebind(probe)).result
        out[control] = {"outcome": result.outcome, **summarise(probe)}
    return out


def _rebind(probe: GraspProbe):
    """The trial builds its own scene: the probe follows whichever scene ticks."""

    def tick(scene, t_s):
        if probe.scene is not scene:
            fresh = GraspProbe(scene, probe.script)
            probe.__dict__.update(fresh.__dict__)
        probe(scene, t_s)

    return tick


def free_space(setup) -> dict:
    """Thumb–finger gaps (mm) of the plan's closed posture and of the retargeted intent."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.intent import human_posture, operator_hand, retarget_posture
    from dexemg_cli.sim.script import hand_kinematics

    scene = bench.build_trial_scene(setup)
    script = bench.script_for(setup, scene)
    names = scene.joint_names
    kin = hand_kinematics(scene.hand)
    hand = operator_hand(scene.config.side)
    open_h = human_posture(script.open_rad, names, hand)
    closed_h = human_posture(script.closed_rad, names, hand, seed_rad=open_h)
    glove = retarget_posture(closed_h, names, hand)
    prefix = f"{scene.config.side}_"

    def gaps(q):
        posture = {n.removeprefix(prefix): float(v) for n, v in zip(names, q, strict=True)}
        tips = {f: kin.tip(f, posture) for f in FINGERS}
        return {f: round(1000 * float(np.linalg.norm(tips[f] - tips["thumb"])), 1)
                for f in FINGERS[1:]}

    return {"plan_gap_mm": gaps(script.closed_rad), "glove_gap_mm": gaps(glove)}


def cell_summary(trials: list[dict]) -> dict:
    """Per control: outcomes, and per finger the mean over trials of the hold means."""
    out = {}
    for control in ("oracle", "glove"):
        rows = [t[control] for t in trials]
        held = [r for r in rows if r.get("held_ticks")]
        cell = {"outcomes": [r["outcome"] for r in rows],
                "slip_after_transport_s": [r.get("slip_after_transport_s") for r in rows]}
        for k in ("force_n", "over_rad", "vs_plan_rad"):
            cell[k] = ({f: round(float(np.mean([r["hold_mean"][k][f] for r in held])), 3)
                        for f in held[0]["hold_mean"][k]} if held else {})
            cell[k + "_at_lift"] = ({f: round(float(np.mean([r["at_lift"][k][f] for r in held])),
                                               3) for f in held[0]["at_lift"][k]} if held else {})
        cell["touch_share"] = ({f: round(float(np.mean([r["touch_share"][f] for r in held])), 2)
                                for f in held[0]["touch_share"]} if held else {})
        out[control] = cell
    return out


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "1 trial of two cells")
    ap.add_argument("--cell", action="append", help="CONDITION:CATEGORY (repeatable)")
    ap.add_argument("--trials", type=int, default=3)
    args = common.parse(ap, {"trials": 1})
    from dexemg_cli.sim import bench

    cells = args.cell or (DEFAULT_CELLS[:2] if args.quick else DEFAULT_CELLS)
    config = bench.BenchConfig(trials=args.trials)
    results = {}
    for cell in cells:
        condition, _, category = cell.partition(":")
        trials = []
        for k in range(args.trials):
            setup = bench.trial_setup(config, condition, category, k)
            row = run_trial_pair(setup)
            row["object"] = setup.obj.name
            row["free_space"] = free_space(setup)
            trials.append(row)
        summary = cell_summary(trials)
        results[cell] = {"summary": summary, "trials": trials}
        for control, s in summary.items():
            log(f"{cell:20s} {control:6s} {' '.join(s['outcomes'])}")
            for k in ("force_n", "over_rad", "vs_plan_rad", "touch_share"):
                log(f"    {k:12s} " + "  ".join(f"{f}={v:+.2f}" for f, v in s[k].items()))
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         {"trials": args.trials, "cells": results}, started)


if __name__ == "__main__":
    main()

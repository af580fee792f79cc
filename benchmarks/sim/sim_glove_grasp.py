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

Each trial also gets its first attempt's closing trace (`ClosingTrace`: when each finger first
touches the object, how far the closing fingers push it before the lift, how high it is lifted,
where the pinch meets relative to it, how far a rigid object turns in the hand while carried),
and the free-space part where the thumb–index pinch meets for the plan and the glove.
`--objects` keeps only the cells' trials of the named objects (the table's own trial indices);
`--retarget-config PATH` gives the glove another retargeter and then also times the retargeter
(ms per frame, frame-interleaved) under the default config and the given one.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_glove_grasp.py --trials 5 \
        --cell unseen:cylinder --cell unseen:tiny --cell unseen:irregular \
        --cell trained:deformable --cell unseen:deformable --cell novel:tiny \
        --cell unseen:sphere --objects \
        jar_76mm,bead_22mm,bracket_long,sponge,soft_pouch,cube_20mm,ball_50mm --variant failing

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


def _wrist_frame(scene) -> tuple[np.ndarray, np.ndarray]:
    """(R_world_wrist (3, 3), wrist origin (3,)) of the hand now."""
    wrist = scene.data.body("wrist")
    return wrist.xmat.reshape(3, 3).copy(), wrist.xpos.copy()


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (deg) of the rotation taking frame a (3, 3) to frame b."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


class ClosingTrace:
    """What happens from the grasp phase's start to the release of the first attempt: when
    each finger first touches the object, how far the closing fingers push it across the table
    before the lift, how high the lift carries it, where the thumb–index pinch meets relative
    to the object (wrist frame, at the lift's start) and how far a rigid object turns in the
    hand between the transport's start and the release (the long bracket's misplacements)."""

    def __init__(self) -> None:
        self.first_touch_s: dict[str, float] = {}
        self.start_m: np.ndarray | None = None
        self.push_m = 0.0
        self.lift_m: float | None = None
        self.pinch_in_wrist_m: np.ndarray | None = None
        self.object_in_wrist_m: np.ndarray | None = None
        self.R_wrist_object0: np.ndarray | None = None
        self.turn_deg = 0.0

    def tick(self, scene, t_s: float, lift_s: float, transport_s: float, probe) -> None:
        from dexemg_cli.sim.scene import HAND_PREFIX

        obj = scene.object_position()
        if self.start_m is None:
            self.start_m = obj.copy()
        if t_s < lift_s:
            self.push_m = max(self.push_m, float(np.linalg.norm((obj - self.start_m)[:2])))
            force = probe._sample()["force_n"]
            for finger, f in force.items():
                if f > 0 and finger not in self.first_touch_s:
                    self.first_touch_s[finger] = round(t_s, 3)
        R, origin = _wrist_frame(scene)
        if self.pinch_in_wrist_m is None and t_s >= lift_s:
            tips = {f: scene.data.site(HAND_PREFIX + frame).xpos for f, frame
                    in scene.hand.fingertips}
            mid = 0.5 * (tips["thumb"] + tips["index"])
            self.pinch_in_wrist_m = R.T @ (mid - origin)
            self.object_in_wrist_m = R.T @ (obj - origin)
        if self.lift_m is None and t_s >= transport_s:
            self.lift_m = float(obj[2] - self.start_m[2])
        if probe.flex_id < 0 and t_s >= transport_s:
            R_obj = scene.data.body(scene.object_body_names[0]).xmat.reshape(3, 3)
            rel = R.T @ R_obj
            if self.R_wrist_object0 is None:
                self.R_wrist_object0 = rel.copy()
            self.turn_deg = max(self.turn_deg, _rotation_deg(self.R_wrist_object0, rel))

    def summary(self) -> dict:
        def mm(v):
            return None if v is None else [round(1000 * float(x), 1) for x in v]

        return {"first_touch_s": self.first_touch_s,
                "push_before_lift_mm": round(1000 * self.push_m, 1),
                "lift_mm": None if self.lift_m is None else round(1000 * self.lift_m, 1),
                "pinch_in_wrist_mm": mm(self.pinch_in_wrist_m),
                "object_in_wrist_mm": mm(self.object_in_wrist_m),
                "turn_in_hand_deg": round(self.turn_deg, 1)}


class CarryTurn:
    """Over the whole trial (every attempt, not only the first): how far a rigid object turns
    in the hand while it is carried (more than `LIFTED_M` above where it rested), the largest
    turn of any carry, in degrees."""

    LIFTED_M = 0.02

    def __init__(self) -> None:
        self.rest_z_m: float | None = None
        self.ref: np.ndarray | None = None
        self.max_deg = 0.0

    def tick(self, scene, rigid: bool) -> None:
        if not rigid:
            return
        obj = scene.object_position()
        if self.rest_z_m is None:
            self.rest_z_m = float(obj[2])
        if obj[2] - self.rest_z_m < self.LIFTED_M:
            self.ref = None  # on the table: the next carry starts afresh
            return
        R, _ = _wrist_frame(scene)
        rel = R.T @ scene.data.body(scene.object_body_names[0]).xmat.reshape(3, 3)
        if self.ref is None:
            self.ref = rel.copy()
        self.max_deg = max(self.max_deg, _rotation_deg(self.ref, rel))


class GraspProbe:
    """An `on_tick` that records the grasp of the first attempt (see the module docstring)."""

    def __init__(self, scene, script):
        self.scene = scene
        self.script = script
        starts = dict(zip(script.phase_names, script.phase_starts_s, strict=True))
        self.lift_s, self.release_s = starts["lift"], starts["release"]
        self.transport_s = starts["transport"]
        self.grasp_s = starts["grasp"]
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
        self.closing = ClosingTrace()
        self.carry = CarryTurn()

    def __call__(self, scene, t_s: float) -> None:
        self.carry.tick(scene, self.flex_id < 0)
        if self.grasp_s <= t_s < self.release_s:
            self.closing.tick(scene, t_s - self.grasp_s, self.lift_s - self.grasp_s,
                              self.transport_s - self.grasp_s, self)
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
        return {"held_ticks": 0, "closing": probe.closing.summary()}
    keys = ("force_n", "over_rad", "vs_plan_rad")
    mean = {k: {f: float(np.mean([r[k][f] for r in probe.hold])) for f in probe.hold[0][k]}
            for k in keys}
    touch = {f: float(np.mean([r["force_n"][f] > 0 for r in probe.hold]))
             for f in probe.hold[0]["force_n"]}
    return {"held_ticks": len(probe.hold), "at_lift": probe.at_lift, "hold_mean": mean,
            "touch_share": touch, "slip_after_transport_s": probe.slip_s,
            "closing": probe.closing.summary()}


def run_trial_pair(setup, retarget_config: str | None = None) -> dict:
    """Oracle and glove on one trial setup (the glove's retargeter: `retarget_config`, None:
    the hand's shipped one)."""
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
            spec = control_spec(LoopBench(retarget_config=retarget_config), GLOVE)
            loop = run_loop_trial(setup, spec, GLOVE, on_tick=_rebind(probe))
            result = loop.result
        out[control] = {"outcome": result.outcome, **summarise(probe),
                        "final_distance_mm": round(1000 * result.final_distance_m, 1),
                        "carried_turn_deg": round(probe.carry.max_deg, 1)}
        if control != "oracle":
            out[control]["attempts_used"] = loop.attempts_used
            out[control]["reactions"] = [list(r) for r in loop.reactions]
    return out


def _rebind(probe: GraspProbe):
    """The trial builds its own scene: the probe follows whichever scene ticks."""

    def tick(scene, t_s):
        if probe.scene is not scene:
            fresh = GraspProbe(scene, probe.script)
            probe.__dict__.update(fresh.__dict__)
        probe(scene, t_s)

    return tick


def free_space(setup, retarget_config: str | None = None) -> dict:
    """Thumb–finger gaps (mm) of the plan's closed posture and of the retargeted intent held
    closed, and where each one's thumb–index pinch meets (the tips' midpoint, mm, hand base
    frame) and how far the retargeted pinch point lies from the plan's."""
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
    config = retarget_config or scene.hand.retarget_config
    glove = retarget_posture(closed_h, names, hand, config=config)
    prefix = f"{scene.config.side}_"

    def tips(q):
        posture = {n.removeprefix(prefix): float(v) for n, v in zip(names, q, strict=True)}
        return {f: kin.tip(f, posture) for f in FINGERS}

    def gaps(t):
        return {f: round(1000 * float(np.linalg.norm(t[f] - t["thumb"])), 1) for f in FINGERS[1:]}

    plan_t, glove_t = tips(script.closed_rad), tips(glove)
    plan_mid = 0.5 * (plan_t["thumb"] + plan_t["index"])
    glove_mid = 0.5 * (glove_t["thumb"] + glove_t["index"])
    return {"plan_gap_mm": gaps(plan_t), "glove_gap_mm": gaps(glove_t),
            "plan_pinch_point_mm": [round(1000 * float(v), 1) for v in plan_mid],
            "glove_pinch_point_mm": [round(1000 * float(v), 1) for v in glove_mid],
            "pinch_point_offset_mm": round(1000 * float(np.linalg.norm(glove_mid - plan_mid)), 1)}


def closing_stream(setup, frames: int = 60, hold: int = 60) -> np.ndarray:
    """The operator's glove keypoints (frames + hold, 25, 3) closing from the plan's open to its
    closed posture (smoothstep) and held closed: the grasp the retargeter is timed on."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.intent import human_posture, operator_hand

    scene = bench.build_trial_scene(setup)
    script = bench.script_for(setup, scene)
    hand = operator_hand(scene.config.side)
    open_h = human_posture(script.open_rad, scene.joint_names, hand)
    closed_h = human_posture(script.closed_rad, scene.joint_names, hand, seed_rad=open_h)
    s = np.clip(np.arange(frames + hold) / frames, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    return np.array([hand.forward_kinematics((1 - c) * open_h + c * closed_h) for c in s])


def retarget_timing(setups, configs: dict[str, str], repeats: int = 3) -> dict:
    """ms per frame (median, p99, wall clock) of the glove's retargeter under each config on
    the trials' closing streams, frame-interleaved in this process so that CPU contention hits
    every config alike."""
    from dexemg_cli.sim.intent import make_retargeter, operator_hand

    hand = operator_hand("right")
    retargeters = {name: make_retargeter("right", hand, cfg) for name, cfg in configs.items()}
    streams = [closing_stream(setup) for setup in setups]
    times: dict[str, list[float]] = {name: [] for name in configs}
    for _ in range(repeats):
        for stream in streams:
            for rt in retargeters.values():
                rt.reset()
            for keypoints in stream:
                for name, rt in retargeters.items():
                    t0 = time.perf_counter()
                    rt.step(keypoints, dt_s=1 / 120)
                    times[name].append(time.perf_counter() - t0)
    out = {name: {"frames": len(t), "median_ms": round(1000 * float(np.median(t)), 3),
                  "p99_ms": round(1000 * float(np.percentile(t, 99)), 3)}
           for name, t in times.items()}
    names = list(configs)
    if len(names) == 2:
        out["ratio_median"] = round(out[names[1]]["median_ms"] / out[names[0]]["median_ms"], 3)
    return out


def cell_summary(trials: list[dict]) -> dict:
    """Per control: outcomes, and per finger the mean over trials of the hold means."""
    out = {}
    for control in ("oracle", "glove"):
        rows = [t[control] for t in trials]
        held = [r for r in rows if r.get("held_ticks")]
        cell = {"outcomes": [r["outcome"] for r in rows],
                "slip_after_transport_s": [r.get("slip_after_transport_s") for r in rows],
                "final_distance_mm": [r.get("final_distance_mm") for r in rows],
                "carried_turn_deg": [r.get("carried_turn_deg") for r in rows]}
        for k in ("force_n", "over_rad", "vs_plan_rad"):
            cell[k] = ({f: round(float(np.mean([r["hold_mean"][k][f] for r in held])), 3)
                        for f in held[0]["hold_mean"][k]} if held else {})
            cell[k + "_at_lift"] = ({f: round(float(np.mean([r["at_lift"][k][f] for r in held])),
                                               3) for f in held[0]["at_lift"][k]} if held else {})
        cell["touch_share"] = ({f: round(float(np.mean([r["touch_share"][f] for r in held])), 2)
                                for f in held[0]["touch_share"]} if held else {})
        out[control] = cell
    return out


def closing_summary(rows: list[dict]) -> dict:
    """Means over trials of the first attempt's closing trace (see `ClosingTrace`)."""
    traces = [r["closing"] for r in rows if "closing" in r]

    def mean(key):
        vals = [t[key] for t in traces if t.get(key) is not None]
        return round(float(np.mean(vals)), 1) if vals else None

    offsets = [np.subtract(t["pinch_in_wrist_mm"], t["object_in_wrist_mm"]) for t in traces
               if t.get("pinch_in_wrist_mm") is not None]
    touch = {f: round(float(np.mean([t["first_touch_s"][f] for t in traces
                                     if f in t["first_touch_s"]])), 3)
             for f in (*FINGERS, "palm") if any(f in t["first_touch_s"] for t in traces)}
    return {"push_before_lift_mm": mean("push_before_lift_mm"), "lift_mm": mean("lift_mm"),
            "turn_in_hand_deg": mean("turn_in_hand_deg"), "first_touch_s": touch,
            "pinch_minus_object_in_wrist_mm": (np.round(np.mean(offsets, axis=0), 1).tolist()
                                               if offsets else None)}


def pick_trials(config, condition: str, category: str, count: int,
                objects: tuple[str, ...]) -> list:
    """The first `count` trial setups of the cell whose object is among `objects` (all when
    empty): the benchmark's own trial indices, so a trial here is the table's trial."""
    from dexemg_cli.sim import bench

    setups = []
    k = 0
    while len(setups) < count and k < 10 * count + 10:
        setup = bench.trial_setup(config, condition, category, k)
        if not objects or setup.obj.name in objects:
            setups.append(setup)
        k += 1
    return setups


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "1 trial of two cells")
    ap.add_argument("--cell", action="append", help="CONDITION:CATEGORY (repeatable)")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--objects", default="",
                    help="comma-separated object names: only the cells' trials of these")
    ap.add_argument("--retarget-config", default=None, metavar="PATH",
                    help="the glove's retarget config (a TOML file or a shipped name; default: "
                    "the hand's own); the retargeter's ms per frame is then timed on both")
    args = common.parse(ap, {"trials": 1})
    from dexemg_cli.sim import bench

    cells = args.cell or (DEFAULT_CELLS[:2] if args.quick else DEFAULT_CELLS)
    objects = tuple(o for o in args.objects.split(",") if o)
    rc = args.retarget_config
    if rc is not None and Path(rc).is_file():
        rc = str(Path(rc).resolve())
    config = bench.BenchConfig(trials=args.trials)
    results = {}
    timed = []
    for cell in cells:
        condition, _, category = cell.partition(":")
        trials = []
        for setup in pick_trials(config, condition, category, args.trials, objects):
            row = run_trial_pair(setup, rc)
            row["object"] = setup.obj.name
            row["trial"] = setup.trial
            row["free_space"] = free_space(setup, rc)
            trials.append(row)
            timed.append(setup)
        summary = cell_summary(trials)
        for control in summary:
            summary[control]["closing"] = closing_summary([t[control] for t in trials])
        results[cell] = {"summary": summary, "trials": trials}
        for control, s in summary.items():
            log(f"{cell:20s} {control:6s} {' '.join(s['outcomes'])}")
            for k in ("force_n", "over_rad", "vs_plan_rad", "touch_share"):
                log(f"    {k:12s} " + "  ".join(f"{f}={v:+.2f}" for f, v in s[k].items()))
            log(f"    closing      {s['closing']}")
    doc = {"trials": args.trials, "objects": list(objects),
           "retarget_config": (common.project_path(rc) if rc and Path(rc).is_file() else rc),
           "cells": results}
    if rc is not None:
        from dexemg_cli.sim.hand import sim_hand

        doc["retarget_ms_per_frame"] = retarget_timing(
            timed, {"default": sim_hand().retarget_config, "given": rc})
        log(f"retarget ms/frame {doc['retarget_ms_per_frame']}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         doc, started)


if __name__ == "__main__":
    main()

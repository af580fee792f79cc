"""The grasp-and-place benchmark: success and drop rates per object category and condition.

Protocol (after the published evaluation): per condition (trained objects, unseen objects,
novel scenes = trained objects at random placements among clutter) and per category, N trials
of reach → grasp → lift → transport → place. The trial script's wrist trajectory drives the
mocap body; the finger commands come from a `Controller` (`dexemg_cli.sim.controllers`) — the
oracle (the trial script's own grasp posture) or a model's predictions from EMG.

Metrics per trial, judged by `sim.judges.GraspPlaceJudge` (the same judge as the loop rows'):
- grasped: at the end of the lift the object's centre is ≥ `GRASPED_HEIGHT_M` above its rest.
- dropped: grasped, then before the release began the object moved ≥ `SLIP_DISTANCE_M` away
  from where it sat in the hand at the end of the lift (it slipped out or fell).
- crushed: a fragile object's grip force stayed above its `crush_force_n` for
  `CRUSH_WINDOW_S` at any time of the trial (`sim.placement.CrushJudge`).
- success: grasped, not dropped, not crushed, and placed: settled inside the target disc, on
  the table and free of the hand for the trial's last `PLACED_WINDOW_S` (`sim.placement`).
SR = successes / trials; DR = drops / grasped trials (the share of grasps that ended in a
drop), as in the published table.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, TypeVar

import mujoco
import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.bench_types import CONDITIONS, BenchConfig, TrialResult, TrialSetup
from dexemg_cli.sim.controllers import Controller, FingerSource, GraspRun, oracle_fingers
from dexemg_cli.sim.judges import GRASPED_HEIGHT_M as GRASPED_HEIGHT_M  # re-exported
from dexemg_cli.sim.judges import GraspPlaceJudge, GraspVerdict, in_wrist_frame
from dexemg_cli.sim.objects import CATEGORIES, SimObject, objects_for
from dexemg_cli.sim.scene import (
    DEFAULT_OBJECT_XY_M,
    DEFAULT_TARGET_XY_M,
    Placement,
    Scene,
    SceneConfig,
    build_scene,
)
from dexemg_cli.sim.script import TrialScript, hand_kinematics, plan_trial
from dexemg_cli.sim.stats import Comparison, compare, reference_pairs, wilson_interval

if TYPE_CHECKING:
    from dexemg_cli.sim.loop_results import LoopTrialResult

R = TypeVar("R")
STATISTICS_NOTE = ("SR with its 95 % Wilson interval; two rows differ when Fisher's exact test "
                   "(two-sided) on their successes gives p < 0.05")
CONTROL_PERIOD_S = 0.01  # finger and wrist commands at 100 Hz, physics at 500 Hz

# Clutter for novel scenes: distractors that are not benchmark objects.
_CLUTTER = (
    SimObject("clutter_box", "irregular", "clutter", "box", (0.03, 0.02, 0.04), 0.2,
              (0.45, 0.45, 0.5, 1), "box distractor"),
    SimObject("clutter_cup", "cylinder", "clutter", "cylinder", (0.03, 0.045), 0.15,
              (0.3, 0.3, 0.8, 1), "cup distractor"),
    SimObject("clutter_slab", "irregular", "clutter", "box", (0.05, 0.025, 0.012), 0.15,
              (0.6, 0.5, 0.3, 1), "slab distractor"),
    SimObject("clutter_ball", "sphere", "clutter", "sphere", (0.03,), 0.1,
              (0.7, 0.2, 0.6, 1), "ball distractor"),
)

def trial_setup(config: BenchConfig, condition: str, category: str, trial: int) -> TrialSetup:
    """Draw one trial's placement deterministically from the seed and the trial's identity."""
    rng = np.random.default_rng(
        [config.seed, CONDITIONS.index(condition), CATEGORIES.index(category), trial]
    )
    object_set = "unseen" if condition == "unseen" else "trained"
    candidates = objects_for(category, object_set)
    obj = candidates[trial % len(candidates)]
    clutter: tuple[Placement, ...] = ()
    if condition == "novel":
        object_xy = (float(rng.uniform(-0.10, 0.08)), float(rng.uniform(-0.16, -0.04)))
        yaw = float(rng.uniform(-np.pi, np.pi))
        target_xy = (float(rng.uniform(-0.12, 0.10)), float(rng.uniform(0.12, 0.22)))
        clutter = _clutter(rng, object_xy, target_xy, config.clutter_count)
        std = config.novel_approach_error_std_m
    else:
        object_xy = DEFAULT_OBJECT_XY_M
        yaw = float(rng.uniform(-0.3, 0.3))
        target_xy = DEFAULT_TARGET_XY_M
        std = config.approach_error_std_m
    error = rng.normal(0.0, std, 3)
    return TrialSetup(
        condition=condition,
        category=category,
        trial=trial,
        obj=obj,
        object_xy_m=object_xy,
        object_yaw_rad=yaw,
        target_xy_m=target_xy,
        clutter=clutter,
        approach_error_m=(float(error[0]), float(error[1]), float(error[2])),
    )


def _clutter(
    rng: np.random.Generator, object_xy: tuple[float, float], target_xy: tuple[float, float],
    count: int,
) -> tuple[Placement, ...]:
    """Distractors scattered on the table, kept clear of the object and the target disc."""
    placed: list[Placement] = []
    tries = 0
    while len(placed) < count and tries < 200:
        tries += 1
        xy = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.32, 0.32)])
        if np.linalg.norm(xy - object_xy) < 0.14 or np.linalg.norm(xy - target_xy) < 0.13:
            continue
        if any(np.linalg.norm(xy - p.xy_m) < 0.10 for p in placed):
            continue
        obj = _CLUTTER[len(placed) % len(_CLUTTER)]
        placed.append(Placement(obj, (float(xy[0]), float(xy[1])), float(rng.uniform(-3, 3))))
    return tuple(placed)


def build_trial_scene(setup: TrialSetup, side: str = "right", hand: str = "wave22") -> Scene:
    """The world for one trial; `hand`: wave22 or an imported hand folder."""
    return build_scene(
        SceneConfig(
            objects=(Placement(setup.obj, setup.object_xy_m, setup.object_yaw_rad),),
            clutter=setup.clutter,
            target_xy_m=setup.target_xy_m,
            side=side,
            hand=str(hand),
        )
    )


def script_for(setup: TrialSetup, scene: Scene) -> TrialScript:
    """The trial script for this trial in this scene."""
    return plan_trial(
        setup.obj,
        setup.object_xy_m,
        setup.object_yaw_rad,
        setup.target_xy_m,
        scene.joint_names,
        scene.config.side,
        scene.config.wrist_start_m,
        hand_kinematics(scene.hand),
        np.asarray(setup.approach_error_m),
    )


def run_trial(
    setup: TrialSetup,
    fingers: FingerSource | None = None,
    controller: str = "oracle",
    side: str = "right",
    hand: str = "wave22",
    on_tick: Callable[[Scene, float], None] | None = None,
) -> TrialResult:
    """Simulate one grasp-and-place; `fingers` defaults to the oracle."""
    wall_start = time.perf_counter()
    scene = build_trial_scene(setup, side, hand)
    script = script_for(setup, scene)
    place_hand(scene, script)
    judge = GraspPlaceJudge(setup.target_xy_m, float(scene.object_position()[2]),
                            setup.obj.crush_force_n)
    grasp = judge.attempt(script, rest_z_m=judge.rest_z_m)
    wrist = scene.data.body("wrist")
    for t_s in play(scene, script, fingers or oracle_fingers):
        if on_tick is not None:
            on_tick(scene, t_s)
        t_after = t_s + CONTROL_PERIOD_S
        obj_m = scene.object_position()
        judge.observe(t_after, scene, obj_m, scene.hand_touches_object)
        grasp.observe(t_after, obj_m, in_wrist_frame(wrist, obj_m))
    return trial_result(setup, controller, judge.verdict(scene.object_position()),
                        float(scene.data.time), time.perf_counter() - wall_start)


def trial_result(setup: TrialSetup, controller: str, verdict: GraspVerdict, sim_time_s: float,
                 wall_time_s: float) -> TrialResult:
    """One trial's row of the table from its verdict (every driver's rows are built here)."""
    return TrialResult(
        controller=controller,
        condition=setup.condition,
        category=setup.category,
        object_name=setup.obj.name,
        trial=setup.trial,
        grasped=verdict.grasped,
        dropped=verdict.dropped,
        success=verdict.success,
        outcome=verdict.outcome,
        final_distance_m=verdict.final_distance_m,
        max_lift_m=verdict.max_lift_m,
        sim_time_s=sim_time_s,
        wall_time_s=wall_time_s,
        crushed=verdict.crushed,
        peak_grip_n=verdict.peak_grip_n,
    )


def over_closed_fingers(delta_rad: float, retarget_onto=None) -> FingerSource:
    """The plan's grasp closed `delta_rad` further along its closing direction (every joint the
    grasp moves by more than 0.1 rad), ramped in with the grasp's own closure: how the grip
    force of the servos (full effort at 0.15 rad of over-command) was probed for the fragile
    and heavy objects. retarget_onto: a wave22 `SimHand`; start from the plan's human intent
    retargeted onto it by the real retargeter (`intent.retarget_plan`, the grip a glove would
    give) instead of from the plan."""
    cache: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def fingers(script: TrialScript, t_s: float) -> np.ndarray:
        key = id(script)
        if key not in cache:
            open_rad, closed_rad = script.open_rad, script.closed_rad
            if retarget_onto is not None:
                from dexemg_cli.sim.intent import operator_hand, retarget_plan

                open_rad, closed_rad = retarget_plan(
                    script.open_rad, script.closed_rad, retarget_onto.joint_names,
                    retarget_onto, operator_hand(retarget_onto.side))
            closing = script.closed_rad - script.open_rad
            cache[key] = (open_rad, closed_rad, np.sign(closing) * (np.abs(closing) > 0.1))
        open_rad, closed_rad, direction = cache[key]
        c = script.closure(t_s)
        return (1 - c) * open_rad + c * (closed_rad + delta_rad * direction)

    return fingers


def play(scene: Scene, script: TrialScript, fingers: FingerSource) -> Iterator[float]:
    """Play a script at the control rate: each tick sets the wrist (mocap) and the fingers,
    advances the physics one control period, then yields the tick's start time (s)."""
    steps = max(1, int(round(CONTROL_PERIOD_S / scene.model.opt.timestep)))
    for tick in range(int(np.ceil(script.duration_s / CONTROL_PERIOD_S))):
        t_s = tick * CONTROL_PERIOD_S
        position, quat = script.wrist(t_s)
        scene.set_wrist(position, quat)
        scene.set_joint_targets(scene.joint_names, fingers(script, t_s))
        scene.step(steps)
        yield t_s


def place_hand(scene: Scene, script: TrialScript) -> None:
    """Start the hand at the script's first pose (no swing-in) with the fingers open."""
    model, data = scene.model, scene.data
    position, quat = script.wrist(0.0)
    free = model.joint("wrist_free")
    adr = int(model.jnt_qposadr[free.id])
    data.qpos[adr : adr + 3] = position
    data.qpos[adr + 3 : adr + 7] = quat
    scene.set_wrist(position, quat)
    opening = script.oracle_fingers(0.0)
    for name, value in zip(scene.joint_names, opening, strict=True):
        data.qpos[scene.qpos_adr[name]] = value
    scene.set_joint_targets(scene.joint_names, opening)
    mujoco.mj_forward(model, data)
    scene.step(25)  # let objects settle onto the table before the clock starts
    data.time = 0.0


@dataclass(frozen=True)
class CellStats:
    """SR and DR of one (controller, condition, category) cell, or a condition's overall."""

    trials: int
    successes: int
    grasps: int
    drops: int
    crushes: int = 0

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials if self.trials else 0.0

    @property
    def drop_rate(self) -> float:
        return self.drops / self.grasps if self.grasps else 0.0

    @property
    def crush_rate(self) -> float:
        """Crushed trials / trials (0 for objects that cannot be crushed)."""
        return self.crushes / self.trials if self.trials else 0.0

    @property
    def sr_ci95(self) -> tuple[float, float]:
        """95 % Wilson interval of the success rate (`sim.stats`)."""
        return wilson_interval(self.successes, self.trials)

    @property
    def dr_ci95(self) -> tuple[float, float]:
        """95 % Wilson interval of the drop rate (drops of the grasped trials)."""
        return wilson_interval(self.drops, self.grasps)

    @property
    def crush_ci95(self) -> tuple[float, float]:
        """95 % Wilson interval of the crush rate."""
        return wilson_interval(self.crushes, self.trials)


def cell_stats(results: Sequence[TrialResult]) -> CellStats:
    return CellStats(
        trials=len(results),
        successes=sum(r.success for r in results),
        grasps=sum(r.grasped for r in results),
        drops=sum(r.dropped for r in results),
        crushes=sum(r.crushed for r in results),
    )


@dataclass
class BenchResult:
    """All trials plus the summary table, per controller."""

    config: BenchConfig
    trials: list[TrialResult] = field(default_factory=list)
    # what the teleop loop did in the loop controls' trials (`loop_results.LoopTrialResult`)
    loop_trials: list[LoopTrialResult] = field(default_factory=list)

    def controllers(self) -> list[str]:
        return list(dict.fromkeys(r.controller for r in self.trials))

    def table(self) -> dict[str, dict[str, dict[str, CellStats]]]:
        """controller → condition → (category | "overall") → CellStats."""
        out: dict[str, dict[str, dict[str, CellStats]]] = {}
        for ctrl in self.controllers():
            out[ctrl] = {}
            for cond in self.config.conditions:
                rows = [r for r in self.trials if r.controller == ctrl and r.condition == cond]
                cells = {
                    cat: cell_stats([r for r in rows if r.category == cat])
                    for cat in self.config.categories
                }
                cells["overall"] = cell_stats(rows)
                out[ctrl][cond] = cells
        return out

    def comparisons(self) -> list[Comparison]:
        """Every row against the oracle and every EMG row against the glove, per condition
        and category (and overall): Fisher's exact test on SR (`sim.stats`)."""
        table = self.table()
        out = []
        for a, b in reference_pairs(self.controllers()):
            for cond in self.config.conditions:
                for cat in (*self.config.categories, "overall"):
                    ca, cb = table[a][cond][cat], table[b][cond][cat]
                    out.append(compare(a, b, cond, cat, ca.successes, ca.trials, cb.successes,
                                       cb.trials))
        return out

    def speed_x_realtime(self) -> float:
        sim = sum(r.sim_time_s for r in self.trials)
        wall = sum(r.wall_time_s for r in self.trials)
        return sim / wall if wall > 0 else 0.0

    def to_json(self) -> dict:
        table = {
            ctrl: {
                cond: {
                    cat: {**asdict(c), "success_rate": c.success_rate,
                          "sr_ci95": list(c.sr_ci95), "drop_rate": c.drop_rate,
                          "dr_ci95": list(c.dr_ci95), "crush_rate": c.crush_rate,
                          "crush_ci95": list(c.crush_ci95)}
                    for cat, c in cells.items()
                }
                for cond, cells in conds.items()
            }
            for ctrl, conds in self.table().items()
        }
        return {
            "config": asdict(self.config),
            "table": table,
            "statistics": STATISTICS_NOTE,
            "comparisons": [c.as_dict() for c in self.comparisons()],
            "speed_x_realtime": self.speed_x_realtime(),
            "trials": [asdict(t) for t in self.trials],
        }


def run_benchmark(
    config: BenchConfig,
    controllers: Mapping[str, Controller],
    progress: Callable[[int, int], None] | None = None,
    jobs: int = 1,
) -> BenchResult:
    """Run every (controller, condition, category, trial) of `controllers` (the reference row:
    `sim.scripted.Oracle`).

    jobs: worker processes that run the trials side by side (each trial is deterministic on
    its own, so the results do not depend on it); the table keeps the trials in order."""
    if jobs < 1:
        raise DexemgError("jobs must be at least 1")
    work = [
        (controllers[name], name, trial_setup(config, cond, cat, k), config)
        for name in controllers
        for cond in config.conditions
        for cat in config.categories
        for k in range(config.trials)
    ]
    result = BenchResult(config)
    for run in run_jobs(_grasp_job, work, jobs, progress):
        result.trials.append(run.result)
        if run.loop is not None:
            result.loop_trials.append(run.loop)
    return result


def _grasp_job(job: tuple) -> GraspRun:
    controller, name, setup, config = job
    return controller.grasp_trial(name, setup, config)


def run_jobs(work_fn: Callable[[tuple], R], work: Sequence[tuple], jobs: int = 1,
             progress: Callable[[int, int], None] | None = None) -> list[R]:
    """`work_fn` of every item of `work`, in order: in this process (jobs 1) or in `jobs`
    spawned worker processes (the items and results are pickled)."""
    if jobs == 1:
        out = []
        for done, item in enumerate(work):
            out.append(work_fn(item))
            if progress is not None:
                progress(done + 1, len(work))
        return out
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    results: list[R | None] = [None] * len(work)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(jobs, mp_context=context) as pool:
        futures = {pool.submit(work_fn, item): i for i, item in enumerate(work)}
        for done, future in enumerate(as_completed(futures)):
            results[futures[future]] = future.result()
            if progress is not None:
                progress(done + 1, len(work))
    return [r for r in results if r is not None]

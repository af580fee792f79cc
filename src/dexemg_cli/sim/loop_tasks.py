"""The long-horizon tasks through the teleop loop: packaging and wiping with the operator in it.

Each trial has the scene, object, placement and approach error of the oracle's task
(`sim.tasks`) and is judged by its judges (`tasks.PackagingJudge`, `tasks.SweepJudge`, the
picks' grasp judges); what is the loop's own is the operator's side of each stage.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from dexemg_cli.sim import tasks
from dexemg_cli.sim.bench_types import TaskResult
from dexemg_cli.sim.judges import in_wrist_frame
from dexemg_cli.sim.loop_output import TrialOutput
from dexemg_cli.sim.loop_results import LoopTaskResult, PickReport, SweepReport
from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
from dexemg_cli.sim.loop_trial import EMG_LEAD_S, SETTLE_S, drive, trial_operator
from dexemg_cli.sim.reaction import ReactiveOperator
from dexemg_cli.sim.scene import Scene
from dexemg_cli.sim.script import PLACE_CLEARANCE_M, hand_kinematics, plan_trial

_TASK_KEYS = {"packaging": 101, "wiping": 102}  # trial identities apart from the grasp cells


def _long_horizon_operator(scene, script, obj, plan, spec: LoopBench, task: str, trial: int,
                           seed: int, glove: bool):
    """A long-horizon task's operator: one retry at most (as the oracle's tasks allow), with
    the EMG draw of (`task`, `seed`, `trial`); the glove row reads the operator's posture with
    no EMG lead, as on the grasp table (`loop_trial.run_loop_trial`)."""
    reaction = replace(spec.reaction, retries=min(spec.reaction.retries, 1))
    return trial_operator(scene, script, obj, plan, spec, reaction,
                          0.0 if glove else EMG_LEAD_S, trial=(_TASK_KEYS[task], seed, trial))


def run_loop_packaging(trial: int, spec: LoopBench, controller: str = "emg-closed",
                       seed: int = 0) -> LoopTaskResult:
    """One packaging trial of the loop control `controller` (`control_spec`): pick the object,
    put it in the box (one re-grasp allowed, as for the oracle's task), then push the box with
    the open hand.

    The scene, object, placement and approach error are those of `tasks.run_packaging` for the
    same trial and seed, and so is the judge (`tasks.PackagingJudge`). Tightening and re-grasps
    come from the operator's watch (`ReactiveOperator.watch`), as in the grasp benchmark."""
    wall0 = time.perf_counter()
    spec = control_spec(spec, controller)
    category = tasks.PACKAGING_CATEGORIES[trial % len(tasks.PACKAGING_CATEGORIES)]
    obj, rng, xy, yaw, scene = tasks.task_scene(trial, seed, category, spec.side,
                                                 tasks.box_mjcf(tasks.BOX_XY_M))
    kin = hand_kinematics(scene.hand)
    error = rng.normal(0.0, 0.002, 3)

    def plan(centre_xy, obj_yaw, start_m):
        return plan_trial(obj, centre_xy, obj_yaw, tasks.BOX_XY_M, scene.joint_names, spec.side,
                          tuple(start_m), kin, error, tasks.BOX_FLOOR_M + tasks.BOX_DROP_M)

    script = plan(xy, yaw, scene.config.wrist_start_m)
    glove = controller == GLOVE
    synth, operator = _long_horizon_operator(scene, script, obj, plan, spec, "packaging",
                                              trial, seed, glove)
    judge = tasks.PackagingJudge()
    over = [False]  # the pick ended outside the box: nothing more to do

    def on_tick(sc, t_s: float) -> None:
        """When the last pick is over: push the box if the object lies in it, else stop."""
        last = operator.attempts[-1]
        if judge.box_x0_m is not None or t_s < last.end_s or over[0]:
            return
        if judge.placed(sc):
            judge.start_push(sc)
            operator.append(tasks.push_script(sc, last.script,
                                              np.array(sc.data.body("box").xpos[:2])), t_s)
        else:
            over[0] = True  # placed outside the box (or never lifted): task failed

    summary, out = drive(scene, operator, spec, synth, on_tick,
                         done=lambda o: over[0] and o.t_s >= operator.end_s + SETTLE_S,
                         glove=glove)
    picks = out.grasp_judges()
    result = _task_result("packaging", controller, trial, obj.name, picks[0].grasped,
                          judge.done(scene), len(picks), scene, wall0)
    return LoopTaskResult(result, summary, out.check, tuple(operator.events),
                          tuple(PickReport(bool(p.grasped), bool(p.dropped)) for p in picks),
                          out.phase_errors())


def _task_result(task: str, controller: str, trial: int, object_name: str, grasp: bool,
                 done: bool, attempts: int, scene: Scene, wall0: float, coverage: float = 0.0):
    """A long-horizon trial's `bench_types.TaskResult` from its judged grasp and execution."""
    done = bool(done)
    return TaskResult(
        task=task, controller=controller, trial=trial, object_name=object_name,
        grasp=bool(grasp), execution=done, one_shot=done and attempts == 1, with_retry=done,
        attempts=attempts, sim_time_s=float(scene.data.time),
        wall_time_s=time.perf_counter() - wall0, coverage=coverage,
    )


class _LoopWiping:
    """The loop's side of a wiping trial: what the operator is doing (`stage`: pick, sweep,
    lost, over), the strokes handed to it one at a time, and the report of each pick. Every
    verdict comes from the task's judges (a `tasks.SweepJudge` per sweep, the picks' grasp
    judges).

    The strokes are steps taken with the sponge held, so the operator watches them as a
    transport (`ReactiveOperator.watch`): it tightens on a creeping sponge and, once it sees the
    sponge lost (one visuomotor delay after it happened), opens and re-grasps it where it lies;
    the open-loop operator (`reacts` False) stops at the loss."""

    def __init__(self, operator: ReactiveOperator, reacts: bool, slip_m: float) -> None:
        self.operator = operator
        self.reacts = reacts
        self.slip_m = slip_m  # the operator's tighten threshold: when a creep became visible
        self.stage = "pick"
        self.sweeps: list = []  # tasks.SweepJudge, one per sweep begun
        self.reports: dict[int, SweepReport] = {}  # grasp attempt (1-based) → how its sweep went
        self.out: TrialOutput | None = None  # set once the loop is built (`done`)
        self._segments: Any = None
        self._picked: Any = None  # the attempt whose grasp holds the sponge
        self._pick_no = 0
        self._stroke = 0
        self._creep_s: float | None = None
        self._prev_t: float | None = None

    def done(self, out: TrialOutput) -> bool:
        self.out = out
        return self.stage == "over"

    def on_tick(self, sc: Scene, t_s: float) -> None:
        dt = 0.0 if self._prev_t is None else t_s - self._prev_t
        self._prev_t = t_s
        if self.stage in ("sweep", "lost"):
            self._watch_operator(sc, t_s)
            if self.stage != "sweep":
                return
            self._sweep_tick(sc, t_s, dt)
        elif self.stage == "pick":
            self._pick_tick(sc, t_s)

    def _watch_operator(self, sc: Scene, t_s: float) -> None:
        """A sweep under way (or lost) ends when the operator gave the sponge up for a new
        grasp, or failed with no retry left."""
        last = self.operator.attempts[-1]
        begun = last.t0_s if last.opening_from_s is None else last.opening_from_s
        if last is not self._picked and not last.holds and t_s >= begun:  # re-grasp begun
            if self.stage == "sweep":  # the operator let go before the judge saw a loss
                sweep = self.sweeps[-1]
                sweep.release(float(np.linalg.norm(
                    in_wrist_frame(sc.data.body("wrist"), sc.object_position())
                    - sweep.held_offset_m)))
                self._lost(t_s, self.operator.grasps() - 1, self.operator.attempts[-2])
            self.stage = "pick"
        elif last.failed:  # seen lost, no retry left
            self.stage = "over"

    def _pick_tick(self, sc: Scene, t_s: float) -> None:
        """When a pick is over: begin the sweep if it holds the sponge, else stop."""
        last = self.operator.attempts[-1]
        if t_s < last.end_s or last.failed:
            return
        assert self.out is not None
        if not self.out.grasp_judges()[-1].grasped:
            self.stage = "over"
            return
        self._picked = last
        self.sweeps.append(tasks.SweepJudge.start(sc, last.script))
        self._stroke = 0
        self._creep_s = None
        self._pick_no = self.operator.grasps()
        self.reports[self._pick_no] = SweepReport()
        self._segments = iter(tasks.sweep_segments(sc, last.script,
                                                   float(sc.object_position()[2])))
        self.stage = "sweep"
        self._next_segment(t_s)

    def _sweep_tick(self, sc: Scene, t_s: float, dt: float) -> None:
        sweep = self.sweeps[-1]
        sweep.observe(sc, dt)
        if self._creep_s is None and sweep.drift_m >= self.slip_m:
            self._creep_s = t_s  # when it had crept a tighten's worth (how fast it went)
        if sweep.lost:
            self._lost(t_s, self._pick_no, self.operator._attempt_at(t_s))
            return
        if t_s >= self.operator.attempts[-1].end_s:
            self._next_segment(t_s)

    def _next_segment(self, t_s: float) -> None:
        plan_segment = next(self._segments, None)
        if plan_segment is None:  # every stroke done with the sponge held
            sweep = self.sweeps[-1]
            sweep.finished = True
            self.reports[self._pick_no] = SweepReport(coverage=sweep.coverage)
            self.stage = "over"
        else:
            self.operator.append(plan_segment(), t_s, grip=True)
            self._stroke += 1

    def _lost(self, t_s: float, pick: int, stroke) -> None:
        """Report how grasp `pick`'s sweep was lost while `stroke` (an attempt) was under way;
        the closed-loop operator reacts when it sees it (its watch), the open-loop one never
        does."""
        sweep = self.sweeps[-1]
        self.reports[pick] = SweepReport(
            coverage=sweep.coverage, lost_s=round(t_s, 3), lost_how=sweep.lost_how,
            lost_in=f"stroke {self._stroke} {stroke.phase(t_s)}",
            drift_mm=round(1e3 * sweep.drift_m, 1),
            creep_s=None if self._creep_s is None else round(t_s - self._creep_s, 3))
        self.stage = "lost" if self.reacts else "over"

    def succeeded(self) -> bool:
        return any(s.succeeded() for s in self.sweeps)


def run_loop_wiping(trial: int, spec: LoopBench, controller: str = "emg-closed",
                    seed: int = 0) -> LoopTaskResult:
    """One wiping trial of the loop control `controller` (`control_spec`): grasp the sponge,
    press it down on the region and sweep the rows (each stroke planned from the sponge's pose
    when its turn comes, as in `tasks.run_wiping`); one re-grasp after a failed grasp or a lost
    sponge (closed loop). Judged by the oracle's judges (`tasks.SweepJudge`); the loop's part
    is `_LoopWiping`. The glove row (`GLOVE`) streams the operator's retargeted glove instead
    of EMG (`sim.glove`)."""
    wall0 = time.perf_counter()
    spec = control_spec(spec, controller)
    obj, rng, xy, yaw, scene = tasks.task_scene(trial, seed, tasks.WIPING_CATEGORY, spec.side,
                                                 tasks.region_mjcf())
    kin = hand_kinematics(scene.hand)
    error = rng.normal(0.0, 0.002, 3)
    floor = tasks.WIPE_REGION_THICK_M - PLACE_CLEARANCE_M - tasks.WIPE_PRESS_M

    def plan(centre_xy, obj_yaw, start_m):
        pick = plan_trial(obj, centre_xy, obj_yaw, tasks.sweep_start_xy(), scene.joint_names,
                          spec.side, tuple(start_m), kin, error, floor, tasks.WIPE_GRASP)
        return tasks.pick_for_wiping(pick)

    script = plan(xy, yaw, scene.config.wrist_start_m)
    glove = controller == GLOVE
    synth, operator = _long_horizon_operator(scene, script, obj, plan, spec, "wiping",
                                              trial, seed, glove)
    run = _LoopWiping(operator, spec.reaction.enabled, spec.reaction.slip_m)
    # the output exists once the loop is built; `done` runs before the first tick
    summary, out = drive(scene, operator, spec, synth, run.on_tick, done=run.done, glove=glove)
    judged = out.grasp_judges()
    picks = tuple(PickReport(bool(p.grasped), sweep=run.reports.get(k + 1))
                  for k, p in enumerate(judged))
    result = _task_result("wiping", controller, trial, obj.name, judged[0].grasped,
                          run.succeeded(), operator.grasps(), scene, wall0,
                          tasks.best_coverage(run.sweeps))
    return LoopTaskResult(result, summary, out.check, tuple(operator.events), picks,
                          out.phase_errors())


LONG_HORIZON = {"packaging": run_loop_packaging, "wiping": run_loop_wiping}

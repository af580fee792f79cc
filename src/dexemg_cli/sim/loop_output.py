"""The trial's MuJoCo scene as the teleop loop's robot output, which the operator watches.

`TrialOutput` advances the physics to each command's time, shows the operator every state it
reaches, hands every state to the benchmark's judges and measures the decoded command against
the plan (hold error, per-phase error, decoded effort).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from dexemg_cli.sim.judges import (
    GraspJudge,
    GraspPlaceJudge,
    GraspVerdict,
    grasp_judge,
    in_wrist_frame,
)
from dexemg_cli.sim.loop_results import CommandCheck, PhaseError
from dexemg_cli.sim.reaction import Observation, ReactiveOperator, yaw_of
from dexemg_cli.sim.scene import Scene
from dexemg_cli.teleop.robot_output import check_command

LEAD_IN_S = 1.0  # decoder warm-up with the hand open above the table before the trial starts


class TrialOutput:
    """The trial's scene as a teleop `RobotOutput`; shows the operator every state it reaches.

    Each command sets the servos by name and the wrist mocap from T_world_hand (already in the
    scene's world), then advances the physics to the command's time. The benchmark's judge
    (`sim.judges.GraspPlaceJudge`, the oracle's) watches every state on ground truth, one
    `GraspJudge` per grasp attempt of the operator.
    """

    def __init__(self, scene: Scene, operator: ReactiveOperator, lower_rad: np.ndarray,
                 upper_rad: np.ndarray, on_tick: Any = None,
                 target_xy_m: tuple[float, float] | None = None) -> None:
        self.scene = scene
        self.on_tick = on_tick  # (scene, trial time s) after each command's physics
        self.operator = operator
        self.lower = np.asarray(lower_rad)
        self.upper = np.asarray(upper_rad)
        self.check = CommandCheck()
        self.start_ns: int | None = None
        self._last_ns: int | None = None
        self.t_s = -LEAD_IN_S
        self.reactions: list[tuple[float, str]] = []
        # the grasp benchmark's judge; a long-horizon task (no target) judges its own goal and
        # uses the grasp judges of its picks (`grasp_judges`)
        self.judge = GraspPlaceJudge(target_xy_m, float(scene.object_position()[2]),
                                     operator.obj.crush_force_n)
        self._grasps: dict[int, GraspJudge] = {}  # operator attempt index → its grasp judge
        self._quat = np.zeros(4)
        self.hold_abs_rad: list[float] = []
        self.hold_closing_rad: list[float] = []
        self.hold_sum_rad: np.ndarray | None = None  # Σ command, Σ plan over the hold ticks
        self.hold_plan_sum_rad: np.ndarray | None = None
        self.phase_error: dict[str, list[float]] = {}  # phase → [ticks, Σ|err|, Σ closing err]
        # (trial time s, decoded effort, closure added rad) per tick, with an effort model
        self.efforts: list[tuple[float, float, float]] = []
        self._hold_effort: list[tuple[float, float]] = []

    def measured_positions_rad(self, joint_names: Sequence[str]) -> np.ndarray:
        """Measured angles of `joint_names` (a `JointStateOutput`, for the torque bound)."""
        return self.scene.joint_positions_of(tuple(joint_names))

    def send_effort(self, t_ns: int, effort: float, closure_rad: float) -> None:
        """The decoded grip effort of the tick just sent (its closure is in the command);
        also kept while the first attempt holds the object, as for the hold error."""
        self.efforts.append((self.t_s, float(effort), float(closure_rad)))
        a = self.operator.attempts[0]
        if not a.failed and a.phase(self.t_s) in ("lift", "transport"):
            self._hold_effort.append((float(effort), float(closure_rad)))

    def hold_effort(self) -> tuple[float, float]:
        """Mean decoded effort and closure added (rad) while the first attempt held the object
        (lift, transport); NaN without an effort model or a hold."""
        if not self._hold_effort:
            return float("nan"), float("nan")
        e, c = np.mean(self._hold_effort, axis=0)
        return float(e), float(c)

    def send(self, t_ns: int, joint_names: Sequence[str], positions_rad: np.ndarray,
             T_world_hand: np.ndarray | None) -> None:
        q = np.asarray(positions_rad, float)
        finite = bool(np.all(np.isfinite(q)))
        check_command(joint_names, q, T_world_hand)
        excess = np.maximum(self.lower - q, q - self.upper).max()
        self.check = self.check.add(finite, float(excess))
        scene = self.scene
        scene.set_joint_targets(tuple(joint_names), q)
        if T_world_hand is not None:
            T = np.asarray(T_world_hand)
            mujoco.mju_mat2Quat(self._quat, np.ascontiguousarray(T[:3, :3]).ravel())
            scene.set_wrist(T[:3, 3], self._quat)
        if self.start_ns is None:
            self.start_ns = int(t_ns)
        if self._last_ns is not None:
            dt = max(0, int(t_ns) - self._last_ns) / 1e9
            steps = int(round(dt / scene.model.opt.timestep))
            if steps:
                scene.step(steps)
        self._last_ns = int(t_ns)
        self.t_s = (int(t_ns) - self.start_ns) / 1e9 - LEAD_IN_S
        self._observe()
        self._hold_error(q)
        self._phase_error(q)
        if self.on_tick is not None:
            self.on_tick(scene, self.t_s)

    def _hold_error(self, q: np.ndarray) -> None:
        """Decoded command vs the plan while the first attempt holds the object (lift,
        transport): mean |error| over the hand, and the signed error along the closing
        direction of the grasping joints (negative: the hand is commanded less closed)."""
        a = self.operator.attempts[0]
        if a.failed or a.phase(self.t_s) not in ("lift", "transport"):
            return
        script = a.script
        plan = script.oracle_fingers(self.t_s - a.t0_s)
        closing = script.closed_rad - script.open_rad
        moving = np.abs(closing) > 0.1
        self.hold_abs_rad.append(float(np.mean(np.abs(q - plan))))
        if self.hold_sum_rad is None:
            self.hold_sum_rad, self.hold_plan_sum_rad = np.zeros_like(q), np.zeros_like(q)
        self.hold_sum_rad += q
        self.hold_plan_sum_rad += plan
        self.hold_closing_rad.append(float(np.mean(((q - plan) * np.sign(closing))[moving])))

    def _phase_error(self, q: np.ndarray) -> None:
        """Decoded command vs the current step's plan, per phase of every step (long-horizon
        tasks: where along the task the decoding error lies), as `_hold_error` measures it."""
        a = self.operator._attempt_at(self.t_s)
        if self.t_s < a.t0_s:
            return  # opening before a retry: no plan to compare with
        script = a.script
        plan = script.oracle_fingers(float(a.script_time(self.t_s)))
        closing = script.closed_rad - script.open_rad
        moving = np.abs(closing) > 0.1
        cell = self.phase_error.setdefault(a.phase(self.t_s), [0, 0.0, 0.0])
        cell[0] += 1
        cell[1] += float(np.mean(np.abs(q - plan)))
        if moving.any():  # an open-hand step (the push) has no closing direction
            cell[2] += float(np.mean(((q - plan) * np.sign(closing))[moving]))

    def phase_errors(self) -> dict[str, PhaseError]:
        """phase → mean |command − plan| and mean signed closing error (rad), ticks (the
        closing error is 0 for open-hand steps)."""
        return {ph: PhaseError(int(n), a / n, c / n) for ph, (n, a, c) in self.phase_error.items()}

    def _observe(self) -> None:
        scene, op = self.scene, self.operator
        obj = scene.object_position()
        wrist = scene.data.body("wrist")
        in_wrist = in_wrist_frame(wrist, obj)
        body = scene.object_body_names[0]
        yaw = yaw_of(scene.data.body(body).xquat)
        touching = scene.hand_touches_object()
        hand_seen = op.looks_at_hand(self.t_s)  # the hand's pose, measured only when looked at
        op.see(Observation(self.t_s, touching, obj, in_wrist, yaw, wrist.xpos.copy(),
                           scene.hand_lowest_points_m() if hand_seen else None,
                           scene.hand_parts_touching() if hand_seen else None))
        self.judge.observe(self.t_s, scene, obj, lambda: touching)
        for k, judge in self._grasp_judges().items():
            a = op.attempts[k]
            if self.t_s >= a.t0_s:
                judge.observe(self.t_s, obj, in_wrist, carried=not a.failed)
        kind = op.watch(self.t_s)
        if kind is not None:  # logged at the time it acts (one visuomotor delay after seen)
            self.reactions.append((op.events[-1][0], kind))

    def _grasp_judges(self) -> dict[int, GraspJudge]:
        """A grasp judge per grasp attempt of the operator so far (not the packaging push, nor
        the wiping strokes), made when the attempt first appears."""
        for k, a in enumerate(self.operator.attempts):
            if k not in self._grasps and "transport" in a.script.phase_names:
                self._grasps[k] = grasp_judge(a.script, a.t0_s)
                self.judge.attempts.append(self._grasps[k])
        return self._grasps

    def grasp_judges(self) -> list[GraspJudge]:
        """The grasp attempts' judges, in order."""
        return list(self._grasp_judges().values())

    def verdict(self) -> GraspVerdict:
        """The grasp-and-place verdict on the scene as it is now (the trial's end)."""
        self._grasp_judges()  # an attempt begun after the last tick is judged too (a miss)
        return self.judge.verdict(self.scene.object_position())

    def close(self) -> None:
        pass

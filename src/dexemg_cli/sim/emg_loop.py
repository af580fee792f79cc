"""EMG in the loop: one grasp-and-place trial driven through the real teleop engine.

The chain per trial, all on one simulated clock:

  operator intent (human finger posture, grip force, wrist path; `sim.reaction`)
    → the synthetic physiology of a given user and armband donning (`synth.SynthEngine`, the
      code behind `dexemg record --source synthetic`) → 8-channel EMG at 500 Hz, streamed in
      20 ms packets as simulated time passes
    → the teleop loop `dexemg teleop` builds (`teleop.runner.build_loop`: streaming predictor,
      input guards, safety layer with limits, velocity/acceleration bounds, self-collision
      projection and watchdog, wrist calibration) at 50 Hz
    → `TrialOutput`, the trial's MuJoCo scene as the robot output, which the operator watches.

The operator's wrist reaches the loop as tracker samples in a tracker world of its own; the
loop calibrates on the first sample (the hand's start pose is its home), so the wrist mapping
is exercised too. The hand lags the EMG by the user's electromechanical delay, so the wrist
the tracker reports is the intended one delayed by it, as for a real arm.

What is the loop's own: the clock, the EMG and tracker sources, the operator's reactions and
the stages of a long-horizon trial. Every verdict comes from the judges the scripted drivers
use (`sim.judges`, `tasks.PackagingJudge`, `tasks.SweepJudge`), and each loop row is a
benchmark `Controller` (`LoopControl`) beside the oracle.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.devices.base import Chunk, StreamKind
from dexemg_cli.devices.synthetic import SyntheticSource
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HumanHand
from dexemg_cli.hands.spec import vec3
from dexemg_cli.sim import bench
from dexemg_cli.sim.controllers import GraspRun, TaskRun
from dexemg_cli.sim.judges import (
    GraspJudge,
    GraspPlaceJudge,
    GraspVerdict,
    grasp_judge,
    in_wrist_frame,
)
from dexemg_cli.sim.reaction import (
    Observation,
    ReactionConfig,
    ReactiveOperator,
    yaw_of,
)
from dexemg_cli.sim.scene import Scene
from dexemg_cli.sim.script import hand_kinematics, plan_trial
from dexemg_cli.sim.stats import compare, reference_pairs, wilson_interval
from dexemg_cli.synth.generate import SyntheticStream
from dexemg_cli.teleop.robot_output import check_command

if TYPE_CHECKING:
    from dexemg_cli.sim.tasks import TaskResult
    from dexemg_cli.teleop.loop import TeleopSummary

AHEAD_S = SyntheticStream.AHEAD_S  # physiology generated this far ahead of the clock
# How far past the clock the physiology may already have used the intent: a block of AHEAD_S
# begins at most at the clock, and its derivatives look two samples (4 ms at 500 Hz) further.
EMG_LEAD_S = AHEAD_S + 0.01
WRIST_RATE_HZ = 100.0
LEAD_IN_S = 1.0  # decoder warm-up with the hand open above the table before the trial starts
SETTLE_S = 0.3  # after the operator is done, before the final state is judged
# The tracker world: a rigid transform away from the robot world (the loop calibrates it out).
_T_TRACKER_WORLD = np.array([[0.0, -1.0, 0.0, 1.2], [1.0, 0.0, 0.0, -0.4],
                             [0.0, 0.0, 1.0, 0.1], [0.0, 0.0, 0.0, 1.0]])
_Q_TRACKER_WORLD = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # wxyz of its rotation


@dataclass(frozen=True)
class EmgUser:
    """Whose arm the EMG comes from: default the benchmark preset's held-out user 3, session 0
    (a person and a donning the model was never trained on).

    Each trial draws its own donning (longitudinal shift, electrode gains) and noise (floor,
    mains, motion artefacts, pops, drift) from a seed of the session's seed and the trial's
    identity (`trial_seed`), so trials of one cell are independent draws while the same trial
    gets the same EMG every time, whichever control drives it. The person (anatomy,
    physiology) and the session's armband rotation stay those of `user` / `session`."""

    user: int = 3
    session: int = 0
    seed: int | None = None

    def base_seed(self) -> int:
        return 1000 * self.user + self.session if self.seed is None else self.seed

    def synth_config(self, duration_s: float, trial: tuple[int, ...] | None = None):
        """The synthetic config of one trial (`trial`: its identity, see `trial_seed`); None:
        the session's own draw, the same for every trial."""
        from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig

        rotation = next((s.armband_rotation_deg for s in BENCHMARK_PRESET.sessions
                         if s.user == self.user and s.session == self.session), None)
        seed = self.seed if trial is None else trial_seed(self.base_seed(), trial)
        return SynthConfig(user=self.user, session=self.session, duration_s=duration_s,
                           armband_rotation_deg=rotation, seed=seed)


def trial_seed(base_seed: int, trial: tuple[int, ...]) -> int:
    """A 32-bit seed of the session's seed and a trial's identity (integers, e.g. condition,
    category and trial index): deterministic, and unrelated between neighbouring trials."""
    state = np.random.SeedSequence([int(base_seed), 0x7E1A1, *map(int, trial)])
    return int(state.generate_state(1, np.uint32)[0])


def grasp_trial_key(setup: bench.TrialSetup) -> tuple[int, int, int]:
    """A grasp-benchmark trial's identity for its EMG draw: condition, category, index (the
    control is not part of it, so every control sees the same EMG on the same trial)."""
    from dexemg_cli.sim.objects import CATEGORIES

    return (bench.CONDITIONS.index(setup.condition), CATEGORIES.index(setup.category),
            setup.trial)


def intent_emg_source(config, operator: ReactiveOperator, clock) -> SyntheticSource:
    """EMG of the operator's current intent: `record --source synthetic`'s source, paced by the
    loop's clock, following the operator instead of the recording protocol.

    The physiology runs `AHEAD_S` at a time (its per-call cost dominates at 20 ms), so the
    intent up to `EMG_LEAD_S` past the clock may already be EMG. The operator therefore decides
    as soon as it sees the scene and schedules the change one visuomotor delay after what it
    saw (`ReactiveOperator.action_time`); with the delay longer than `EMG_LEAD_S`, seen → EMG
    is exactly the delay."""
    return SyntheticSource("emg", config, clock, name=f"synthetic:user={config.user},"
                           f"session={config.session}", motion=operator)


class OperatorWristSource:
    """The operator's wrist as a tracker (position, quaternion xyzw) in its own world."""

    kind: StreamKind = "wrist"
    name = "operator-wrist"

    def __init__(self, operator: ReactiveOperator, clock,
                 delay_s: Callable[[], float]) -> None:
        self.operator = operator
        self.clock = clock
        self.delay_s = delay_s  # callable: the EMG source's electromechanical delay
        self._start_ns = 0
        self._next = 0
        self._seq = 0

    full_scale_uV = None
    dropped_samples = 0
    skeleton_name = ""
    offsets = ()
    exhausted = False

    def info(self) -> dict:
        return {"source": "synthetic-operator-wrist"}

    def start(self) -> None:
        self._start_ns = int(self.clock.now_ns())
        self._next = 0

    def pose_at(self, t_s: float) -> np.ndarray:
        """Tracker sample (7,): position, quaternion xyzw, for loop time t_s (s since start)."""
        trial_t = t_s - self.operator.lead_in_s - self.delay_s()
        position, quat_wxyz = self.operator.wrist(max(0.0, trial_t))
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, _Q_TRACKER_WORLD, np.asarray(quat_wxyz, float))
        tracker_m = _T_TRACKER_WORLD[:3, :3] @ position + _T_TRACKER_WORLD[:3, 3]
        return np.concatenate([tracker_m, quat[1:], quat[:1]])

    def read(self, timeout_s: float) -> list[Chunk]:
        """The newest tracker sample the clock has passed (the loop uses only the newest)."""
        now_s = (int(self.clock.now_ns()) - self._start_ns) / 1e9
        last = int(np.floor(now_s * WRIST_RATE_HZ + 1e-9))
        if last < self._next:
            return []
        self._next = last + 1
        t_s = last / WRIST_RATE_HZ
        t_ns = np.array([self._start_ns + round(t_s * 1e9)], np.int64)
        chunk = Chunk("wrist", t_ns, self.pose_at(t_s)[None], WRIST_RATE_HZ, self._seq)
        self._seq += 1
        return [chunk]

    def stop(self) -> None:
        pass


@dataclass(frozen=True)
class CommandCheck:
    """Every command the simulator received, checked against the robot's limits."""

    commands: int = 0
    nonfinite: int = 0
    max_limit_excess_rad: float = 0.0  # largest excursion beyond a joint limit (0 = none)

    def add(self, finite: bool, excess_rad: float) -> CommandCheck:
        """The check with one more command (`excess_rad`: its largest excursion)."""
        return CommandCheck(self.commands + 1, self.nonfinite + (not finite),
                            max(self.max_limit_excess_rad, excess_rad))


@dataclass(frozen=True)
class EmgDraw:
    """Whose EMG a loop trial decoded: the user, session, the trial's own seed and the
    session's armband rotation (deg)."""

    user: int
    session: int
    seed: int
    armband_rotation_deg: float | None


@dataclass(frozen=True)
class PhaseError:
    """Decoded command vs plan over one phase: mean |error| and mean signed closing error."""

    ticks: int
    abs_rad: float
    closing_rad: float


@dataclass(frozen=True)
class SweepReport:
    """How a wiping pick's sweep ended: its coverage (None: it never ended) and, when the
    sponge was lost, when (trial time s), how (slip, let go, released), in which stroke and
    phase, how far it had drifted (mm) and how long after it had crept `slip_m` (s)."""

    coverage: float | None = None
    lost_s: float | None = None
    lost_how: str | None = None
    lost_in: str | None = None
    drift_mm: float | None = None
    creep_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        lost = ({} if self.lost_how is None else
                {"lost_s": self.lost_s, "lost_how": self.lost_how, "lost_in": self.lost_in,
                 "drift_mm": self.drift_mm, "creep_s": self.creep_s})
        return {**({} if self.coverage is None else {"coverage": self.coverage}), **lost}


@dataclass(frozen=True)
class PickReport:
    """One grasp attempt of a long-horizon loop trial: grasped, dropped (packaging; None for
    wiping, whose loss is in `sweep`), and for wiping how its sweep ended (None: no sweep)."""

    grasped: bool
    dropped: bool | None = None
    sweep: SweepReport | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"grasped": self.grasped,
                **({} if self.dropped is None else {"dropped": self.dropped}),
                **({} if self.sweep is None else self.sweep.as_dict())}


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
        plan = script.oracle_fingers(self.t_s - a.t0_s)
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
        in_wrist = in_wrist_frame(scene.data.body("wrist"), obj)
        body = scene.object_body_names[0]
        yaw = yaw_of(scene.data.body(body).xquat)
        touching = scene.hand_touches_object()
        op.see(Observation(self.t_s, touching, obj, in_wrist, yaw))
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


@dataclass(frozen=True)
class LoopTrialResult:
    """One closed- or open-loop EMG trial: the benchmark's result plus what the loop did."""

    result: bench.TrialResult
    attempts_used: int
    one_shot_success: bool
    one_shot_grasped: bool
    one_shot_dropped: bool
    reactions: tuple[tuple[float, str], ...]  # (trial time s it acts, kind)
    teleop: TeleopSummary  # what the teleop loop did (ticks, timing, safety counters)
    commands: CommandCheck
    emg_user: EmgDraw
    hold_error_rad: float  # mean |command − plan| while the first attempt holds (nan: never)
    hold_closing_error_rad: float  # signed, along the grasp's closing direction
    cpu_time_s: float = float("nan")  # this process's CPU time for the trial (all threads)
    # mean command and plan (joint order of the scene) over the first attempt's hold (() never)
    hold_posture_rad: tuple[float, ...] = ()
    hold_plan_rad: tuple[float, ...] = ()
    # mean decoded grip effort and closure it added over the first attempt's lift and
    # transport (nan: no effort output, or no hold)
    hold_effort: float = float("nan")
    hold_effort_closure_rad: float = float("nan")

    def as_dict(self) -> dict:
        return {**asdict(self.result), "attempts_used": self.attempts_used,
                "one_shot_success": self.one_shot_success,
                "one_shot_grasped": self.one_shot_grasped,
                "one_shot_dropped": self.one_shot_dropped,
                "reactions": [list(r) for r in self.reactions],
                "teleop": self.teleop.as_dict(), "commands": asdict(self.commands),
                "emg_user": asdict(self.emg_user),
                "hold_error_rad": self.hold_error_rad,
                "hold_closing_error_rad": self.hold_closing_error_rad,
                "hold_posture_rad": list(self.hold_posture_rad),
                "hold_plan_rad": list(self.hold_plan_rad),
                "hold_effort": self.hold_effort,
                "hold_effort_closure_rad": self.hold_effort_closure_rad,
                "cpu_time_s": self.cpu_time_s}


@dataclass(frozen=True)
class LoopTaskResult:
    """One long-horizon trial through the loop: the task's result (judged as the oracle's) and
    what happened on the way: the operator's reactions, each pick's fate, decoding error per
    phase, the teleop statistics and the check of every command the simulator received."""

    result: TaskResult
    teleop: TeleopSummary
    commands: CommandCheck
    reactions: tuple[tuple[float, str, str], ...]  # (trial time s, kind, phase it was seen in)
    picks: tuple[PickReport, ...]  # per grasp attempt
    phase_error: dict[str, PhaseError]  # per phase (decoded command vs plan)

    def as_dict(self) -> dict:
        return {**asdict(self.result), "teleop": self.teleop.as_dict(),
                "commands": asdict(self.commands),
                "reactions": [list(r) for r in self.reactions],
                "picks": [p.as_dict() for p in self.picks],
                "phase_error": {ph: asdict(e) for ph, e in self.phase_error.items()}}


@dataclass
class LoopBench:
    """What stays the same across trials: the checkpoint, the EMG user, the reaction model."""

    model: Path | None = None  # the checkpoint of the EMG rows (None: the glove row only)
    user: EmgUser = field(default_factory=EmgUser)
    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    teleop_config: Any = None  # TeleopConfig; default the shipped defaults
    side: str = "right"
    episodes: Path | None = None  # save every trial here as an episode file (sim.episode)
    hand: str = "wave22"  # the simulated hand: wave22 or an imported hand folder
    # also run emg-closed+effort: the closed loop with the decoded grip effort mapped onto the
    # command (`teleop.effort`); emg-open and emg-closed always run with the mapping off
    effort: bool = False
    latch: bool = False  # the grasp table's EMG rows with the grasp latch (`emg-closed+latch`)


def drive(scene: Scene, operator: ReactiveOperator, spec: LoopBench, synth, on_tick: Any = None,
          done: Callable[[TrialOutput], bool] | None = None, glove: bool = False,
          log: Path | None = None, target_xy_m: tuple[float, float] | None = None):
    """Run the teleop loop `dexemg teleop` builds on `scene` until the operator is done (or
    `done(output)`); returns (TeleopSummary, TrialOutput). The hand starts at the first
    attempt's start pose, which is also the wrist calibration's home. glove: the operator's
    glove and the retargeter feed the loop instead of EMG and the checkpoint (`sim.glove`).
    target_xy_m: a grasp-and-place trial's target, judged by `TrialOutput.judge`."""
    from dexemg_cli.teleop.config import TeleopConfig, WristConfig
    from dexemg_cli.teleop.runner import TeleopOptions, build_loop

    position, quat_wxyz = operator.attempts[0].script.wrist(0.0)
    cfg = spec.teleop_config or TeleopConfig()
    home = WristConfig(home_xyz_m=vec3(position),
                       home_xyzw=(float(quat_wxyz[1]), float(quat_wxyz[2]),
                                  float(quat_wxyz[3]), float(quat_wxyz[0])))
    cfg = replace(cfg, wrist=home)
    clock = SimulatedClock()
    output_box: list[TrialOutput] = []

    def open_robot(joint_names, rate_hz):
        from dexemg_cli.hands.robot import load_robot

        robot = load_robot(spec.hand, spec.side)
        index = {n: i for i, n in enumerate(robot.joint_names)}
        order = [index[n] for n in joint_names]
        out = TrialOutput(scene, operator, robot.lower_rad[order], robot.upper_rad[order],
                          on_tick, target_xy_m)
        output_box.append(out)
        return out

    if glove:
        from dexemg_cli.sim.glove import build_glove_loop

        assert scene.hand is not None  # a built trial scene carries its hand

        loop = build_glove_loop(spec.hand, spec.side, operator, operator.hand, clock,
                                lambda names: open_robot(names, cfg.loop.rate_hz),
                                OperatorWristSource(operator, clock, lambda: 0.0), cfg,
                                scene.hand.retarget_config)
        return _run(loop, output_box[0], operator, done)
    assert spec.model is not None  # the EMG rows run a checkpoint
    emg = intent_emg_source(synth, operator, clock)
    wrist = OperatorWristSource(operator, clock, lambda: emg.delay_s)
    opts = TeleopOptions(model=spec.model, emg=emg.name, robot="sim", hand=spec.hand,
                         calibrate_wrist=True, config=cfg, log=log)
    loop = build_loop(opts, clock=clock, open_robot=open_robot, emg_source=emg,
                      wrist_source=wrist)
    return _run(loop, output_box[0], operator, done)


def _run(loop, out: TrialOutput, operator: ReactiveOperator,
         done: Callable[[TrialOutput], bool] | None):
    """Run `loop` until `done(out)` or the operator is done and the scene settled."""

    def stop() -> bool:
        if done is not None and done(out):
            return True
        return out.t_s >= operator.end_s + SETTLE_S

    return loop.run(stop=stop), out


def run_loop_trial(setup: bench.TrialSetup, spec: LoopBench, controller: str = "emg-closed",
                   on_tick: Any = None,
                   until_s: float | None = None, log: Path | None = None) -> LoopTrialResult:
    """One trial of the loop control `controller` (its meaning applied to `spec` here, as in the
    tables: `control_spec`): emg-open never reacts, emg-closed and the glove do.

    on_tick(scene, t_s): called after every command's physics (renders, live views).
    until_s: stop at this trial time (a short render); the result then judges an unfinished
    trial, so only the teleop statistics and the commands mean anything.
    log: also write the teleop loop's log of the trial there (`teleop --log`)."""
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    spec = control_spec(spec, controller)
    scene = bench.build_trial_scene(setup, spec.side, spec.hand)
    script = bench.script_for(setup, scene)
    kin = hand_kinematics(scene.hand)

    def replan(object_xy, yaw, start_m):
        return plan_trial(setup.obj, object_xy, yaw, setup.target_xy_m, scene.joint_names,
                          spec.side, tuple(start_m), kin, np.asarray(setup.approach_error_m))

    glove = controller == GLOVE
    synth, operator = _operator(scene, script, setup.obj, replan, spec, spec.reaction,
                                0.0 if glove else EMG_LEAD_S, grasp_trial_key(setup))
    done = None if until_s is None else (lambda o: o.t_s >= until_s)
    summary, out = drive(scene, operator, spec, synth, on_tick, done, glove=glove, log=log,
                         target_xy_m=setup.target_xy_m)
    verdict = out.verdict()
    return LoopTrialResult(
        result=bench.trial_result(setup, controller, verdict, float(scene.data.time),
                                  time.perf_counter() - wall0),
        attempts_used=verdict.attempts,
        one_shot_success=verdict.one_shot_success,
        one_shot_grasped=verdict.one_shot_grasped,
        one_shot_dropped=verdict.one_shot_dropped,
        reactions=tuple(out.reactions),
        teleop=summary,
        commands=out.check,
        emg_user=EmgDraw(synth.user, synth.session, synth.effective_seed,
                         synth.armband_rotation_deg),
        hold_error_rad=float(np.mean(out.hold_abs_rad)) if out.hold_abs_rad else float("nan"),
        hold_closing_error_rad=(float(np.mean(out.hold_closing_rad)) if out.hold_closing_rad
                                else float("nan")),
        cpu_time_s=time.process_time() - cpu0,
        **_hold_postures(out),
        **dict(zip(("hold_effort", "hold_effort_closure_rad"), out.hold_effort(), strict=True)),
    )


def _hold_postures(out: TrialOutput) -> dict:
    ticks = len(out.hold_abs_rad)
    if not ticks or out.hold_sum_rad is None or out.hold_plan_sum_rad is None:
        return {}
    return {"hold_posture_rad": tuple(float(v) for v in out.hold_sum_rad / ticks),
            "hold_plan_rad": tuple(float(v) for v in out.hold_plan_sum_rad / ticks)}


def loop_discrimination(results: Sequence[LoopTrialResult]) -> dict:
    """control → condition → grasp discrimination (`evaluate.metrics.posture_discrimination`)
    of the commanded hold postures per category (mean over its trials' first-attempt holds)
    against the planned ones: how much of the plans' difference between two grasps the
    decoded commands keep."""
    from dexemg_cli.evaluate.metrics import posture_discrimination

    groups: dict = {}
    for r in results:
        if not r.hold_posture_rad:
            continue
        t = r.result
        cell = groups.setdefault(t.controller, {}).setdefault(t.condition, {}).setdefault(
            t.category, ([], []))
        cell[0].append(r.hold_posture_rad)
        cell[1].append(r.hold_plan_rad)
    return {control: {cond: posture_discrimination(
                {c: np.mean(d, axis=0) for c, (d, _) in cats.items()},
                {c: np.mean(pl, axis=0) for c, (_, pl) in cats.items()})
                for cond, cats in conds.items()}
            for control, conds in groups.items()}


CONTROLS = ("emg-open", "emg-closed")
EFFORT = "+effort"  # emg-closed named with this suffix maps the decoded effort (`--effort`)
EFFORT_CONTROL = "emg-closed" + EFFORT
LATCH = "+latch"  # an EMG control named with this suffix runs with the teleop grasp latch on
GLOVE = "glove"  # the operator's glove through the loop (`sim.glove`): the EMG rows' ceiling


def parse_control(control: str) -> tuple[str, bool, bool]:
    """(base control, effort mapped, latch on) of a loop control name: a base of CONTROLS or
    GLOVE, then optionally `EFFORT` (emg-closed only), then optionally `LATCH` (EMG only)."""
    latch = control.endswith(LATCH)
    name = control.removesuffix(LATCH)
    effort = name.endswith(EFFORT)
    return name.removesuffix(EFFORT), effort, latch


def _known_control(control: str) -> bool:
    base, effort, latch = parse_control(control)
    if base == GLOVE:
        return not (effort or latch)
    return base in CONTROLS and (not effort or base == "emg-closed")


def check_model(spec: LoopBench) -> None:
    """Refuse, before any trial is simulated, a checkpoint the loop cannot run: missing,
    damaged, trained on another hand's joints, or for the other side than `spec.side`."""
    from dexemg_cli.hands.robot import load_robot, require_same_joints
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.teleop.runner import robot_side

    assert spec.model is not None  # the EMG rows run a checkpoint
    ckpt = load_checkpoint(spec.model)
    side = robot_side(ckpt.joint_names)
    if side != spec.side:
        raise DexemgError(f"checkpoint {spec.model} drives the {side} hand; the simulated "
                          f"trials use the {spec.side} hand")
    require_same_joints(ckpt.joint_names, load_robot(spec.hand, side),
                        f"checkpoint {spec.model}")


def _check_controls(controls: Sequence[str], spec: LoopBench) -> None:
    unknown = [c for c in controls if not _known_control(c)]
    if unknown:
        raise DexemgError(f"unknown loop control {unknown[0]!r}; use {GLOVE}, "
                          f"{', '.join(CONTROLS)}, {EFFORT_CONTROL} (each EMG one optionally "
                          f"with {LATCH})")
    if spec.model is None and any(c != GLOVE for c in controls):
        raise DexemgError("the EMG controls need a checkpoint (--model); without one only the "
                          "glove row runs")


@dataclass(frozen=True)
class LoopControl:
    """One loop control as a benchmark `Controller` (`sim.controllers`): `control` (the glove,
    emg-open, emg-closed, with `EFFORT` / `LATCH`; `parse_control`) runs each trial through the
    real teleop loop on `spec`, with the operator in it, and is judged by the same judges as
    the scripted controllers. Its row in the tables is named after the control."""

    spec: LoopBench
    control: str

    def __post_init__(self) -> None:
        _check_controls((self.control,), self.spec)

    def _row(self, name: str) -> None:
        if name != self.control:
            raise DexemgError(f"the loop control {self.control!r} runs as the row "
                              f"{self.control!r}, not {name!r}")

    def grasp_trial(self, name: str, setup: bench.TrialSetup,
                    config: bench.BenchConfig) -> GraspRun:
        self._row(name)
        if self.spec.episodes is not None and self.control != GLOVE:  # the glove row is no
            from dexemg_cli.sim.episode import record_trial  # EMG episode

            run = record_trial(setup, control_spec(self.spec, self.control), self.control,
                               self.spec.episodes)
        else:
            run = run_loop_trial(setup, self.spec, self.control)
        return GraspRun(run.result, run)

    def task_trial(self, name: str, task: str, trial: int, seed: int) -> TaskRun:
        self._row(name)
        if task not in LONG_HORIZON:
            raise DexemgError(f"no EMG loop for task {task!r}; choose {', '.join(LONG_HORIZON)}")
        if self.control == GLOVE:
            raise DexemgError("the glove row runs on the grasp table only")
        run = LONG_HORIZON[task](trial, self.spec, self.control, seed)
        return TaskRun(run.result, run)

    def describe(self) -> dict[str, Any]:
        return {}  # the loop rows are reported together (`grasp_loop_report`)


def loop_controllers(spec: LoopBench, controls: Sequence[str]) -> dict[str, LoopControl]:
    """The loop controls `controls` on `spec`, named as their rows."""
    _check_controls(controls, spec)
    return {c: LoopControl(spec, c) for c in controls}


def run_loop_benchmark(config: bench.BenchConfig, spec: LoopBench,
                       controls: Sequence[str] = CONTROLS,
                       progress: Any = None, jobs: int = 1) -> list[LoopTrialResult]:
    """Every (control, condition, category, trial) of `config` through the teleop loop
    (`bench.run_benchmark` with the `LoopControl`s): what the loop did in each.

    emg-open: the operator executes the plan and never reacts (and so never retries);
    emg-closed: the operator of `spec.reaction`. Same trial setups as the oracle's. `jobs`
    worker processes run trials side by side (each trial is deterministic on its own simulated
    clock, so the results do not depend on it; the loop uses one torch thread per process).
    """
    if jobs < 1:
        raise DexemgError("jobs must be at least 1")
    controllers = loop_controllers(spec, controls)
    return bench.run_benchmark(config, controllers, progress, jobs).loop_trials


def _loop_controls(controllers: Mapping[str, Any]) -> dict[str, LoopControl]:
    return {n: c for n, c in controllers.items() if isinstance(c, LoopControl)}


def grasp_loop_report(result: bench.BenchResult,
                      controllers: Mapping[str, Any]) -> dict[str, Any] | None:
    """The grasp report's `loop` section: the loop rows' one-shot and with-retry table, their
    comparisons, grasp discrimination, safety summary and every trial; None without a loop
    control among `controllers`."""
    loops = _loop_controls(controllers)
    if not loops:
        return None
    rows = result.loop_trials
    model = next(iter(loops.values())).spec.model
    table = loop_table(rows)
    return {"model": None if model is None else str(model), "controls": list(loops),
            "summary": loop_summary(rows), "table": table,
            "comparisons": loop_comparisons(table),
            "grasp_discrimination": loop_discrimination(rows),
            "trials": [r.as_dict() for r in rows]}


def emg_controls(spec: LoopBench) -> tuple[str, ...]:
    """The EMG rows `spec` runs: emg-open, emg-closed, and emg-closed+effort with `effort`;
    each named with `LATCH` (the grasp latch on) when `spec.latch`."""
    rows = CONTROLS + ((EFFORT_CONTROL,) if spec.effort else ())
    return tuple(c + LATCH for c in rows) if spec.latch else rows


def control_spec(spec: LoopBench, control: str) -> LoopBench:
    """`spec` for one loop control: emg-closed(+effort) and the glove react (`spec.reaction`),
    emg-open never does; only emg-closed+effort maps the decoded effort onto the command, and a
    control named with `LATCH` runs with the grasp latch on (`teleop.latch`)."""
    from dexemg_cli.teleop.config import TeleopConfig

    base, effort, latch = parse_control(control)
    cfg = spec.teleop_config or TeleopConfig()
    cfg = replace(cfg, effort=replace(cfg.effort, enabled=effort))
    if latch:
        cfg = replace(cfg, latch=replace(cfg.latch, enabled=True))
    reacts = base in ("emg-closed", GLOVE)
    return replace(spec, reaction=replace(spec.reaction, enabled=reacts), teleop_config=cfg)


def loop_table(results: Sequence[LoopTrialResult]) -> dict:
    """control → condition → (category | "overall") → one-shot and with-retry SR, DR, attempts.

    One-shot: the first attempt alone (success needs it to succeed without a retry); with
    retry: the trial's final attempt. DR = drops / grasps of the same attempt.
    """
    table: dict = {}
    for r in results:
        t = r.result
        for cat in (t.category, "overall"):
            cell = table.setdefault(t.controller, {}).setdefault(t.condition, {}).setdefault(
                cat, {"trials": 0, "one_shot_successes": 0, "successes": 0, "one_shot_grasps": 0,
                      "one_shot_drops": 0, "grasps": 0, "drops": 0, "attempts": 0,
                      "corrections": 0, "crushes": 0})
            cell["trials"] += 1
            cell["one_shot_successes"] += r.one_shot_success
            cell["successes"] += t.success
            cell["one_shot_grasps"] += r.one_shot_grasped
            cell["one_shot_drops"] += r.one_shot_dropped
            cell["grasps"] += t.grasped
            cell["drops"] += t.dropped
            cell["crushes"] += t.crushed
            cell["attempts"] += r.attempts_used
            cell["corrections"] += sum(k in ("squeeze", "tighten") for _, k in r.reactions)
            if np.isfinite(r.hold_error_rad):
                cell.setdefault("hold_error_rad", []).append(r.hold_error_rad)
                cell.setdefault("hold_closing_error_rad", []).append(r.hold_closing_error_rad)
    for conds in table.values():
        for cells in conds.values():
            for c in cells.values():
                n = c["trials"]
                c["one_shot_sr"] = c["one_shot_successes"] / n
                c["sr"] = c["successes"] / n
                c["one_shot_dr"] = c["one_shot_drops"] / max(c["one_shot_grasps"], 1)
                c["dr"] = c["drops"] / max(c["grasps"], 1)
                c["attempts_mean"] = c["attempts"] / n
                c["one_shot_sr_ci95"] = list(wilson_interval(c["one_shot_successes"], n))
                c["sr_ci95"] = list(wilson_interval(c["successes"], n))
                c["dr_ci95"] = list(wilson_interval(c["drops"], c["grasps"]))
                c["crush_rate"] = c["crushes"] / n
                c["crush_ci95"] = list(wilson_interval(c["crushes"], n))
                for key in ("hold_error_rad", "hold_closing_error_rad"):
                    values = c.pop(key, [])
                    c[key] = float(np.mean(values)) if values else None
    return table


def _operator(scene, script, obj, plan, spec: LoopBench, reaction: ReactionConfig,
              lookahead_s: float = EMG_LEAD_S, trial: tuple[int, ...] | None = None):
    """The hand placed at the script's start and the trial's operator: the EMG user's
    physiology and human hand, reacting as `reaction` says. lookahead_s: how far ahead of
    the clock the input is used (the EMG's `EMG_LEAD_S`; 0 for the glove). trial: the
    trial's identity, which seeds its EMG draw (`EmgUser`)."""
    bench.place_hand(scene, script)
    synth = spec.user.synth_config(duration_s=3600.0, trial=trial)
    hand = HumanHand.for_user(synth.user, spec.side, synth.population_seed)
    operator = ReactiveOperator(script, obj, scene.joint_names, hand, plan, reaction,
                                lead_in_s=LEAD_IN_S, emg_lookahead_s=lookahead_s)
    return synth, operator


_TASK_KEYS = {"packaging": 101, "wiping": 102}  # trial identities apart from the grasp cells


def _long_horizon_operator(scene, script, obj, plan, spec: LoopBench, task: str, trial: int,
                           seed: int):
    """A long-horizon task's operator: one retry at most (as the oracle's tasks allow), with
    the EMG draw of (`task`, `seed`, `trial`)."""
    reaction = replace(spec.reaction, retries=min(spec.reaction.retries, 1))
    return _operator(scene, script, obj, plan, spec, reaction,
                     trial=(_TASK_KEYS[task], seed, trial))


def run_loop_packaging(trial: int, spec: LoopBench, controller: str = "emg-closed",
                       seed: int = 0) -> LoopTaskResult:
    """One packaging trial of the loop control `controller` (`control_spec`): pick the object,
    put it in the box (one re-grasp allowed, as for the oracle's task), then push the box with
    the open hand.

    The scene, object, placement and approach error are those of `tasks.run_packaging` for the
    same trial and seed, and so is the judge (`tasks.PackagingJudge`). Tightening and re-grasps
    come from the operator's watch (`ReactiveOperator.watch`), as in the grasp benchmark."""
    from dexemg_cli.sim import tasks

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
    synth, operator = _long_horizon_operator(scene, script, obj, plan, spec, "packaging",
                                              trial, seed)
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
                         done=lambda o: over[0] and o.t_s >= operator.end_s + SETTLE_S)
    picks = out.grasp_judges()
    result = _task_result("packaging", controller, trial, obj.name, picks[0].grasped,
                          judge.done(scene), len(picks), scene, wall0)
    return LoopTaskResult(result, summary, out.check, tuple(operator.events),
                          tuple(PickReport(bool(p.grasped), bool(p.dropped)) for p in picks),
                          out.phase_errors())


def _task_result(task: str, controller: str, trial: int, object_name: str, grasp: bool,
                 done: bool, attempts: int, scene: Scene, wall0: float, coverage: float = 0.0):
    """A long-horizon trial's `tasks.TaskResult` from its judged grasp and execution."""
    from dexemg_cli.sim.tasks import TaskResult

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
        from dexemg_cli.sim import tasks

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
    is `_LoopWiping`."""
    from dexemg_cli.sim import tasks
    from dexemg_cli.sim.script import PLACE_CLEARANCE_M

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
    synth, operator = _long_horizon_operator(scene, script, obj, plan, spec, "wiping",
                                              trial, seed)
    run = _LoopWiping(operator, spec.reaction.enabled, spec.reaction.slip_m)
    # the output exists once the loop is built; `done` runs before the first tick
    summary, out = drive(scene, operator, spec, synth, run.on_tick, done=run.done)
    judged = out.grasp_judges()
    picks = tuple(PickReport(bool(p.grasped), sweep=run.reports.get(k + 1))
                  for k, p in enumerate(judged))
    result = _task_result("wiping", controller, trial, obj.name, judged[0].grasped,
                          run.succeeded(), operator.grasps(), scene, wall0,
                          tasks.best_coverage(run.sweeps))
    return LoopTaskResult(result, summary, out.check, tuple(operator.events), picks,
                          out.phase_errors())


LONG_HORIZON = {"packaging": run_loop_packaging, "wiping": run_loop_wiping}


def run_loop_task(task: str, trials: int, spec: LoopBench, seed: int = 0,
                  progress: Any = None) -> dict:
    """A long-horizon task through the teleop loop for the EMG controls (emg-open: no
    reaction; emg-closed: `spec.reaction`; `emg_controls`), on the oracle's trials: the report
    section of `task_loop_report`."""
    from dexemg_cli.sim.tasks import run_task_trials

    if task not in LONG_HORIZON:
        raise DexemgError(f"no EMG loop for task {task!r}; choose {', '.join(LONG_HORIZON)}")
    controllers = loop_controllers(spec, emg_controls(spec))
    runs = run_task_trials(task, trials, controllers, seed, progress)
    report = task_loop_report([r.loop for r in runs if r.loop is not None], controllers)
    assert report is not None  # the controllers are loop controls
    return report


def task_loop_report(rows: Sequence[LoopTaskResult],
                     controllers: Mapping[str, Any]) -> dict[str, Any] | None:
    """A long-horizon report's `loop` section: Grasp / Execution / One-shot / With-retry counts,
    attempts and corrections per loop control, every trial with its teleop statistics; None
    without a loop control among `controllers`."""
    loops = _loop_controls(controllers)
    if not loops:
        return None
    table: dict = {}
    for control in loops:
        mine = [r for r in rows if r.result.controller == control]
        counts = {"trials": len(mine), "grasp": 0, "execution": 0, "one_shot": 0,
                  "with_retry": 0, "attempts": 0, "corrections": 0}
        for trial in mine:
            for key in ("grasp", "execution", "one_shot", "with_retry"):
                counts[key] += bool(getattr(trial.result, key))
            counts["attempts"] += trial.result.attempts
            counts["corrections"] += sum(kind in ("squeeze", "tighten")
                                         for _, kind, _ in trial.reactions)
        table[control] = counts
    sim_s = sum(r.result.sim_time_s for r in rows)
    wall_s = sum(r.result.wall_time_s for r in rows)
    model = next(iter(loops.values())).spec.model
    return {"model": str(model), "table": table,
            "x_realtime": sim_s / wall_s if wall_s else 0.0,
            "trials": [r.as_dict() for r in rows]}


def loop_comparisons(table: dict) -> list[dict]:
    """Each EMG row against the glove (its ceiling), and each row with the effort mapped
    against the same row without it (what the mapping changed; latched rows against latched
    ones), per condition and category, one-shot and with retry: Fisher's exact test on SR
    (`sim.stats`)."""
    out = []
    pairs = reference_pairs(list(table))
    for control in table:
        base, effort, latch = parse_control(control)
        without = base + (LATCH if latch else "")
        if effort and without in table:
            pairs.append((control, without))
    for a, b in pairs:
        for cond, cells in table[a].items():
            for cat, ca in cells.items():
                cb = table[b].get(cond, {}).get(cat)
                if cb is None:
                    continue
                for key, label in (("one_shot_successes", "one-shot"),
                                   ("successes", "with retry")):
                    c = compare(a, b, cond, cat, ca[key], ca["trials"], cb[key], cb["trials"])
                    out.append({**c.as_dict(), "attempt": label})
    return out


def loop_summary(rows: Sequence[LoopTrialResult]) -> str:
    """One line over the loop trials of a grasp table: ticks, safety counters, limits."""
    ticks = [r.teleop for r in rows]
    counters = [t.counters for t in ticks]
    return (f"{len(rows)} loop trials, {sum(t.ticks for t in ticks)} ticks, "
            f"{sum(t.missed_ticks for t in ticks)} missed, model update p99 max "
            f"{max(t.update_ms_p99 for t in ticks):.1f} ms, clamped "
            f"{sum(c.clamped for c in counters)}, collision-projected "
            f"{sum(c.collisions_rejected for c in counters)}, non-finite rejected "
            f"{sum(c.emg_nonfinite + c.predictions_rejected for c in counters)}, commands "
            f"out of limits {sum(r.commands.max_limit_excess_rad > 1e-9 for r in rows)}")

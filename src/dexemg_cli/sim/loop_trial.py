"""EMG in the loop: one grasp-and-place trial driven through the real teleop engine.

The chain per trial, all on one simulated clock:

  operator intent (human finger posture, grip force, wrist path; `sim.reaction`)
    → the synthetic physiology of a given user and armband donning (`synth.SynthEngine`, the
      code behind `dexemg record --source synthetic`) → 8-channel EMG at 500 Hz, streamed in
      20 ms packets as simulated time passes
    → the teleop loop `dexemg teleop` builds (`teleop.runner.build_loop`: streaming predictor,
      input guards, safety layer with limits, velocity/acceleration bounds, self-collision
      projection and watchdog, wrist calibration) at 50 Hz
    → `TrialOutput` (`sim.loop_output`), the trial's MuJoCo scene as the robot output, which
      the operator watches.

The operator's wrist reaches the loop as tracker samples in a tracker world of its own; the
loop calibrates on the first sample (the hand's start pose is its home), so the wrist mapping
is exercised too. The hand lags the EMG by the user's electromechanical delay, so the wrist
the tracker reports is the intended one delayed by it, as for a real arm.

What is the loop's own: the clock, the EMG and tracker sources, the operator's reactions and
the stages of a long-horizon trial (`sim.loop_tasks`). Every verdict comes from the judges the
scripted drivers use (`sim.judges`, `tasks.PackagingJudge`, `tasks.SweepJudge`), and each loop
row is a benchmark `Controller` (`sim.loop_control.LoopControl`) beside the oracle.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.devices.base import Chunk, StreamKind
from dexemg_cli.devices.synthetic import SyntheticSource
from dexemg_cli.hands.human import HumanHand
from dexemg_cli.hands.spec import vec3
from dexemg_cli.sim import bench
from dexemg_cli.sim.bench_types import CONDITIONS, TrialSetup
from dexemg_cli.sim.emg_draw import EmgDraw
from dexemg_cli.sim.loop_output import LEAD_IN_S, TrialOutput
from dexemg_cli.sim.loop_results import LoopTrialResult
from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
from dexemg_cli.sim.reaction import ReactionConfig, ReactiveOperator
from dexemg_cli.sim.scene import Scene
from dexemg_cli.sim.script import hand_kinematics, plan_trial
from dexemg_cli.synth.generate import SyntheticStream

AHEAD_S = SyntheticStream.AHEAD_S  # physiology generated this far ahead of the clock
# How far past the clock the physiology may already have used the intent: a block of AHEAD_S
# begins at most at the clock, and its derivatives look two samples (4 ms at 500 Hz) further.
EMG_LEAD_S = AHEAD_S + 0.01
WRIST_RATE_HZ = 100.0
SETTLE_S = 0.3  # after the operator is done, before the final state is judged
# The tracker world: a rigid transform away from the robot world (the loop calibrates it out).
_T_TRACKER_WORLD = np.array([[0.0, -1.0, 0.0, 1.2], [1.0, 0.0, 0.0, -0.4],
                             [0.0, 0.0, 1.0, 0.1], [0.0, 0.0, 0.0, 1.0]])
_Q_TRACKER_WORLD = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # wxyz of its rotation


def grasp_trial_key(setup: TrialSetup) -> tuple[int, int, int]:
    """A grasp-benchmark trial's identity for its EMG draw: condition, category, index (the
    control is not part of it, so every control sees the same EMG on the same trial)."""
    from dexemg_cli.sim.objects import CATEGORIES

    return (CONDITIONS.index(setup.condition), CATEGORIES.index(setup.category),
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
                                spec.retarget_config or scene.hand.retarget_config)
        return _run(loop, output_box[0], operator, done)
    assert spec.model is not None  # the EMG rows run a checkpoint
    emg = intent_emg_source(synth, operator, clock)
    wrist = OperatorWristSource(operator, clock, lambda: emg.delay_s)
    opts = TeleopOptions(model=spec.model, emg=emg.name, robot="sim", hand=spec.hand,
                         calibrate_wrist=True, config=cfg, log=log, ensemble=spec.ensemble)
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


def run_loop_trial(setup: TrialSetup, spec: LoopBench, controller: str = "emg-closed",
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
    synth, operator = trial_operator(scene, script, setup.obj, replan, spec, spec.reaction,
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


def trial_operator(scene, script, obj, plan, spec: LoopBench, reaction: ReactionConfig,
              lookahead_s: float = EMG_LEAD_S, trial: tuple[int, ...] | None = None):
    """The hand placed at the script's start and the trial's operator: the EMG user's
    physiology and human hand, reacting as `reaction` says. lookahead_s: how far ahead of
    the clock the input is used (the EMG's `EMG_LEAD_S`; 0 for the glove). trial: the
    trial's identity, which seeds its EMG draw (`emg_draw.EmgUser`)."""
    bench.place_hand(scene, script)
    synth = spec.user.synth_config(duration_s=3600.0, trial=trial)
    hand = HumanHand.for_user(synth.user, spec.side, synth.population_seed)
    operator = ReactiveOperator(script, obj, scene.joint_names, hand, plan, reaction,
                                lead_in_s=LEAD_IN_S, emg_lookahead_s=lookahead_s)
    return synth, operator

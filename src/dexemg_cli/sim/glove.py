"""The glove row: the operator's human hand, retargeted by the real retargeter, streamed through
the real teleop loop, no EMG.

What a flawless glove-trained decoder would send: the same operator as the EMG rows (the same
human intent over time, the same reactions and retries, `sim.reaction.ReactiveOperator`) wears
a manus-25 glove instead of the armband. Its keypoints (the human hand's forward kinematics of
the intended posture, at the glove's rate) go to the retargeter `dexemg retarget` runs (the
scene hand's config, scale calibrated on this person's hand, warm-started frame to frame), and
the retargeted joints go through the loop `dexemg teleop` runs: the same safety layer (limits,
velocity and acceleration bounds, self-collision projection, watchdog), the same wrist
calibration and the same robot output as the EMG rows. So every row below it in a table shares
its operator and its loop and differs only in where the joints come from: the glove row is the
ceiling of the EMG rows.

How it plugs into the loop: the loop's input stream carries glove frames (25 keypoints × xyz
flattened, metres, wrist frame) in place of EMG samples, and the predictor is the retargeter
(`RetargetPredictor`: one retargeted frame per glove frame). The glove has no electromechanical
delay, so the wrist the tracker reports is the intended one, undelayed.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.devices.base import Chunk, StreamKind
from dexemg_cli.hands.human import HumanHand

GLOVE_RATE_HZ = 120.0  # the synthetic glove's rate (`dexemg record --source synthetic`)
KEYPOINTS = 25  # manus-25
CHANNELS = KEYPOINTS * 3


class GloveSource:
    """The operator's intended human posture as glove frames (n, 75), paced by the loop clock.

    Frame k is the posture at k / rate seconds since `start` (the operator's stream time, as
    the synthetic EMG source evaluates it)."""

    kind: StreamKind = "emg"  # the loop's input stream (see the module docstring)
    name = "operator-glove"
    full_scale_uV = None
    dropped_samples = 0
    skeleton_name = "manus-25"
    offsets = ()
    exhausted = False
    delay_s = 0.0  # a glove reads the hand itself: no electromechanical delay

    def __init__(self, operator, hand: HumanHand, clock, rate_hz: float = GLOVE_RATE_HZ):
        self.operator = operator
        self.hand = hand
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self._start_ns = 0
        self._next = 0
        self._seq = 0

    def info(self) -> dict:
        return {"source": "synthetic-operator-glove", "skeleton": self.skeleton_name,
                "sample_rate_hz": self.rate_hz}

    def start(self) -> None:
        self._start_ns = int(self.clock.now_ns())
        self._next = 0

    def read(self, timeout_s: float) -> list[Chunk]:
        """Every glove frame the clock has passed since the last read."""
        now_s = (int(self.clock.now_ns()) - self._start_ns) / 1e9
        last = int(np.floor(now_s * self.rate_hz + 1e-9))
        if last < self._next:
            return []
        k = np.arange(self._next, last + 1)
        self._next = last + 1
        t_s = k / self.rate_hz
        q = self.operator.evaluate(t_s)["q"]  # (n, 20) human joint angles
        keypoints = self.hand.forward_kinematics(q).reshape(len(k), CHANNELS)
        t_ns = self._start_ns + np.round(t_s * 1e9).astype(np.int64)
        chunk = Chunk("emg", t_ns, keypoints.astype(np.float32), self.rate_hz, self._seq)
        self._seq += 1
        return [chunk]

    def stop(self) -> None:
        pass


class RetargetPredictor:
    """The loop's predictor for a glove: each glove frame retargeted (warm-started), frames
    (n, J) in `retargeter.joint_names` order."""

    def __init__(self, retargeter, rate_hz: float = GLOVE_RATE_HZ):
        self.retargeter = retargeter
        self.dt_s = 1.0 / rate_hz
        self.joint_names = tuple(retargeter.joint_names)
        self._out = np.zeros((0, len(self.joint_names)))
        self.effort: np.ndarray | None = None  # a glove measures posture, not grip effort

    def push(self, frames: np.ndarray) -> np.ndarray:
        n = len(frames)
        if self._out.shape[0] < n:
            self._out = np.zeros((n, len(self.joint_names)))
        keypoints = np.asarray(frames, np.float64).reshape(n, KEYPOINTS, 3)
        for i in range(n):
            self._out[i] = self.retargeter.step(keypoints[i], dt_s=self.dt_s).q_rad
        return self._out[:n].copy()

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        self.retargeter.reset(theta0_rad)


def build_glove_loop(hand_name: str, side: str, operator, human: HumanHand, clock, output_for,
                     wrist_source, cfg, retarget_config: str):
    """The teleop loop `dexemg teleop` assembles (`teleop.runner`: the hand's limits and
    collision model, the safety layer, the wrist mapping), fed by the glove and the retargeter
    instead of EMG and a checkpoint. `output_for(joint_names)` opens the robot output."""
    from dexemg_cli.hands.robot import load_robot
    from dexemg_cli.sim.intent import make_retargeter
    from dexemg_cli.teleop.loop import TeleopLoop
    from dexemg_cli.teleop.runner import open_projector
    from dexemg_cli.teleop.safety import SafetyLayer

    robot = load_robot(hand_name, side)
    projector = open_projector(robot) if cfg.safety.collision_check else None
    rest = np.clip(np.zeros(robot.n_joints), robot.lower_rad, robot.upper_rad)
    safety = SafetyLayer(robot.joint_names, robot.lower_rad, robot.upper_rad, rest, cfg.safety,
                         cfg.watchdog, projector)
    predictor = RetargetPredictor(make_retargeter(side, human, retarget_config))
    glove = GloveSource(operator, human, clock)
    return TeleopLoop(
        predictor=predictor, model_joint_names=predictor.joint_names, emg_channels=CHANNELS,
        emg_rate_hz=glove.rate_hz, safety=safety, emg_source=glove,
        output=output_for(safety.joint_names), cfg=cfg, clock=clock, wrist_source=wrist_source,
        calibrate_wrist=True, signal_checks=False,  # keypoints, not EMG: no EMG signal checks
    )

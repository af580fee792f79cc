"""The synthetic operator following timed grip-effort cues (rest, light, firm, maximal).

`record --cues effort` shows a timed sequence of squeeze holds; with the synthetic source the
operator follows it: after a reaction time of 0.25–0.45 s (simple visual reaction) the hand
closes into a cylinder wrap and the grip force ramps over 0.4 s (minimum jerk) to the cued
share of the user's maximal grip (`synth.effort.max_grip_force_n`), with the power-grip force
pattern. People match a requested share of their maximum only roughly without force feedback,
so each hold lands within a relative error drawn from N(0, 8 %) (never above the maximum); a
rest cue opens the hand and releases the force. Times are program times: the EMG follows the
program at once and the hand's force lags it by the electromechanical delay, as in
`SynthEngine`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.hands.human import HumanHand
from dexemg_cli.synth.effort import power_grip_pattern
from dexemg_cli.synth.grasps import GRASP_TYPES
from dexemg_cli.synth.motion import (
    SLICE_F,
    SLICE_G,
    SLICE_Q,
    MotionProgram,
    MotionSegment,
    MotionStyle,
)

REACTION_S = (0.25, 0.45)
RAMP_S = 0.4
LEVEL_SD = 0.08  # relative error of a held share of the maximum


@dataclass(frozen=True)
class EffortCue:
    """One timed cue: [start_s, end_s) from the session start, the cued share of the maximal
    grip (0 = rest) and its name (rest, light, firm, maximal)."""

    start_s: float
    end_s: float
    level: float
    name: str


class CueMotion(MotionProgram):
    """A motion program made of the cued holds (`evaluate` and `segments` as MotionProgram)."""

    def __init__(self, cues: list[EffortCue], hand: HumanHand, style: MotionStyle,
                 rng: np.random.Generator, max_grip_n: float) -> None:
        super().__init__(("rest",), hand, style, rng)
        rest = self._rest_value()
        # the cues own the timeline: drop the protocol's opening rest
        self._t, self._v, self.segments, self._dirty = [-1.0, 0.0], [rest, rest.copy()], [], True
        wrap = self._grasp_posture("cylinder", 0.5)[0]
        power = np.array([float(g == "power") for g in GRASP_TYPES])
        pattern = power_grip_pattern() * max_grip_n
        for i, cue in enumerate(cues):
            value = rest.copy()
            if cue.level > 0:
                held = cue.level * (1.0 + rng.normal(0.0, LEVEL_SD))
                value[SLICE_Q] = wrap
                value[SLICE_F] = pattern * float(np.clip(held, 0.0, 1.0))
                value[SLICE_G] = power
            onset = cue.start_s + rng.uniform(*REACTION_S)
            self._at(onset, self._v[-1])
            self._at(onset + RAMP_S, value)
            self.segments.append(MotionSegment(
                cue.start_s, cue.end_s, "grasp" if cue.level > 0 else "rest",
                "squeeze" if cue.level > 0 else "", i, cue.name,
                "power" if cue.level > 0 else ""))
        self._rest_after = rest

    def _at(self, t_s: float, value: np.ndarray) -> None:
        """A keyframe at program time `t_s` exactly (not scaled by the style's speed)."""
        self._t.append(max(t_s, self._t[-1] + 0.01))
        self._v.append(value.copy())
        self._dirty = True

    def extend_until(self, t_s: float) -> None:
        """After the last cue the operator rests."""
        while self._t[-1] < t_s + 1.0:
            self._at(self._t[-1] + 10.0, self._rest_after)

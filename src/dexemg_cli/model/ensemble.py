"""Several trained draws of one recipe decoding together: the mean of their poses and efforts.

Why: two trainings of the same recipe on the same data (another seed) differ in closed-loop
grasp success by as much as a change of recipe does, in an order that offline accuracy and
another person's loop do not share, so choosing one draw is a lottery. Averaging K draws is
the standard remedy (a deep ensemble): each keeps its own input normalisation and streaming
state, and every frame is the mean of theirs. The cost is K model updates per tick.

Members must decode the same thing at the same times: the same joints in the same order,
EMG channels, EMG rate and samples per pose frame, all or none with an effort output, and
for the same hand (fingerprint; `check_members`, one line naming the first difference). One
ensemble file holds them all (`checkpoint.save_ensemble`, `dexemg model ensemble`); offline,
`predict_members` decodes a session with them as teleop does live.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.inference import (
    StreamingPredictor,
    WindowPredictor,
    predict_session_effort,
)


def check_members(ckpts: Sequence[Any], names: Sequence[str]) -> None:
    """Refuse members that do not decode the same frames as the first (`names`: one label
    per checkpoint, for the message)."""
    first = ckpts[0]
    for ckpt, name in zip(ckpts[1:], names[1:], strict=True):
        if ckpt.kind != first.kind:
            why = f"is a {ckpt.kind} model, not {first.kind} like {names[0]}"
        elif tuple(ckpt.joint_names) != tuple(first.joint_names):
            why = "predicts other joints (or in another order)"
        elif ckpt.config.channels != first.config.channels:
            why = f"takes {ckpt.config.channels} EMG channels, not {first.config.channels}"
        elif ckpt.config.emg_rate_hz != first.config.emg_rate_hz:
            why = f"takes EMG at {ckpt.config.emg_rate_hz:g} Hz, not {first.config.emg_rate_hz:g}"
        elif ckpt.config.samples_per_frame != first.config.samples_per_frame:
            why = "decodes poses at another rate"
        elif ckpt.has_effort != first.has_effort:
            why = "has an effort output where the first has none" if ckpt.has_effort else (
                "has no effort output where the first has one")
        elif _hand_digest(ckpt) != _hand_digest(first):
            why = (f"was trained for another hand ({_hand_digest(ckpt) or 'no fingerprint'}, "
                   f"not {_hand_digest(first) or 'no fingerprint'}; `dexemg model convert` "
                   "an older checkpoint first)")
        else:
            continue
        raise DexemgError(f"ensemble member {name} {why}; an ensemble averages draws of one "
                          "recipe on one hand")


def _hand_digest(ckpt: Any) -> str | None:
    hand = ckpt.hand
    return None if hand is None else str(hand.get("digest"))


class EnsemblePredictor:
    """Teleop's `Predictor` over K member predictors: each push goes to every member and
    returns the mean of their (m, J) frames; `effort` is the mean of theirs (None without)."""

    def __init__(self, members: Sequence[StreamingPredictor | WindowPredictor]) -> None:
        if not members:
            raise DexemgError("an ensemble needs at least one model")
        self.members = tuple(members)
        self.pose_rate_hz = self.members[0].pose_rate_hz
        self.effort: np.ndarray | None = None

    def reset(self, theta0_rad: np.ndarray | None = None) -> None:
        for member in self.members:
            member.reset(theta0_rad)
        self.effort = self.members[0].effort

    def push(self, emg_uV: np.ndarray) -> np.ndarray:
        frames = [member.push(emg_uV) for member in self.members]
        efforts = [member.effort for member in self.members if member.effort is not None]
        self.effort = np.mean(efforts, axis=0) if efforts else None  # all members or none
        return np.mean(frames, axis=0)


def predict_members(ckpts: Sequence[Any], emg_uV: np.ndarray, emg_rate_hz: float | None,
                    mode: str = "window"
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """`predict_session_effort` of K members decoding together: every frame the mean of
    their poses and efforts, as `EnsemblePredictor` emits live (one member: its own)."""
    outputs = [predict_session_effort(c, emg_uV, emg_rate_hz, mode=mode) for c in ckpts]
    efforts = [o[2] for o in outputs if o[2] is not None]  # all members or none
    return (outputs[0][0], np.mean([o[1] for o in outputs], axis=0),
            np.mean(efforts, axis=0) if efforts else None)

"""The grasp latch: hold a decoded grasp steady once the operator has clearly closed the hand.

A decoder's hold wanders (its hold error is 0.25-0.3 rad on the sample model) and a grasp
that loosens for a moment drops the object. The latch watches the decoded signal only: when a
finger's decoded flexion (the mean of its flexion joints: `teleop.flexion`, the rule the
effort mapping uses too) stays above its engage threshold
(`engage_flexion_rad`, or the finger's entry in `engage_overrides_rad`) for `engage_s`, that
finger's flexion joints are frozen at their values of that moment, never to open from there
while latched (a joint decoded further closed is followed: the latch is a ratchet, so a latch
that engages while the hand is still closing does not freeze a half-closed grasp); when the
decoded flexion stays `release_margin_rad` below the latched flexion for `release_s`, the
finger follows the decoder again. A brief spike never engages (it must last `engage_s`), and a brief
dip never releases. It runs on the decoded target, before the safety layer, which still
bounds every command (limits, rates, self-collision). Thresholds and their measurement:
docs/teleop.md "Grasp latch".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.teleop.config import LatchConfig
from dexemg_cli.teleop.flexion import FLEXION_SUFFIXES, flexion_groups


class GraspLatch:
    """Per-finger latch state; `apply` once per tick on the decoded target."""

    def __init__(self, config: LatchConfig, joint_names: Sequence[str]) -> None:
        groups = flexion_groups(joint_names)
        if not groups:
            raise DexemgError(
                "the grasp latch finds no finger flexion joints in this hand's joint names "
                f"(it looks for names with a finger and one of {', '.join(FLEXION_SUFFIXES)}); "
                "run without --latch")
        self.config = config
        self.fingers = tuple(groups)
        self._index = tuple(groups.values())
        unknown = sorted(set(config.engage_overrides_rad) - set(FINGERS))
        if unknown:
            raise DexemgError(f"latch.engage_overrides_rad names {unknown[0]!r}, not a finger; "
                              f"use any of {', '.join(FINGERS)}")
        self._engage_rad = np.array([config.engage_overrides_rad.get(f, config.engage_flexion_rad)
                                     for f in self.fingers])
        n = len(self.fingers)
        self.latched = np.zeros(n, bool)
        self._closed_since_s = np.full(n, np.nan)
        self._opening_since_s = np.full(n, np.nan)
        self._hold_rad = [np.zeros(len(idx)) for idx in self._index]
        self._hold_flexion_rad = np.zeros(n)
        self._out = np.zeros(len(joint_names))
        self.engagements = 0
        self.releases = 0
        self.latched_ticks = 0

    def reset(self) -> None:
        """Release every finger (a restart, a long stall)."""
        self.latched[:] = False
        self._closed_since_s[:] = np.nan
        self._opening_since_s[:] = np.nan

    def apply(self, target_rad: np.ndarray, t_s: float) -> np.ndarray:
        """The decoded target (J,) with every latched finger's flexion joints held; updates the
        latch from this target at time t_s (s, any increasing clock). Returns an internal
        buffer, valid until the next call."""
        cfg = self.config
        out = self._out
        out[:] = target_rad
        for i, idx in enumerate(self._index):
            flexion = float(target_rad[idx].mean())
            if not self.latched[i]:
                if flexion > self._engage_rad[i]:
                    if np.isnan(self._closed_since_s[i]):
                        self._closed_since_s[i] = t_s
                    if t_s - self._closed_since_s[i] >= cfg.engage_s - 1e-9:
                        self.latched[i] = True
                        self._hold_rad[i][:] = target_rad[idx]
                        self._hold_flexion_rad[i] = flexion
                        self._opening_since_s[i] = np.nan
                        self.engagements += 1
                else:
                    self._closed_since_s[i] = np.nan
            else:
                hold = self._hold_rad[i]
                np.maximum(hold, target_rad[idx], out=hold)  # follows closing, never opens
                self._hold_flexion_rad[i] = float(hold.mean())
                if flexion < self._hold_flexion_rad[i] - cfg.release_margin_rad:
                    if np.isnan(self._opening_since_s[i]):
                        self._opening_since_s[i] = t_s
                    if t_s - self._opening_since_s[i] >= cfg.release_s - 1e-9:
                        self.latched[i] = False
                        self._closed_since_s[i] = np.nan
                        self.releases += 1
                else:
                    self._opening_since_s[i] = np.nan
            if self.latched[i]:
                out[idx] = self._hold_rad[i]
        if self.latched.any():
            self.latched_ticks += 1
        return out

    def stats(self) -> dict[str, int]:
        """Engagements, releases and ticks with any finger latched, for the run's summary."""
        return {"engagements": self.engagements, "releases": self.releases,
                "latched_ticks": self.latched_ticks}

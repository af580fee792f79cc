"""Was the object placed, was it crushed? One rule each for every grasp-and-place judge (the
oracle bench, the glove and EMG loop rows).

Placed means *settled inside the target*: for the last `PLACED_WINDOW_S` of the trial, at every
tick, the object's centre lies inside the target disc, within `ON_TABLE_TOLERANCE_M` of its rest
height (on the table or in the shallow tray, not still held above it) and above the table top,
and no part of the hand touches it. Why a window rather than a speed threshold: a sphere set
down in the tray keeps rolling at a few cm/s for seconds, which a threshold on the final speed
(5 cm/s before) judges by chance; an object that rolls or is flung out of the target, or is
still in the hand, fails the window instead.

Crushed means the grip's summed contact normal force on a fragile object (`SimObject.
crush_force_n`, `Scene.grip_force_n`) stayed above its threshold for longer than
`CRUSH_WINDOW_S`: a short window, so a single stiff-contact spike as a finger lands does not
count, while a held over-squeeze (hundreds of ms) does.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dexemg_cli.sim.scene import TABLE_TOP_Z_M, TARGET_RADIUS_M

PLACED_WINDOW_S = 0.4  # the settle phase at the end of every trial
CRUSH_WINDOW_S = 0.05  # five 100 Hz oracle ticks; 2.5 50 Hz loop ticks
ON_TABLE_TOLERANCE_M = 0.012


@dataclass
class PlacementJudge:
    """Feed it every tick of the trial (`observe`); ask `placed` at the end (ticks before the
    release change nothing: the release, retreat and settle phases outlast the window).

    target_xy_m: the target disc's centre (world, m); rest_z_m: the object's centre height
    (world, m) where it lay before the grasp."""

    target_xy_m: tuple[float, float]
    rest_z_m: float
    window_s: float = PLACED_WINDOW_S
    _inside_since_s: float | None = None
    _last_s: float | None = None

    def inside(self, object_m: np.ndarray, touching: bool | Callable[[], bool]) -> bool:
        """Whether the object lies in the target, on the table, free of the hand, now.

        touching: whether the hand touches the object, or a callable that says so, asked only
        when the object lies in the target (the contact scan is the costly part)."""
        z = float(object_m[2])
        distance = float(np.linalg.norm(np.asarray(object_m[:2]) - np.asarray(self.target_xy_m)))
        if not (distance <= TARGET_RADIUS_M and z - self.rest_z_m < ON_TABLE_TOLERANCE_M
                and z > TABLE_TOP_Z_M):
            return False
        return not (touching() if callable(touching) else touching)

    def observe(self, t_s: float, object_m: np.ndarray,
                touching: bool | Callable[[], bool]) -> None:
        """One tick at time t_s (s, any clock that increases) of the object's centre (3,)."""
        if self.inside(object_m, touching):
            if self._inside_since_s is None:
                self._inside_since_s = t_s
        else:
            self._inside_since_s = None
        self._last_s = t_s

    def placed(self) -> bool:
        """Inside the target at every observed tick of the last `window_s` (1 µs slack)."""
        if self._inside_since_s is None or self._last_s is None:
            return False
        return self._last_s - self._inside_since_s >= self.window_s - 1e-6


@dataclass
class CrushJudge:
    """Feed it every tick of the trial (`observe`); `crushed` once the grip force stayed above
    `threshold_n` for longer than `window_s`. threshold_n None: the object cannot be crushed
    (nothing is measured, `observe` costs nothing)."""

    threshold_n: float | None
    window_s: float = CRUSH_WINDOW_S
    crushed: bool = False
    peak_n: float = 0.0  # largest grip force seen (N), for the report's margins
    _above_since_s: float | None = None

    @property
    def active(self) -> bool:
        return self.threshold_n is not None

    def observe(self, t_s: float, grip_force_n: float) -> None:
        """One tick at time t_s (s) with the grip's summed normal force on the object (N)."""
        if self.threshold_n is None:
            return
        self.peak_n = max(self.peak_n, grip_force_n)
        if grip_force_n > self.threshold_n:
            if self._above_since_s is None:
                self._above_since_s = t_s
            elif t_s - self._above_since_s >= self.window_s - 1e-6:
                self.crushed = True
        else:
            self._above_since_s = None

    def observe_scene(self, t_s: float, scene) -> None:
        """`observe` with the scene's grip force on its object (only for a fragile one)."""
        if self.threshold_n is not None:
            self.observe(t_s, scene.grip_force_n())

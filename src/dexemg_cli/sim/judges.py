"""The grasp-and-place judge: grasped, dropped, crushed, placed — one rule each, for every driver.

The scripted drivers (the oracle, error replay: `sim.bench.run_trial`) and the teleop loop
(`sim.loop_trial`: glove and EMG rows) feed the same judge with what the scene shows at each of
their ticks; they differ only in their clock (100 Hz scripted ticks, 50 Hz loop ticks after a
decoder lead-in at negative times) and in how many grasp attempts a trial has (the operator in
the loop may retry). The long-horizon tasks (`sim.tasks`) use `GraspJudge` for their picks and
keep their own goal judges (`tasks.PackagingJudge`, `tasks.SweepJudge`) beside their worlds.

- grasped: at the end of an attempt's lift the object's centre is ≥ `GRASPED_HEIGHT_M` above
  its rest height.
- dropped: grasped, then before the release began the object moved ≥ `SLIP_DISTANCE_M` away
  from where it sat in the hand at the end of the lift (it slipped out or fell).
- crushed, placed: `sim.placement` (`CrushJudge`, `PlacementJudge`).
- success: the judged (last) attempt grasped, not dropped, nothing crushed, and placed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.sim.placement import CrushJudge, PlacementJudge

GRASPED_HEIGHT_M = 0.04
SLIP_DISTANCE_M = 0.04


def in_wrist_frame(wrist_body, point_m: np.ndarray) -> np.ndarray:
    """A world point (m) in the wrist body's frame: a held object stays put there."""
    rotation = np.asarray(wrist_body.xmat).reshape(3, 3)
    return rotation.T @ (point_m - wrist_body.xpos)


@dataclass
class GraspJudge:
    """One grasp attempt: feed it every tick from the attempt's start (`observe`).

    lift_end_s, release_s: the attempt's end of lift and start of release on the driver's clock
    (s). rest_z_m: the object's rest height (m); None takes the first observed one. early_s:
    the lift is judged this long before `lift_end_s` (the long-horizon oracle's half tick, which
    absorbs its float tick times)."""

    lift_end_s: float
    release_s: float
    rest_z_m: float | None = None
    early_s: float = 0.0
    grasped: bool = False
    dropped: bool = False
    held_offset_m: np.ndarray | None = None  # the object in the wrist frame at the lift's end

    @property
    def judged(self) -> bool:
        """Whether the lift is over (`grasped` is final)."""
        return self.held_offset_m is not None

    def observe(self, t_s: float, object_m: np.ndarray, in_wrist_m: np.ndarray,
                carried: bool = True) -> None:
        """One tick at time t_s (s) with the object's centre (3,) in the world and in the wrist
        frame; carried False: the attempt was given up (a drop is no longer judged)."""
        if self.rest_z_m is None:
            self.rest_z_m = float(object_m[2])
        if self.held_offset_m is None:
            if t_s >= self.lift_end_s - self.early_s:
                self.grasped = float(object_m[2]) - self.rest_z_m >= GRASPED_HEIGHT_M
                self.held_offset_m = np.array(in_wrist_m, dtype=float)
        elif self.grasped and not self.dropped and t_s < self.release_s and carried:
            if np.linalg.norm(in_wrist_m - self.held_offset_m) >= SLIP_DISTANCE_M:
                self.dropped = True


def grasp_judge(script, t0_s: float = 0.0, rest_z_m: float | None = None,
                early_s: float = 0.0) -> GraspJudge:
    """The judge of a grasp attempt that follows `script` (a `TrialScript`) from time t0_s on:
    its lift ends where its transport begins, its carrying where its release begins (or where
    it ends, for a pick without a release: the wiping sponge stays in the hand)."""
    names, starts = script.phase_names, script.phase_starts_s
    release_s = (t0_s + starts[names.index("release")] if "release" in names
                 else t0_s + script.duration_s)
    return GraspJudge(t0_s + starts[names.index("transport")], release_s, rest_z_m, early_s)


def trial_outcome(success: bool, grasped: bool, dropped: bool, crushed: bool = False) -> str:
    """success | crushed | drop | miss | misplaced: one naming for every driver's trials."""
    if success:
        return "success"
    if crushed:
        return "crushed"
    if dropped:
        return "drop"
    if not grasped:
        return "miss"
    return "misplaced"


@dataclass(frozen=True)
class GraspVerdict:
    """What the judge says of one grasp-and-place trial (final: the last attempt's grasp;
    one-shot: the first attempt alone)."""

    grasped: bool
    dropped: bool
    crushed: bool
    success: bool
    outcome: str
    final_distance_m: float  # the object's centre to the target's centre, horizontally
    max_lift_m: float
    peak_grip_n: float
    attempts: int
    one_shot_success: bool
    one_shot_grasped: bool
    one_shot_dropped: bool


@dataclass
class GraspPlaceJudge:
    """A whole grasp-and-place trial: its grasp attempts, the placement, the crush window, the
    highest lift. The trial starts at t = 0 s: before it (the loop's decoder lead-in) only the
    grip force is watched. target_xy_m None: a long-horizon task's picks, whose goal the task's
    own judge decides (no placement, no verdict)."""

    target_xy_m: tuple[float, float] | None
    rest_z_m: float  # the object's rest height before the trial (m)
    crush_force_n: float | None  # the object's crush threshold (None: it cannot be crushed)
    attempts: list[GraspJudge] = field(default_factory=list)
    max_lift_m: float = 0.0
    placement: PlacementJudge | None = field(init=False)
    crush: CrushJudge = field(init=False)

    def __post_init__(self) -> None:
        self.placement = (None if self.target_xy_m is None else
                          PlacementJudge((self.target_xy_m[0], self.target_xy_m[1]),
                                         self.rest_z_m))
        self.crush = CrushJudge(self.crush_force_n)

    def attempt(self, script, t0_s: float = 0.0, rest_z_m: float | None = None) -> GraspJudge:
        """A new grasp attempt following `script` from t0_s (the first, or a retry)."""
        judge = grasp_judge(script, t0_s, rest_z_m)
        self.attempts.append(judge)
        return judge

    def observe(self, t_s: float, scene, object_m: np.ndarray,
                touching: Callable[[], bool]) -> None:
        """The world at t_s (s): the grip force on the object (`scene`), its centre (3,), and
        whether the hand touches it (asked only when the placement needs it)."""
        self.crush.observe_scene(t_s, scene)
        if t_s < 0:
            return
        self.max_lift_m = max(self.max_lift_m, float(object_m[2]) - self.rest_z_m)
        if self.placement is not None:
            self.placement.observe(t_s, object_m, touching)

    def verdict(self, final_object_m: np.ndarray) -> GraspVerdict:
        """The trial's verdict from the object's final centre (3,)."""
        assert self.placement is not None and self.target_xy_m is not None  # a grasp trial
        first, last = self.attempts[0], self.attempts[-1]
        crushed = self.crush.crushed
        success = bool(last.grasped and not last.dropped and not crushed
                       and self.placement.placed())
        distance = float(np.linalg.norm(np.asarray(final_object_m)[:2]
                                        - np.asarray(self.target_xy_m)))
        return GraspVerdict(
            grasped=bool(last.grasped), dropped=bool(last.dropped), crushed=crushed,
            success=success,
            outcome=trial_outcome(success, bool(last.grasped), bool(last.dropped), crushed),
            final_distance_m=distance, max_lift_m=self.max_lift_m, peak_grip_n=self.crush.peak_n,
            attempts=len(self.attempts), one_shot_success=success and len(self.attempts) == 1,
            one_shot_grasped=bool(first.grasped), one_shot_dropped=bool(first.dropped))

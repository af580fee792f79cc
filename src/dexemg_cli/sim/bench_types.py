"""The benchmarks' shared records: what the grasp table runs and what one trial returns.

`BenchConfig` (the grasp-and-place benchmark's protocol), `TrialSetup` (one trial's world),
`TrialResult` (its row) and `TaskResult` (a long-horizon trial's row). They sit below every
driver and runner, so that the `Controller` protocol (`sim.controllers`), the loop's results
(`sim.loop_results`), the grasp table (`sim.bench`) and the tasks (`sim.tasks`) speak one
vocabulary without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.objects import PUBLISHED_CATEGORIES, SimObject, check_category
from dexemg_cli.sim.scene import Placement

CONDITIONS = ("trained", "unseen", "novel")


@dataclass(frozen=True)
class BenchConfig:
    """What the benchmark runs; defaults follow the published protocol (20 trials)."""

    trials: int = 20
    conditions: tuple[str, ...] = CONDITIONS
    # the published five by default (their table stays comparable with the published one);
    # the force categories (fragile, heavy) run when named
    categories: tuple[str, ...] = PUBLISHED_CATEGORIES
    seed: int = 0
    side: str = "right"
    hand: str = "wave22"  # wave22 or an imported hand folder (`dexemg hand import`)
    # Arm-level placement error of the operator (std per axis, m): small in the familiar
    # layout, larger in novel scenes where placement is randomised and the view is cluttered.
    approach_error_std_m: float = 0.002
    novel_approach_error_std_m: float = 0.005
    clutter_count: int = 4

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise DexemgError("--trials must be at least 1")
        for c in self.conditions:
            if c not in CONDITIONS:
                raise DexemgError(f"unknown condition {c!r}; use any of {', '.join(CONDITIONS)}")
        for c in self.categories:
            check_category(c)
        if not self.conditions or not self.categories:
            raise DexemgError("choose at least one condition and one category")
        from dexemg_cli.sim.hand import sim_hand

        sim_hand(self.hand, self.side)  # a bad --hand fails before any trial


@dataclass(frozen=True)
class TrialSetup:
    """One trial's world, fully determined by (seed, condition, category, trial)."""

    condition: str
    category: str
    trial: int
    obj: SimObject
    object_xy_m: tuple[float, float]
    object_yaw_rad: float
    target_xy_m: tuple[float, float]
    clutter: tuple[Placement, ...]
    approach_error_m: tuple[float, float, float]


@dataclass(frozen=True)
class TrialResult:
    """What happened in one trial."""

    controller: str
    condition: str
    category: str
    object_name: str
    trial: int
    grasped: bool
    dropped: bool
    success: bool
    outcome: str  # success | drop | miss | misplaced | crushed
    final_distance_m: float
    max_lift_m: float
    sim_time_s: float
    wall_time_s: float
    crushed: bool = False
    peak_grip_n: float = 0.0  # largest grip force on a fragile object (N); 0 for the others


@dataclass(frozen=True)
class TaskResult:
    """What happened in one long-horizon trial (`sim.tasks`), whoever drove it."""

    task: str
    controller: str
    trial: int
    object_name: str
    grasp: bool
    execution: bool
    one_shot: bool
    with_retry: bool
    attempts: int
    sim_time_s: float
    wall_time_s: float
    coverage: float = 0.0  # wiping: best fraction of the region's cells wiped in one attempt

"""Who drives a benchmark trial: the `Controller` protocol and what a controller's trial returns.

The grasp-and-place table and the long-horizon tasks run every trial once per controller: a
controller runs one trial (`grasp_trial`, `task_trial`) and describes itself for the report.
The scripted controllers (`sim.scripted`: the oracle, error replay, any controller that only
says how the fingers move) play the trial script with their finger source; the loop controls
(`sim.loop_control.LoopControl`: the glove and the EMG rows) run the trial through the real
teleop loop with the operator in it. Every driver's trial is judged by the same judges
(`sim.judges`, `sim.tasks`); a new controller implements these three methods and the
benchmark code does not change. This module sits below the runners that call a controller
(`sim.bench`, `sim.tasks`) and the controllers themselves, which call the runners.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from dexemg_cli.sim.bench_types import BenchConfig, TaskResult, TrialResult, TrialSetup
    from dexemg_cli.sim.loop_results import LoopTaskResult, LoopTrialResult
    from dexemg_cli.sim.script import TrialScript

FingerSource = Callable[["TrialScript", float], np.ndarray]
"""Finger command (22,) in the scene's joint order at time t_s of a trial."""


@dataclass(frozen=True)
class GraspRun:
    """One grasp-and-place trial as a controller ran it: the table's row, and for a loop control
    what the teleop loop did (None for a scripted one)."""

    result: TrialResult
    loop: LoopTrialResult | None = None


@dataclass(frozen=True)
class TaskRun:
    """One long-horizon trial as a controller ran it (loop: as in `GraspRun`)."""

    result: TaskResult
    loop: LoopTaskResult | None = None


@runtime_checkable
class Controller(Protocol):
    """Runs benchmark trials; `name` is its row in the tables."""

    def grasp_trial(self, name: str, setup: TrialSetup, config: BenchConfig) -> GraspRun:
        """One trial of the grasp-and-place table."""
        ...

    def task_trial(self, name: str, task: str, trial: int, seed: int) -> TaskRun:
        """Trial `trial` of the long-horizon task `task` (`sim.tasks.TASKS`)."""
        ...

    def describe(self) -> dict[str, Any]:
        """What the report records about this controller (JSON-able; {} for nothing)."""
        ...


def oracle_fingers(script: TrialScript, t_s: float) -> np.ndarray:
    """The trial script's own grasp posture: the glove-level ground truth."""
    return script.oracle_fingers(t_s)

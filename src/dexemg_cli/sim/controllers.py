"""Who drives a benchmark trial: the `Controller` protocol, the scripted controllers, the
loop controls.

The grasp-and-place table and the long-horizon tasks run every trial once per controller: a
controller runs one trial (`grasp_trial`, `task_trial`) and describes itself for the report.
The scripted controllers (`ScriptedController`: the oracle, error replay, any controller that
only says how the fingers move) play the trial script with their finger source; the loop
controls (`emg_loop.LoopControl`: the glove and the EMG rows) run the trial through the real
teleop loop with the operator in it. Every driver's trial is judged by the same judges
(`sim.judges`, `sim.tasks`); a new controller implements these three methods and the
benchmark code does not change.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from dexemg_cli.sim.bench import BenchConfig, TrialResult, TrialSetup
    from dexemg_cli.sim.emg import EmgErrorBank
    from dexemg_cli.sim.emg_loop import LoopTaskResult, LoopTrialResult
    from dexemg_cli.sim.script import TrialScript
    from dexemg_cli.sim.tasks import TaskResult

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


class ScriptedController(ABC):
    """A controller that plays the trial script with its own finger source (`fingers_for`);
    the wrist follows the script. Subclasses say how the fingers move."""

    @abstractmethod
    def fingers_for(self, category: str, trial: int) -> FingerSource:
        """The finger source for trial `trial` of object category `category`."""

    def describe(self) -> dict[str, Any]:
        return {}

    def grasp_trial(self, name: str, setup: TrialSetup, config: BenchConfig) -> GraspRun:
        from dexemg_cli.sim.bench import run_trial

        fingers = self.fingers_for(setup.obj.grasp_category, setup.trial)
        return GraspRun(run_trial(setup, fingers, name, config.side, config.hand))

    def task_trial(self, name: str, task: str, trial: int, seed: int) -> TaskRun:
        from dexemg_cli.sim.tasks import run_task_trial

        return TaskRun(run_task_trial(task, trial, self.fingers_for, name, seed))


def oracle_fingers(script: TrialScript, t_s: float) -> np.ndarray:
    """The trial script's own grasp posture: the glove-level ground truth."""
    return script.oracle_fingers(t_s)


@dataclass(frozen=True)
class Oracle(ScriptedController):
    """The script's own fingers, the reference every other controller is compared with."""

    def fingers_for(self, category: str, trial: int) -> FingerSource:
        return oracle_fingers


@dataclass(frozen=True)
class EmgControl(ScriptedController):
    """A checkpoint's decoding error on synthetic grasp trials, replayed on the oracle."""

    bank: EmgErrorBank
    checkpoint: str

    def fingers_for(self, category: str, trial: int) -> FingerSource:
        return self.bank.source_for(category, trial)

    def describe(self) -> dict[str, Any]:
        return {"checkpoint": self.checkpoint, "kind": self.bank.model_kind,
                "source": self.bank.emg_source, "mae_rad": self.bank.mae_rad,
                "trials_per_category": {k: len(v) for k, v in self.bank.trials.items()}}


def emg_control(checkpoint: str | Path, emg_session: str | Path | None = None,
                side: str = "right",
                progress: Callable[[str], None] | None = None) -> EmgControl:
    """EMG control from a checkpoint, on `emg_session` or a synthetic held-out session."""
    from dexemg_cli.sim.emg import build_error_bank
    from dexemg_cli.sim.hand import sim_hand

    # the error bank is measured on the built-in hand's labels (the table on another hand
    # runs EMG through the teleop loop instead: `sim bench --loop --hand`)
    bank = build_error_bank(checkpoint, sim_hand("wave22", side).joint_names, emg_session,
                            progress=progress)
    return EmgControl(bank, str(checkpoint))

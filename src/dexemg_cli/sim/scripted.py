"""The scripted controllers: a finger source played on the trial script (`ScriptedController`).

The oracle (the script's own fingers, the reference every row is compared with) and error
replay (`EmgControl`: a checkpoint's decoding error measured on synthetic grasp trials, replayed
on the oracle). They implement the `Controller` protocol (`sim.controllers`) on top of the
scripted runners: `bench.run_trial` for the grasp table, `tasks.run_task_trial` for the
long-horizon tasks.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dexemg_cli.sim.bench import run_trial
from dexemg_cli.sim.bench_types import BenchConfig, TrialSetup
from dexemg_cli.sim.controllers import FingerSource, GraspRun, TaskRun, oracle_fingers
from dexemg_cli.sim.tasks import run_task_trial

if TYPE_CHECKING:
    from dexemg_cli.sim.emg import EmgErrorBank


class ScriptedController(ABC):
    """A controller that plays the trial script with its own finger source (`fingers_for`);
    the wrist follows the script. Subclasses say how the fingers move."""

    @abstractmethod
    def fingers_for(self, category: str, trial: int) -> FingerSource:
        """The finger source for trial `trial` of object category `category`."""

    def describe(self) -> dict[str, Any]:
        return {}

    def grasp_trial(self, name: str, setup: TrialSetup, config: BenchConfig) -> GraspRun:
        fingers = self.fingers_for(setup.obj.grasp_category, setup.trial)
        return GraspRun(run_trial(setup, fingers, name, config.side, config.hand))

    def task_trial(self, name: str, task: str, trial: int, seed: int) -> TaskRun:
        return TaskRun(run_task_trial(task, trial, self.fingers_for, name, seed))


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

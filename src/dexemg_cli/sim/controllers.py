"""Who moves the fingers in a benchmark trial: the `Controller` protocol and the shipped two.

The grasp-and-place table and the long-horizon tasks run every trial once per controller. A
controller hands out one `FingerSource` per trial (so it can prepare per-trial data, as EMG
control does) and describes itself for the report. A new controller implements these two
methods; the benchmark code does not change.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from dexemg_cli.sim.emg import EmgErrorBank
    from dexemg_cli.sim.script import TrialScript

FingerSource = Callable[["TrialScript", float], np.ndarray]
"""Finger command (22,) in the scene's joint order at time t_s of a trial."""


@runtime_checkable
class Controller(Protocol):
    """Finger commands for benchmark trials."""

    def fingers_for(self, category: str, trial: int) -> FingerSource:
        """The finger source for trial `trial` of object category `category`."""
        ...

    def describe(self) -> dict[str, Any]:
        """What the report records about this controller (JSON-able; {} for nothing)."""
        ...


def oracle_fingers(script: TrialScript, t_s: float) -> np.ndarray:
    """The trial script's own grasp posture: the glove-level ground truth."""
    return script.oracle_fingers(t_s)


@dataclass(frozen=True)
class Oracle:
    """The script's own fingers, the reference every other controller is compared with."""

    def fingers_for(self, category: str, trial: int) -> FingerSource:
        return oracle_fingers

    def describe(self) -> dict[str, Any]:
        return {}


@dataclass(frozen=True)
class EmgControl:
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

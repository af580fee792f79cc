"""What a trial through the teleop loop returns: the benchmark's row and what the loop did.

Plain frozen records (`LoopTrialResult` for a grasp-and-place trial, `LoopTaskResult` for a
long-horizon one), below the runners that fill them and the tables that read them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

from dexemg_cli.sim.bench_types import TaskResult, TrialResult
from dexemg_cli.sim.emg_draw import EmgDraw

if TYPE_CHECKING:
    from dexemg_cli.teleop.loop import TeleopSummary


@dataclass(frozen=True)
class CommandCheck:
    """Every command the simulator received, checked against the robot's limits."""

    commands: int = 0
    nonfinite: int = 0
    max_limit_excess_rad: float = 0.0  # largest excursion beyond a joint limit (0 = none)

    def add(self, finite: bool, excess_rad: float) -> CommandCheck:
        """The check with one more command (`excess_rad`: its largest excursion)."""
        return CommandCheck(self.commands + 1, self.nonfinite + (not finite),
                            max(self.max_limit_excess_rad, excess_rad))


@dataclass(frozen=True)
class PhaseError:
    """Decoded command vs plan over one phase: mean |error| and mean signed closing error."""

    ticks: int
    abs_rad: float
    closing_rad: float


@dataclass(frozen=True)
class SweepReport:
    """How a wiping pick's sweep ended: its coverage (None: it never ended) and, when the
    sponge was lost, when (trial time s), how (slip, let go, released), in which stroke and
    phase, how far it had drifted (mm) and how long after it had crept `slip_m` (s)."""

    coverage: float | None = None
    lost_s: float | None = None
    lost_how: str | None = None
    lost_in: str | None = None
    drift_mm: float | None = None
    creep_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        lost = ({} if self.lost_how is None else
                {"lost_s": self.lost_s, "lost_how": self.lost_how, "lost_in": self.lost_in,
                 "drift_mm": self.drift_mm, "creep_s": self.creep_s})
        return {**({} if self.coverage is None else {"coverage": self.coverage}), **lost}


@dataclass(frozen=True)
class PickReport:
    """One grasp attempt of a long-horizon loop trial: grasped, dropped (packaging; None for
    wiping, whose loss is in `sweep`), and for wiping how its sweep ended (None: no sweep)."""

    grasped: bool
    dropped: bool | None = None
    sweep: SweepReport | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"grasped": self.grasped,
                **({} if self.dropped is None else {"dropped": self.dropped}),
                **({} if self.sweep is None else self.sweep.as_dict())}


@dataclass(frozen=True)
class LoopTrialResult:
    """One closed- or open-loop EMG trial: the benchmark's result plus what the loop did."""

    result: TrialResult
    attempts_used: int
    one_shot_success: bool
    one_shot_grasped: bool
    one_shot_dropped: bool
    reactions: tuple[tuple[float, str], ...]  # (trial time s it acts, kind)
    teleop: TeleopSummary  # what the teleop loop did (ticks, timing, safety counters)
    commands: CommandCheck
    emg_user: EmgDraw
    hold_error_rad: float  # mean |command − plan| while the first attempt holds (nan: never)
    hold_closing_error_rad: float  # signed, along the grasp's closing direction
    cpu_time_s: float = float("nan")  # this process's CPU time for the trial (all threads)
    # mean command and plan (joint order of the scene) over the first attempt's hold (() never)
    hold_posture_rad: tuple[float, ...] = ()
    hold_plan_rad: tuple[float, ...] = ()
    # mean decoded grip effort and closure it added over the first attempt's lift and
    # transport (nan: no effort output, or no hold)
    hold_effort: float = float("nan")
    hold_effort_closure_rad: float = float("nan")

    def as_dict(self) -> dict:
        return {**asdict(self.result), "attempts_used": self.attempts_used,
                "one_shot_success": self.one_shot_success,
                "one_shot_grasped": self.one_shot_grasped,
                "one_shot_dropped": self.one_shot_dropped,
                "reactions": [list(r) for r in self.reactions],
                "teleop": self.teleop.as_dict(), "commands": asdict(self.commands),
                "emg_user": asdict(self.emg_user),
                "hold_error_rad": self.hold_error_rad,
                "hold_closing_error_rad": self.hold_closing_error_rad,
                "hold_posture_rad": list(self.hold_posture_rad),
                "hold_plan_rad": list(self.hold_plan_rad),
                "hold_effort": self.hold_effort,
                "hold_effort_closure_rad": self.hold_effort_closure_rad,
                "cpu_time_s": self.cpu_time_s}


@dataclass(frozen=True)
class LoopTaskResult:
    """One long-horizon trial through the loop: the task's result (judged as the oracle's) and
    what happened on the way: the operator's reactions, each pick's fate, decoding error per
    phase, the teleop statistics and the check of every command the simulator received."""

    result: TaskResult
    teleop: TeleopSummary
    commands: CommandCheck
    reactions: tuple[tuple[float, str, str], ...]  # (trial time s, kind, phase it was seen in)
    picks: tuple[PickReport, ...]  # per grasp attempt
    phase_error: dict[str, PhaseError]  # per phase (decoded command vs plan)

    def as_dict(self) -> dict:
        return {**asdict(self.result), "teleop": self.teleop.as_dict(),
                "commands": asdict(self.commands),
                "reactions": [list(r) for r in self.reactions],
                "picks": [p.as_dict() for p in self.picks],
                "phase_error": {ph: asdict(e) for ph, e in self.phase_error.items()}}

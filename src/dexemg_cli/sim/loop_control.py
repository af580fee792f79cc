"""The EMG loop as a benchmark `Controller`, and the loop sections of the benchmark reports.

`LoopControl` runs each trial of its row (the glove, emg-open, emg-closed, with `EFFORT` /
`LATCH`) through the real teleop loop with the operator in it (`sim.loop_trial`,
`sim.loop_tasks`), beside the scripted controllers and judged by the same judges.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim import bench
from dexemg_cli.sim.bench_types import BenchConfig, TrialSetup
from dexemg_cli.sim.controllers import GraspRun, TaskRun
from dexemg_cli.sim.loop_results import LoopTaskResult, LoopTrialResult
from dexemg_cli.sim.loop_spec import (
    CONTROLS,
    GLOVE,
    LoopBench,
    check_controls,
    control_spec,
    loop_controls,
)
from dexemg_cli.sim.loop_tables import loop_report
from dexemg_cli.sim.loop_tasks import LONG_HORIZON
from dexemg_cli.sim.loop_trial import run_loop_trial
from dexemg_cli.sim.tasks import run_task_trials


@dataclass(frozen=True)
class LoopControl:
    """One loop control as a benchmark `Controller` (`sim.controllers`): `control` (the glove,
    emg-open, emg-closed, with `EFFORT` / `LATCH`; `loop_spec.parse_control`) runs each trial
    through the real teleop loop on `spec`, with the operator in it, and is judged by the same
    judges as the scripted controllers. Its row in the tables is named after the control."""

    spec: LoopBench
    control: str

    def __post_init__(self) -> None:
        check_controls((self.control,), self.spec)

    def _row(self, name: str) -> None:
        if name != self.control:
            raise DexemgError(f"the loop control {self.control!r} runs as the row "
                              f"{self.control!r}, not {name!r}")

    def grasp_trial(self, name: str, setup: TrialSetup,
                    config: BenchConfig) -> GraspRun:
        self._row(name)
        if self.spec.episodes is not None and self.control != GLOVE:  # the glove row is no
            from dexemg_cli.sim.episode import record_trial  # EMG episode

            run = record_trial(setup, control_spec(self.spec, self.control), self.control,
                               self.spec.episodes)
        else:
            run = run_loop_trial(setup, self.spec, self.control)
        return GraspRun(run.result, run)

    def task_trial(self, name: str, task: str, trial: int, seed: int) -> TaskRun:
        self._row(name)
        if task not in LONG_HORIZON:
            raise DexemgError(f"no teleop-loop run of task {task!r}; "
                              f"choose {', '.join(LONG_HORIZON)}")
        run = LONG_HORIZON[task](trial, self.spec, self.control, seed)
        return TaskRun(run.result, run)

    def describe(self) -> dict[str, Any]:
        return {}  # the loop rows are reported together (`grasp_loop_report`)


def loop_controllers(spec: LoopBench, controls: Sequence[str]) -> dict[str, LoopControl]:
    """The loop controls `controls` on `spec`, named as their rows."""
    check_controls(controls, spec)
    return {c: LoopControl(spec, c) for c in controls}


def run_loop_benchmark(config: BenchConfig, spec: LoopBench,
                       controls: Sequence[str] = CONTROLS,
                       progress: Any = None, jobs: int = 1) -> list[LoopTrialResult]:
    """Every (control, condition, category, trial) of `config` through the teleop loop
    (`bench.run_benchmark` with the `LoopControl`s): what the loop did in each.

    emg-open: the operator executes the plan and never reacts (and so never retries);
    emg-closed: the operator of `spec.reaction`. Same trial setups as the oracle's. `jobs`
    worker processes run trials side by side (each trial is deterministic on its own simulated
    clock, so the results do not depend on it; the loop uses one torch thread per process).
    """
    if jobs < 1:
        raise DexemgError("jobs must be at least 1")
    controllers = loop_controllers(spec, controls)
    return bench.run_benchmark(config, controllers, progress, jobs).loop_trials


def run_loop_task(task: str, trials: int, spec: LoopBench, seed: int = 0,
                  progress: Any = None, glove: bool = False) -> dict:
    """A long-horizon task through the teleop loop, on the oracle's trials: the glove row when
    `glove` (the operator's glove retargeted, no EMG: the EMG rows' ceiling), then the EMG
    controls when `spec` names a checkpoint (emg-open: no reaction; emg-closed:
    `spec.reaction`; `loop_spec.loop_controls`); the report section of `task_loop_report`."""
    if task not in LONG_HORIZON:
        raise DexemgError(f"no teleop-loop run of task {task!r}; choose {', '.join(LONG_HORIZON)}")
    controls = loop_controls(spec, glove)
    if not controls:
        raise DexemgError("no loop rows to run: add the glove row or give a checkpoint")
    controllers = loop_controllers(spec, controls)
    runs = run_task_trials(task, trials, controllers, seed, progress)
    report = task_loop_report([r.loop for r in runs if r.loop is not None], controllers)
    assert report is not None  # the controllers are loop controls
    return report


def _loop_controls(controllers: Mapping[str, Any]) -> dict[str, LoopControl]:
    return {n: c for n, c in controllers.items() if isinstance(c, LoopControl)}


def grasp_loop_report(result: bench.BenchResult,
                      controllers: Mapping[str, Any]) -> dict[str, Any] | None:
    """The grasp report's `loop` section: the loop rows' one-shot and with-retry table, their
    comparisons, grasp discrimination, safety summary and every trial; None without a loop
    control among `controllers`."""
    loops = _loop_controls(controllers)
    if not loops:
        return None
    spec = next(iter(loops.values())).spec
    return {"model": None if spec.model is None else str(spec.model),
            **_spec_entries(spec), "controls": list(loops), **loop_report(result.loop_trials)}


def task_loop_report(rows: Sequence[LoopTaskResult],
                     controllers: Mapping[str, Any]) -> dict[str, Any] | None:
    """A long-horizon report's `loop` section: Grasp / Execution / One-shot / With-retry counts,
    attempts and corrections per loop control, every trial with its teleop statistics; None
    without a loop control among `controllers`."""
    loops = _loop_controls(controllers)
    if not loops:
        return None
    table: dict = {}
    for control in loops:
        mine = [r for r in rows if r.result.controller == control]
        counts = {"trials": len(mine), "grasp": 0, "execution": 0, "one_shot": 0,
                  "with_retry": 0, "attempts": 0, "corrections": 0}
        for trial in mine:
            for key in ("grasp", "execution", "one_shot", "with_retry"):
                counts[key] += bool(getattr(trial.result, key))
            counts["attempts"] += trial.result.attempts
            counts["corrections"] += sum(kind in ("squeeze", "tighten")
                                         for _, kind, _ in trial.reactions)
        table[control] = counts
    sim_s = sum(r.result.sim_time_s for r in rows)
    wall_s = sum(r.result.wall_time_s for r in rows)
    spec = next(iter(loops.values())).spec
    return {"model": None if spec.model is None else str(spec.model), **_spec_entries(spec),
            "table": table,
            "x_realtime": sim_s / wall_s if wall_s else 0.0,
            "trials": [r.as_dict() for r in rows]}


def _spec_entries(spec: LoopBench) -> dict[str, Any]:
    """The report's `emg_user` (whose EMG the EMG rows decode), `ensemble` entry (the
    checkpoints decoding beside `model`) and `glove_retarget_config` (the glove row's
    retargeter when not the hand's own), each only where it applies."""
    out: dict[str, Any] = {} if spec.model is None else {
        "emg_user": {"user": spec.user.user, "session": spec.user.session}}
    if spec.ensemble:
        out["ensemble"] = [str(p) for p in spec.ensemble]
    if spec.retarget_config is not None:
        out["glove_retarget_config"] = str(spec.retarget_config)
    return out

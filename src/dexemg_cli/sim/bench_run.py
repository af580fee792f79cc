"""One `dexemg sim bench` run: the grasp-and-place table or a long-horizon task, every controller,
reports written.

Outputs are checked before any trial runs (a benchmark takes minutes), written through a
temporary file, and never overwritten without `force`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import (
    check_output_path,
    make_output_dir,
    removed_on_failure,
    write_text_atomic,
)
from dexemg_cli.sim.bench import BenchConfig, BenchResult, run_benchmark
from dexemg_cli.sim.controllers import Controller
from dexemg_cli.sim.tasks import TASKS, run_task

GRASP_TASK = "grasp"
GRASP_REPORTS = ("bench.json", "bench.md", "bench.png")


@dataclass(frozen=True)
class BenchRun:
    """What one run produced: `payload` is what the JSON report holds (trials included)."""

    task: str
    payload: dict[str, Any]
    grasp: BenchResult | None  # the grasp-and-place table; None for a long-horizon task
    written: tuple[Path, ...]


def output_paths(task: str, output: Path | None) -> tuple[Path, ...]:
    """The report files a run of `task` writes into `output`."""
    if output is None:
        return ()
    names = GRASP_REPORTS if task == GRASP_TASK else (f"{task}.json",)
    return tuple(output / name for name in names)


def loop_controls(loop: Any, glove: bool = True) -> tuple[str, ...]:
    """The teleop-loop rows a grasp table gets from `loop` (an `emg_loop.LoopBench`): the glove
    row when `glove`, the EMG rows when it names a checkpoint (`emg_loop.emg_controls`: with
    `loop.effort` also emg-closed+effort; each latched, `+latch`, when `loop.latch`)."""
    from dexemg_cli.sim.emg_loop import GLOVE, emg_controls

    if loop is None:
        return ()
    return ((GLOVE,) if glove else ()) + (emg_controls(loop) if loop.model is not None else ())


def check_bench(task: str, output: Path | None, force: bool) -> None:
    """Refuse an unknown task or existing reports before minutes of work."""
    if task != GRASP_TASK and task not in TASKS:
        raise DexemgError(f"unknown task {task!r}; choose grasp or one of {', '.join(TASKS)}")
    if output is not None and output.exists():
        for path in output_paths(task, output):
            check_output_path(path, force)


def run_bench(
    task: str,
    config: BenchConfig,
    controllers: Mapping[str, Controller],
    output: Path | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    loop: Any = None,
    jobs: int = 1,
    glove: bool = True,
) -> BenchRun:
    """Run `task` for every controller; write the reports into `output` when given.

    loop: an `emg_loop.LoopBench` adds the rows that run through the real teleop loop on the
    same trials: `glove` (the operator's glove retargeted, no EMG; when `glove`) and, when it
    names a checkpoint, emg-open and emg-closed (synthetic EMG of a held-out user); `jobs`
    worker processes run those trials side by side. The glove row runs on the grasp table
    only."""
    from dexemg_cli.sim.bench_report import write_reports

    check_bench(task, output, force)
    descriptions = {name: c.describe() for name, c in controllers.items()}
    described = {name: d for name, d in descriptions.items() if d}
    if task == GRASP_TASK:
        result = run_benchmark(config, controllers, progress=progress)
        controls = loop_controls(loop, glove)
        if controls:
            from dexemg_cli.sim.emg_loop import (
                loop_comparisons,
                loop_discrimination,
                loop_summary,
                loop_table,
                run_loop_benchmark,
            )

            rows = run_loop_benchmark(config, loop, controls, progress=progress, jobs=jobs)
            result.trials.extend(r.result for r in rows)
            table = loop_table(rows)
            described["loop"] = {"model": None if loop.model is None else str(loop.model),
                                 "controls": list(controls), "summary": loop_summary(rows),
                                 "table": table, "comparisons": loop_comparisons(table),
                                 "grasp_discrimination": loop_discrimination(rows),
                                 "trials": [r.as_dict() for r in rows]}
        payload = result.to_json()
        payload.update(described)
        written = () if output is None else tuple(
            write_reports(result, output, force, described).values())
        return BenchRun(task, payload, result, written)
    payload = run_task(task, config.trials, controllers, config.seed, progress)
    payload.update(described)
    if loop is not None and loop.model is not None:
        from dexemg_cli.sim.emg_loop import run_loop_task

        loop_run = run_loop_task(task, config.trials, loop, config.seed, progress)
        payload["table"].update(loop_run["table"])
        payload["loop"] = loop_run
    written = output_paths(task, output)
    if output is not None:
        with removed_on_failure(output):
            make_output_dir(output)
            write_text_atomic(written[0], json.dumps(payload, indent=2) + "\n", force)
    return BenchRun(task, payload, None, written)

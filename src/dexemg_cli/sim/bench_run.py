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
from dexemg_cli.sim.bench import BenchResult, run_benchmark
from dexemg_cli.sim.bench_types import BenchConfig
from dexemg_cli.sim.controllers import Controller
from dexemg_cli.sim.tasks import TASKS, run_task_trials, task_payload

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
    jobs: int = 1,
) -> BenchRun:
    """Run `task` for every controller; write the reports into `output` when given.

    Scripted controllers and loop controls (`loop_control.LoopControl`: the glove, emg-open,
    emg-closed, ...; `loop_controllers`) run side by side on the same trials; the loop rows
    also get the report's `loop` section. `jobs` worker processes run the grasp table's
    trials side by side."""
    from dexemg_cli.sim.bench_report import write_reports
    from dexemg_cli.sim.loop_control import grasp_loop_report, task_loop_report

    check_bench(task, output, force)
    descriptions = {name: c.describe() for name, c in controllers.items()}
    described = {name: d for name, d in descriptions.items() if d}
    if task == GRASP_TASK:
        result = run_benchmark(config, controllers, progress=progress, jobs=jobs)
        loop = grasp_loop_report(result, controllers)
        if loop is not None:
            described["loop"] = loop
        payload = result.to_json()
        payload.update(described)
        written = () if output is None else tuple(
            write_reports(result, output, force, described).values())
        return BenchRun(task, payload, result, written)
    runs = run_task_trials(task, config.trials, controllers, config.seed, progress)
    payload = task_payload(task, [r.result for r in runs if r.loop is None])
    payload.update(described)
    loop = task_loop_report([r.loop for r in runs if r.loop is not None], controllers)
    if loop is not None:
        payload["table"].update(loop["table"])
        payload["loop"] = loop
    written = output_paths(task, output)
    if output is not None:
        with removed_on_failure(output):
            make_output_dir(output)
            write_text_atomic(written[0], json.dumps(payload, indent=2) + "\n", force)
    return BenchRun(task, payload, None, written)

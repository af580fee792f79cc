"""`dexemg train`: fit EMG2Pose or a baseline on labelled sessions."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.table import Table

from dexemg_cli.console import console, progress, set_quiet
from dexemg_cli.durations import parse_duration_s
from dexemg_cli.errors import DexemgError
from dexemg_cli.options import SEED_MAX, check_range

if TYPE_CHECKING:
    from rich.progress import TaskID


class _RichReporter:
    """Renders training progress: a bar per epoch with the running loss, then a summary row."""

    def __init__(self) -> None:
        self._progress = progress(transient=True)
        self._task: TaskID | None = None
        self._loss_sum = 0.0
        self._n = 0
        self._loading: TaskID | None = None

    def loading(self, fraction: float) -> None:
        if self._loading is None:
            self._progress.start()
            self._loading = self._progress.add_task("loading sessions", total=100)
        self._progress.update(self._loading, completed=100 * fraction)

    def epoch_start(self, epoch: int, epochs: int, batches: int) -> None:
        self._progress.start()
        if self._loading is not None:
            self._progress.remove_task(self._loading)
            self._loading = None
        self._task = self._progress.add_task(f"epoch {epoch}/{epochs}", total=batches)
        self._loss_sum, self._n = 0.0, 0

    def batch(self, loss: float) -> None:
        self._loss_sum += loss
        self._n += 1
        assert self._task is not None  # epoch_start comes first
        self._progress.update(self._task, advance=1,
                              description=f"loss {self._loss_sum / self._n:.4f}")

    def epoch_end(self, record: dict) -> None:
        if self._task is not None:
            self._progress.remove_task(self._task)
        val = record.get("val_mae_rad")
        val_txt = f"{val:.4f} rad" if val is not None else "—"
        star = " *" if record.get("best_epoch") == record["epoch"] else ""
        console.print(f"epoch {record['epoch']:>3}  train L1 {record['train_loss_rad']:.4f}  "
                      f"val MAE {val_txt}  {record['windows_per_s']:.0f} windows/s{star}")

    def close(self) -> None:
        self._progress.stop()


def train_cmd(
    data: list[Path] = typer.Argument(None, help="Session files, folders or a manifest.json."),
    out: Path = typer.Option(None, "--out", "-o", help="Run folder, e.g. runs/NAME."),
    config: Path = typer.Option(None, "--config", "-c", help="train.toml (see docs/model.md)."),
    model: str = typer.Option("emg2pose", "--model", help="emg2pose, ridge or mean."),
    epochs: int = typer.Option(None, "--epochs", help="Override [optim] epochs, 1 to 100000."),
    seed: int = typer.Option(None, "--seed", help="Override [optim] seed, 0 to 4294967295."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out."),
    describe: bool = typer.Option(False, "--describe",
                                  help="Print the model's sizes (and the data's) and exit."),
    device: str = typer.Option("auto", "--device", help="auto, cpu or cuda."),
    time_budget: str = typer.Option(None, "--time-budget", help="Stop after e.g. 20m."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing run folder."),
) -> None:
    """Train EMG2Pose (or the ridge / mean baseline) on sessions with /robot/joint_targets."""
    from dexemg_cli.train.config import load_train_config
    from dexemg_cli.train.loop import (
        MODEL_KINDS,
        describe_model,
        fit_model_config,
        load_dataset,
        train,
    )

    if model not in MODEL_KINDS:
        raise DexemgError(f"unknown --model {model!r}; choose from {', '.join(MODEL_KINDS)}")
    check_range("--epochs", epochs, 1, 100_000)
    check_range("--seed", seed, 0, SEED_MAX)
    budget_s = parse_duration_s(time_budget)
    cfg = load_train_config(config).with_overrides(epochs=epochs, seed=seed)
    if describe:
        model_cfg = cfg.model
        if data:
            ds = load_dataset(data, cfg, None)
            model_cfg = fit_model_config(cfg, ds)
            console.print(f"data: {len(ds.sessions)} labelled session(s), "
                          f"{ds.channels} channels at {ds.emg_rate_hz:g} Hz, "
                          f"{len(ds.joint_names)} joints; labelled frames train "
                          f"{ds.labelled_frames(ds.train)}, val {ds.labelled_frames(ds.val)}, "
                          f"test {ds.labelled_frames(ds.test)}")
        table = Table(title="EMG2Pose", show_header=False)
        for key, value in describe_model(model_cfg).items():
            table.add_row(key, f"{value:,}" if isinstance(value, int) else
                          (f"{value:g}" if isinstance(value, float) else str(value)))
        console.print(table)
        return
    if not data:
        raise DexemgError("no training data given; pass session files, folders or a manifest")
    if out is None:
        raise DexemgError("--out is required, e.g. --out runs/my-model")
    if int(os.environ.get("RANK", "0")) > 0:
        set_quiet(True)  # under torchrun only rank 0 reports
    reporter = _RichReporter()
    try:
        # A run is staged beside `out` and renamed into place when it ends: a failure
        # leaves nothing, Ctrl-C after a checkpoint keeps the run for --resume.
        result = train(data, out, cfg, model, resume=resume, force=force, device=device,
                       time_budget_s=budget_s, reporter=reporter)
    finally:
        reporter.close()
    best = result.best_val_mae_rad
    console.print(f"[bold green]done[/] ({result.stop_reason}): {result.kind} checkpoint "
                  f"{result.best_path}" + (f", best val MAE {best:.4f} rad" if best is not None
                                           else "") + _penalty_note(result))


def _penalty_note(result) -> str:
    """The ridge's L2 penalty and how it was chosen ('' for other models)."""
    if result.kind != "ridge":
        return ""
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.model.features import ridge_penalty_note

    baseline = load_checkpoint(result.best_path).baseline
    return ", " + ridge_penalty_note(baseline["alpha"],
                                     (baseline.get("alpha_selection") or {}).get("folds"))


def register(app: typer.Typer) -> None:
    app.command("train")(train_cmd)

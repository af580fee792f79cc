"""`dexemg calibrate`: adapt a trained EMG2Pose checkpoint to a new user or a new donning."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from dexemg_cli.console import console
from dexemg_cli.durations import parse_duration_s
from dexemg_cli.errors import DexemgError
from dexemg_cli.options import check_range


def calibrate_cmd(
    sessions: list[Path] = typer.Argument(None, help="The new user's / donning's session(s)."),
    model: Path = typer.Option(None, "--model", "-m", help="Trained checkpoint to adapt."),
    out: Path = typer.Option(None, "--out", "-o", help="Run folder for the adapted model."),
    emg_only: bool = typer.Option(False, "--emg-only",
                                  help="New donning, no labels: re-estimate the armband "
                                       "rotation and the normalisation from EMG alone."),
    no_rotation: bool = typer.Option(False, "--no-rotation",
                                     help="With --emg-only: normalisation only."),
    limit: str = typer.Option(None, "--limit",
                              help="Use only the first e.g. 2m of the labelled recording."),
    epochs: int = typer.Option(20, "--epochs",
                               help="Fine-tuning epochs (labelled), 1 to 100000."),
    lr: float = typer.Option(3e-4, "--lr", help="Fine-tuning learning rate (labelled), "
                             "above 0 and at most 10."),
    config: Path = typer.Option(None, "--config", "-c", help="train.toml for the fine-tuning."),
    device: str = typer.Option("auto", "--device", help="auto, cpu or cuda."),
    convert: bool = typer.Option(False, "--convert",
                                 help="Adapt a model made for this hand in another joint "
                                      "convention (a checkpoint from before hand "
                                      "fingerprints), converting it exactly first."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing run folder."),
) -> None:
    """Fine-tune a checkpoint on a short labelled recording of a new user, or (--emg-only)
    adapt it to a new donning from unlabelled EMG."""
    check_range("--epochs", epochs, 1, 100_000)
    check_range("--lr", lr, 0.0, 10.0, lo_open=True)
    if no_rotation and not emg_only:
        raise DexemgError("--no-rotation belongs to --emg-only (the donning adaptation); add "
                          "--emg-only or drop --no-rotation")
    if limit is not None and emg_only:
        raise DexemgError("--limit cuts the labelled recording; --emg-only uses all the EMG "
                          "given (drop --limit, or trim the session)")
    if model is None:
        raise DexemgError("pass --model CHECKPOINT to adapt")
    if not sessions:
        raise DexemgError("pass the new user's (or donning's) session file(s)")
    if out is None:
        raise DexemgError("--out is required, e.g. --out runs/user7")
    from dexemg_cli.model.checkpoint import read_models

    held = read_models(model)  # an ensemble file: its members
    members = held.members
    ckpt = members[0]
    if ckpt.kind != "emg2pose":
        raise DexemgError(f"{model} is a {ckpt.kind} checkpoint; calibrate adapts emg2pose "
                          "checkpoints (train a baseline on the new data instead)")
    if emg_only:
        _donning(tuple(_own_hand(m, model, convert) for m in members), sessions, out,
                 not no_rotation, force, held.half)
        return
    if len(members) > 1:
        raise DexemgError(f"{model} is an ensemble of {len(members)} models; fine-tuning "
                          "adapts one: calibrate each draw it was packed from, then pack the "
                          "results with `dexemg model ensemble` (--emg-only adapts an ensemble)")
    from dexemg_cli.train.config import load_train_config
    from dexemg_cli.train.loop import train

    cfg = load_train_config(config)
    if config is None:
        cfg = cfg.with_overrides(lr=lr, patience=5)
    cfg = cfg.with_overrides(epochs=epochs)
    # the labels' hand is read from the sessions; the model must be for it (or --convert)
    result = train(sessions, out, cfg, "emg2pose", force=force, device=device,
                   init=ckpt, limit_s=parse_duration_s(limit), convert_init=convert)
    best = result.best_val_mae_rad
    console.print(f"[bold green]calibrated[/] ({result.stop_reason}): "
                  f"{escape(str(result.best_path))}"
                  + (f", best val MAE {best:.4f} rad" if best is not None else ""))


def _own_hand(ckpt, model: Path, convert: bool):
    """With no labels to compare with, a checkpoint is checked against its own hand: one in
    wave22's legacy convention is refused (or converted with --convert)."""
    from dexemg_cli.model.hand import match_hand, trained_hand, wave22_fingerprint

    hand = trained_hand(ckpt)
    if hand is None or ckpt.hand is not None:
        return ckpt
    target = wave22_fingerprint(hand["side"])
    match = match_hand(ckpt, target, f"checkpoint {model}", convert)
    console.print(f"[dim]{escape(match.note)}[/]")
    return match.ckpt


def _donning(members: tuple, sessions: list[Path], out: Path, rotation: bool,
             force: bool, half: bool = False) -> None:
    """Adapt every member (one, or an ensemble's) to the new donning; an ensemble stays one
    file (`half`: stored as it was), each member re-fitted on the same EMG."""
    from dexemg_cli.io_utils import atomic_output_folder, check_output_folder
    from dexemg_cli.model.checkpoint import save_checkpoint, save_ensemble
    from dexemg_cli.train.calibrate import adapt_donning, read_emg
    from dexemg_cli.train.loop import holds_run

    target = out / "best.pt"
    check_output_folder(out, force, owned=holds_run, what="run folder")  # fail before work
    emg, rate = read_emg(sessions)
    cfg = members[0].config
    if abs(rate - cfg.emg_rate_hz) > 1e-3 * cfg.emg_rate_hz:
        raise DexemgError(f"the model expects EMG at {cfg.emg_rate_hz:g} Hz, the "
                          f"sessions are at {rate:g} Hz")
    fits = [adapt_donning(m, emg, rotation=rotation) for m in members]
    adapted = tuple(a for a, _ in fits)
    with atomic_output_folder(out, force, owned=holds_run, what="run folder") as tmp:
        if len(adapted) == 1:
            save_checkpoint(adapted[0], tmp / target.name)
        else:
            save_ensemble(adapted, tmp / target.name, note="adapted to a new donning",
                          half=half)
    fit = fits[0][1]
    rot = (f"armband rotation {fit.rotation_channels:+.1f} electrodes (profile correlation "
           f"{fit.correlation:.2f}), " if rotation else "")
    if len(adapted) > 1:
        rot = f"{len(adapted)} members, {rot}"
    console.print(f"[bold green]adapted[/] to the new donning: {rot}normalisation re-fitted on "
                  f"{emg.shape[0] / rate:.0f} s of EMG → {escape(str(target))}")


def register(app: typer.Typer) -> None:
    app.command("calibrate")(calibrate_cmd)

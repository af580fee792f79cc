"""`dexemg model`: look after checkpoints (convert one to its hand's current joint convention)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError

model_app = typer.Typer(help="Checkpoint tools: convert a model to its hand's joint convention.",
                        no_args_is_help=True)


@model_app.command("convert")
def convert_cmd(
    checkpoint: Path = typer.Argument(..., help="Checkpoint to convert."),
    out: Path = typer.Option(None, "--out", "-o", help="The converted checkpoint (a new file)."),
    hand: str = typer.Option("wave22", "--hand", help="The hand to convert for: a built-in "
                             "name (wave22), a folder from `dexemg hand import`, or a URDF."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing OUT."),
) -> None:
    """Write a copy of CHECKPOINT for HAND where an exact mapping exists (e.g. a wave22 model
    from before hand fingerprints: its six abduction joints negated in every output)."""
    from dexemg_cli.hands.fingerprint import hand_fingerprint
    from dexemg_cli.hands.robot import load_robot
    from dexemg_cli.io_utils import check_output_path
    from dexemg_cli.model import load_checkpoint, save_checkpoint
    from dexemg_cli.model.hand import match_hand, robot_side

    if out is None:
        raise DexemgError("pass --out NEW.pt for the converted checkpoint")
    if out.resolve() == checkpoint.resolve():
        raise DexemgError("--out must be a new file; the original checkpoint is kept as it is")
    check_output_path(out, force)
    ckpt = load_checkpoint(checkpoint)
    side = robot_side(tuple(ckpt.joint_names))
    if side is None:
        raise DexemgError(f"{checkpoint} predicts no robot hand's joints (e.g. "
                          f"{ckpt.joint_names[0]!r}); there is nothing to convert")
    target = hand_fingerprint(load_robot(hand, side))
    match = match_hand(ckpt, target, f"checkpoint {checkpoint}", convert=True)
    if not match.negated:
        console.print(f"{escape(str(checkpoint))} is already for {escape(target['name'])} "
                      f"({target['digest']}); nothing to convert")
        return
    save_checkpoint(match.ckpt, out, force=force)
    console.print(f"[bold green]converted[/]: {escape(match.note)} → {escape(str(out))}")


def register(app: typer.Typer) -> None:
    app.add_typer(model_app, name="model")

"""`dexemg model`: look after checkpoints: convert one to its hand's current joint convention,
pack trained draws into one ensemble file."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError

model_app = typer.Typer(help="Checkpoint tools: show what a model file holds, convert a model to "
                             "its hand's joint convention, pack draws into one ensemble file.",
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
    from dexemg_cli.model.checkpoint import read_models, save_checkpoint, save_ensemble
    from dexemg_cli.model.hand import match_hand, robot_side

    if out is None:
        raise DexemgError("pass --out NEW.pt for the converted checkpoint")
    if out.resolve() == checkpoint.resolve():
        raise DexemgError("--out must be a new file; the original checkpoint is kept as it is")
    check_output_path(out, force)
    held = read_models(checkpoint)  # an ensemble: every member, into a new ensemble
    members = held.members
    side = robot_side(tuple(members[0].joint_names))
    if side is None:
        raise DexemgError(f"{checkpoint} predicts no robot hand's joints (e.g. "
                          f"{members[0].joint_names[0]!r}); there is nothing to convert")
    target = hand_fingerprint(load_robot(hand, side))
    matches = [match_hand(m, target, f"checkpoint {checkpoint}", convert=True) for m in members]
    if not any(m.negated for m in matches):
        console.print(f"{escape(str(checkpoint))} is already for {escape(target['name'])} "
                      f"({target['digest']}); nothing to convert")
        return
    if held.info is None:
        save_checkpoint(matches[0].ckpt, out, force=force)
    else:
        save_ensemble(tuple(m.ckpt for m in matches), out, force=force, note=held.note,
                      half=held.half)
    note = next(m.note for m in matches if m.negated)
    console.print(f"[bold green]converted[/]: {escape(note)} → {escape(str(out))}")


@model_app.command("ensemble")
def ensemble_cmd(
    checkpoints: list[Path] = typer.Argument(..., help="Two or more checkpoints of one recipe "
                                             "(draws: the same data, other seeds)."),
    out: Path = typer.Option(None, "--out", "-o", help="The ensemble file (a new file)."),
    note: str = typer.Option("", "--note", help="How the draws were chosen, kept in the file."),
    half: bool = typer.Option(False, "--half", help="Store the network weights as float16: "
                              "half the size (for shipping), each weight rounded to 11 "
                              "significant bits; read back as float32."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing OUT."),
) -> None:
    """Pack trained draws into one file that decodes them together: every frame the mean of
    their poses and efforts. teleop, sim bench, eval and calibrate --emg-only take it wherever
    they take a checkpoint; streamed, draws of one configuration run as one batched network.

    The draws must decode the same joints at the same rate from the same EMG channels, for
    the same hand (one line names the first difference)."""
    from dexemg_cli.io_utils import check_output_path
    from dexemg_cli.model.checkpoint import load_models, save_ensemble

    if out is None:
        raise DexemgError("pass --out ENSEMBLE.pt for the packed file")
    if len(checkpoints) < 2:
        raise DexemgError("an ensemble needs at least two checkpoints")
    if any(out.resolve() == c.resolve() for c in checkpoints):
        raise DexemgError("--out must be a new file; the member checkpoints are kept as they are")
    check_output_path(out, force)
    loaded = [(m, path) for path in checkpoints for m in load_models(path)]
    members = tuple(m for m, _ in loaded)
    save_ensemble(members, out, force=force, note=note, half=half,
                  names=[str(path) for _, path in loaded])
    console.print(f"[bold green]packed[/] {len(members)} models ({members[0].kind}, "
                  f"{len(members[0].joint_names)} joints; {_streaming(members)}) → "
                  f"{escape(str(out))}")


@model_app.command("show")
def show_cmd(
    checkpoint: Path = typer.Argument(..., help="A checkpoint or an ensemble file."),
    as_json: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """What a model file holds: kind, size, EMG and pose rates, effort output, the hand it is
    for, and what it was trained on (subjects, sessions, epoch, validation MAE); for an
    ensemble file, each member and the file's note."""
    import json

    from dexemg_cli.model.checkpoint import read_models

    held = read_models(checkpoint)
    members, ensemble = held.members, held.info
    rows = [_member_facts(m) for m in members]
    if as_json:
        out = {"path": str(checkpoint), "bytes": checkpoint.stat().st_size, "models": rows,
               "ensemble": ensemble}
        console.print_json(json.dumps(out, default=str))
        return
    head = (f"ensemble of {len(members)} models ({_streaming(members)})"
            if ensemble is not None else f"{members[0].kind} checkpoint")
    console.print(f"[bold]{escape(str(checkpoint))}[/]: {head}, "
                  f"{checkpoint.stat().st_size / 1e6:.2f} MB")
    if ensemble is not None:
        console.print(f"  weights {ensemble.get('weights_dtype', 'float32')}, written by "
                      f"dexemg {ensemble.get('package_version')} at {ensemble.get('created_utc')}")
        if ensemble.get("note"):
            console.print(f"  note: {escape(str(ensemble['note']))}")
    first = rows[0]
    console.print(f"  {first['channels']} EMG channels at {first['emg_rate_hz']:g} Hz → "
                  f"{first['joints']} joints at {first['pose_rate_hz']:g} Hz; grip effort "
                  f"{'yes' if first['has_effort'] else 'no'}; hand {escape(str(first['hand']))}")
    for k, row in enumerate(rows):
        label = f"member {k + 1}" if len(rows) > 1 else "trained"
        mae = row["val_mae_rad"]
        console.print(
            f"  {label}: {row['parameters']:,} parameters, {len(row['train_sessions'])} training "
            f"session(s) of {', '.join(row['subjects']) or 'unrecorded subjects'}, epoch "
            f"{row['epoch']}, validation MAE {'–' if mae is None else f'{mae:.3f} rad'}, "
            f"commit {str(row['git_commit'])[:10]}")


def _member_facts(ckpt) -> dict:
    """One model's facts for `model show` (plain values, JSON-able)."""
    info, facts = ckpt.info, ckpt.describe()
    hand = ckpt.hand
    return {**facts, "hand": None if hand is None else f"{hand['name']} ({hand['digest']})",
            "subjects": list(info.subjects or ()),
            "train_sessions": list(info.sessions.train) if info.sessions else [],
            "val_sessions": list(info.sessions.val) if info.sessions else [],
            "epoch": info.epoch, "val_mae_rad": info.val_mae_rad,
            "git_commit": info.git_commit, "created_utc": info.created_utc,
            "conversions": len(info.conversions)}


def _streaming(members) -> str:
    """How teleop streams these members (`model.stacked.can_stack`)."""
    from dexemg_cli.model.stacked import can_stack

    return "one batched network when streamed" if can_stack(members) else "one model each"


def register(app: typer.Typer) -> None:
    app.add_typer(model_app, name="model")

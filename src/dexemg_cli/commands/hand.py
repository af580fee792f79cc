"""`dexemg hand show|export`: the built-in robot hands (joint table, URDF/MJCF export)."""

from __future__ import annotations

import shutil
from pathlib import Path

import typer
from rich import box
from rich.table import Table

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import atomic_output

hand_app = typer.Typer(help="Built-in robot hands: joint tables and model files.",
                       no_args_is_help=True)

_HANDS = ("wave22",)


def _hand(name: str):
    if name not in _HANDS:
        raise DexemgError(f"unknown hand {name!r}; built-in hands: {', '.join(_HANDS)}")
    from dexemg_cli.hands import wave22  # scipy and the generated model files: only when asked

    return wave22


@hand_app.command("show")
def show_cmd(
    name: str = typer.Argument("wave22", help="Built-in hand name."),
    side: str = typer.Option("right", "--side", help="right or left."),
) -> None:
    """Print the joint table (controller order, limits, efforts) and the keypoint frames."""
    # rows are in controller order, the order of every joint vector in session files
    hand = _hand(name)
    names = hand.joint_names(side)
    lower, upper = hand.joint_limits(side)
    eff = hand.efforts(side)
    title = f"{name} ({side}): {len(names)} joints"
    table = Table(box=box.SIMPLE_HEAD, pad_edge=False, title=title)
    table.add_column("joint", no_wrap=True, min_width=max(len(n) for n in names))
    for col in ("lower rad", "upper rad", "lower °", "upper °", "effort N·m"):
        table.add_column(col, justify="right", no_wrap=True)
    for i, n in enumerate(names):
        table.add_row(n, f"{lower[i]:.4f}", f"{upper[i]:.4f}",
                      f"{lower[i] * 57.29578:.1f}", f"{upper[i] * 57.29578:.1f}", f"{eff[i]:.3f}")
    console.print(table)
    console.print("frames: " + ", ".join(hand.frame_names(side)))
    console.print(f"URDF: {hand.urdf_path(side)}\nMJCF: {hand.mjcf_path(side)}")


@hand_app.command("export")
def export_cmd(
    name: str = typer.Argument("wave22", help="Built-in hand name."),
    urdf: Path | None = typer.Option(None, "--urdf", help="Write the URDF here."),
    mjcf: Path | None = typer.Option(None, "--mjcf", help="Write the MJCF here."),
    side: str = typer.Option("right", "--side", help="right or left."),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite existing files."),
) -> None:
    """Copy the hand's generated URDF and/or MJCF out of the package."""
    hand = _hand(name)
    if urdf is None and mjcf is None:
        raise DexemgError("nothing to export; pass --urdf PATH and/or --mjcf PATH")
    for src, dst in ((hand.urdf_path(side), urdf), (hand.mjcf_path(side), mjcf)):
        if dst is None:
            continue
        with atomic_output(dst, force) as tmp:
            shutil.copyfile(src, tmp)
        console.print(f"wrote {dst}")


def register(app: typer.Typer) -> None:
    app.add_typer(hand_app, name="hand")

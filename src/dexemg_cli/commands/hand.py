"""`dexemg hand show|export|import`: built-in hands (joint table, URDF/MJCF export) and
vendor URDFs turned into ready hand folders."""

from __future__ import annotations

import shutil
from pathlib import Path

import typer
from rich import box
from rich.markup import escape
from rich.table import Table

from dexemg_cli.console import console
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import atomic_output

hand_app = typer.Typer(help="Robot hands: joint tables, model files, importing a vendor URDF.",
                       no_args_is_help=True)

_HANDS = ("wave22",)


def _hand(name: str):
    if name not in _HANDS:
        raise DexemgError(f"unknown hand {name!r}; built-in hands: {', '.join(_HANDS)}")
    from dexemg_cli.hands import wave22  # scipy and the generated model files: only when asked

    return wave22


@hand_app.command("show")
def show_cmd(
    name: str = typer.Argument("wave22", help="Built-in hand name or an imported hand folder."),
    side: str = typer.Option("right", "--side", help="right or left."),
) -> None:
    """Print the joint table (controller order, limits, efforts) and the keypoint frames."""
    # rows are in controller order, the order of every joint vector in session files
    if Path(name).is_dir():
        _show_imported(Path(name))
        return
    hand = _hand(name)
    names = hand.joint_names(side)
    lower, upper = hand.joint_limits(side)
    eff = hand.efforts(side)
    _joint_table(f"{name} ({side}): {len(names)} joints", names, lower, upper, eff)
    console.print("frames: " + ", ".join(hand.frame_names(side)))
    console.print(f"URDF: {hand.urdf_path(side)}\nMJCF: {hand.mjcf_path(side)}")


def _show_imported(hand_dir: Path) -> None:
    from dexemg_cli.hands.imported import MJCF_FILE
    from dexemg_cli.hands.robot import load_robot

    robot = load_robot(hand_dir)
    model = robot.model
    eff = [model.effortLimit[model.joints[model.getJointId(n)].idx_v] for n in robot.joint_names]
    _joint_table(f"{robot.name} ({robot.side}): {robot.n_joints} joints", robot.joint_names,
                 robot.lower_rad, robot.upper_rad, eff)
    console.print(f"collision shapes: {len(robot.collision_model.geometryObjects)} "
                  f"({len(robot.proxied)} mesh proxies), {len(robot.allowed_pairs)} allowed pairs")
    for c in robot.couplings:
        console.print(f"coupling: {c.joint} = {c.multiplier:g}·{c.parent} + {c.offset:g} rad")
    console.print(f"URDF: {robot.urdf_path}\nMJCF: {hand_dir / MJCF_FILE}")


def _joint_table(title: str, names, lower, upper, eff) -> None:
    table = Table(box=box.SIMPLE_HEAD, pad_edge=False, title=title)
    table.add_column("joint", no_wrap=True, min_width=max(len(n) for n in names))
    for col in ("lower rad", "upper rad", "lower °", "upper °", "effort N·m"):
        table.add_column(col, justify="right", no_wrap=True)
    for i, n in enumerate(names):
        table.add_row(n, f"{lower[i]:.4f}", f"{upper[i]:.4f}",
                      f"{lower[i] * 57.29578:.1f}", f"{upper[i] * 57.29578:.1f}", f"{eff[i]:.3f}")
    console.print(table)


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


@hand_app.command("import")
def import_cmd(
    urdf: Path = typer.Argument(..., help="The vendor's URDF (mesh or primitive collisions)."),
    output: Path = typer.Option(..., "--output", "-o", help="Hand folder to write."),
    srdf: Path | None = typer.Option(
        None, "--srdf", help="Use this SRDF's disabled pairs instead of sampling them."),
    package_dir: list[Path] = typer.Option(
        [], "--package-dir", help="Folder that contains PKG (or PKG's package.xml) for "
        "package://PKG/… (repeatable; the URDF's parent folders and the package.xml above it "
        "are searched anyway)."),
    side: str | None = typer.Option(None, "--side", help="right or left (default: the URDF "
                                    "name, else the kinematics)."),
    proxy: str = typer.Option("auto", "--proxy", help="Collision proxies per mesh: auto "
                              "(capsule where it fits as well, else convex), convex, capsule."),
    max_vertices: int = typer.Option(32, "--max-vertices", help="Vertex bound of a convex "
                                     "proxy (≥ 8)."),
    wrist_rpy: tuple[float, float, float] | None = typer.Option(
        None, "--wrist-rpy", help="Override the detected wrist orientation (roll pitch yaw, "
        "rad, finite): the glove's wrist frame in the robot base frame."),
    samples: int = typer.Option(2000, "--samples", help="Random poses for the "
                                "allowed-collision matrix (≥ 20)."),
    mesh_scale: float | None = typer.Option(
        None, "--mesh-scale", help="Multiply every mesh's scale by this (> 0), e.g. 0.001 for "
        "meshes in millimetres written without a scale (default: as written, checked against "
        "the joints' size)."),
    force: bool = typer.Option(False, "--force", "-f", help="Replace OUTPUT if it exists."),
) -> None:
    """Turn a URDF into a hand folder: retarget configs, collision proxies, SRDF.

    Vendor packages import as shipped: their own <mujoco> block, package:// paths (the
    package.xml above the URDF names the package), mimic joints kept as couplings, and the
    package's own MJCF checked against the URDF when it ships one."""
    from dexemg_cli.hands.imported import import_hand

    if side is not None and side not in ("right", "left"):
        raise DexemgError(f"--side must be right or left, got {side!r}")
    with console.status("importing (fitting proxies, sampling collisions)"):
        r = import_hand(urdf, output, srdf=srdf, package_dirs=tuple(str(d) for d in package_dir),
                        side=side, proxy=proxy, max_vertices=max_vertices,
                        wrist_rpy=wrist_rpy, samples=samples, force=force,
                        mesh_scale=mesh_scale)
    table = Table(box=box.SIMPLE, pad_edge=False, show_header=False,
                  title=f"imported {r.urdf.name} → {r.hand_dir}")
    table.add_column(style="bold")
    table.add_column()
    rows = [
        ("joints / side", f"{r.joints} / {r.side}"),
        ("fingers", ", ".join(f"{f.name}: {f.tip}" + ("" if f.by_name else " (by geometry)")
                              for f in r.anatomy.fingers)),
        ("wrist_in_base_rpy", " ".join(f"{x:.4f}" for x in r.wrist_in_base_rpy)
         + (" (given)" if r.wrist_overridden else " (detected)")),
        ("proxies", ", ".join(f"{n} {k}" for k, n in sorted(r.proxy_kinds.items())) or "none"),
        ("proxy gap to mesh", f"max {r.proxy_gap_max_mm:.2f} mm, median "
                              f"{r.proxy_gap_median_mm:.2f} mm"),
        ("allowed pairs", ", ".join(f"{n} {k}" for k, n in r.allowed.items())
         + f"; {r.never_pairs} never in contact (still checked)"),
        ("mesh scale", r.mesh_scale),
        ("mimic couplings", ", ".join(f"{c.joint} = {c.multiplier:g}·{c.parent} "
                                      f"{'+' if c.offset >= 0 else '-'} {abs(c.offset):g}"
                                      for c in r.couplings) or "none"),
        ("vendor MJCF", r.vendor_mjcf),
        ("fused capsules", ", ".join(r.fused) or "none"),
        ("configs", ", ".join(r.configs)),
        ("time", f"{r.seconds:.1f} s"),
    ]
    for k, v in rows:
        table.add_row(k, escape(v))
    console.print(table)
    for w in r.warnings:
        console.print(f"[yellow]warning:[/] {escape(w)}")
    console.print(f"retarget with: dexemg retarget SESSION.mcap --robot {r.hand_dir}")


def register(app: typer.Typer) -> None:
    app.add_typer(hand_app, name="hand")

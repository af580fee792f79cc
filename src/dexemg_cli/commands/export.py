"""`dexemg export`: teleoperation data out, as ROS 2 bags and LeRobot datasets."""

from __future__ import annotations

from pathlib import Path

import typer

from dexemg_cli.console import console, progress

export_app = typer.Typer(
    help="Teleop logs and simulated episodes out: ROS 2 bags (MCAP) and LeRobot datasets.",
    no_args_is_help=True,
)


@export_app.command("ros2")
def ros2_cmd(
    source: Path = typer.Argument(..., help="Teleop log, simulated episode or retargeted "
                                  "session (.mcap)."),
    output: Path = typer.Option(..., "--output", "-o", help="The ROS 2 bag to write (.mcap)."),
    force: bool = typer.Option(False, "--force", "-f", help="Overwrite OUTPUT."),
) -> None:
    """Write a ROS 2 bag: JointState (commanded, measured), PoseStamped wrist, /tf hand base,
    Float32MultiArray EMG; ros2msg schemas, CDR, one MCAP file."""
    from dexemg_cli.export.ros2 import export_ros2

    with progress() as bar:
        task = bar.add_task("messages", total=None)
        result = export_ros2(source, output, force,
                             progress=lambda done, total: bar.update(task, completed=done,
                                                                     total=total))
    counts = ", ".join(f"{topic} {n}" for topic, n in result.messages.items())
    console.print(f"wrote {result.path} ({result.duration_s:.1f} s): {counts}")


@export_app.command("lerobot")
def lerobot_cmd(
    episodes: list[Path] = typer.Argument(..., help="Teleop logs or simulated episodes "
                                          "(.mcap files, or folders of them)."),
    output: Path = typer.Option(..., "--output", "-o", help="Dataset folder to create."),
    fps: int | None = typer.Option(None, "--fps", help="Frames per second, 1 to 1000 "
                                   "(default: the teleop command rate)."),
    task: str | None = typer.Option(None, "--task", help="Task text for every episode "
                                    "(default: the episode's own, else a generic one)."),
    repo_id: str = typer.Option("dexemg/teleop", "--repo-id", help="Dataset name stored in "
                                "its metadata (LeRobot's repo_id)."),
    force: bool = typer.Option(False, "--force", "-f", help="Replace OUTPUT."),
    video: bool | None = typer.Option(None, "--video/--no-video", help="Camera video of "
                                      "simulated episodes, rendered offscreen (default: when "
                                      "every episode is one)."),
    camera: str = typer.Option("overview", "--camera", help="Scene camera of the video: "
                               "overview or side."),
    camera_size: str = typer.Option("128", "--camera-size", help="Video frame size: N (square) "
                                    "or WIDTHxHEIGHT, even, 16 to 1920 pixels."),
) -> None:
    """Write a LeRobot dataset (format v3.0): state, action, EMG, wrist pose, camera video of
    simulated episodes, tasks, episode boundaries and success flags, as parquet files, MP4
    files and LeRobot metadata."""
    from dexemg_cli.export.lerobot import export_lerobot
    from dexemg_cli.export.video import VideoOptions, parse_size
    from dexemg_cli.options import check_range
    from dexemg_cli.sim.episode import SCENE_FRAMES

    check_range("--fps", fps, 1, 1000)
    width, height = parse_size(camera_size)
    options = VideoOptions(camera=camera, width=width, height=height)
    with progress() as bar:
        bar_id = bar.add_task("episodes", total=None)
        result = export_lerobot(episodes, output, fps=fps, task=task, repo_id=repo_id,
                                force=force, video=video, video_options=options,
                                frame_source=SCENE_FRAMES,
                                progress=lambda done, total: bar.update(bar_id, completed=done,
                                                                        total=total))
    console.print(f"wrote {result.path}: {result.episodes} episode(s), {result.frames} frames "
                  f"at {result.fps} fps ({result.duration_s:.1f} s)"
                  + (f", video {result.video}" if result.video else ""))


def register(app: typer.Typer) -> None:
    app.add_typer(export_app, name="export")

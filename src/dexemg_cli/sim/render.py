"""Offscreen images and videos of the scene (OSMesa on machines without a GPU).

MuJoCo picks its GL backend when it is first imported, so `MUJOCO_GL` must be set before that;
the package `__init__` sets `osmesa` when no display is available and nothing was chosen. Videos:
`.mp4` through the ffmpeg binary of `imageio-ffmpeg` (the `sim` extra), `.gif` through Pillow.
An oracle trial (`render_trial`) or a trial with EMG in the loop (`render_loop_trial`, with the
oracle beside it at the grasp instant) is rendered as it runs, from the trial's tick hook.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError

VIDEO_SUFFIXES = (".mp4", ".gif")
IMAGE_SUFFIXES = (".png",)
_MP4_NEEDS_EXTRA = ("writing .mp4 needs the sim extra (pip install 'dexemg-cli[sim]'); or "
                    "write a .gif")


def rendering_unavailable_reason() -> str | None:
    """None if an offscreen frame can be rendered here, else why not (used by tests to skip)."""
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string(
            '<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>'
        )
        renderer = mujoco.Renderer(model, 16, 16)
        renderer.close()
    except Exception as exc:  # any GL failure means "cannot render here"
        return (
            f"offscreen rendering unavailable ({type(exc).__name__}: {exc}); install Debian's "
            f"libosmesa6 and set MUJOCO_GL=osmesa (now {os.environ.get('MUJOCO_GL', 'unset')})"
        )
    return None


class FrameRenderer:
    """Renders RGB frames of a scene from a named camera; close() frees the GL context."""

    def __init__(self, model, width: int = 640, height: int = 480, camera: str = "overview"):
        import mujoco

        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            raise DexemgError(f"unknown camera {camera!r}; the scene has 'overview' and 'side'")
        # The offscreen buffer is sized by the model (1280 × 960 in the scene); grow it to the
        # frame asked for, so every size the options allow renders.
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), int(width))
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), int(height))
        try:
            self._renderer = mujoco.Renderer(model, height, width)
        except Exception as exc:
            raise DexemgError(
                f"cannot render offscreen ({exc}); install libosmesa6 and set MUJOCO_GL=osmesa"
            ) from exc
        self._camera = camera

    def render(self, data) -> np.ndarray:
        """One frame (height, width, 3) uint8."""
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()


def write_png(path: Path, frame: np.ndarray) -> None:
    """Save one RGB frame as PNG."""
    from PIL import Image

    Image.fromarray(frame).save(path, format="PNG")


def write_video(path: Path, frames: Sequence[np.ndarray], fps: float, suffix: str) -> None:
    """Save frames as MP4 (H.264 via imageio-ffmpeg's ffmpeg) or GIF (Pillow)."""
    if not frames:
        raise DexemgError("no frames to write")
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, format="GIF", save_all=True, append_images=images[1:],
            duration=int(round(1000 / fps)), loop=0,
        )
        return
    try:
        import imageio_ffmpeg
    except ImportError:
        raise DexemgError(_MP4_NEEDS_EXTRA) from None
    height, width, _ = frames[0].shape
    command = [
        imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f", "rawvideo",
        "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{fps:g}", "-i", "-",
        "-an", "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(path),
    ]
    process = subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    assert process.stdin is not None
    for frame in frames:
        process.stdin.write(np.ascontiguousarray(frame).tobytes())
    process.stdin.close()
    stderr = process.stderr.read().decode(errors="replace") if process.stderr else ""
    if process.wait() != 0:
        raise DexemgError(f"ffmpeg failed writing {path}: {stderr.strip()[:200]}")


def grasp_instant_s() -> float:
    """Trial time when the object is in hand: the end of the lift (reach + grasp + lift), where
    the benchmark judges "grasped"; the default PNG moment and the side-by-side still's."""
    from dexemg_cli.sim.script import PHASES_S

    return float(sum(d for _, d in PHASES_S[:3]))


def _font(size_px: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: one small bitmap font
        return ImageFont.load_default()


def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """`frame` with `text` in its top-left corner, white on a dark band (so it reads on the
    table and on the sky alike)."""
    from PIL import Image, ImageDraw

    height = frame.shape[0]
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    font = _font(max(8, height // 20))
    pad = max(2, height // 80)
    left, top, right, bottom = draw.textbbox((pad, pad), text, font=font)
    draw.rectangle((0, 0, right + pad, bottom + pad), fill=(0, 0, 0, 150))
    draw.text((pad, pad), text, font=font, fill=(255, 255, 255, 255))
    return np.asarray(image)


def side_by_side(panels: Sequence[tuple[str, np.ndarray]]) -> np.ndarray:
    """Labelled frames of equal size in one row (same total width), a thin white line between."""
    row = np.concatenate([label_frame(frame, text) for text, frame in panels], axis=1)
    width = panels[0][1].shape[1]
    line = max(1, width // 320)
    for k in range(1, len(panels)):
        row[:, k * width - line:k * width + line] = 255
    return row


@dataclass
class TrialFrames:
    """What one trial contributes to a render as it runs (fed from its tick hook): a video's
    frames every 1/fps s of trial time from 0 to `until_s`, and the frame at `still_s`.

    One GL context and one render per tick that needs a frame, shared by the video and the
    still. `label`: text drawn on the video frames, with the trial time."""

    width: int
    height: int
    camera: str
    fps: float | None = None  # None: no video
    still_s: float | None = None  # None: no still
    until_s: float | None = None
    label: str = ""
    video: list[np.ndarray] = field(default_factory=list)
    still: np.ndarray | None = None
    _renderer: Any = field(default=None, init=False, repr=False)
    _next_s: float = field(default=0.0, init=False, repr=False)

    def on_tick(self, scene, t_s: float) -> None:
        if self._renderer is None:
            self._renderer = FrameRenderer(scene.model, self.width, self.height, self.camera)
        need_still = self.still is None and self.still_s is not None and t_s >= self.still_s
        need_video = (self.fps is not None and t_s >= self._next_s
                      and (self.until_s is None or t_s <= self.until_s + 1e-9))
        if not (need_still or need_video):
            return
        frame = self._renderer.render(scene.data)
        if need_still:
            self.still = frame
        if need_video and self.fps is not None:  # need_video implies a frame rate
            self.video.append(label_frame(frame, f"{self.label}  {t_s:4.1f} s")
                              if self.label else frame)
            self._next_s += 1.0 / self.fps

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _check_output(output: Path, suffixes: tuple[str, ...] = IMAGE_SUFFIXES + VIDEO_SUFFIXES,
                  what: str = "a .png image or a .mp4 / .gif video") -> str:
    """The output's suffix, if it is one of `suffixes` and its encoder is installed: checked
    before a trial is simulated, not after."""
    suffix = output.suffix.lower()
    if suffix not in suffixes:
        raise DexemgError(f"{output}: write {what}")
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise DexemgError(_MP4_NEEDS_EXTRA) from None
    return suffix


def _check_size(width: int, height: int) -> None:
    if width < 16 or height < 16 or width % 2 or height % 2:
        raise DexemgError("--width and --height must be even and at least 16 pixels")


def _check_request(output: Path, width: int, height: int, until_s: float | None) -> str:
    """What every render refuses before a trial is simulated; returns the output's suffix."""
    suffix = _check_output(output)
    _check_size(width, height)
    if until_s is not None and suffix == ".png":
        raise DexemgError("--until is for videos; a .png is the one frame at --at")
    return suffix


def _write(tmp: Path, suffix: str, frames: TrialFrames, fps: float, at_s: float | None) -> None:
    if suffix == ".png":
        if frames.still is None:
            raise DexemgError(f"--at {at_s} s is past the end of the trial")
        write_png(tmp, frames.still)
    else:
        write_video(tmp, frames.video, fps, suffix)


def render_trial(
    setup,
    output: Path,
    force: bool = False,
    width: int = 640,
    height: int = 480,
    camera: str = "overview",
    fps: float = 25.0,
    at_s: float | None = None,
    side: str = "right",
    until_s: float | None = None,
    hand: str = "wave22",
) -> dict:
    """Run one oracle trial and save a PNG (one moment) or a video (the whole trial, or up to
    `until_s`).

    PNG: the frame at `at_s` seconds into the trial (default: the start of the transport,
    object in hand). Returns the trial result and what was written.
    """
    from dexemg_cli.io_utils import atomic_output
    from dexemg_cli.sim.bench import CONTROL_PERIOD_S, run_trial

    suffix = _check_request(output, width, height, until_s)
    reason = rendering_unavailable_reason()
    if reason:
        raise DexemgError(reason)
    png = suffix == ".png"
    frames = TrialFrames(width, height, camera, fps=None if png else fps,
                         still_s=(at_s if at_s is not None else grasp_instant_s()) if png else None,
                         until_s=until_s)
    try:
        with atomic_output(output, force) as tmp:
            # the oracle's hook gets a tick's start time, after its physics: the state is
            # the tick's end
            result = run_trial(setup, side=side, hand=hand,
                               on_tick=lambda scene, t_s: frames.on_tick(scene,
                                                                         t_s + CONTROL_PERIOD_S))
            _write(tmp, suffix, frames, fps, at_s)
    finally:
        frames.close()
    return {"result": result, "frames": 1 if png else len(frames.video), "path": output}


@dataclass(frozen=True)
class LoopRender:
    """A rendered EMG-in-the-loop trial: its result, the oracle's (with a still), the files."""

    loop: Any  # loop_results.LoopTrialResult
    oracle: Any  # bench_types.TrialResult, or None without a still
    frames: int
    path: Path
    still: Path | None
    stopped_at_s: float | None  # --until cut the EMG trial here (unjudged); None: it ran out


LOOP_LABELS = {"emg-closed": "EMG closed loop", "emg-open": "EMG open loop"}


def render_loop_trial(
    setup,
    spec,
    output: Path,
    force: bool = False,
    width: int = 640,
    height: int = 480,
    camera: str = "overview",
    fps: float = 25.0,
    at_s: float | None = None,
    until_s: float | None = None,
    still: Path | None = None,
    control: str = "emg-closed",
    progress: Callable[[str, float, float], None] | None = None,
) -> LoopRender:
    """Run one trial with EMG in the loop (`loop_trial.run_loop_trial`, `spec` a LoopBench) and
    save a PNG (the frame at `at_s`, default the grasp instant) or a video of it.

    still: also run the oracle's trial of the same setup and save a PNG of both at the grasp
    instant, oracle left and EMG right, each labelled: what the decoded hand does differently
    at the moment the benchmark judges the grasp. progress(stage, done_s, total_s): trial
    seconds simulated so far, per trial.
    """
    from dexemg_cli.io_utils import atomic_output
    from dexemg_cli.sim.loop_spec import CONTROLS, check_model, control_spec
    from dexemg_cli.sim.loop_trial import SETTLE_S
    from dexemg_cli.sim.script import PHASES_S

    if control not in CONTROLS:
        raise DexemgError(f"unknown EMG control {control!r}; use {', '.join(CONTROLS)}")
    suffix = _check_request(output, width, height, until_s)
    png = suffix == ".png"
    grasp_s = grasp_instant_s()
    _check_still(still, output, png, until_s, grasp_s)
    label = LOOP_LABELS[control]
    spec = control_spec(spec, control)
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(atomic_output(output, force))
        tmp_still = None if still is None else stack.enter_context(atomic_output(still, force))
        check_model(spec)
        reason = rendering_unavailable_reason()
        if reason:
            raise DexemgError(reason)
        still_s = grasp_s if at_s is None or not png else at_s
        frames = TrialFrames(width, height, camera, fps=None if png else fps,
                             still_s=still_s if png or still is not None else None,
                             until_s=until_s, label=label)
        stack.callback(frames.close)
        total_s = until_s if until_s is not None else sum(d for _, d in PHASES_S) + SETTLE_S
        loop, stopped = _run_loop_frames(setup, spec, control, frames, label, total_s,
                                         until_s, progress)
        _write(tmp, suffix, frames, fps, at_s)
        oracle = None
        if tmp_still is not None:
            if frames.still is None:
                raise DexemgError("the EMG trial ended before the grasp instant")
            oracle_frames = TrialFrames(width, height, camera, still_s=grasp_s)
            stack.callback(oracle_frames.close)
            oracle = _run_oracle_frames(setup, spec, oracle_frames, progress)
            # the oracle's scripted trial always reaches the grasp instant; the EMG trial's
            # still was checked above
            assert oracle_frames.still is not None and frames.still is not None
            write_png(tmp_still, side_by_side([
                (f"oracle  {grasp_s:g} s", oracle_frames.still),
                (f"{label}  {grasp_s:g} s", frames.still),
            ]))
    return LoopRender(loop=loop, oracle=oracle, frames=1 if png else len(frames.video),
                      path=output, still=still, stopped_at_s=stopped)


def _check_still(still: Path | None, output: Path, png: bool, until_s: float | None,
                 grasp_s: float) -> None:
    """Refuse a `--still` the render cannot make, before any trial runs."""
    if still is None:
        return
    _check_output(still, IMAGE_SUFFIXES, "the --still as a .png image")
    if png:
        raise DexemgError("--still goes with a video --output (.mp4 or .gif); for one EMG "
                          "frame alone, -o x.png is it")
    if still.resolve() == output.resolve():
        raise DexemgError(f"--still {still} is the --output file; give another name")
    if until_s is not None and until_s < grasp_s:
        raise DexemgError(f"--still shows the grasp instant ({grasp_s:g} s into the trial); "
                          f"--until {until_s:g} s stops before it")


def _run_loop_frames(setup, spec, control: str, frames: TrialFrames, label: str,
                     total_s: float, until_s: float | None, progress):
    """The loop trial with every tick shown to `frames`; returns (its LoopTrialResult, the
    trial time it was stopped at, or None when it ran to its end)."""
    from dexemg_cli.sim.loop_trial import run_loop_trial

    last_s = [0.0]

    def on_loop_tick(scene, t_s: float) -> None:
        last_s[0] = t_s
        frames.on_tick(scene, t_s)
        if progress is not None and t_s >= 0:
            progress(label, min(t_s, total_s), max(total_s, t_s))

    loop = run_loop_trial(setup, spec, control, on_tick=on_loop_tick, until_s=until_s)
    stopped = until_s if until_s is not None and last_s[0] >= until_s else None
    return loop, stopped


def _run_oracle_frames(setup, spec, frames: TrialFrames, progress):
    """The oracle's trial of the same setup with every tick shown to `frames`."""
    from dexemg_cli.sim.bench import CONTROL_PERIOD_S, run_trial
    from dexemg_cli.sim.script import PHASES_S

    total_s = sum(d for _, d in PHASES_S)

    def on_oracle_tick(scene, t_s: float) -> None:
        frames.on_tick(scene, t_s + CONTROL_PERIOD_S)
        if progress is not None:
            progress("oracle", min(t_s, total_s), total_s)

    return run_trial(setup, side=spec.side, hand=spec.hand, on_tick=on_oracle_tick)

"""Assemble a teleop run from user-level options: checkpoint, sources, robot output, log.

The CLI calls `build_loop` / `run_teleop`; the simulator's benchmark and tests call the same
functions with a simulated clock, so there is exactly one way the pieces are put together.
Outputs other than `lsl` and `none` (the simulator's) come in as an `OutputFactory` from the
caller: teleop does not depend on the packages that provide them.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dexemg_cli import __version__
from dexemg_cli.clock import Clock, SystemClock
from dexemg_cli.devices.base import Source
from dexemg_cli.devices.registry import open_source
from dexemg_cli.errors import DexemgError
from dexemg_cli.teleop.config import TeleopConfig, load_config
from dexemg_cli.teleop.loop import TeleopLoop, TeleopStatus, TeleopSummary
from dexemg_cli.teleop.outputs import TeleopLog, open_output
from dexemg_cli.teleop.robot_output import OutputFactory, RobotOutput
from dexemg_cli.teleop.safety import Projector, SafetyLayer

if TYPE_CHECKING:
    from dexemg_cli.hands.robot import Robot


@dataclass(frozen=True)
class TeleopOptions:
    """What a user chooses on the command line (see `dexemg teleop --help`)."""

    model: Path
    emg: str
    wrist: str | None = None
    robot: str = "none"  # sim | lsl | none (sim: the caller passes the simulator's output)
    hand: str = "wave22"  # the robot hand model (joint order, limits, collision geometry)
    log: Path | None = None
    force: bool = False
    duration_s: float | None = None
    calibrate_wrist: bool = False
    view: bool = False
    view_port: int = 8080
    convert: bool = False  # convert a model whose hand differs by a known mapping (exact)
    config: TeleopConfig = field(default_factory=TeleopConfig)
    # more checkpoints decoding beside `model`, every frame the mean of all
    # (`model.ensemble`: independently trained draws of one recipe)
    ensemble: tuple[Path, ...] = ()


def robot_side(joint_names: tuple[str, ...], hand: str = "wave22") -> str:
    """The hand side a checkpoint's joint names belong to (`right_…` / `left_…`)."""
    sides = {n.split("_", 1)[0] for n in joint_names}
    if sides == {"right"} or sides == {"left"}:
        return sides.pop()
    raise DexemgError(
        f"the checkpoint's joints are not {hand} robot joints (e.g. "
        f"{joint_names[0]!r}); teleop needs a model trained on robot joint targets"
    )


def open_projector(robot: Robot) -> Projector:
    """The self-collision projection of `robot` (the safety layer's last stage)."""
    from dexemg_cli.teleop.projector import SafetyProjector

    return SafetyProjector(robot=robot)


def build_safety(ckpt: Any, cfg: TeleopConfig, robot: Robot,
                 projector: Projector | None) -> SafetyLayer:
    """The safety layer in the hand's controller order, resting at the checkpoint's rest pose."""
    names = robot.joint_names
    lower, upper = robot.lower_rad, robot.upper_rad
    rest = np.clip(np.zeros(len(names)), lower, upper)
    index = {n: i for i, n in enumerate(names)}
    for name, value in zip(ckpt.joint_names, np.asarray(ckpt.rest_pose_rad), strict=True):
        if name in index:
            rest[index[name]] = value
    return SafetyLayer(names, lower, upper, rest, cfg.safety, cfg.watchdog, projector,
                       robot.couplings)


def make_predictor(ckpt: Any, mode: str) -> Any:
    from dexemg_cli.model import StreamingPredictor, WindowPredictor

    return StreamingPredictor(ckpt) if mode == "stream" else WindowPredictor(ckpt)


def make_ensemble_predictor(ckpts: tuple[Any, ...], mode: str) -> Any:
    """The mean of the checkpoints' poses and efforts (`model.ensemble`): streaming EMG2Pose
    draws of one configuration run stacked as one batched network (`model.stacked`, the same
    frames at about 1.5 single-model updates for three draws), anything else as one predictor
    per checkpoint."""
    from dexemg_cli.model.ensemble import EnsemblePredictor
    from dexemg_cli.model.stacked import StackedStreamingPredictor, can_stack

    if mode == "stream" and can_stack(ckpts):
        return StackedStreamingPredictor(ckpts)
    return EnsemblePredictor([make_predictor(c, mode) for c in ckpts])


def build_loop(
    opts: TeleopOptions,
    clock: Clock | None = None,
    output: RobotOutput | None = None,
    on_status: Callable[[TeleopStatus], None] | None = None,
    source_options: dict[str, Any] | None = None,
    open_robot: OutputFactory | None = None,
    emg_source: Source | None = None,
    wrist_source: Source | None = None,
) -> TeleopLoop:
    """Open everything a run needs; errors are DexemgErrors naming the bad option.

    output: an open output to use; else `open_robot(joint_names, rate_hz)` opens one; else
    `opts.robot` (lsl or none) does. emg_source / wrist_source: open sources to use instead
    of the ones `opts.emg` / `opts.wrist` name (the simulator's reacting operator).
    """
    from dexemg_cli.model import load_models

    cfg = opts.config
    clock = clock or SystemClock()
    # an ensemble file's members decode together, like --ensemble checkpoints beside it
    own = load_models(opts.model)
    ckpt = own[0]
    from dexemg_cli.hands.fingerprint import hand_fingerprint
    from dexemg_cli.hands.robot import load_robot

    side = robot_side(ckpt.joint_names, opts.hand)
    robot = load_robot(opts.hand, side)  # loaded once: limits, joint order and collision model
    robot_fingerprint = hand_fingerprint(robot)
    match = _match(ckpt, opts.model, robot_fingerprint, opts.convert)
    ckpt = match.ckpt
    sources = [(m, opts.model) for m in own[1:]]
    sources += [(m, path) for path in opts.ensemble for m in load_models(path)]
    members = tuple(_match(m, path, robot_fingerprint, opts.convert).ckpt for m, path in sources)
    if members:
        from dexemg_cli.model.ensemble import check_members

        check_members((ckpt, *members), [str(opts.model), *(str(p) for _, p in sources)])
    exported = False
    if cfg.loop.mode == "window" and not match.negated and not members:  # of the file's weights
        from dexemg_cli.teleop.export import load_window_export

        ckpt, exported = load_window_export(Path(opts.model), ckpt)
    projector = open_projector(robot) if cfg.safety.collision_check else None
    safety = build_safety(ckpt, cfg, robot, projector)
    src_opts = {"clock": clock, **(source_options or {})}
    if emg_source is None:
        emg_source = open_source(opts.emg, "emg", **src_opts)
    if wrist_source is None and opts.wrist:
        wrist_source = open_source(opts.wrist, "wrist", **src_opts)
    if output is None and open_robot is not None:
        output = open_robot(safety.joint_names, cfg.loop.rate_hz)
    elif output is None:
        output = open_output(opts.robot, safety.joint_names, cfg.loop.rate_hz, view=opts.view,
                             view_port=opts.view_port)
    log = None
    if opts.log is not None:
        metadata = {
            "session_id": Path(opts.log).stem,
            "hand_side": side,
            "source": opts.emg.partition(":")[0],
            "emg_sample_rate_hz": ckpt.config.emg_rate_hz,
            "emg_channel_count": ckpt.config.channels,
            "emg_units": "uV",
            "software_version": __version__,
            "teleop": {
                "model": str(opts.model), "ensemble": [str(p) for p in opts.ensemble],
                "models_decoding": 1 + len(members),
                "emg": opts.emg, "wrist": opts.wrist,
                "robot": opts.robot, "hand": opts.hand, "rate_hz": cfg.loop.rate_hz,
                "mode": cfg.loop.mode,
                "smoothing": cfg.loop.smoothing,
                "collision_check": projector is not None,
                "converted_joints": list(match.negated),
                # the driven hand (joints, axes, limits): what the commands are angles of
                "hand_fingerprint": robot_fingerprint,
                "torchscript_window": exported,
            },
        }
        log = TeleopLog(opts.log, metadata, safety.joint_names,
                        flush_ticks=max(1, int(cfg.loop.stats_flush_s * cfg.loop.rate_hz)),
                        force=opts.force)
    return TeleopLoop(
        predictor=(make_ensemble_predictor((ckpt, *members), cfg.loop.mode) if members
                   else make_predictor(ckpt, cfg.loop.mode)),
        model_joint_names=ckpt.joint_names,
        emg_channels=ckpt.config.channels,
        emg_rate_hz=ckpt.config.emg_rate_hz,
        safety=safety,
        emg_source=emg_source,
        output=output,
        cfg=cfg,
        clock=clock,
        wrist_source=wrist_source,
        log=log,
        on_status=on_status,
        calibrate_wrist=opts.calibrate_wrist,
    )


def _match(ckpt: Any, path: Path, robot_fingerprint: dict[str, Any], convert: bool) -> Any:
    """`ckpt` (read from `path`) matched to the driven hand (`model.hand.match_hand`): a model
    for another hand is refused (same numbers, another pose), or converted exactly with
    --convert where the hands differ only in joints that turn the other way (logged)."""
    from dexemg_cli.model.hand import match_hand

    match = match_hand(ckpt, robot_fingerprint, f"checkpoint {path}", convert)
    if match.negated:
        logging.getLogger(__name__).warning("%s", match.note)
    return match


def run_teleop(
    opts: TeleopOptions,
    clock: Clock | None = None,
    on_status: Callable[[TeleopStatus], None] | None = None,
    stop: Callable[[], bool] | None = None,
    on_loop: Callable[[TeleopLoop], None] | None = None,
    open_robot: OutputFactory | None = None,
) -> TeleopSummary:
    """Build, run for `opts.duration_s` (or until a replay ends / `stop()`), close the output."""
    loop = build_loop(opts, clock=clock, on_status=on_status, open_robot=open_robot)
    if on_loop is not None:
        on_loop(loop)
    try:
        return loop.run(duration_s=opts.duration_s, stop=stop)
    finally:
        loop.output.close()


def options_from_cli(model: Path, emg: str, **kwargs: Any) -> TeleopOptions:
    """TeleopOptions from CLI values; loop settings override the TOML config file."""
    config_path = kwargs.pop("config_path", None)
    cfg = load_config(
        config_path,
        loop__rate_hz=kwargs.pop("rate_hz", None),
        loop__mode=kwargs.pop("mode", None),
        loop__smoothing=kwargs.pop("smoothing", None),
        loop__threads=kwargs.pop("threads", None),
        latch__enabled=True if kwargs.pop("latch", False) else None,  # --latch; else the file's
        effort__torque_bound=True if kwargs.pop("torque_bound", False) else None,
    )
    return TeleopOptions(model=Path(model), emg=emg, config=cfg, **kwargs)

"""The loop benchmark's spec and its controls: which row runs what.

`LoopBench` is what stays the same across trials (checkpoint, EMG user, reaction model, teleop
config); a control name (`emg-open`, `emg-closed`, the `glove`, with `EFFORT`, `BOUND` and
`LATCH` suffixes) says how one row differs from it (`control_spec`). `check_model` refuses a
checkpoint the loop cannot run before any trial is simulated.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.emg_draw import EmgUser
from dexemg_cli.sim.reaction import ReactionConfig


@dataclass
class LoopBench:
    """What stays the same across trials: the checkpoint, the EMG user, the reaction model."""

    model: Path | None = None  # the checkpoint of the EMG rows (None: the glove row only)
    # more checkpoints decoding beside `model` (teleop's --ensemble: the mean of all)
    ensemble: tuple[Path, ...] = ()
    user: EmgUser = field(default_factory=EmgUser)
    reaction: ReactionConfig = field(default_factory=ReactionConfig)
    teleop_config: Any = None  # TeleopConfig; default the shipped defaults
    side: str = "right"
    episodes: Path | None = None  # save every trial here as an episode file (sim.episode)
    hand: str = "wave22"  # the simulated hand: wave22 or an imported hand folder
    # also run emg-closed+effort: the closed loop with the decoded grip effort mapped onto the
    # command (`teleop.effort`); emg-open and emg-closed always run with the mapping off
    effort: bool = False
    latch: bool = False  # the grasp table's EMG rows with the grasp latch (`emg-closed+latch`)
    # with `effort`, also emg-closed+effort+bound: the effort's grip-torque bound on as well
    # (`teleop.effort`, the decoded effort bounding the servo torque through measured joints)
    torque_bound: bool = False
    # the glove row's retargeter (a shipped config name or a TOML path); None: the scene
    # hand's own (`SimHand.retarget_config`). The operator's intent is unchanged by it.
    retarget_config: str | None = None


CONTROLS = ("emg-open", "emg-closed")
EFFORT = "+effort"  # emg-closed named with this suffix maps the decoded effort (`--effort`)
EFFORT_CONTROL = "emg-closed" + EFFORT
BOUND = "+bound"  # after EFFORT: the effort's grip-torque bound on too (`--torque-bound`)
BOUND_CONTROL = EFFORT_CONTROL + BOUND
LATCH = "+latch"  # an EMG control named with this suffix runs with the teleop grasp latch on
GLOVE = "glove"  # the operator's glove through the loop (`sim.glove`): the EMG rows' ceiling


def parse_control(control: str) -> tuple[str, bool, bool]:
    """(base control, effort mapped, latch on) of a loop control name: a base of CONTROLS or
    GLOVE, then optionally `EFFORT` (emg-closed only) and after it `BOUND`, then optionally
    `LATCH` (EMG only)."""
    latch = control.endswith(LATCH)
    name = control.removesuffix(LATCH).removesuffix(BOUND)
    effort = name.endswith(EFFORT)
    return name.removesuffix(EFFORT), effort, latch


def is_bounded(control: str) -> bool:
    """Whether the control runs the effort's grip-torque bound (`BOUND` after `EFFORT`)."""
    return control.removesuffix(LATCH).endswith(EFFORT + BOUND)


def known_control(control: str) -> bool:
    base, effort, latch = parse_control(control)
    if base == GLOVE:
        return not (effort or latch) and control == GLOVE
    bound = control.removesuffix(LATCH).endswith(BOUND)  # only after EFFORT
    return base in CONTROLS and (not effort or base == "emg-closed") and (effort or not bound)


def check_controls(controls: Sequence[str], spec: LoopBench) -> None:
    unknown = [c for c in controls if not known_control(c)]
    if unknown:
        raise DexemgError(f"unknown loop control {unknown[0]!r}; use {GLOVE}, "
                          f"{', '.join(CONTROLS)}, {EFFORT_CONTROL}, {BOUND_CONTROL} (each "
                          f"EMG one optionally with {LATCH})")
    if spec.model is None and any(c != GLOVE for c in controls):
        raise DexemgError("the EMG controls need a checkpoint (--model); without one only the "
                          "glove row runs")


def emg_controls(spec: LoopBench) -> tuple[str, ...]:
    """The EMG rows `spec` runs: emg-open, emg-closed, and emg-closed+effort with `effort`
    (and emg-closed+effort+bound with `torque_bound` too); each named with `LATCH` (the grasp
    latch on) when `spec.latch`."""
    rows = CONTROLS + ((EFFORT_CONTROL,) if spec.effort else ())
    rows += (BOUND_CONTROL,) if spec.effort and spec.torque_bound else ()
    return tuple(c + LATCH for c in rows) if spec.latch else rows


def loop_controls(spec: LoopBench | None, glove: bool = True) -> tuple[str, ...]:
    """The teleop-loop rows a table gets from `spec` (grasp table and long-horizon task alike):
    the glove row when `glove`, the EMG rows when it names a checkpoint (`emg_controls`)."""
    if spec is None:
        return ()
    return ((GLOVE,) if glove else ()) + (emg_controls(spec) if spec.model is not None else ())


def control_spec(spec: LoopBench, control: str) -> LoopBench:
    """`spec` for one loop control: emg-closed(+effort) and the glove react (`spec.reaction`),
    emg-open never does; only emg-closed+effort maps the decoded effort onto the command (with
    `BOUND` also bounding the grip torque by it), and a control named with `LATCH` runs with
    the grasp latch on (`teleop.latch`)."""
    from dexemg_cli.teleop.config import TeleopConfig

    base, effort, latch = parse_control(control)
    cfg = spec.teleop_config or TeleopConfig()
    cfg = replace(cfg, effort=replace(cfg.effort, enabled=effort,
                                      torque_bound=is_bounded(control)))
    if latch:
        cfg = replace(cfg, latch=replace(cfg.latch, enabled=True))
    reacts = base in ("emg-closed", GLOVE)
    return replace(spec, reaction=replace(spec.reaction, enabled=reacts), teleop_config=cfg)


def check_model(spec: LoopBench) -> None:
    """Refuse, before any trial is simulated, a checkpoint the loop cannot run: missing,
    damaged, trained on another hand's joints, or for the other side than `spec.side`."""
    from dexemg_cli.hands.robot import load_robot, require_same_joints
    from dexemg_cli.model import load_models
    from dexemg_cli.teleop.runner import robot_side

    assert spec.model is not None  # the EMG rows run a checkpoint
    ckpts, names = [], []
    for path in (spec.model, *spec.ensemble):
        for ckpt in load_models(path):  # an ensemble file: each of its members
            side = robot_side(ckpt.joint_names)
            if side != spec.side:
                raise DexemgError(f"checkpoint {path} drives the {side} hand; the simulated "
                                  f"trials use the {spec.side} hand")
            require_same_joints(ckpt.joint_names, load_robot(spec.hand, side),
                                f"checkpoint {path}")
            ckpts.append(ckpt)
            names.append(str(path))
    if len(ckpts) > 1:
        from dexemg_cli.model.ensemble import check_members

        check_members(ckpts, names)

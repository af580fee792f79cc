"""The robot-output contract: what the teleop loop sends to, and the check every output makes.

An output gets one command per control tick and is closed once at the end; it needs nothing
else. The LSL and none outputs live in `teleop.outputs`, the simulator provides its own
(`dexemg_cli.sim.robot.SimRobot`) and the command layer wires it in. Every output refuses a
non-finite command with `check_command`, whoever calls it: the safety layer never produces one,
so this is the last line, not the mechanism.

An output may also take the decoded grip effort of a model with an effort output
(`EffortOutput.send_effort`, once per tick after `send`); the loop calls it where it exists.
An output that reports the robot's measured joints (`JointStateOutput`) also serves the
effort's grip-torque bound.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from dexemg_cli.errors import DexemgError


class RobotOutput(Protocol):
    """Anything that accepts one command per control tick."""

    def send(
        self,
        t_ns: int,
        joint_names: Sequence[str],
        positions_rad: np.ndarray,
        T_world_hand: np.ndarray | None,
    ) -> None:
        """positions_rad (J,) in the order of joint_names; T_world_hand (4, 4) or None.

        t_ns is the command's host time. Raises DexemgError for a non-finite command.
        """
        ...

    def close(self) -> None:
        """Release the output (outlets, viewers); called once after the last send."""
        ...


@runtime_checkable
class EffortOutput(Protocol):
    """An output that also takes the decoded grip effort (LSL, the simulator)."""

    def send_effort(self, t_ns: int, effort: float, closure_rad: float) -> None:
        """effort: the model's newest grip effort, 0 (relaxed) … 1 (the user's maximal
        squeeze); closure_rad: the closure the loop added for it this tick (0: none), already
        inside the command just sent."""
        ...


@runtime_checkable
class JointStateOutput(Protocol):
    """An output that reports the robot's measured joint angles (the simulator): what the
    effort's grip-torque bound (`teleop.effort`) needs."""

    def measured_positions_rad(self, joint_names: Sequence[str]) -> np.ndarray:
        """The measured angles (J,) in the order of `joint_names`, as of the last command."""
        ...


def joint_state_reader(output: object) -> Callable[[Sequence[str]], np.ndarray] | None:
    """The measured-joint reader of `output` (`JointStateOutput`), looking through wrappers
    that forward to an `inner` output (the live view); None when the robot reports none."""
    seen: object | None = output
    while seen is not None:
        if isinstance(seen, JointStateOutput):
            return seen.measured_positions_rad
        seen = getattr(seen, "inner", None)
    return None


# (joint_names in command order, control rate in Hz) → an open output.
OutputFactory = Callable[[Sequence[str], float], RobotOutput]


def check_command(joint_names: Sequence[str], positions_rad: np.ndarray,
                  T_world_hand: np.ndarray | None) -> None:
    """Raise DexemgError unless the command is (J,) finite radians and a finite (4, 4) pose."""
    q = np.asarray(positions_rad)
    if q.shape != (len(joint_names),):
        raise DexemgError(
            f"robot command has shape {q.shape} for {len(joint_names)} joint names")
    if not np.all(np.isfinite(q)):
        bad = [n for n, v in zip(joint_names, q, strict=True) if not np.isfinite(v)]
        raise DexemgError("refusing to send a non-finite robot command (NaN or infinite at "
                          f"{', '.join(bad[:3])})")
    if T_world_hand is not None:
        T = np.asarray(T_world_hand)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise DexemgError("refusing to send a non-finite or malformed hand base pose")

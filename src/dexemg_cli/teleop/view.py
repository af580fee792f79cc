"""`dexemg teleop --view`: the robot output wrapped so every command also reaches a viser page.

With `--robot sim` the page mirrors the simulated scene (the physics the SimRobot already
steps; the command layer passes its scene as `mirror`); with
`--robot lsl|none` it shows the kinematic wave22 hand from its MJCF, posed by the commanded
joints (mj_kinematics, run only when the page is due for a frame). Both add a plot of a few
commanded joints. Per tick the hot loop pays one ring-buffer write; poses are computed and
sent at most 30 times a second.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from typing import Any, Protocol

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.teleop.robot_output import EffortOutput, RobotOutput, check_command


class KinematicHand:
    """The wave22 MJCF alone (no physics): joint positions in, body poses out."""

    def __init__(self, joint_names: Sequence[str], side: str) -> None:
        import mujoco

        from dexemg_cli.hands import wave22

        self._mujoco = mujoco
        self.model = mujoco.MjModel.from_xml_path(str(wave22.mjcf_path(side)))
        self.data = mujoco.MjData(self.model)
        adr = []
        for name in joint_names:
            joint = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if joint < 0:
                raise DexemgError(f"joint {name!r} is not in the {side} wave22 hand model")
            adr.append(int(self.model.jnt_qposadr[joint]))
        self._qpos_adr = np.array(adr, np.int64)
        self._mujoco.mj_kinematics(self.model, self.data)

    def pose(self, positions_rad: np.ndarray) -> None:
        """Set the joints (in the constructor's joint order) and recompute body poses."""
        self.data.qpos[self._qpos_adr] = positions_rad
        self._mujoco.mj_kinematics(self.model, self.data)


class MirroredScene(Protocol):
    """What the page needs of a simulated scene: its MuJoCo model and data, and the bodies of
    the hand (to frame and follow). Read only; the ids are a set (the scene's own test for
    "is this a hand body"), not an ordered list."""

    @property
    def model(self) -> Any: ...

    @property
    def data(self) -> Any: ...

    @property
    def hand_body_ids(self) -> Collection[int]: ...


class ViewedOutput:
    """A RobotOutput that forwards to `inner` and mirrors each command on a viser page.

    mirror: a scene `inner` already steps (the simulator's), shown as it is; without it the
    page poses the kinematic hand from the commanded joints.
    """

    def __init__(self, inner: RobotOutput, joint_names: Sequence[str], rate_hz: float,
                 port: int = 8080, mirror: MirroredScene | None = None) -> None:
        from dexemg_cli.viewer import JointPlot, SceneView, open_server, server_url, stop_server

        self.inner = inner
        # resolved once: a runtime Protocol isinstance check costs microseconds every tick
        self._inner_effort = inner.send_effort if isinstance(inner, EffortOutput) else None
        self.joint_names = tuple(joint_names)
        self._stop_server = stop_server
        self.server = open_server(port)
        try:
            if mirror is not None:
                self.hand: KinematicHand | None = None
                model, data = mirror.model, mirror.data
                # Framed on the hand (the table and objects around it in view); the camera
                # follows the hand as the wrist tracker moves it.
                focus = follow = sorted(mirror.hand_body_ids)
                points = None
            else:
                side = self.joint_names[0].split("_", 1)[0]
                self.hand = KinematicHand(self.joint_names, side)
                model, data = self.hand.model, self.hand.data
                focus, points, follow = list(range(1, model.nbody)), None, None  # fixed base
            self._data = data
            self.scene_view = SceneView(self.server, model, data, focus_bodies=focus,
                                        focus_points_m=points, follow_bodies=follow)
            self.plot = JointPlot(self.server, self.joint_names, sample_rate_hz=rate_hz)
        except Exception:
            stop_server(self.server)
            raise
        self.url = server_url(self.server)
        self._t0_ns: int | None = None

    def send(self, t_ns: int, joint_names: Sequence[str], positions_rad: np.ndarray,
             T_world_hand: np.ndarray | None) -> None:
        check_command(joint_names, positions_rad, T_world_hand)
        self.inner.send(t_ns, joint_names, positions_rad, T_world_hand)
        if self._t0_ns is None:
            self._t0_ns = int(t_ns)
        self.plot.push((int(t_ns) - self._t0_ns) / 1e9, positions_rad)
        if self.scene_view.due():
            if self.hand is not None:
                self.hand.pose(positions_rad)
            self.scene_view.update(self._data)

    def send_effort(self, t_ns: int, effort: float, closure_rad: float) -> None:
        """Passed on to the wrapped output when it takes the decoded effort."""
        if self._inner_effort is not None:
            self._inner_effort(t_ns, effort, closure_rad)

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            self._stop_server(self.server)

"""`SimRobot`: the MuJoCo scene as a teleop robot output (`dexemg teleop --robot sim`).

Each `send` sets the position servos by joint name and the wrist mocap body from T_world_hand,
then advances the physics to the command's time. The robot world of this output has its origin
at the centre of the table top, z up (so the teleop home pose 0.3 m above the origin hovers
over the table).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.rotations import matrix_to_quat_wxyz
from dexemg_cli.sim.objects import get_object
from dexemg_cli.sim.scene import TABLE_TOP_Z_M, Placement, Scene, SceneConfig, build_scene
from dexemg_cli.teleop.robot_output import check_command

SCENES: dict[str, tuple[tuple[str, tuple[float, float]], ...]] = {
    "default": (("can_66mm", (0.0, -0.10)), ("ball_65mm", (0.12, 0.0)),
                ("cube_20mm", (-0.12, 0.02)), ("sponge", (0.12, -0.18))),
    "empty": (),
}
MAX_STEP_S = 0.1  # a command after a longer pause advances the physics this much at most


def scene_config(name: str, side: str = "right", hand: str = "wave22") -> SceneConfig:
    """The SceneConfig of a named teleop scene (`default`: one object per shape, `empty`) with
    `hand`: wave22, or a folder from `dexemg hand import` (`sim.hand.sim_hand`)."""
    try:
        layout = SCENES[name]
    except KeyError:
        raise DexemgError(
            f"unknown scene {name!r}; choose one of {', '.join(SCENES)}"
        ) from None
    objects = tuple(Placement(get_object(o), xy) for o, xy in layout)
    return SceneConfig(objects=objects, side=side, hand=hand)


class SimRobot:
    """A simulated hand (wave22 or an imported one) on a mocap wrist, one command per tick.

    realtime=True: the physics advances by the time between commands (their t_ns), so the
    simulated hand moves at the speed the operator did. realtime=False: every command advances
    the physics by one control period of `step_s`, as fast as the host allows (batch replays).
    view=True serves the scene live on a viser page (`self.url`; needs the `view` extra, no
    display); `dexemg teleop --view` adds joint plots through `teleop.view.ViewedOutput`.
    """

    def __init__(self, scene: str = "default", realtime: bool = True, view: bool = False,
                 side: str = "right", step_s: float = 0.01, hand: str = "wave22"):
        self.scene: Scene = build_scene(scene_config(scene, side, hand))
        self.realtime = realtime
        self.step_s = step_s
        self._last_t_ns: int | None = None
        self._viewer = None
        self._server = None
        self.url: str | None = None
        self.commands = 0
        # the newest (t_ns, effort, closure_rad) of a model with an effort output, and how many
        # were sent: kept bounded, a `teleop --sim` run may last hours (the log has them all)
        self.last_effort: tuple[int, float, float] | None = None
        self.effort_count = 0
        if view:
            from dexemg_cli.viewer import SceneView, open_server, server_url

            self._server = open_server()
            self._viewer = SceneView(self._server, self.scene.model, self.scene.data)
            self.url = server_url(self._server)

    def send(
        self,
        t_ns: int,
        joint_names: Sequence[str],
        positions_rad: np.ndarray,
        T_world_hand: np.ndarray | None,
    ) -> None:
        """Apply one command and advance the physics to its time."""
        check_command(joint_names, positions_rad, T_world_hand)  # the outputs' one check
        positions = np.asarray(positions_rad, dtype=float)
        self.scene.set_joint_targets(tuple(joint_names), positions)
        if T_world_hand is not None:
            self.scene.set_wrist(*self._wrist_pose(np.asarray(T_world_hand, dtype=float)))
        if not self.realtime:
            dt_s = self.step_s
        elif self._last_t_ns is None:
            dt_s = 0.0  # the first command only sets the state
        else:
            dt_s = min(max((int(t_ns) - self._last_t_ns) / 1e9, 0.0), MAX_STEP_S)
        self._last_t_ns = int(t_ns)
        steps = int(round(dt_s / self.scene.model.opt.timestep))
        if steps:
            self.scene.step(steps)
        self.commands += 1
        if self._viewer is not None:
            self._viewer.update(self.scene.data)

    def send_effort(self, t_ns: int, effort: float, closure_rad: float) -> None:
        """Keep the newest decoded grip effort (the servos already got its closure in `send`)."""
        self.last_effort = (int(t_ns), float(effort), float(closure_rad))
        self.effort_count += 1

    @staticmethod
    def _wrist_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A finite (4, 4) transform (`check_command`) → the simulator's position, quaternion."""
        quat = matrix_to_quat_wxyz(T[:3, :3])
        position = T[:3, 3] + np.array([0.0, 0.0, TABLE_TOP_Z_M])
        return position, quat

    def measured_positions_rad(self, joint_names: Sequence[str]) -> np.ndarray:
        """Measured angles of `joint_names` (a `JointStateOutput`, for the torque bound)."""
        return self.scene.joint_positions_of(tuple(joint_names))

    def joint_positions(self) -> dict[str, float]:
        """Measured joint angles by name."""
        return dict(zip(self.scene.joint_names, self.scene.joint_positions(), strict=True))

    @property
    def sim_time_s(self) -> float:
        return float(self.scene.data.time)

    def close(self) -> None:
        if self._server is not None:
            from dexemg_cli.viewer import stop_server

            stop_server(self._server)
            self._server = None
            self._viewer = None

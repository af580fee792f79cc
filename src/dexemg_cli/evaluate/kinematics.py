"""Forward kinematics for the distance metrics: any URDF through pinocchio, by frame name.

The metric needs only "joint angles by name → named 3-D points", so the robot is whatever URDF
the user evaluates against; joints the model does not predict stay at their neutral value.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dexemg_cli.errors import DexemgError

FINGER_NAMES = ("thumb", "index", "middle", "ring", "pinky")
# Per finger, the frame suffixes tried in order from tip to base; missing ones are skipped.
POINT_SUFFIXES = ("fingertip", "DIP", "IP", "PIP", "MCP")


def default_frame_names(all_frames: Sequence[str], side: str = "right") -> tuple[str, ...]:
    """The keypoint frames of the dexemg robot naming (`<side>_<finger>_<point>`) that exist."""
    present = set(all_frames)
    names = [
        f"{side}_{finger}_{suffix}"
        for finger in FINGER_NAMES
        for suffix in POINT_SUFFIXES
        if f"{side}_{finger}_{suffix}" in present
    ]
    if f"{side}_palm_center" in present:
        names.append(f"{side}_palm_center")
    return tuple(names)


class UrdfForwardKinematics:
    """Positions of named frames of a URDF for batches of joint angles (pinocchio).

    frame_names None picks the dexemg keypoint frames (fingertips, DIP/IP, PIP, MCP, palm
    centre) that the model has; if it has none of those, every frame whose name contains
    `tip` is used.
    """

    def __init__(
        self,
        urdf_path: str | Path,
        frame_names: Sequence[str] | None = None,
        side: str = "right",
    ) -> None:
        import pinocchio as pin

        path = Path(urdf_path)
        if not path.is_file():
            raise DexemgError(f"robot model {path} not found; pass an existing URDF file")
        from dexemg_cli.hands.robot import parser_messages, urdf_load_error

        # the C++ parser prints its own lines on stderr: caught, so a failure is one line
        with parser_messages() as messages:
            try:
                self._model = pin.buildModelFromUrdf(str(path))
            except Exception as exc:  # pinocchio raises plain ValueError/RuntimeError
                raise urdf_load_error(path, exc, [], messages()) from None
        self._data = self._model.createData()
        self._pin = pin
        all_frames = [f.name for f in self._model.frames]
        if frame_names is None:
            chosen = default_frame_names(all_frames, side)
            if not chosen:
                chosen = tuple(n for n in all_frames if "tip" in n.lower())
        else:
            chosen = tuple(frame_names)
            missing = [n for n in chosen if not self._model.existFrame(n)]
            if missing:
                raise DexemgError(f"URDF {path.name} has no frame(s) {', '.join(missing)}")
        self.frame_names: tuple[str, ...] = chosen
        self._frame_ids = [self._frame_id(n) for n in chosen]
        self._q0 = pin.neutral(self._model)

    def _frame_id(self, name: str) -> int:
        """A frame by name; where a joint shares the name, the link/operational frame wins."""
        matches = [i for i, f in enumerate(self._model.frames) if f.name == name]
        non_joint = [i for i in matches
                     if self._model.frames[i].type != self._pin.FrameType.JOINT]
        return (non_joint or matches)[0]

    def _q_map(self, joint_names: Sequence[str]) -> list[tuple[int, int, int]]:
        """(column in the angle array, idx_q, nq) for every named joint the URDF has."""
        out = []
        for col, name in enumerate(joint_names):
            if not self._model.existJointName(name):
                continue
            jid = self._model.getJointId(name)
            joint = self._model.joints[jid]
            out.append((col, joint.idx_q, joint.nq))
        if not out:
            raise DexemgError(
                "none of the evaluated joints exists in the robot model; "
                "check the URDF matches the checkpoint's joint names"
            )
        return out

    def positions_m(self, joint_names: Sequence[str], angles_rad: np.ndarray) -> np.ndarray:
        """(n, J) angles → (n, F, 3) frame positions in the URDF root frame, metres."""
        pin = self._pin
        angles = np.asarray(angles_rad, dtype=np.float64)
        mapping = self._q_map(joint_names)
        out = np.empty((angles.shape[0], len(self._frame_ids), 3))
        q = self._q0.copy()
        for i in range(angles.shape[0]):
            for col, idx_q, nq in mapping:
                if nq == 1:
                    q[idx_q] = angles[i, col]
                else:  # continuous joint stored as (cos, sin)
                    q[idx_q] = np.cos(angles[i, col])
                    q[idx_q + 1] = np.sin(angles[i, col])
            pin.forwardKinematics(self._model, self._data, q)
            for k, fid in enumerate(self._frame_ids):
                out[i, k] = pin.updateFramePlacement(self._model, self._data, fid).translation
        return out


class HumanForwardKinematics:
    """manus-25 keypoints of the human hand model, for labels in emg2pose joint angles.

    Uses the 50th-percentile adult hand (no per-user bone lengths are known for imported
    data), so distances compare finger shapes on one reference hand, as emg2pose does.
    """

    def __init__(self, side: str = "right") -> None:
        from dexemg_cli.hands.human import HUMAN_JOINT_NAMES, HumanHand
        from dexemg_cli.hands.skeletons import SKELETONS

        self._hand = HumanHand(side=side)
        self._names = HUMAN_JOINT_NAMES
        self.frame_names: tuple[str, ...] = tuple(SKELETONS["manus-25"].keypoint_names)

    def positions_m(self, joint_names: Sequence[str], angles_rad: np.ndarray) -> np.ndarray:
        """(n, J) human angles (any subset, by name; missing ones 0) → (n, 25, 3) metres."""
        angles = np.asarray(angles_rad, dtype=np.float64)
        q = np.zeros((angles.shape[0], len(self._names)))
        for col, name in enumerate(joint_names):
            if name in self._names:
                q[:, self._names.index(name)] = angles[:, col]
        return self._hand.forward_kinematics(q)


def robot_forward_kinematics(
    joint_names: Sequence[str],
    urdf: str | Path | None = None,
    frame_names: Sequence[str] | None = None,
) -> UrdfForwardKinematics | HumanForwardKinematics | None:
    """FK for the hand the joints belong to: the given URDF, else the built-in wave22, else
    the human hand model for emg2pose joint names.

    Returns None when no model applies, so the distance metric is skipped rather than computed
    on the wrong hand.
    """
    side: str | None
    if urdf is not None:
        side = "left" if any(n.startswith("left_") for n in joint_names) else "right"
        return UrdfForwardKinematics(urdf, frame_names, side=side)
    side = next((s for s in ("right", "left") if all(n.startswith(s + "_") for n in joint_names)),
                None)
    if side is None:
        from dexemg_cli.hands.human import HUMAN_JOINT_NAMES

        return HumanForwardKinematics() if set(joint_names) <= set(HUMAN_JOINT_NAMES) else None
    from dexemg_cli.hands import wave22

    if not set(joint_names) <= set(wave22.joint_names(side)):
        return None
    return UrdfForwardKinematics(wave22.urdf_path(side), frame_names, side=side)

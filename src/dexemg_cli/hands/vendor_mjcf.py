"""The package's own MJCF next to its URDF: found, and checked to be the same hand.

Why: a vendor ships an MJCF with calibrated joint dynamics (armature, friction loss, damping,
force ranges) and soft fingertip contacts that the URDF cannot carry. The simulator can use it
only if it is the same kinematics as the URDF the retargeter and the safety layer use: same
joints, same axes, and the same link positions at a few poses. The import records the check in
`hand.toml` ([hand.vendor_mjcf]); the MJCF itself stays in the vendor's package.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pinocchio as pin

from dexemg_cli.hands.package import PACKAGE_XML
from dexemg_cli.hands.robot import Robot

POSES = 6  # the neutral pose and this many minus one random coupled poses
POSITION_TOLERANCE_M = 1e-4
AXIS_TOLERANCE_RAD = 1e-3


def find_vendor_mjcf(urdf: Path) -> Path | None:
    """`mjcf/<urdf stem>.xml` (or `<stem>.xml` in any folder named mjcf/mujoco) of the package
    holding the URDF: the folder with package.xml above it, else the URDF folder's parent."""
    urdf = Path(urdf).resolve()
    root = next((p for p in urdf.parents if (p / PACKAGE_XML).is_file()), urdf.parent.parent)
    for sub in ("mjcf", "mujoco", "xml"):
        cand = root / sub / f"{urdf.stem}.xml"
        if cand.is_file():
            return cand
    return None


def _pin_axes(robot: Robot, q_pin: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """joint name → (axis, anchor) in the base frame."""
    model = robot.model
    data = model.createData()
    pin.computeJointJacobians(model, data, q_pin)
    out = {}
    for name in robot.joint_names:
        j = model.getJointId(name)
        J = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        out[name] = (J[3:, model.joints[j].idx_v].copy(), data.oMi[j].translation.copy())
    return out


def check_vendor_mjcf(mjcf: Path, robot: Robot, hand_dir: Path, seed: int = 0):
    """Compare the MJCF's joints, axes and body positions with the URDF's; a VendorMjcfTable."""
    import mujoco

    from dexemg_cli.hands.imported import VendorMjcfTable

    rel = os.path.relpath(mjcf, hand_dir)
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf))
    except (ValueError, OSError) as exc:
        first = (str(exc).strip().splitlines() or ["error"])[0]
        return VendorMjcfTable(rel, False, note=f"MuJoCo cannot load it: {first}")
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(m.njnt)}
    movable = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    hinges = {n for n, j in names.items() if int(m.jnt_type[j]) in movable}
    own = set(robot.joint_names)
    if hinges != own:
        miss, extra = sorted(own - hinges), sorted(hinges - own)
        return VendorMjcfTable(rel, False, note=f"joints differ: {len(miss)} of the URDF's "
                               f"missing (e.g. {miss[:2]}), {len(extra)} extra (e.g. {extra[:2]})")
    bodies = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(m.nbody)}
    # the URDF's root link: pinocchio's first link on the universe joint
    root_link = next(f.name for f in robot.model.frames
                     if f.type == pin.FrameType.BODY and f.parentJoint == 0)
    if root_link not in bodies:
        return VendorMjcfTable(rel, False, note="no body named like the URDF's root link")
    common = [n for n in robot.frames if n in bodies and n != root_link]
    if not common:
        return VendorMjcfTable(rel, False, note="no body named like a URDF link")
    rng = np.random.default_rng(seed)
    qs = [robot.neutral()] + list(robot.couple(rng.uniform(robot.lower_rad, robot.upper_rad,
                                                           size=(POSES - 1, robot.n_joints))))
    pos_err, axis_err = _kinematic_errors(m, robot, names, bodies, bodies[root_link], common,
                                          qs)
    ok = pos_err <= POSITION_TOLERANCE_M and axis_err <= AXIS_TOLERANCE_RAD
    note = (f"{len(common)} links at {len(qs)} poses within {pos_err * 1e6:.1f} µm, axes "
            f"within {axis_err:.1e} rad")
    if not ok:
        note = (f"links differ by up to {pos_err * 1e3:.2f} mm and axes by {axis_err:.3f} rad "
                f"at {len(qs)} poses")
    return VendorMjcfTable(rel, ok, len(own), len(qs), round(pos_err, 9), round(axis_err, 9),
                           note)


def _kinematic_errors(m, robot: Robot, joints: dict[str, int], bodies: dict[str, int],
                      root_body: int, common: list[str], qs: list[np.ndarray]
                      ) -> tuple[float, float]:
    """(largest link position error (m), largest joint axis error (rad)) between the MJCF
    and the URDF over the poses `qs`, both in the root link's frame."""
    import mujoco

    d = mujoco.MjData(m)
    pos_err = axis_err = 0.0
    for q in qs:
        d.qpos[:] = m.qpos0
        for k, name in enumerate(robot.joint_names):
            d.qpos[m.jnt_qposadr[joints[name]]] = q[k]
        mujoco.mj_kinematics(m, d)
        R0, t0 = d.xmat[root_body].reshape(3, 3), d.xpos[root_body]
        q_pin = robot.to_pin(q)
        ours = robot.frame_positions(q, common)
        theirs = (np.array([d.xpos[bodies[n]] for n in common]) - t0) @ R0
        pos_err = max(pos_err, float(np.abs(ours - theirs).max()))
        for name, (axis, _) in _pin_axes(robot, q_pin).items():
            a = d.xaxis[joints[name]] @ R0
            c = float(np.clip(axis @ a / (np.linalg.norm(axis) * np.linalg.norm(a)), -1, 1))
            axis_err = max(axis_err, float(np.arccos(c)))
    return pos_err, axis_err

"""MJCF for the simulator from any URDF: MuJoCo's own URDF compiler, plus our actuators and the
collision proxies as contact geometry.

Why MuJoCo's compiler: it already turns URDF links, joints, limits and inertials into bodies
and hinges the way MuJoCo users expect. What it lacks for us: actuators (a position servo per
joint, force capped at the URDF effort, named after the joint), contact shapes that are cheap
and conservative (the proxies that the retargeter and the safety layer use, not raw meshes),
contact exclusions for the allowed pairs, sites for the keypoint frames, and a root placed so
that the model's frame is the glove's wrist frame (as wave22's is).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import coal
import mujoco
import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.mjcf import (
    GEOM_FRICTION,
    JOINT_ARMATURE_KG_M2,
    JOINT_DAMPING_NMS,
    SERVO_DAMPRATIO,
    SERVO_FULL_EFFORT_ERROR_RAD,
)
from dexemg_cli.hands.package import parse_urdf_xml
from dexemg_cli.hands.robot import Robot
from dexemg_cli.rotations import matrix_to_quat_wxyz, rpy_to_matrix


def mjcf_from_urdf(robot: Robot, wrist_in_base_rpy=(0.0, 0.0, 0.0),
                   wrist_in_base_xyz_m=(0.0, 0.0, 0.0)) -> str:
    """The MJCF text of `robot` (its URDF + proxies + allowed pairs), rooted in the wrist frame.

    Joint limits, efforts and the kinematic tree come from the URDF through MuJoCo's compiler;
    every other choice matches the shipped wave22 MJCF.
    """
    spec = _urdf_spec(robot)
    spec.compiler.degree = False
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10
    for j in spec.joints:
        j.damping = [JOINT_DAMPING_NMS, 0.0, 0.0]
        j.armature = JOINT_ARMATURE_KG_M2
    for i, obj in enumerate(robot.collision_model.geometryObjects):
        _add_geom(spec, robot, i, obj)
    for name in robot.frames:  # frames as sites, named like the URDF links they came from
        body = spec.body(name)
        if body is not None:
            body.add_site(name=name, size=[0.002, 0, 0], rgba=[1, 0.3, 0.3, 0.6], group=4)
    for a, b in sorted(robot.allowed_pairs):
        if spec.body(a) is not None and spec.body(b) is not None:
            spec.add_exclude(bodyname1=a, bodyname2=b)
    _add_servos(spec, robot)
    # root: base pose in the wrist frame, the inverse of the wrist's pose in the base frame
    R = rpy_to_matrix(*wrist_in_base_rpy)
    root = spec.worldbody.first_body()
    root.quat = matrix_to_quat_wxyz(R.T)
    root.pos = -R.T @ np.asarray(wrist_in_base_xyz_m, float)
    # mimic joints: MuJoCo's joint equality q1 = c0 + c1·q2 (its URDF compiler writes one per
    # <mimic>; an imported hand's couplings may have been edited, so they are the truth)
    for eq in list(spec.equalities):
        if eq.type == mujoco.mjtEq.mjEQ_JOINT:
            spec.delete(eq)
    for c in robot.couplings:
        spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"{c.joint}_mimic", name1=c.joint,
                          name2=c.parent, data=[c.offset, c.multiplier] + [0.0] * 10)
    try:
        spec.compile()  # fail here, with MuJoCo's message, rather than in the simulator
        return spec.to_xml()
    except ValueError as exc:
        raise DexemgError(f"MuJoCo cannot build the simulator model of "
                          f"{robot.urdf_path.name}: {_first_line(exc)}") from None


def _urdf_spec(robot: Robot) -> mujoco.MjSpec:
    """The URDF's kinematic tree read by MuJoCo's compiler, without its own geometry.

    Geometry comes from the proxies; links stay bodies so every frame keeps its name. The
    URDF's own <mujoco> block (vendors ship one, with their meshdir) gives way to ours: no
    mesh is loaded, and one <mujoco> element is all MuJoCo accepts.
    """
    root = parse_urdf_xml(robot.urdf_path)
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in ("visual", "collision") or (parent is root and child.tag == "mujoco"):
                parent.remove(child)
    block = ET.Element("mujoco")
    ET.SubElement(block, "compiler", fusestatic="false", discardvisual="true", angle="radian")
    root.insert(0, block)
    try:
        return mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    except ValueError as exc:
        raise DexemgError(f"MuJoCo cannot read URDF {robot.urdf_path.name}: "
                          f"{_first_line(exc)}") from None


def _add_geom(spec: mujoco.MjSpec, robot: Robot, i: int, obj) -> None:
    """Collision object `i` of the robot (a capsule, cylinder, sphere, box or convex proxy)
    as a MuJoCo geom on its link's body, with the contact settings of the wave22 MJCF."""
    body = spec.body(robot.geom_link(i))
    frame = robot.model.frames[obj.parentFrame]
    local = frame.placement.inverse() * obj.placement  # shape pose in its link frame
    g = obj.geometry
    geom = body.add_geom(name=obj.name)
    if isinstance(g, coal.Capsule | coal.Cylinder):
        z = local.rotation[:, 2] * g.halfLength
        geom.type = (mujoco.mjtGeom.mjGEOM_CAPSULE if isinstance(g, coal.Capsule)
                     else mujoco.mjtGeom.mjGEOM_CYLINDER)
        geom.fromto = np.concatenate([local.translation - z, local.translation + z])
        geom.size = [g.radius, 0.0, 0.0]
    elif isinstance(g, coal.Sphere):
        geom.type = mujoco.mjtGeom.mjGEOM_SPHERE
        geom.pos = local.translation
        geom.size = [g.radius, 0.0, 0.0]
    elif isinstance(g, coal.Box):
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.pos = local.translation
        geom.quat = matrix_to_quat_wxyz(local.rotation)
        geom.size = np.asarray(g.halfSide, float)
    elif isinstance(g, coal.ConvexBase):
        pts = np.asarray(g.points(), float) @ local.rotation.T + local.translation
        mesh = spec.add_mesh(name=f"{obj.name}_proxy")
        mesh.uservert = pts.ravel().tolist()
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
    else:  # pragma: no cover - load_robot never leaves other shapes
        raise TypeError(f"unsupported collision shape {type(g).__name__} for {obj.name}")
    geom.condim = 4
    geom.friction = list(GEOM_FRICTION)
    geom.solref = [0.004, 1.0]
    geom.solimp = [0.95, 0.99, 0.001, 0.5, 2.0]
    geom.margin = 0.0005
    geom.rgba = [0.75, 0.75, 0.8, 1.0]


def _add_servos(spec: mujoco.MjSpec, robot: Robot) -> None:
    """One position servo per joint: gain from the URDF effort (full effort at
    SERVO_FULL_EFFORT_ERROR_RAD of error), critically damped, within the joint's limits."""
    model = robot.model
    for k, name in enumerate(robot.joint_names):
        effort = float(model.effortLimit[model.joints[model.getJointId(name)].idx_v])
        act = spec.add_actuator(name=name, target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=effort / SERVO_FULL_EFFORT_ERROR_RAD, dampratio=SERVO_DAMPRATIO)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [float(robot.lower_rad[k]), float(robot.upper_rad[k])]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]


def _first_line(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return " ".join(lines[:2]) if lines else type(exc).__name__

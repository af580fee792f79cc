"""A robot hand as plain data: one tree of bodies from which the URDF and the MJCF are written.

Why a spec of our own: the URDF (pinocchio, retargeting) and the MJCF (MuJoCo, simulation) must
describe exactly the same hand. Both are generated from this one description, and the spec has
its own forward kinematics so a test can prove the generated files agree with it.

Conventions: every body frame has its bone along local +z at q = 0; a body may carry one or two
revolute joints at its origin, applied in the listed order (the second axis is expressed in the
frame after the first rotation, which is both URDF-chain and MuJoCo multi-joint semantics).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from typing import overload

import numpy as np

from dexemg_cli.rotations import axis_angle_to_matrix

# Reflection across the y-z plane: turns a right hand into a left hand (x is radial).
_MIRROR = np.diag([-1.0, 1.0, 1.0])


def vec3(values: Iterable[float]) -> tuple[float, float, float]:
    """Three numbers (a position, an axis) as the 3-tuple of floats the specs store."""
    x, y, z = (float(v) for v in values)
    return x, y, z


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint at its body's origin; `axis` is a unit vector in the body frame."""

    name: str
    axis: tuple[float, float, float]
    lower_rad: float
    upper_rad: float
    effort_Nm: float
    velocity_rad_s: float = 6.0


@dataclass(frozen=True)
class GeomSpec:
    """A collision primitive in its body frame.

    capsule/cylinder: segment `from_m` → `to_m` with `radius_m`.
    box: centre `from_m`, half extents `half_extents_m`, axis-aligned with the body frame.
    """

    kind: str
    from_m: tuple[float, float, float]
    to_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    half_extents_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FrameSpec:
    """A named point fixed to a body (keypoint targets: fingertips, joints, palm centre)."""

    name: str
    position_m: tuple[float, float, float]


@dataclass(frozen=True)
class BodySpec:
    """A rigid link: pose relative to its parent at q = 0, its joints, geometry, mass, frames."""

    name: str
    parent: str | None
    position_m: tuple[float, float, float]
    rotation: tuple[tuple[float, float, float], ...]  # 3x3 rows, parent ← body
    joints: tuple[JointSpec, ...] = ()
    geoms: tuple[GeomSpec, ...] = ()
    mass_kg: float = 0.0
    com_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    inertia_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # principal, body axes
    frames: tuple[FrameSpec, ...] = field(default=())


@dataclass(frozen=True)
class HandSpec:
    """A whole hand: bodies in parent-before-child order and the controller joint order."""

    name: str
    side: str
    bodies: tuple[BodySpec, ...]
    joint_order: tuple[str, ...]

    def joints(self) -> dict[str, JointSpec]:
        return {j.name: j for b in self.bodies for j in b.joints}

    def frame_names(self) -> tuple[str, ...]:
        return tuple(f.name for b in self.bodies for f in b.frames)


def rotation_from_z(direction: np.ndarray, toward_minus_y: np.ndarray) -> np.ndarray:
    """Rotation whose z is `direction` and whose −y points as close as possible to `toward_minus_y`.

    Used to place a bone (thumb) in the palm: z along the bone, flexion (about x) toward −y.
    """
    z = np.asarray(direction, float)
    z = z / np.linalg.norm(z)
    y = -np.asarray(toward_minus_y, float)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


def mirror(spec: HandSpec, side: str, rename: dict[str, str] | None = None) -> HandSpec:
    """The other hand: reflect every body across x = 0 and rename `right_` → `left_`.

    Frames are conjugated (R' = M R M) and joint axes flipped as axial vectors (a' = −M a), so a
    positive angle still means flexion / the same anatomical direction on both hands.
    """
    old, new = f"{spec.side}_", f"{side}_"

    @overload
    def nm(name: str) -> str: ...
    @overload
    def nm(name: None) -> None: ...

    def nm(name: str | None) -> str | None:
        if name is None:
            return None
        if rename and name in rename:
            return rename[name]
        return new + name[len(old):] if name.startswith(old) else name

    def mp(v: tuple[float, float, float]) -> tuple[float, float, float]:
        return vec3(_MIRROR @ np.asarray(v))

    bodies = []
    for b in spec.bodies:
        rot = _MIRROR @ np.asarray(b.rotation) @ _MIRROR
        joints = tuple(
            replace(j, name=nm(j.name), axis=vec3(-_MIRROR @ np.asarray(j.axis)))
            for j in b.joints
        )
        geoms = tuple(replace(g, from_m=mp(g.from_m), to_m=mp(g.to_m)) for g in b.geoms)
        frames = tuple(FrameSpec(nm(f.name), mp(f.position_m)) for f in b.frames)
        bodies.append(
            replace(
                b,
                name=nm(b.name),
                parent=nm(b.parent),
                position_m=mp(b.position_m),
                rotation=(vec3(rot[0]), vec3(rot[1]), vec3(rot[2])),
                joints=joints,
                geoms=geoms,
                frames=frames,
                com_m=mp(b.com_m),
            )
        )
    return HandSpec(spec.name, side, tuple(bodies), tuple(nm(n) for n in spec.joint_order))


def forward_kinematics(spec: HandSpec, angles_rad: dict[str, float]) -> dict[str, np.ndarray]:
    """Positions (3,) in the root frame of every frame and body origin, from the spec alone.

    Independent of pinocchio and MuJoCo on purpose: tests compare both generated files to it.
    """
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    out: dict[str, np.ndarray] = {}
    for b in spec.bodies:
        if b.parent is None:
            r_parent, p_parent = np.eye(3), np.zeros(3)
        else:
            r_parent, p_parent = poses[b.parent]
        r = r_parent @ np.asarray(b.rotation)
        p = p_parent + r_parent @ np.asarray(b.position_m)
        for j in b.joints:
            r = r @ axis_angle_to_matrix(np.asarray(j.axis), angles_rad.get(j.name, 0.0))
        poses[b.name] = (r, p)
        out[b.name] = p
        for f in b.frames:
            out[f.name] = p + r @ np.asarray(f.position_m)
    return out

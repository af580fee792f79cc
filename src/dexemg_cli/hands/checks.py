"""Plausibility checks of a hand description before it is imported: mesh scale and inertials.

Why: the two mistakes a vendor export makes most are silent downstream. Meshes in millimetres
read as metres make every link 1000× too large: each proxy then overlaps every other one at
rest, the allowed-collision matrix disables those pairs, and self-collision checking quietly
stops covering the hand. A zero or negative mass, or an inertia that is not positive definite,
only fails later inside the simulator. Both are checked here, with the fix in the message.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dexemg_cli.errors import DexemgError

# meshes span this many times the joint origins' span, at most (and at least its inverse):
# a hand's flesh adds a few centimetres around its joints, never a factor of three
MAX_MESH_TO_JOINT_SPAN = 3.0
HAND_SPAN_M = (0.03, 1.5)  # joint origins of anything hand-sized span this much


@dataclass(frozen=True)
class ScaleCheck:
    """What the import states about the mesh scale."""

    scales: tuple[float, ...]  # distinct scale factors written in the URDF (×mesh_scale)
    meshes: int
    mesh_span_m: float  # bounding-box diagonal of every collision mesh at the neutral pose
    joint_span_m: float  # bounding-box diagonal of every frame origin at the neutral pose

    def describe(self, mesh_scale: float) -> str:
        if not self.meshes:
            return "no collision meshes"
        written = ", ".join(f"{s:g}" for s in self.scales)
        how = (f"{written} (URDF scale × --mesh-scale {mesh_scale:g})" if mesh_scale != 1.0
               else f"{written} as written in the URDF")
        return (f"{how}, {self.meshes} meshes; meshes span {self.mesh_span_m * 1e3:.0f} mm, "
                f"joints {self.joint_span_m * 1e3:.0f} mm")


def _diagonal(points: np.ndarray) -> float:
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) if len(points) else 0.0


def check_scale(model: pin.Model, geom: pin.GeometryModel, scales: Sequence[tuple[float, ...]],
                mesh_scale: float, urdf: Path) -> ScaleCheck:
    """Compare the meshes' extent with the joints' at the neutral pose; refuse a mismatch.

    Cheap at any mesh size: each mesh contributes its local bounding box (8 corners).
    """
    from dexemg_cli.hands.proxies import is_mesh

    data = model.createData()
    q = pin.neutral(model)
    pin.framesForwardKinematics(model, data, q)
    frames = np.array([f.translation for f in data.oMf])
    gdata = pin.GeometryData(geom)
    pin.updateGeometryPlacements(model, data, geom, gdata, q)
    corners = []
    meshes = 0
    for k, obj in enumerate(geom.geometryObjects):
        if not is_mesh(obj.geometry):
            continue
        meshes += 1
        obj.geometry.computeLocalAABB()
        box = obj.geometry.aabb_local
        lo, hi = np.asarray(box.min_, float), np.asarray(box.max_, float)
        if obj.geometry.num_vertices < 4 or not (np.all(np.isfinite(lo))
                                                 and np.all(np.isfinite(hi))):
            raise DexemgError(f"URDF {urdf.name}: collision mesh {obj.name!r} has "
                              f"{obj.geometry.num_vertices} vertices or non-finite ones; "
                              "re-export it as a closed solid")
        c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                      for z in (lo[2], hi[2])])
        M = gdata.oMg[k]
        corners.append(c @ M.rotation.T + M.translation)
    if meshes != len(scales):
        raise DexemgError(
            f"URDF {urdf.name} names {len(scales)} collision meshes but {meshes} could be read "
            "(an empty or unreadable mesh file is skipped by the loader); check the files")
    joint_span = _diagonal(frames)
    mesh_span = _diagonal(np.vstack(corners)) if corners else 0.0
    distinct = tuple(sorted({round(x * mesh_scale, 12) for s in scales for x in s}))
    result = ScaleCheck(distinct, meshes, mesh_span, joint_span)
    if meshes and joint_span > 0:
        ratio = mesh_span / joint_span
        if not 1 / MAX_MESH_TO_JOINT_SPAN <= ratio <= MAX_MESH_TO_JOINT_SPAN:
            factor = 10.0 ** round(math.log10(1.0 / ratio))
            raise DexemgError(
                f"URDF {urdf.name}: the collision meshes span {mesh_span:.3g} m but the joints "
                f"{joint_span:.3g} m ({ratio:.3g}× — meshes in millimetres read as metres?); "
                f"pass --mesh-scale {factor * mesh_scale:g} to rescale every mesh, or fix the "
                'meshes\' scale="…" in the URDF')
    return result


def hand_size_warning(check: ScaleCheck) -> str | None:
    """A warning when the joints themselves are not hand-sized (a URDF in the wrong unit)."""
    lo, hi = HAND_SPAN_M
    if check.joint_span_m and not lo <= check.joint_span_m <= hi:
        return (f"the joint origins span {check.joint_span_m:.3g} m, not a hand's "
                f"{lo:g}–{hi:g} m: check the URDF's <origin> units")
    return None


def _inertia_matrix(el: ET.Element) -> np.ndarray:
    g = {k: float(el.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array([[g["ixx"], g["ixy"], g["ixz"]], [g["ixy"], g["iyy"], g["iyz"]],
                     [g["ixz"], g["iyz"], g["izz"]]])


def check_inertials(robot_xml: ET.Element, model: pin.Model, urdf: Path) -> list[str]:
    """Refuse negative/non-finite masses, non-positive-definite inertias and moving bodies
    without mass; return warnings for inertias that break the triangle inequality."""
    warnings = []
    for link in robot_xml.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        name = link.get("name")
        m_el, i_el = inertial.find("mass"), inertial.find("inertia")
        try:
            mass = float(m_el.get("value", "nan")) if m_el is not None else 0.0
            inertia = _inertia_matrix(i_el) if i_el is not None else np.zeros((3, 3))
        except ValueError:
            raise DexemgError(f"URDF {urdf.name}: link {name!r} has a mass or inertia that is "
                              "not a number") from None
        if not math.isfinite(mass) or mass < 0:
            raise DexemgError(f"URDF {urdf.name}: link {name!r} has mass {mass:g} kg; a mass "
                              "must be finite and ≥ 0 (fix its <inertial><mass>)")
        if not np.all(np.isfinite(inertia)):
            raise DexemgError(f"URDF {urdf.name}: link {name!r} has a non-finite inertia")
        if mass == 0:
            continue
        eig = np.linalg.eigvalsh(inertia)
        if eig[0] <= 0:
            raise DexemgError(
                f"URDF {urdf.name}: link {name!r} has an inertia that is not positive definite "
                f"(principal moments {', '.join(f'{e:.3g}' for e in eig)} kg·m²); fix its "
                "<inertial><inertia>")
        if eig[0] + eig[1] < eig[2] * (1 - 1e-6):
            warnings.append(f"link {name!r}: its principal moments break the triangle "
                            "inequality (a physical body cannot have them); the simulator "
                            "may refuse or rebalance them")
    for j in range(1, model.njoints):
        if model.inertias[j].mass <= 0:
            raise DexemgError(
                f"URDF {urdf.name}: joint {model.names[j]!r} moves a body with no mass (its "
                "child link and the links fixed to it have mass 0 or no <inertial>); give the "
                "child link a mass > 0")
    return warnings

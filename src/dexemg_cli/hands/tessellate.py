"""Write a `HandSpec` as a vendor-style description: one STL mesh per link, `package://` paths.

Why: vendor hands ship URDFs whose visual and collision geometry is one dense triangle mesh per
link, laid out as a ROS package (`PKG/urdf/*.urdf`, `PKG/meshes/*.stl`). This writes wave22 that
way, with every primitive tessellated (a few thousand triangles per link), so the mesh import,
proxy fitting, allowed-collision matrix and the whole pipeline can be exercised without the
vendor's files. A few meshes carry extra pads that overlap a non-adjacent neighbour by design,
as real meshes do (a pinky web reaching the ring finger, a thenar pad under the thumb).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dexemg_cli.hands.spec import BodySpec, GeomSpec, HandSpec
from dexemg_cli.hands.urdf import to_urdf

PACKAGE = "wave22_description"


@dataclass(frozen=True)
class Pad:
    """An extra sphere on one link's mesh, in the link frame (metres)."""

    link: str
    centre_m: tuple[float, float, float]
    radius_m: float


def overlap_pads(side: str = "right") -> tuple[Pad, ...]:
    """Pads that make non-adjacent neighbours overlap, as vendor meshes do (right-hand coords)."""
    sx = 1.0 if side == "right" else -1.0
    return (
        # the pinky metacarpal's web reaches under the ring finger's proximal phalanx
        Pad(f"{side}_pinky_metacarpal", (sx * 0.0035, 0.0, 0.072), 0.0070),
        # a thenar pad of the palm sits under the thumb's proximal phalanx
        Pad(f"{side}_palm", (sx * 0.050, -0.032, 0.062), 0.0080),
    )


def _segment_frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """4x4 transform whose z runs from a to b, origin at the midpoint."""
    z = (b - a) / np.linalg.norm(b - a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    tf = np.eye(4)
    tf[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    tf[:3, 3] = (a + b) / 2
    return tf


def geom_mesh(g: GeomSpec, sections: int) -> trimesh.Trimesh:
    """One primitive as a closed triangle mesh in its body frame."""
    if g.kind == "box":
        mesh = trimesh.creation.box(extents=[2 * h for h in g.half_extents_m])
        for _ in range(4):  # vendor meshes are dense; 12 triangles would be unrealistic
            mesh = mesh.subdivide()
        mesh.apply_translation(g.from_m)
        return mesh
    a, b = np.asarray(g.from_m, float), np.asarray(g.to_m, float)
    length = float(np.linalg.norm(b - a))
    if g.kind == "capsule":
        mesh = trimesh.creation.capsule(height=length, radius=g.radius_m,
                                        count=[sections, sections])
    else:
        mesh = trimesh.creation.cylinder(radius=g.radius_m, height=length, sections=sections)
    mesh.apply_transform(_segment_frame(a, b))
    return mesh


def body_mesh(body: BodySpec, pads: tuple[Pad, ...] = (), sections: int = 36) -> trimesh.Trimesh:
    """All of a body's primitives (and its pads) as one mesh in the body (= link) frame."""
    parts = [geom_mesh(g, sections) for g in body.geoms]
    for p in pads:
        if p.link == body.name:
            s = trimesh.creation.icosphere(subdivisions=3, radius=p.radius_m)
            s.apply_translation(p.centre_m)
            parts.append(s)
    # Trimesh parts concatenate to a Trimesh; trimesh annotates the result as its base class.
    return trimesh.util.concatenate(parts)  # type: ignore[return-value]


def write_mesh_package(spec: HandSpec, root: str | Path, package: str = PACKAGE,
                       pads: tuple[Pad, ...] | None = None, sections: int = 36,
                       units_per_m: float = 1.0) -> Path:
    """Write `root/package/{urdf,meshes}` and return the URDF path.

    Every link with collision primitives gets one STL (binary) used for both its <visual> and
    its <collision>, referenced as `package://package/meshes/LINK.stl`. `units_per_m=1000`
    writes the STL in millimetres with `scale="0.001 …"`, as many CAD exports do.
    """
    root = Path(root)
    pads = overlap_pads(spec.side) if pads is None else pads
    meshes = root / package / "meshes"
    urdf_dir = root / package / "urdf"
    meshes.mkdir(parents=True, exist_ok=True)
    urdf_dir.mkdir(parents=True, exist_ok=True)
    tree = ET.fromstring(to_urdf(spec))
    bodies = {b.name: b for b in spec.bodies}
    for link in tree.findall("link"):
        name = link.get("name", "")
        for c in link.findall("collision"):
            link.remove(c)
        body = bodies.get(name)
        if body is None or not body.geoms:
            continue
        mesh = body_mesh(body, pads, sections)
        mesh.apply_scale(units_per_m)
        mesh.export(meshes / f"{name}.stl")
        uri = f"package://{package}/meshes/{name}.stl"
        for tag in ("visual", "collision"):
            el = ET.SubElement(link, tag, name=f"{name}_{tag}")
            ET.SubElement(el, "origin", xyz="0 0 0", rpy="0 0 0")
            geometry = ET.SubElement(el, "geometry")
            k = f"{1.0 / units_per_m:.9g}"
            ET.SubElement(geometry, "mesh", filename=uri, scale=f"{k} {k} {k}")
    ET.indent(tree, "  ")
    path = urdf_dir / f"{spec.name}_{spec.side}.urdf"
    path.write_text('<?xml version="1.0"?>\n' + ET.tostring(tree, encoding="unicode") + "\n")
    return path

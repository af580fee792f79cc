"""A vendor-like mesh hand: wave22's kinematics with the geometry statistics of a real hand's CAD.

Why: tessellated wave22 (one capsule per link, a few thousand triangles) is an easy case for
the collision layer: auto proxies come out as capsules, fingers sit 3.5 mm apart and the thumb
is far from the palm. A published hand description is harder in exactly the ways that cost
time and holds:

- dense meshes: tens of thousands of triangles per link, hundreds of thousands in all;
- phalanges that are not capsules (joint barrels across each flexion axis), so the import fits
  convex proxies, and neighbouring fingers' proxies a couple of millimetres apart;
- fingertip pads that bulge palmar of each distal phalanx (where pinches touch);
- a thenar bulge on the palm a couple of millimetres from the thumb's proximal phalanx.

`write_vendor_like_package` writes it as a ROS-style package (`package://` STL per link) through
the project's own tessellator; `geometry_statistics` measures what was written. Nothing here is
taken from a vendor's files.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from dexemg_cli.hands import wave22
from dexemg_cli.hands.robot import Robot, load_robot
from dexemg_cli.hands.spec import GeomSpec, HandSpec
from dexemg_cli.hands.tessellate import Pad, write_mesh_package

PACKAGE = "vendorlike_description"
FINGERS = ("index", "middle", "ring", "pinky")
BARREL_HALF_WIDTH = 1.10  # joint barrel half length / phalanx radius: the lateral bulge
THENAR_GAP_M = 0.002  # thenar bulge to thumb proximal phalanx at the neutral pose
SECTIONS = 150  # tessellation of every round primitive (~tens of thousands of triangles)


def vendor_like_spec(side: str = "right") -> HandSpec:
    """wave22 with a joint barrel (a cylinder across the flexion axis) at every finger joint."""
    spec = wave22.spec(side)
    bodies = []
    for b in spec.bodies:
        geoms = list(b.geoms)
        is_phalanx = any(f"_{f}_" in b.name for f in (*FINGERS, "thumb")) and \
            not b.name.endswith("metacarpal")
        if is_phalanx and geoms and geoms[0].kind == "capsule":
            r = geoms[0].radius_m
            h = BARREL_HALF_WIDTH * r
            geoms.append(GeomSpec("cylinder", (-h, 0.0, 0.0), (h, 0.0, 0.0), radius_m=0.85 * r))
        bodies.append(dataclasses.replace(b, geoms=tuple(geoms)))
    return dataclasses.replace(spec, name="vendorlike", bodies=tuple(bodies))


def _segment_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> float:
    t = float(np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0))
    return float(np.linalg.norm(a + t * (b - a) - p))


def vendor_like_pads(side: str = "right") -> tuple[Pad, ...]:
    """Fingertip pads (palmar of every distal phalanx), the thenar bulge and the pinky web."""
    spec = wave22.spec(side)
    bodies = {b.name: b for b in spec.bodies}
    pads = []
    for finger in (*FINGERS, "thumb"):
        distal = bodies[f"{side}_{finger}_distal"]
        cap = distal.geoms[0]
        length = float(np.linalg.norm(np.subtract(cap.to_m, cap.from_m)))
        pads.append(Pad(distal.name, (0.0, -0.35 * cap.radius_m, 0.65 * length),
                        0.85 * cap.radius_m))
    sx = 1.0 if side == "right" else -1.0
    pads.append(Pad(f"{side}_pinky_metacarpal", (sx * 0.0035, 0.0, 0.072), 0.0070))
    # thenar bulge: as large as leaves THENAR_GAP_M to the thumb's proximal phalanx at neutral
    robot = load_robot("wave22", side)
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, robot.to_pin(robot.neutral()))
    thumb = bodies[f"{side}_thumb_proximal"].geoms[0]
    jid = robot.model.getJointId(f"{side}_thumb_MCP_AA")
    h = BARREL_HALF_WIDTH * thumb.radius_m
    centre = np.array([sx * 0.030, -0.020, 0.062])
    clear = []  # the phalanx capsule and its joint barrel (see vendor_like_spec)
    for a, b, r in ((thumb.from_m, thumb.to_m, thumb.radius_m),
                    ((-h, 0.0, 0.0), (h, 0.0, 0.0), 0.85 * thumb.radius_m)):
        pa, pb = data.oMi[jid].act(np.asarray(a)), data.oMi[jid].act(np.asarray(b))
        clear.append(_segment_point_distance(pa, pb, centre) - r)
    radius = min(clear) - THENAR_GAP_M
    pads.append(Pad(f"{side}_palm", tuple(centre), float(radius)))
    return tuple(pads)


def write_vendor_like_package(root: str | Path, side: str = "right",
                              sections: int = SECTIONS) -> Path:
    """Write `root/vendorlike_description/{urdf,meshes}` and return the URDF path."""
    return write_mesh_package(vendor_like_spec(side), root, package=PACKAGE,
                              pads=vendor_like_pads(side), sections=sections)


def _link_distance(geom: pin.GeometryModel, gdata: pin.GeometryData, a: str, b: str) -> float:
    names = [o.name for o in geom.geometryObjects]
    ia = next(i for i, n in enumerate(names) if n.startswith(a))
    ib = next(i for i, n in enumerate(names) if n.startswith(b))
    res = coal.DistanceResult()
    coal.distance(geom.geometryObjects[ia].geometry, gdata.oMg[ia],
                  geom.geometryObjects[ib].geometry, gdata.oMg[ib], coal.DistanceRequest(), res)
    return float(res.min_distance)


NEIGHBOURS = (("index_proximal", "middle_proximal"), ("middle_proximal", "ring_proximal"),
              ("ring_proximal", "pinky_proximal"), ("index_intermediate", "middle_intermediate"),
              ("index_distal", "middle_distal"), ("palm", "thumb_proximal"))


def neutral_gaps_mm(robot: Robot, geom: pin.GeometryModel, side: str = "right") -> dict:
    """Distances at the neutral pose between neighbouring fingers and palm–thumb, mm."""
    data = robot.model.createData()
    gdata = pin.GeometryData(geom)
    pin.forwardKinematics(robot.model, data, robot.to_pin(robot.neutral()))
    pin.updateGeometryPlacements(robot.model, data, geom, gdata)
    return {f"{a}/{b}": round(1e3 * _link_distance(geom, gdata, f"{side}_{a}", f"{side}_{b}"), 2)
            for a, b in NEIGHBOURS}


def geometry_statistics(urdf: Path, hand_dir: Path | None = None) -> dict:
    """Triangle counts of the written meshes, neighbour and palm–thumb gaps on the meshes and
    (given an imported hand) on its proxies."""
    from dexemg_cli.hands.robot import load_mesh_geometry, read_urdf

    _, geom = read_urdf(urdf)
    tris = [int(o.geometry.num_tris) for o in geom.geometryObjects]
    out = {"links_with_meshes": len(tris), "triangles_total": int(sum(tris)),
           "triangles_per_link_min": int(min(tris)), "triangles_per_link_max": int(max(tris)),
           "triangles_per_link_median": int(np.median(tris)), "joints": 22}
    if hand_dir is not None:
        robot = load_robot(hand_dir)
        out["neutral_gap_on_meshes_mm"] = neutral_gaps_mm(robot, load_mesh_geometry(robot))
        out["neutral_gap_on_proxies_mm"] = neutral_gaps_mm(robot, robot.collision_model)
        kinds = [type(o.geometry).__name__ for o in robot.collision_model.geometryObjects]
        out["proxy_types"] = {k: kinds.count(k) for k in sorted(set(kinds))}
    return out

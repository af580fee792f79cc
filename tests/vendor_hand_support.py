"""A vendor-style hand package written by the tests themselves (no vendor files are used).

The layout and quirks of a published dexterous-hand description, on wave22's geometry so that
retargeting works on it:

    ROOT/<folder>/package.xml                 <name>PACKAGE</name> (the folder may differ)
    ROOT/<folder>/urdf/<name>.urdf            its own <mujoco><compiler meshdir=…/></mujoco>
    ROOT/<folder>/meshes/<link>.STL           millimetres; the URDF says scale="0.001 …"
    ROOT/<folder>/mjcf/<name>.xml             an MJCF of its own: armature, frictionloss,
                                              damping, actuatorfrcrange, soft fingertips

Variants: `unscaled=True` drops the scale attributes (the millimetre meshes then read as
metres: the hand is 1000× too large); `mimic=True` makes every finger's DIP follow its PIP
(`<mimic joint=… multiplier=… offset=…/>`).
"""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexemg_cli.hands import wave22
from dexemg_cli.hands.tessellate import write_mesh_package

PACKAGE = "vendorwave_description"
# DIP = multiplier · PIP + offset, chosen inside both joints' limits (PIP 0–1.745, DIP 0–1.396)
MIMIC = {"index": (0.8, 0.0), "middle": (0.8, 0.0), "ring": (0.75, 0.05), "pinky": (0.7, 0.1)}
# the vendor's calibrated joint dynamics, written into its MJCF (values of this fixture)
ARMATURE_KG_M2 = 0.0012
FRICTIONLOSS_NM = 0.035
DAMPING_NMS = 0.11
FINGERTIP_SOLREF = (0.02, 1.2)  # softer than the project's 0.004: elastomer pads


@dataclass(frozen=True)
class VendorPackage:
    """Paths of one written package."""

    root: Path  # the folder that holds the package folder
    package_dir: Path  # the folder with package.xml
    urdf: Path
    mjcf: Path | None
    mimic: dict[str, tuple[str, float, float]]  # mimic joint → (parent, multiplier, offset)


def _mujoco_block(robot: ET.Element) -> None:
    block = ET.Element("mujoco")
    ET.SubElement(block, "compiler", meshdir="../meshes/", balanceinertia="true", strippath="true",
                  discardvisual="false", fusestatic="false")
    robot.insert(0, block)


def _add_tip_frames(robot: ET.Element, side: str) -> None:
    """The vendor's three frames per fingertip: `_DP` (distal phalanx, modified DH) and
    `_elastomer` (the tactile pad, palmar of the tip) beside `_fingertip` (the IK target)."""
    for finger in ("thumb", "index", "middle", "ring", "pinky"):
        frame = f"{side}_{finger}_fingertip_frame"
        tip = next(j for j in robot.iter("joint") if j.get("name") == frame)
        distal = tip.find("parent").get("link")
        xyz = np.array([float(v) for v in tip.find("origin").get("xyz").split()])
        for kind, offset in (("DP", -xyz), ("elastomer", np.array([0.0, -0.006, -0.004]))):
            name = f"{side}_{finger}_{kind}"
            ET.SubElement(robot, "link", name=name)
            j = ET.SubElement(robot, "joint", name=f"{name}_frame", type="fixed")
            ET.SubElement(j, "origin", xyz=" ".join(f"{v:.6g}" for v in xyz + offset),
                          rpy="0 0 0")
            ET.SubElement(j, "parent", link=distal)
            ET.SubElement(j, "child", link=name)


def _add_mimics(robot: ET.Element, side: str) -> dict[str, tuple[str, float, float]]:
    out = {}
    for finger, (mult, off) in MIMIC.items():
        dip, pip = f"{side}_{finger}_DIP", f"{side}_{finger}_PIP"
        joint = next(j for j in robot.iter("joint") if j.get("name") == dip)
        ET.SubElement(joint, "mimic", joint=pip, multiplier=repr(mult), offset=repr(off))
        out[dip] = (pip, mult, off)
    return out


def _vendor_mjcf(urdf: Path, mjcf: Path, mimic: dict[str, tuple[str, float, float]]) -> None:
    """The vendor's own MJCF: MuJoCo's compile of the URDF (meshes through meshdir, mimic
    joints as equalities) plus calibrated joint parameters, servos and soft fingertips."""
    spec = mujoco.MjSpec.from_file(str(urdf))
    spec.compiler.degree = False
    for j in spec.joints:
        j.armature = ARMATURE_KG_M2
        j.frictionloss = FRICTIONLOSS_NM
        j.damping = [DAMPING_NMS, 0.0, 0.0]
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-1.5, 1.5]
    for g in spec.geoms:
        if "distal" in g.name or "distal" in (g.parent.name or ""):
            g.solref = list(FINGERTIP_SOLREF)
    # MuJoCo's URDF compiler already writes each <mimic> as a joint equality
    assert sum(e.type == mujoco.mjtEq.mjEQ_JOINT for e in spec.equalities) == len(mimic)
    for j in spec.joints:
        if j.name in mimic:
            continue
        act = spec.add_actuator(name=f"{j.name}_act", target=j.name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=10.0, kv=0.2)
    spec.compile()
    text = spec.to_xml()
    mjcf.write_text(text)


def write_vendor_package(root: str | Path, side: str = "right", *, unscaled: bool = False,
                         mimic: bool = False, with_mjcf: bool = True,
                         folder: str = "vendorwave-main", name: str | None = None,
                         sections: int = 36) -> VendorPackage:
    """Write a vendor-style package under `root` (see the module docstring)."""
    root = Path(root)
    name = name or f"vendorwave_{side}"
    staging = root / f".{folder}.staging"
    shutil.rmtree(staging, ignore_errors=True)
    urdf0 = write_mesh_package(wave22.spec(side), staging, package=PACKAGE, sections=sections,
                               units_per_m=1000.0)
    pkg_dir = root / folder
    shutil.rmtree(pkg_dir, ignore_errors=True)
    pkg_dir.mkdir(parents=True)
    (pkg_dir / "urdf").mkdir()
    robot = ET.parse(urdf0).getroot()
    meshes = pkg_dir / "meshes"
    shutil.copytree(staging / PACKAGE / "meshes", meshes)
    for stl in sorted(meshes.glob("*.stl")):  # vendors export upper-case extensions
        stl.rename(stl.with_suffix(".STL"))
    shutil.rmtree(staging)
    (pkg_dir / "package.xml").write_text(
        '<?xml version="1.0"?>\n<package format="3">\n'
        f"  <name>{PACKAGE}</name>\n  <version>1.0.0</version>\n"
        "  <description>A vendor-style hand description written by the tests.</description>\n"
        '  <maintainer email="tests@example.invalid">tests</maintainer>\n'
        "  <license>Apache-2.0</license>\n</package>\n")
    robot.set("name", name)
    for m in robot.iter("mesh"):
        m.set("filename", m.get("filename", "").removesuffix(".stl") + ".STL")
        if unscaled:
            del m.attrib["scale"]
    _mujoco_block(robot)
    _add_tip_frames(robot, side)
    mimics = _add_mimics(robot, side) if mimic else {}
    ET.indent(robot, "  ")
    urdf = pkg_dir / "urdf" / f"{name}.urdf"
    urdf.write_text('<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n")
    mjcf = None
    if with_mjcf and not unscaled:
        (pkg_dir / "mjcf").mkdir()
        mjcf = pkg_dir / "mjcf" / f"{name}.xml"
        _vendor_mjcf(urdf, mjcf, mimics)
    return VendorPackage(root, pkg_dir, urdf, mjcf, mimics)


def dense_sphere_stl(path: Path, triangles: int, radius_m: float = 0.01,
                     units_per_m: float = 1.0) -> int:
    """A UV sphere with about `triangles` triangles (the sphere-like worst case for proxies)."""
    import trimesh

    n = max(4, int(round(np.sqrt(triangles / 4))))  # a UV sphere has ~4n² triangles
    mesh = trimesh.creation.uv_sphere(radius=radius_m * units_per_m, count=[n, n])
    mesh.export(path)
    return len(mesh.faces)

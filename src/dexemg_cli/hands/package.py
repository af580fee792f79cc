"""A vendor URDF read as shipped: `package://` paths, mesh scales, mimic joints.

Why: a published hand description is a ROS package (`package.xml`, `urdf/`, `meshes/`) whose
folder name is often not the package name (a download unpacks to `vendor_hand-main/`), so
`package://PKG/…` cannot be found by folder name alone. The package's own `package.xml`,
found upward from the URDF (or in a given folder), says which folder PKG is. The URDF text is
then handed to pinocchio with those URIs resolved to absolute paths; nothing is written next to
the vendor's files. `mesh_scale` multiplies every mesh's `scale` (a mesh exported in the wrong
unit); it is recorded with an imported hand, so every later load sees the same geometry.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.coupling import Coupling

PACKAGE_XML = "package.xml"


def _package_name(folder: Path) -> str | None:
    try:
        name = ET.parse(folder / PACKAGE_XML).getroot().findtext("name")
    except (OSError, ET.ParseError):
        return None
    return name.strip() if name and name.strip() else None


def package_map(urdf: Path, package_dirs: Sequence[str | os.PathLike[str]] = ()
                ) -> dict[str, Path]:
    """Package name → its folder, from every `package.xml` above the URDF, in a given folder,
    or one level below it (a ROS package path); the nearest to the URDF wins."""
    out: dict[str, Path] = {}
    for parent in Path(urdf).resolve().parents:
        if (parent / PACKAGE_XML).is_file():
            name = _package_name(parent)
            if name is not None:
                out.setdefault(name, parent)
    for d in package_dirs:
        d = Path(d).resolve()
        for folder in (d, *(sorted(d.iterdir()) if d.is_dir() else ())):
            if folder.is_dir() and (folder / PACKAGE_XML).is_file():
                name = _package_name(folder)
                if name is not None:
                    out.setdefault(name, folder)
    return out


def parse_urdf_xml(path: Path) -> ET.Element:
    """The URDF's root element; one clear error for unreadable or malformed files."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise DexemgError(f"cannot load URDF {path}: {exc}") from None
    if root.tag != "robot":
        raise DexemgError(f"{path} is not a URDF: its root element is <{root.tag}>, not <robot>")
    return root


def resolved_urdf_text(path: Path, package_dirs: Sequence[str | os.PathLike[str]] = (),
                       mesh_scale: float = 1.0) -> str:
    """The URDF text with `package://` URIs of known packages (and relative mesh paths) made
    absolute and every mesh scale multiplied by `mesh_scale`; other URIs are left for
    pinocchio's own package search."""
    root = parse_urdf_xml(path)
    packages = package_map(path, package_dirs)
    base = Path(path).resolve().parent
    for m in root.iter("mesh"):
        uri = m.get("filename", "")
        if uri.startswith("package://"):
            pkg, _, rest = uri.removeprefix("package://").partition("/")
            if pkg in packages:
                target = packages[pkg] / rest
                if not target.is_file():
                    raise DexemgError(
                        f"URDF {Path(path).name}: mesh {uri} not found: package {pkg} is "
                        f"{packages[pkg]} (its package.xml), which has no {rest}")
                m.set("filename", str(target))
        elif uri.startswith("file://"):
            m.set("filename", uri.removeprefix("file://"))
        elif uri and not os.path.isabs(uri) and (base / uri).is_file():
            m.set("filename", str((base / uri).resolve()))
        if mesh_scale != 1.0:
            s = [float(x) * mesh_scale for x in (m.get("scale") or "1 1 1").split()]
            m.set("scale", " ".join(f"{x:.9g}" for x in s))
    return ET.tostring(root, encoding="unicode")


def mesh_scales(path: Path) -> list[tuple[float, float, float]]:
    """The `scale` of every collision mesh as written in the URDF (1 1 1 when absent)."""
    out = []
    for coll in parse_urdf_xml(path).iter("collision"):
        for m in coll.iter("mesh"):
            try:
                s = tuple(float(x) for x in (m.get("scale") or "1 1 1").split())
            except ValueError:
                raise DexemgError(f"URDF {path}: mesh {m.get('filename')!r} has a scale that "
                                  f"is not three numbers: {m.get('scale')!r}") from None
            if len(s) != 3 or not all(math.isfinite(x) and x > 0 for x in s):
                raise DexemgError(f"URDF {path}: mesh {m.get('filename')!r} needs a scale of "
                                  f"three positive numbers, got {m.get('scale')!r}")
            out.append(s)
    return out


def read_couplings(path: Path) -> tuple[Coupling, ...]:
    """Every `<mimic>` of the URDF as a coupling, in file order."""
    out = []
    for j in parse_urdf_xml(path).iter("joint"):
        m = j.find("mimic")
        if m is None:
            continue
        try:
            mult = float(m.get("multiplier", "1"))
            off = float(m.get("offset", "0"))
        except ValueError:
            raise DexemgError(f"URDF {path}: joint {j.get('name')!r} has a <mimic> whose "
                              "multiplier/offset are not numbers") from None
        parent = m.get("joint")
        if not parent or not (math.isfinite(mult) and math.isfinite(off)):
            raise DexemgError(f"URDF {path}: joint {j.get('name')!r} has a <mimic> without a "
                              "joint or with a non-finite multiplier/offset")
        out.append(Coupling(str(j.get("name")), parent, mult, off))
    return tuple(out)

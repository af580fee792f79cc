"""Import a vendor URDF as a ready hand folder, and load such a folder back.

`import_hand` writes HAND_DIR/ with:
- `hand.toml`: the URDF (path relative to the folder), package dirs, side, joint order, the
  proxy and SRDF files, the wrist orientation detected from the kinematics;
- `proxies.json`: one convex polytope or capsule per collision mesh (editable);
- `hand.srdf`: the allowed-collision matrix (pinocchio reads it);
- `hand.xml`: the MJCF for the simulator (MuJoCo's URDF compiler + servos + proxies);
- `retarget-<skeleton>.toml`: a retarget config per shipped glove layout, keypoint pairs
  proposed from the detected fingers (fingertip and distal joint per finger; edit freely).
Everything is written to a temporary folder first and renamed into place.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import shutil
import time
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from annotated_types import Gt, MinLen

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import proxies as px
from dexemg_cli.hands.acm import compute_acm, read_srdf, write_srdf
from dexemg_cli.hands.anatomy import Anatomy, detect
from dexemg_cli.hands.checks import check_inertials, check_scale, hand_size_warning
from dexemg_cli.hands.coupling import Coupling
from dexemg_cli.hands.package import mesh_scales, parse_urdf_xml
from dexemg_cli.hands.robot import HAND_FILE, Robot, load_urdf_robot, read_urdf
from dexemg_cli.hands.spec import vec3
from dexemg_cli.toml_config import load, read_toml

log = logging.getLogger(__name__)

PROXIES_FILE = "proxies.json"
SRDF_FILE = "hand.srdf"
MJCF_FILE = "hand.xml"
PROXY_CHOICES = ("auto", "convex", "capsule")
# auto: a capsule wins when it is at most this much looser than the convex proxy (it is ~100x
# cheaper to query and has closed-form witness points)
AUTO_CAPSULE_SLACK_M = 0.0005


MIN_SAMPLES = 20


@dataclass(frozen=True)
class VendorMjcfTable:
    """[hand.vendor_mjcf]: the package's own MJCF and how well it matches the URDF."""

    path: Annotated[str, MinLen(1)]  # relative to the hand folder
    kinematics_match: bool = False
    joints_compared: int = 0
    poses_compared: int = 0
    max_frame_error_m: float = 0.0
    max_axis_error_rad: float = 0.0
    note: str = ""


@dataclass(frozen=True)
class HandTable:
    """[hand] of HAND_DIR/hand.toml; paths relative to the folder."""

    urdf: Annotated[str, MinLen(1)]
    package_dirs: tuple[str, ...] = ()
    side: Literal["right", "left"] = "right"
    joint_order: tuple[str, ...] = ()
    proxies: str = PROXIES_FILE
    srdf: str = SRDF_FILE
    mjcf: str = MJCF_FILE
    detected_wrist_in_base_rpy: tuple[float, float, float] | None = None
    # factor on every mesh scale of the URDF (`--mesh-scale`; 1.0: as written)
    mesh_scale: Annotated[float, Gt(0.0)] = 1.0
    # the URDF's mimic joints, kept: q[joint] = multiplier · q[parent] + offset
    couplings: tuple[Coupling, ...] = ()
    # the package's own MJCF for this URDF and the kinematics check against it (if shipped)
    vendor_mjcf: VendorMjcfTable | None = None


@dataclass(frozen=True)
class HandFile:
    """HAND_DIR/hand.toml, written by `dexemg hand import`."""

    hand: HandTable


@dataclass(frozen=True)
class ImportReport:
    """What `dexemg hand import` prints."""

    hand_dir: Path
    urdf: Path
    side: str
    joints: int
    anatomy: Anatomy
    wrist_in_base_rpy: tuple[float, float, float]
    wrist_overridden: bool
    proxy_kinds: dict[str, int]
    proxy_gap_max_mm: float
    proxy_gap_median_mm: float
    allowed: dict[str, int]  # reason → pairs
    never_pairs: int
    fused: tuple[str, ...]
    configs: tuple[str, ...]
    seconds: float
    warnings: tuple[str, ...]
    mesh_scale: str = ""  # the scale used and the spans it was checked on
    couplings: tuple[Coupling, ...] = ()
    vendor_mjcf: str = ""  # what was found and checked


def _choose(mesh_geom, kind: str, max_vertices: int) -> dict[str, px.Proxy]:
    if kind != "auto":
        return px.fit_proxies(mesh_geom, kind, max_vertices)
    convex = px.fit_proxies(mesh_geom, "convex", max_vertices)
    capsule = px.fit_proxies(mesh_geom, "capsule")
    return {n: capsule[n] if capsule[n].gap_m <= convex[n].gap_m + AUTO_CAPSULE_SLACK_M
            else convex[n] for n in convex}


def _roles_from_shipped(skeleton_config: dict) -> tuple[list[tuple[str, str, str, float]],
                                                          list[str]]:
    """(finger, role, human keypoint(s), weight) per shipped pair, and the scale's human chain."""
    out = []
    for p in skeleton_config["pairs"]:
        robot = str(p["robot"]).replace("{side}_", "")
        finger, _, rest = robot.partition("_")
        role = "tip" if rest == "fingertip" else "distal" if rest in ("DIP", "IP") else None
        if role is None:
            continue  # palm centre: vendor hands have no such frame
        out.append((finger, role, p["human"], float(p.get("weight", 1.0))))
    return out, list(skeleton_config["scale"]["human_chain"])


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def retarget_config_text(anatomy: Anatomy, skeleton: str, shipped: dict,
                         wrist_rpy: tuple[float, float, float]) -> str:
    """A retarget config for the imported hand, pairs proposed from the detected fingers."""
    roles, human_chain = _roles_from_shipped(shipped)
    lines = [
        f"# Retarget config for an imported hand, glove layout {skeleton}.",
        "# Pairs were proposed from the hand's kinematics (fingertip and distal joint per "
        "finger); edit freely.",
        "[robot]",
        'hand = "."',
        f"wrist_in_base_rpy = {_toml_value(list(wrist_rpy))}",
        f"wrist_in_base_xyz_m = {_toml_value(list(anatomy.wrist_in_base_xyz_m))}",
        "",
        "[human]",
        f'skeleton = "{skeleton}"',
        "",
    ]
    for finger, role, human, weight in roles:
        f = anatomy.finger(finger)
        if f is None:
            continue
        frame = f.tip if role == "tip" else f.distal
        lines += ["[[pairs]]", f"human = {_toml_value(human)}", f'robot = "{frame}"',
                  f"weight = {weight!r}"]
    middle = anatomy.finger("middle") or next(f for f in anatomy.fingers if f.name != "thumb")
    chain = [anatomy.root, *middle.links, middle.tip]
    lines.append("")
    if len(chain) == len(human_chain):
        lines += ["[scale]", 'mode = "calibrate"', f"human_chain = {_toml_value(human_chain)}",
                  f"robot_chain = {_toml_value(chain)}"]
    else:
        lines += [f"# the {middle.name} chain has {len(chain)} frames, the glove's "
                  f"{len(human_chain)}:",
                  "# no calibrated scale; set value to robot/human hand length", "[scale]",
                  'mode = "fixed"', "value = 1.0"]
    lines += ["", "[collision]", "enabled = true", "margin_m = 0.001", ""]
    return "\n".join(lines)


def _shipped_configs() -> dict[str, dict]:
    """wave22's shipped configs by skeleton: their human keypoint names per role."""
    out = {}
    for res in resources.files("dexemg_cli.retarget.configs").iterdir():
        if res.name.startswith("wave22-") and res.name.endswith(".toml"):
            data = tomllib.loads(res.read_text())
            out[data["human"]["skeleton"]] = data
    return out


def import_hand(urdf: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                srdf: str | os.PathLike[str] | None = None,
                package_dirs: tuple[str, ...] = (), side: str | None = None,
                proxy: str = "auto", max_vertices: int = px.DEFAULT_MAX_VERTICES,
                wrist_rpy: tuple[float, float, float] | None = None, samples: int = 2000,
                force: bool = False, mesh_scale: float | None = None) -> ImportReport:
    """Turn a URDF into a hand folder (see the module docstring).

    Any failure is one DexemgError line and leaves nothing behind (the temporary folder is
    removed; an existing hand folder is replaced only once the new one is complete).
    """
    try:
        return _import_hand(urdf, out_dir, srdf, package_dirs, side, proxy, max_vertices,
                            wrist_rpy, samples, force, mesh_scale)
    except DexemgError:
        raise
    # the cause stays chained: `dexemg --verbose` shows its traceback
    except MemoryError as exc:
        raise DexemgError(f"importing {Path(urdf).name} ran out of memory") from exc
    except OSError as exc:
        raise DexemgError(f"importing {Path(urdf).name} failed: "
                          f"{exc.strerror or exc} ({exc.filename or 'output'})") from exc
    except (ValueError, RuntimeError, TypeError, KeyError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise DexemgError(f"importing {Path(urdf).name} failed: {first}") from exc


def _check_options(urdf: Path, out: Path, proxy: str, max_vertices: int,
                   wrist_rpy: tuple[float, float, float] | None, samples: int, force: bool,
                   mesh_scale: float) -> None:
    if not urdf.is_file():
        raise DexemgError(f"URDF {urdf} does not exist")
    if proxy not in PROXY_CHOICES:
        raise DexemgError(f"--proxy must be one of {', '.join(PROXY_CHOICES)}, got {proxy!r}")
    if max_vertices < 8:
        raise DexemgError(f"--max-vertices must be ≥ 8, got {max_vertices}")
    if samples < MIN_SAMPLES:
        raise DexemgError(f"--samples must be ≥ {MIN_SAMPLES} (random poses for the "
                          f"allowed-collision matrix), got {samples}")
    if wrist_rpy is not None and (len(wrist_rpy) != 3
                                  or not all(math.isfinite(float(x)) for x in wrist_rpy)):
        raise DexemgError(f"--wrist-rpy needs three finite angles (rad), got {wrist_rpy}")
    if not (math.isfinite(mesh_scale) and mesh_scale > 0):
        raise DexemgError(f"--mesh-scale must be a positive number, got {mesh_scale}")
    if out.exists() and not force:
        raise DexemgError(f"{out} already exists; pass --force to replace it")
    if out.exists() and not (out.is_dir() and ((out / HAND_FILE).is_file()
                                               or not any(out.iterdir()))):
        # --force replaces a hand folder, never an arbitrary folder or file
        raise DexemgError(f"{out} exists and is not an imported hand folder (no {HAND_FILE}); "
                          "refusing to replace it, choose another -o")
    if not out.absolute().parent.is_dir():
        raise DexemgError(f"output folder {out.absolute().parent} does not exist")


def _hand_toml(urdf: Path, out: Path, pkg: tuple[str, ...], hand_side: str, robot: Robot,
               anatomy: Anatomy, scale: float, vendor: VendorMjcfTable | None) -> str:
    rel = os.path.relpath(urdf, out.absolute())
    lines = [
        f"# An imported hand (`dexemg hand import {urdf.name}`); paths relative to this "
        "folder.",
        "[hand]",
        f"urdf = {_toml_value(rel)}",
        f"package_dirs = {_toml_value([os.path.relpath(d, out.absolute()) for d in pkg])}",
        f'side = "{hand_side}"',
        f"joint_order = {_toml_value(list(robot.joint_names))}",
        f'proxies = "{PROXIES_FILE}"',
        f'srdf = "{SRDF_FILE}"',
        f'mjcf = "{MJCF_FILE}"',
        "# the glove's wrist frame in the base frame, read from the kinematics",
        f"detected_wrist_in_base_rpy = {_toml_value(list(anatomy.wrist_in_base_rpy))}",
        "# factor on every mesh scale written in the URDF (1.0: as written)",
        f"mesh_scale = {float(scale)!r}",
    ]
    if robot.couplings:
        lines.append("# mimic joints kept as couplings: q[joint] = multiplier · q[parent] + "
                     "offset (rad)")
        lines.append("couplings = [")
        lines += [f'  {{joint = "{c.joint}", parent = "{c.parent}", multiplier = '
                  f"{float(c.multiplier)!r}, offset = {float(c.offset)!r}}}," for c in
                  robot.couplings]
        lines.append("]")
    if vendor is not None:
        lines += ["", "# the package's own MJCF (calibrated dynamics) and its check against "
                  "the URDF", "[hand.vendor_mjcf]"]
        for f in dataclasses.fields(vendor):
            lines.append(f"{f.name} = {_toml_value(getattr(vendor, f.name))}")
    return "\n".join(lines) + "\n"


def _import_hand(urdf: str | os.PathLike[str], out_dir: str | os.PathLike[str],
                 srdf: str | os.PathLike[str] | None, package_dirs: tuple[str, ...],
                 side: str | None, proxy: str, max_vertices: int,
                 wrist_rpy: tuple[float, float, float] | None, samples: int, force: bool,
                 mesh_scale: float | None) -> ImportReport:
    t0 = time.perf_counter()
    urdf = Path(urdf).resolve()
    out = Path(out_dir)
    scale = 1.0 if mesh_scale is None else float(mesh_scale)
    _check_options(urdf, out, proxy, max_vertices, wrist_rpy, samples, force, scale)
    pkg = tuple(str(Path(d).resolve()) for d in package_dirs)
    xml = parse_urdf_xml(urdf)
    scales = mesh_scales(urdf)
    model, mesh_geom = read_urdf(urdf, pkg, scale)
    warnings = check_inertials(xml, model, urdf)
    scale_check = check_scale(model, mesh_geom, scales, scale, urdf)
    if (w := hand_size_warning(scale_check)) is not None:
        warnings.append(w)
    proxies = _choose(mesh_geom, proxy, max_vertices)
    robot = load_urdf_robot(urdf, urdf.stem, side or "right", pkg, None, proxies,
                            mesh_scale=scale, loaded=(model, mesh_geom))
    del mesh_geom  # the meshes' BVHs are not needed past the proxies
    if srdf is not None:
        allowed = read_srdf(srdf)
        acm = None
    else:
        acm = compute_acm(robot, samples)
        allowed = acm.disabled()
    anatomy = detect(robot)
    hand_side, rpy = _side_and_wrist(urdf, side, wrist_rpy, anatomy, warnings)
    from dexemg_cli.hands.mjcf_import import mjcf_from_urdf  # mujoco: only to import

    sim_robot = dataclasses.replace(robot, allowed_pairs=allowed)
    mjcf_text = mjcf_from_urdf(sim_robot, rpy, anatomy.wrist_in_base_xyz_m)
    vendor, vendor_note = _vendor_mjcf(urdf, robot, out, warnings)
    tmp = out.absolute().parent / f".{out.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        px.save_proxies(proxies, tmp / PROXIES_FILE, max_vertices)
        if acm is not None:
            write_srdf(acm, urdf.stem, tmp / SRDF_FILE)
        else:
            shutil.copyfile(srdf, tmp / SRDF_FILE)  # type: ignore[arg-type]
        (tmp / MJCF_FILE).write_text(mjcf_text)
        (tmp / HAND_FILE).write_text(_hand_toml(urdf, out, pkg, hand_side, robot, anatomy,
                                                scale, vendor))
        configs = []
        for skeleton, shipped in sorted(_shipped_configs().items()):
            name = f"retarget-{skeleton}.toml"
            (tmp / name).write_text(retarget_config_text(anatomy, skeleton, shipped, rpy))
            configs.append(name)
        _swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    kinds: dict[str, int] = {}
    for p in proxies.values():
        kinds[p.kind] = kinds.get(p.kind, 0) + 1
    gaps = np.array([p.gap_m for p in proxies.values()]) * 1e3
    counts = ({"Adjacent": len(acm.adjacent), "Default": len(acm.default),
               "Always": len(acm.always)} if acm is not None else {"from SRDF": len(allowed)})
    return ImportReport(
        hand_dir=out, urdf=urdf, side=hand_side, joints=robot.n_joints, anatomy=anatomy,
        wrist_in_base_rpy=rpy, wrist_overridden=wrist_rpy is not None, proxy_kinds=kinds,
        proxy_gap_max_mm=float(gaps.max()) if gaps.size else 0.0,
        proxy_gap_median_mm=float(np.median(gaps)) if gaps.size else 0.0,
        allowed=counts, never_pairs=len(acm.never) if acm is not None else 0,
        fused=robot.fused, configs=tuple(configs), seconds=time.perf_counter() - t0,
        warnings=tuple(warnings), mesh_scale=scale_check.describe(scale),
        couplings=robot.couplings, vendor_mjcf=vendor_note,
    )


def _side_and_wrist(urdf: Path, side: str | None,
                    wrist_rpy: tuple[float, float, float] | None, anatomy: Anatomy,
                    warnings: list[str]) -> tuple[str, tuple[float, float, float]]:
    """The hand's side (given, else named in the file name, else read from the kinematics)
    and the wrist orientation (given, else detected); appends what the user should check."""
    named_side = next((s for s in ("right", "left") if s in urdf.stem.lower()), None)
    hand_side = side or named_side or anatomy.side
    if hand_side != anatomy.side:
        warnings.append(f"the kinematics read as a {anatomy.side} hand but the side is "
                        f"{hand_side}; check --side and the wrist orientation")
    rpy = vec3(wrist_rpy) if wrist_rpy is not None else anatomy.wrist_in_base_rpy
    missing = [f for f in ("thumb", "index", "middle") if anatomy.finger(f) is None]
    if missing:
        warnings.append(f"no chain found for {', '.join(missing)}; edit the configs' pairs")
    guessed = [f.name for f in anatomy.fingers if not f.by_name]
    if guessed:
        warnings.append("fingers told apart by geometry, not names: " + ", ".join(guessed))
    return hand_side, rpy


def _vendor_mjcf(urdf: Path, robot: Robot, out: Path,
                 warnings: list[str]) -> tuple[VendorMjcfTable | None, str]:
    """(the check of the package's own MJCF, or None; its one-line note for the report)."""
    from dexemg_cli.hands.vendor_mjcf import check_vendor_mjcf, find_vendor_mjcf

    found = find_vendor_mjcf(urdf)
    if found is None:
        return None, "none shipped"
    vendor = check_vendor_mjcf(found, robot, out.absolute())
    note = (f"{found.name}: " + ("kinematics match the URDF" if vendor.kinematics_match
                                 else f"NOT used: {vendor.note}"))
    if not vendor.kinematics_match:
        warnings.append(f"the package's MJCF {found.name} does not match the URDF "
                        f"({vendor.note}); the simulator uses the project's MJCF")
    return vendor, note


def _swap_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished folder onto `out`; an old folder is removed only once the new one
    is in place."""
    if out.exists():
        old = out.absolute().parent / f".{out.name}.old"
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def read_hand_file(hand_dir: Path) -> HandTable:
    """The [hand] table of HAND_DIR/hand.toml, checked."""
    path = hand_dir / HAND_FILE
    if not path.is_file():
        raise DexemgError(f"{hand_dir} is not an imported hand: no {HAND_FILE} "
                          "(create one with `dexemg hand import URDF -o DIR`)")
    return load(HandFile, read_toml(path, "hand file"), str(path)).hand


def load_imported(hand_dir: Path, side: str | None = None,
                  joint_names=None) -> Robot:
    """A hand folder written by `import_hand` as a Robot with its proxies and allowed pairs."""
    table = read_hand_file(hand_dir)
    urdf = (hand_dir / table.urdf).resolve()
    if not urdf.is_file():
        raise DexemgError(f"{hand_dir / HAND_FILE}: URDF {urdf} does not exist")
    pkg = tuple(str((hand_dir / d).resolve()) for d in table.package_dirs)
    proxies_path = hand_dir / table.proxies
    srdf_path = hand_dir / table.srdf
    proxies = px.load_proxies(proxies_path) if proxies_path.is_file() else None
    allowed = read_srdf(srdf_path) if srdf_path.is_file() else frozenset()
    h = hashlib.sha256()
    for p in (proxies_path, srdf_path):
        if p.is_file():
            h.update(p.read_bytes())
    order = tuple(joint_names) if joint_names else table.joint_order or None
    return load_urdf_robot(urdf, hand_dir.resolve().name, table.side, pkg, order, proxies,
                           allowed, h.hexdigest()[:16], hand_dir.resolve(), table.mesh_scale,
                           table.couplings)


def detected_wrist_rpy(robot: Robot) -> tuple[float, float, float] | None:
    """The wrist orientation read from the kinematics (an imported hand's stored value)."""
    if robot.hand_dir is not None:
        v = read_hand_file(robot.hand_dir).detected_wrist_in_base_rpy
        if v is not None:
            return v
    try:
        return detect(robot).wrist_in_base_rpy
    except DexemgError:
        return None

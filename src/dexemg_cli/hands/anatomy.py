"""Read a hand's anatomy off its kinematics: which chain is which finger, and the wrist frame.

Why: a vendor URDF names links its own way (`ffdistal`, `link_3.0_tip`, `f1_l3`) and puts its
base frame anywhere. Retargeting needs the fingertips and distal joints per finger and the
rotation from the glove's wrist frame (x radial on a right hand, y dorsal, z distal) into the
robot's base frame. Names are tried first (common vendor tokens); the geometry decides when the
names say nothing: the thumb is the chain pointing furthest from the others, the remaining
fingers are ordered from the thumb's side, and flexion (the larger side of a joint's range)
points palmar (ad/abduction joints, with symmetric ranges, are left out of it).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import Robot
from dexemg_cli.hands.skeletons import FINGERS, NON_THUMB_FINGERS
from dexemg_cli.hands.spec import vec3
from dexemg_cli.rotations import matrix_to_rpy

_TOKENS = {
    "thumb": ("thumb", "th", "pollex"),
    "index": ("index", "ff", "first", "forefinger", "pointer"),
    "middle": ("middle", "mf", "mid"),
    "ring": ("ring", "rf"),
    "pinky": ("pinky", "little", "lf", "small", "pinkie"),
}


@dataclass(frozen=True)
class Finger:
    """One finger chain: `links` root-side first (child links of its movable joints, deduped
    by position), the `tip` frame, and the `distal` link (origin at the last joint)."""

    name: str
    links: tuple[str, ...]
    tip: str
    distal: str
    by_name: bool


@dataclass(frozen=True)
class Anatomy:
    """Fingers found, the root link, and the detected wrist orientation."""

    root: str  # the palm link: the last link every finger chain shares
    fingers: tuple[Finger, ...]
    wrist_in_base_rpy: tuple[float, float, float]
    side: str  # chirality read from the kinematics: "right" or "left"
    # the palm link's origin in the base frame, taken as the wrist centre
    wrist_in_base_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def finger(self, name: str) -> Finger | None:
        return next((f for f in self.fingers if f.name == name), None)


def _link_tree(urdf: Path) -> tuple[str, dict[str, str], dict[str, list[str]], dict[str, str]]:
    """(root, child → parent link, parent → children, child link → joint type)."""
    try:
        root_el = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise DexemgError(f"cannot read URDF {urdf}: {exc}") from None
    parent: dict[str, str] = {}
    children: dict[str, list[str]] = {}
    jtype: dict[str, str] = {}
    for j in root_el.iter("joint"):
        p, c = j.find("parent"), j.find("child")
        if p is None or c is None:
            continue
        parent[c.get("link", "")] = p.get("link", "")
        children.setdefault(p.get("link", ""), []).append(c.get("link", ""))
        jtype[c.get("link", "")] = j.get("type", "")
    links = [el.get("name", "") for el in root_el.iter("link")]
    roots = [n for n in links if n not in parent]
    if len(roots) != 1:
        raise DexemgError(f"URDF {urdf} must have one root link, found {roots}")
    return roots[0], parent, children, jtype


def _tokens(name: str) -> set[str]:
    return {t for t in re.split(r"[^a-z]+", name.lower()) if t}


def _name_of(chain: list[str]) -> str | None:
    hits = {f for f, toks in _TOKENS.items() for link in chain if _tokens(link) & set(toks)}
    return hits.pop() if len(hits) == 1 else None


_MOVABLE = ("revolute", "prismatic")
# (chain from the palm's child to the tip, the finger's distinct moving links, its tip frame)
_RawFinger = tuple[list[str], tuple[str, ...], str]


def detect(robot: Robot) -> Anatomy:
    """Fingers and wrist orientation of a hand (see the module docstring for the rules)."""
    _, parent, children, jtype = _link_tree(robot.urdf_path)
    q0 = robot.neutral()
    paths = _leaf_paths(robot, parent, children)
    palm, live, common = _palm(robot, paths, jtype)
    chains: dict[str, list[str]] = {}
    for p in live:
        chains.setdefault(p[common], []).append(p[-1])
    fingers_raw = []
    for branch, tips in chains.items():
        finger = _finger_chain(robot, q0, branch, tips, paths, common, jtype)
        if finger is not None:
            fingers_raw.append(finger)
    if len(fingers_raw) < 2:
        raise DexemgError(f"URDF {robot.urdf_path}: found {len(fingers_raw)} finger chain(s); "
                          "a hand needs at least two")
    names, dirs, others = _finger_names(robot, q0, fingers_raw)
    by_name = [_name_of(c) is not None for c, _, _ in fingers_raw]
    fingers = tuple(
        Finger(names[i], lk, tip, lk[-1], by_name[i])
        for i, (_, lk, tip) in sorted(enumerate(fingers_raw),
                                      key=lambda x: FINGERS.index(names[x[0]]))
    )
    middle = next((i for i in others if names[i] == "middle"), others[0])
    rpy, side = _wrist(robot, fingers, dirs[middle])
    xyz = np.round(robot.frame_positions(q0, [palm])[0], 9) + 0.0
    return Anatomy(palm, fingers, rpy, side, vec3(xyz))


def _leaf_paths(robot: Robot, parent: dict[str, str], children: dict[str, list[str]]
                ) -> dict[str, list[str]]:
    """Leaf link → its links from the root (root first): one candidate fingertip each."""
    leaves = [n for n in parent if n not in children and n in robot.frames]
    paths = {}
    for leaf in leaves:
        path = [leaf]
        while path[-1] in parent:
            path.append(parent[path[-1]])
        paths[leaf] = path[::-1]
    if not paths:
        raise DexemgError(f"URDF {robot.urdf_path} has no leaf links to use as fingertips")
    return paths


def _palm(robot: Robot, paths: dict[str, list[str]], jtype: dict[str, str]
          ) -> tuple[str, list[list[str]], int]:
    """(palm link, the leaf paths with a moving joint below it, the depth of the palm's
    children). Descends from the root while every leaf with a moving joint below lies under
    one child: through a forearm or wrist joints to the palm, past sensors hanging off the way."""
    depth = 0
    while True:
        live = [p for p in paths.values() if len(p) > depth + 1
                and any(jtype.get(lk) in _MOVABLE for lk in p[depth + 1:])]
        if len(live) > 1 and len({p[depth + 1] for p in live}) == 1:
            depth += 1
        else:
            break
    if not live:
        raise DexemgError(f"URDF {robot.urdf_path} has no finger chains (no movable joints)")
    return live[0][depth], live, depth + 1


def _finger_chain(robot: Robot, q0: np.ndarray, branch: str, tips: list[str],
                  paths: dict[str, list[str]], common: int, jtype: dict[str, str]
                  ) -> _RawFinger | None:
    """One branch below the palm as a finger: its tip (a frame named as an IK target, else
    the leaf furthest from the branch) and its moving links, two joints at one point counted
    once; None for a branch that does not move."""
    positions = robot.frame_positions(q0, tips)
    base = robot.frame_positions(q0, [branch])[0]
    # `tip`, `fingertip`, `thtip`: named as the IK target, beside vendor frames such as
    # `_DP` (the distal phalanx) or `_elastomer` (the tactile pad) on the same link
    named_tip = [t for t in tips if any(k.endswith("tip") for k in _tokens(t))]
    tip = named_tip[0] if named_tip else tips[int(np.argmax(
        np.linalg.norm(positions - base, axis=1)))]
    chain = paths[tip][common:]
    moving = [lk for lk in chain if jtype.get(lk) in _MOVABLE]
    if not moving:
        return None
    pts = robot.frame_positions(q0, moving)
    links = [moving[0]]
    for k in range(1, len(moving)):
        if np.linalg.norm(pts[k] - pts[k - 1]) > 1e-4:
            links.append(moving[k])
        else:
            links[-1] = moving[k]  # two joints at one point: keep the outer link
    return chain, tuple(links), tip


def _finger_names(robot: Robot, q0: np.ndarray, fingers_raw: list[_RawFinger]
                  ) -> tuple[list[str], np.ndarray, list[int]]:
    """(each finger's name, each finger's unit direction base → tip at the neutral pose, the
    indices of the non-thumb fingers). Names come from the links where they are unambiguous;
    otherwise the thumb is the finger pointing furthest from the others, and the rest are
    index to pinky in lateral order from the thumb's side."""
    names = [_name_of(c) for c, _, _ in fingers_raw]
    if len(set(n for n in names if n)) != len([n for n in names if n]):
        names = [None] * len(names)  # ambiguous names: let the geometry decide
    base_pts = np.array([robot.frame_positions(q0, [lk[0]])[0] for _, lk, _ in fingers_raw])
    tip_pts = np.array([robot.frame_positions(q0, [t])[0] for _, _, t in fingers_raw])
    dirs = tip_pts - base_pts
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    if "thumb" not in names:
        # the thumb points furthest from the mean direction of the others
        score = [float(dirs[i] @ np.delete(dirs, i, axis=0).mean(axis=0))
                 for i in range(len(dirs))]
        names[int(np.argmin(score))] = "thumb"
    thumb = names.index("thumb")
    others = [i for i in range(len(names)) if i != thumb]
    distal = dirs[others].mean(axis=0)
    distal /= np.linalg.norm(distal)
    # lateral order from the thumb's side: index first
    lateral = base_pts[thumb] - base_pts[others].mean(axis=0)
    lateral -= distal * (lateral @ distal)
    order = sorted(others, key=lambda i: -float(base_pts[i] @ lateral))
    if any(names[i] is None for i in others):
        for k, i in enumerate(order):
            names[i] = NON_THUMB_FINGERS[min(k, 3)]
    return [cast(str, n) for n in names], dirs, others  # every chain is named now


def _wrist(robot: Robot, fingers: tuple[Finger, ...], distal: np.ndarray
           ) -> tuple[tuple[float, float, float], str]:
    """Glove wrist axes in the base frame: z distal, y dorsal (against flexion), x = y × z.
    Chirality: x points radial (toward the thumb side) on a right hand, ulnar on a left one.
    `distal`: the middle finger's direction at the neutral pose."""
    q0 = robot.neutral()
    long_fingers = [f for f in fingers if f.name != "thumb"]
    f = next((x for x in long_fingers if x.name == "middle"), long_fingers[0])
    q = q0.copy()
    chain_joints = set()
    model = robot.model
    for link in f.links:
        j = model.frames[robot.frame_id(link)].parentJoint
        chain_joints.add(model.names[j])
    ks = [k for k, name in enumerate(robot.joint_names) if name in chain_joints]
    lo, hi = robot.lower_rad[ks], robot.upper_rad[ks]
    # flexion joints have lopsided ranges (flex far, extend little); ad/abduction is symmetric
    lopsided = np.abs(np.abs(hi) - np.abs(lo)) > 0.1 * np.maximum(np.abs(hi), np.abs(lo))
    if not lopsided.any():
        lopsided[:] = True
    for k, l_, h_, flex in zip(ks, lo, hi, lopsided, strict=True):
        if flex:
            q[k] = h_ * 0.5 if abs(h_) >= abs(l_) else l_ * 0.5  # flex: the larger side
    before = robot.frame_positions(q0, [f.tip])[0]
    after = robot.frame_positions(q, [f.tip])[0]
    palmar = after - before
    palmar -= distal * (palmar @ distal)
    if np.linalg.norm(palmar) < 1e-6:
        raise DexemgError("cannot tell the palm side: the middle finger does not flex")
    y = -palmar / np.linalg.norm(palmar)
    z = distal
    x = np.cross(y, z)
    thumb = next((x_ for x_ in fingers if x_.name == "thumb"), None)
    radial = np.zeros(3)
    if thumb is not None:
        tb = robot.frame_positions(q0, [thumb.links[0]])[0]
        mb = robot.frame_positions(q0, [f.links[0]])[0]
        radial = tb - mb
    side = "right" if float(x @ radial) >= 0 else "left"
    u, _, vt = np.linalg.svd(np.column_stack([x, y, z]))
    rpy = np.array(matrix_to_rpy(u @ vt))
    # snap to quarter turns within 1 mrad: vendor bases are usually axis-aligned
    quarter = np.round(rpy / (np.pi / 2)) * (np.pi / 2)
    rpy = np.where(np.abs(rpy - quarter) < 1e-3, quarter, rpy) + 0.0
    return tuple(float(a) for a in rpy), side  # type: ignore[return-value]

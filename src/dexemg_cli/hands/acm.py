"""The allowed-collision matrix of a hand, computed by sampling, written as SRDF.

The convention robot setup tools use: link pairs whose contact is expected are not checked —
links adjacent in the tree (joined by a joint, links without geometry collapsed), pairs in
contact at the default pose (meshes that overlap by design), and pairs in contact in nearly
every sampled pose. Pairs never in contact over the samples are reported but stay checked:
checking them is cheap and keeps the collision guarantee free of a sampling argument.
pinocchio reads the file with `pinocchio.removeCollisionPairs(model, geom_model, srdf)`.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import Robot

ALWAYS_FRACTION = 0.95  # "always in collision": in contact in at least this share of samples
REASONS = ("Adjacent", "Default", "Always")


@dataclass(frozen=True)
class AllowedCollisions:
    """Link pairs (sorted within a pair) per reason; `never` pairs are not disabled."""

    adjacent: tuple[tuple[str, str], ...]
    default: tuple[tuple[str, str], ...]
    always: tuple[tuple[str, str], ...]
    never: tuple[tuple[str, str], ...]
    samples: int

    def disabled(self) -> frozenset[tuple[str, str]]:
        return frozenset(self.adjacent + self.default + self.always)


def _pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a <= b else (b, a)


def _geom_parent(model: pin.Model, has_geom: set[int], j: int) -> int:
    p = model.parents[j]
    while p > 0 and p not in has_geom:
        p = model.parents[p]
    return p


def compute_acm(robot: Robot, samples: int = 2000, seed: int = 0) -> AllowedCollisions:
    """Sample `samples` uniform in-limit poses (plus the neutral one) on the robot's collision
    shapes (its proxies for a mesh hand) and classify every link pair."""
    geom = robot.collision_model.copy()
    objects = list(geom.geometryObjects)
    links = [robot.geom_link(i) for i in range(len(objects))]
    joints = [o.parentJoint for o in objects]
    has_geom = set(joints)
    model = robot.model
    adjacent: set[tuple[str, str]] = set()
    pairs: dict[tuple[str, str], list[int]] = {}
    for i in range(len(objects)):
        for k in range(i + 1, len(objects)):
            if links[i] == links[k]:
                continue
            key = _pair(links[i], links[k])
            ja, jb = joints[i], joints[k]
            if (ja == jb or _geom_parent(model, has_geom, ja) == jb
                    or _geom_parent(model, has_geom, jb) == ja):
                adjacent.add(key)
                continue
            pairs.setdefault(key, []).append(len(geom.collisionPairs))
            geom.addCollisionPair(pin.CollisionPair(i, k))
    gdata = pin.GeometryData(geom)
    data = model.createData()
    keys = list(pairs)
    index = np.zeros(len(geom.collisionPairs), dtype=np.int64)
    for n, key in enumerate(keys):
        index[pairs[key]] = n
    rng = np.random.default_rng(seed)
    qs = rng.uniform(robot.lower_rad, robot.upper_rad, size=(samples, robot.n_joints))
    qs = robot.couple(qs)  # a hand with mimic joints only takes coupled poses
    hits = np.zeros(len(keys), dtype=np.int64)
    default = np.zeros(len(keys), dtype=bool)
    for s in range(samples + 1):
        q = robot.neutral() if s == 0 else qs[s - 1]
        pin.computeCollisions(model, data, geom, gdata, robot.to_pin(q), False)
        touching = np.zeros(len(keys), dtype=bool)
        for c, res in enumerate(gdata.collisionResults):
            if res.isCollision():
                touching[index[c]] = True
        if s == 0:
            default = touching
        else:
            hits += touching
    always = (hits >= ALWAYS_FRACTION * samples) & ~default
    never = (hits == 0) & ~default
    pick = lambda mask: tuple(sorted(k for k, m in zip(keys, mask, strict=True) if m))  # noqa: E731
    return AllowedCollisions(tuple(sorted(adjacent)), pick(default), pick(always), pick(never),
                             samples)


def write_srdf(acm: AllowedCollisions, robot_name: str, path: str | Path) -> None:
    """SRDF with one <disable_collisions> per allowed pair (reasons: Adjacent/Default/Always)."""
    root = ET.Element("robot", name=robot_name)
    root.append(ET.Comment(
        f" allowed-collision matrix from {acm.samples} sampled poses; {len(acm.never)} pairs "
        "never in contact stay checked "
    ))
    for reason, pairs in (("Adjacent", acm.adjacent), ("Default", acm.default),
                          ("Always", acm.always)):
        for a, b in pairs:
            ET.SubElement(root, "disable_collisions", link1=a, link2=b, reason=reason)
    ET.indent(root, "  ")
    Path(path).write_text('<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode")
                          + "\n")


def read_srdf(path: str | os.PathLike[str]) -> frozenset[tuple[str, str]]:
    """Link pairs of every <disable_collisions> in an SRDF (any reason)."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise DexemgError(f"cannot read SRDF {path}: {exc}") from None
    out = set()
    for el in root.iter("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise DexemgError(f"SRDF {path}: <disable_collisions> needs link1 and link2")
        out.add(_pair(a, b))
    return frozenset(out)


def checked_geometry(geom: pin.GeometryModel, model: pin.Model,
                     allowed: frozenset[tuple[str, str]]) -> pin.GeometryModel:
    """A copy of `geom` with every pair of different links except the allowed ones."""
    out = geom.copy()
    out.removeAllCollisionPairs()
    objs = list(out.geometryObjects)
    for i in range(len(objs)):
        for k in range(i + 1, len(objs)):
            a = model.frames[objs[i].parentFrame].name
            b = model.frames[objs[k].parentFrame].name
            if a != b and _pair(a, b) not in allowed:
                out.addCollisionPair(pin.CollisionPair(i, k))
    return out


class MeshJudge:
    """Is a pose in collision on the URDF's *original* meshes, minus the allowed pairs?

    pinocchio's own `computeCollisions` over the raw BVH meshes: slow (milliseconds) and
    blind to containment, so never in the hot path, but independent of the proxies — the
    referee for tests and benchmarks of what the retargeter emits.
    """

    def __init__(self, robot: Robot) -> None:
        from dexemg_cli.hands.robot import load_mesh_geometry

        self.robot = robot
        self.geom = checked_geometry(load_mesh_geometry(robot), robot.model, robot.allowed_pairs)
        self.gdata = pin.GeometryData(self.geom)
        self.data = robot.model.createData()

    def colliding_pairs(self, q_rad: np.ndarray) -> list[tuple[str, str]]:
        """Link pairs in contact at `q_rad` (the robot's joint order)."""
        model = self.robot.model
        pin.computeCollisions(model, self.data, self.geom, self.gdata,
                              self.robot.to_pin(np.asarray(q_rad, float)), False)
        objs = self.geom.geometryObjects
        return [(model.frames[objs[cp.first].parentFrame].name,
                 model.frames[objs[cp.second].parentFrame].name)
                for cp, res in zip(self.geom.collisionPairs, self.gdata.collisionResults,
                                   strict=True) if res.isCollision()]

    def __call__(self, q_rad: np.ndarray) -> bool:
        return bool(pin.computeCollisions(self.robot.model, self.data, self.geom, self.gdata,
                                          self.robot.to_pin(np.asarray(q_rad, float)), True))

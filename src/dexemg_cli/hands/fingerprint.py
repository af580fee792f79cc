"""A robot hand's identity as plain data: which joints, which way each turns, how far.

Why: a model's outputs are joint angles of the hand its labels were retargeted to. The same
names on another hand, or on the same hand with a joint turning the other way, mean another
pose, so a checkpoint records the fingerprint of its hand and the commands that drive or judge
a hand compare it with that hand's own.

A fingerprint is a JSON-able dict: the readable fields (hand name, side and, per joint, its
axis in the hand base frame at q = 0 and its limits) and `digest`, a hash of the joints alone
(rounded, so float noise of a re-export does not change it; the hand's name is not hashed, so
an imported copy of a hand is the same hand).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from dexemg_cli.hands.robot import Robot

VERSION = 1
_AXIS_DECIMALS = 3
_LIMIT_DECIMALS = 4
# Built-in wave22 before its abduction joints were turned the vendor's way: checkpoints
# without a fingerprint whose joints are wave22's were trained on labels of this hand.
LEGACY_WAVE22 = "wave22-legacy"
LEGACY_WAVE22_REVERSED = ("thumb_CMC_AA", "thumb_MCP_AA", "index_MCP_AA", "middle_MCP_AA",
                          "ring_MCP_AA", "pinky_MCP_AA")


def _clean(values: ArrayLike, decimals: int) -> list[float]:
    return [float(v) + 0.0 for v in np.round(np.asarray(values, float), decimals)]


def _digest(joints: dict[str, dict[str, Any]]) -> str:
    rows = [[name, j["axis"], j["lower_rad"], j["upper_rad"]] for name, j in sorted(joints.items())]
    return hashlib.sha256(json.dumps([VERSION, rows]).encode()).hexdigest()[:16]


def make_fingerprint(name: str, side: str, joints: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A fingerprint from its readable fields (joints: name → axis, lower_rad, upper_rad)."""
    joints = {n: {"axis": _clean(j["axis"], _AXIS_DECIMALS),
                  "lower_rad": _clean([j["lower_rad"]], _LIMIT_DECIMALS)[0],
                  "upper_rad": _clean([j["upper_rad"]], _LIMIT_DECIMALS)[0]}
              for n, j in joints.items()}
    return {"version": VERSION, "name": name, "side": side, "digest": _digest(joints),
            "joints": joints}


def hand_fingerprint(robot: Robot) -> dict[str, Any]:
    """The fingerprint of a loaded hand: each joint's axis in the base frame at q = 0."""
    model = robot.model
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    joints = {}
    for name, lo, hi in zip(robot.joint_names, robot.lower_rad, robot.upper_rad, strict=True):
        jid = model.getJointId(name)
        axis = data.J[3:, model.joints[jid].idx_v]
        joints[name] = {"axis": axis, "lower_rad": lo, "upper_rad": hi}
    return make_fingerprint(robot.name, robot.side, joints)


def legacy_wave22_fingerprint(current: dict[str, Any]) -> dict[str, Any]:
    """wave22 as it was before the convention change: the six abduction axes reversed."""
    side = current["side"]
    reversed_names = {f"{side}_{j}" for j in LEGACY_WAVE22_REVERSED}
    joints = {n: {**j, "axis": [-a for a in j["axis"]] if n in reversed_names else j["axis"]}
              for n, j in current["joints"].items()}
    return make_fingerprint(LEGACY_WAVE22, side, joints)


def is_fingerprint(value: Any) -> bool:
    return isinstance(value, dict) and {"digest", "joints", "name"} <= set(value)


def reversed_joints(trained: dict[str, Any], target: dict[str, Any]) -> tuple[str, ...] | None:
    """Joints to negate so `trained`'s angles mean the same pose on `target`, if that is all.

    A known, exact mapping exists when both hands have the same joints and limits and some
    axes point the opposite way, each such joint with limits symmetric about zero (so the
    negated angle stays in range). None when the hands differ in any other way.
    """
    a, b = trained["joints"], target["joints"]
    if set(a) != set(b):
        return None
    out = []
    for name in sorted(a):
        ja, jb = a[name], b[name]
        dot = float(np.dot(ja["axis"], jb["axis"]))
        if dot > 0.999 and (ja["lower_rad"], ja["upper_rad"]) == (jb["lower_rad"],
                                                                   jb["upper_rad"]):
            continue
        symmetric = ja["lower_rad"] == -ja["upper_rad"] == jb["lower_rad"] == -jb["upper_rad"]
        if dot < -0.999 and symmetric:
            out.append(name)
        else:
            return None
    return tuple(out)


def describe_difference(trained: dict[str, Any], target: dict[str, Any]) -> str:
    """What differs between two hands, in a few words for a one-line error."""
    a, b = trained["joints"], target["joints"]
    missing, extra = sorted(set(b) - set(a)), sorted(set(a) - set(b))
    common = sorted(set(a) & set(b))
    axes = [n for n in common if float(np.dot(a[n]["axis"], b[n]["axis"])) < 0.999]
    limits = [n for n in common
              if (a[n]["lower_rad"], a[n]["upper_rad"]) != (b[n]["lower_rad"], b[n]["upper_rad"])]
    parts = []
    for what, names in (("missing", missing), ("unknown", extra), ("turning another way", axes),
                        ("with other limits", limits)):
        if names:
            parts.append(f"{len(names)} joint{'s' if len(names) != 1 else ''} {what} "
                         f"(e.g. {names[0]})")
    return ", ".join(parts) or "same joints, other digest"

"""The benchmark objects' grasps as the recording protocol needs them: the operator's human intent.

The synthetic operator's `objects` block (`synth.motion`) grasps the benchmark's trained
objects with the very postures a benchmark trial's operator intends for them: the grasp plan
of the object's category (`sim.script`), its fingertips aimed at the object's grasp point on
wave22, inverted through the retargeter onto the operator's human hand (`sim.intent`), exactly
as `sim.reaction.ReactiveOperator` does at the start of every trial. The generator sits below
the retargeter and the simulator (the layer contract), so it cannot run this itself: it reads
the table this module writes (`synth/data/benchmark_objects.json`,
`scripts/make_protocol_grasps.py`), and a test recomputes the table from the simulator, so the
one definition stays the simulator's.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES, HumanHand
from dexemg_cli.io_utils import write_text_atomic
from dexemg_cli.sim.hand import sim_hand
from dexemg_cli.sim.intent import OPERATOR_USER, human_posture, operator_hand
from dexemg_cli.sim.objects import OBJECTS, SimObject
from dexemg_cli.sim.script import (
    closed_posture,
    grasp_plan,
    grasp_point,
    hand_kinematics,
    posture_vector,
)

# The synthetic operator's grasp type (`synth.grasps.GRASP_TYPES`) of each grasp plan: which
# muscles co-activate. The five-finger plan aims every fingertip at one point (tripod-like).
PLAN_GRASP_TYPE = {"pinch": "pinch", "power": "power", "spherical": "spherical",
                   "five-finger": "precision", "squeeze": "power"}
SIDE = "right"  # human joint angles are the same for both sides (the hand is mirrored)


def object_intent(obj: SimObject, hand: HumanHand | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(open, closed) human joint angles (20,) rad, in HUMAN_JOINT_NAMES order, that the
    benchmark's operator (`hand`, default the simulator's operator) intends for `obj`."""
    hand = hand or operator_hand(SIDE)
    kin = hand_kinematics(sim_hand("wave22", SIDE))
    names = kin.hand.joint_names
    plan = grasp_plan(obj.category)
    plan_open = posture_vector(plan.open_rad, names, SIDE)
    plan_closed = posture_vector(closed_posture(plan, grasp_point(plan, obj, kin), kin), names,
                                 SIDE)
    open_h = human_posture(plan_open, names, hand)
    return open_h, human_posture(plan_closed, names, hand, seed_rad=open_h)


def grasp_type(obj: SimObject) -> str:
    """The synthetic grasp type of `obj`'s grasp plan; a clear error for a plan with none."""
    name = grasp_plan(obj.category).name
    try:
        return PLAN_GRASP_TYPE[name]
    except KeyError:
        raise DexemgError(f"grasp plan {name!r} of {obj.name} has no synthetic grasp type; add "
                          "it to sim.protocol_grasps.PLAN_GRASP_TYPE") from None


def object_grasps(object_set: str = "trained") -> dict[str, Any]:
    """The table the recording protocol reads: every object of `object_set`, its category,
    grasp type, size, mass and the operator's open and closed intent (joint name → rad)."""
    rows = []
    for obj in OBJECTS:
        if obj.object_set != object_set:
            continue
        open_h, closed_h = object_intent(obj)
        rows.append({
            "name": obj.name, "category": obj.category, "grasp": grasp_type(obj),
            "description": obj.description, "radius_m": obj.radius_m,
            "half_height_m": obj.half_height_m, "mass_kg": obj.mass_kg,
            "open_rad": _by_name(open_h), "closed_rad": _by_name(closed_h),
        })
    return {
        "about": ("The benchmark's trained objects and the simulated operator's human intent "
                  "for each (sim.protocol_grasps); regenerate with "
                  "scripts/make_protocol_grasps.py, never by hand."),
        "object_set": object_set,
        "operator_user": OPERATOR_USER,
        "objects": rows,
    }


def _by_name(q_rad: np.ndarray) -> dict[str, float]:
    return {n: round(float(v), 5) for n, v in zip(HUMAN_JOINT_NAMES, q_rad, strict=True)}


def write_object_grasps(path: Path, object_set: str = "trained") -> Path:
    """Write `object_grasps(object_set)` as JSON to `path` (temp file, then rename)."""
    return write_text_atomic(path, json.dumps(object_grasps(object_set), indent=1) + "\n",
                             force=True)

"""The benchmark's trained objects, as the synthetic operator grasps them in the `objects` block.

The simulator's benchmark trains on a trained set of objects and tests on unseen ones; the
published system recorded its training data on the trained objects. This table holds, per
trained object, its category, grasp type, size, mass and the human posture the simulator's
operator intends when it grasps it (open and closed, joint name → rad). It is written from the
simulator (`sim.protocol_grasps`, `scripts/make_protocol_grasps.py`) because the generator sits
below the retargeter and simulator that compute it; a test checks it still matches. Unseen
objects are not in it, so they stay out of every recording.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexemg_cli.hands.human import HUMAN_JOINT_NAMES

TABLE_PATH = Path(__file__).with_name("data") / "benchmark_objects.json"


@dataclass(frozen=True)
class ProtocolObject:
    """One trained benchmark object: what the operator grasps and the posture it intends."""

    name: str
    category: str
    grasp: str  # synth.grasps.GRASP_TYPES
    radius_m: float
    half_height_m: float
    mass_kg: float
    open_rad: np.ndarray  # (20,) HUMAN_JOINT_NAMES order
    closed_rad: np.ndarray  # (20,)


@functools.cache
def trained_objects() -> tuple[ProtocolObject, ...]:
    """The trained benchmark objects in table order (read once)."""
    table = json.loads(TABLE_PATH.read_text())
    return tuple(ProtocolObject(
        name=row["name"], category=row["category"], grasp=row["grasp"],
        radius_m=float(row["radius_m"]), half_height_m=float(row["half_height_m"]),
        mass_kg=float(row["mass_kg"]),
        open_rad=np.array([row["open_rad"][n] for n in HUMAN_JOINT_NAMES]),
        closed_rad=np.array([row["closed_rad"][n] for n in HUMAN_JOINT_NAMES]),
    ) for row in table["objects"])

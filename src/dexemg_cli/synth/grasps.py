"""Grasp types, the objects grasped, the grip force they need, and grasp-specific muscle use.

Grip force follows the object: the digits squeeze just enough for friction to carry the
object's weight, times a safety margin (Westling & Johansson 1984: people hold objects with a
grip force 10–60 % above the slip limit, less for fragile ones), plus a light contact force.
The grasp type sets how the forearm muscles co-activate beyond the joint torques: power
grasps recruit the long finger flexors together and the wrist extensors strongly (they hold the
wrist against the flexors' moment); precision pinches rely on the deep flexor of the index, the
long thumb flexor and the thumb's abductor/extensors for stabilisation, with much of the work
done by intrinsic hand muscles (first dorsal interosseous, thenar group) that a forearm band
does not see; the lateral (key) pinch loads the thumb muscles and the radial wrist extensors;
spherical grasps add finger-extensor and thumb-abductor activity for the spread fingers
(qualitative patterns of grasp EMG studies, e.g. Maier & Hepp-Reymond 1995; Long et al. 1970).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY_M_S2 = 9.81
GRASP_TYPES: tuple[str, ...] = ("pinch", "lateral", "power", "spherical", "precision")
N_GRASP = len(GRASP_TYPES)
# digits in contact per grasp type (thumb, index, middle, ring, little): share of the thumb's
# opposing force each finger carries
_FINGER_SHARE = {
    "pinch": (1.0, 0.0, 0.0, 0.0),
    "lateral": (1.0, 0.0, 0.0, 0.0),
    "power": (0.3, 0.3, 0.25, 0.15),
    "spherical": (0.3, 0.3, 0.25, 0.15),
    "precision": (0.5, 0.5, 0.0, 0.0),
}
# object masses (kg) per category: small parts, bottles/cans, balls/fruit, tools and brackets,
# sponges and soft balls; skin friction coefficient against everyday surfaces 0.3–1.2
_MASS_KG = {"tiny": (0.002, 0.03), "cylinder": (0.1, 0.8), "sphere": (0.05, 0.4),
            "irregular": (0.03, 0.3), "deformable": (0.02, 0.15)}
_FRAGILE_PROB = {"tiny": 0.3, "cylinder": 0.2, "sphere": 0.3, "irregular": 0.1,
                 "deformable": 0.8}


@dataclass(frozen=True)
class GraspObject:
    """What the hand holds: mass, friction against skin, fragility (0 robust … 1 fragile)."""

    category: str
    mass_kg: float
    friction: float
    fragility: float


def sample_object(category: str, rng: np.random.Generator) -> GraspObject:
    """One object of a category (ranges above)."""
    lo, hi = _MASS_KG[category]
    mass = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    friction = float(rng.uniform(0.3, 1.2))
    fragile = float(rng.uniform(0.5, 1.0)) if rng.uniform() < _FRAGILE_PROB[category] else 0.0
    return GraspObject(category, mass, friction, fragile)


def grip_forces_n(obj: GraspObject, grasp: str, rng: np.random.Generator) -> np.ndarray:
    """Normal force (5,) per digit (thumb … little) to hold `obj` in `grasp`.

    The thumb opposes the fingers, so the thumb force equals the fingers' sum and friction
    acts at both sides: slip limit F_thumb = m·g / (2·μ). Safety margin 1.3–1.8 (fragile
    objects 1.1–1.3), plus a contact force of 0.2–0.5 N on each digit in contact.
    """
    slip = obj.mass_kg * GRAVITY_M_S2 / (2.0 * obj.friction)
    if obj.fragility > 0.0:
        margin = rng.uniform(1.1, 1.3)
    else:
        margin = rng.uniform(1.3, 1.8)
    thumb = margin * slip
    share = np.asarray(_FINGER_SHARE[grasp])
    contact = rng.uniform(0.2, 0.5)
    fingers = thumb * share + contact * (share > 0)
    if grasp == "lateral":  # the thumb presses the index's radial side; the others curl
        fingers = fingers + np.array([0.0, 0.3, 0.2, 0.2]) * contact
    return np.concatenate([[thumb + contact], fingers])


def _coactivation_table() -> dict[str, dict[str, float]]:
    fds = {f"FDS_{f}": 1.0 for f in ("index", "middle", "ring", "little")}
    fdp = {f"FDP_{f}": 1.0 for f in ("index", "middle", "ringpinky")}
    edc = {f"EDC_{f}": 1.0 for f in ("index", "middle", "ringpinky")}

    def scaled(d: dict[str, float], k: float) -> dict[str, float]:
        return {n: k * v for n, v in d.items()}

    return {
        "pinch": {"FDP_index": 0.5, "FDS_index": 0.3, "FPL": 0.6, "EDC_index": 0.25,
                  "EPL": 0.2, "APL": 0.25, "EPB": 0.15, "FCR": 0.1, "ECRL": 0.15, "ECRB": 0.15},
        "lateral": {"FPL": 0.7, "APL": 0.4, "EPB": 0.3, "EPL": 0.2, "FDS_index": 0.3,
                    "FDP_index": 0.3, "FDS_middle": 0.2, "ECRB": 0.3, "ECRL": 0.3, "FCU": 0.15,
                    "ECU": 0.2},
        "power": {**scaled(fds, 0.5), **scaled(fdp, 0.6), **scaled(edc, 0.15), "FPL": 0.4,
                  "ECRB": 0.6, "ECRL": 0.4, "ECU": 0.4, "FCU": 0.3, "FCR": 0.2, "PL": 0.2},
        "spherical": {**scaled(fds, 0.4), **scaled(fdp, 0.4), **scaled(edc, 0.35), "APL": 0.35,
                      "FPL": 0.3, "ECRB": 0.4, "ECU": 0.3, "ECRL": 0.3},
        "precision": {"FDP_index": 0.5, "FDP_middle": 0.5, "FDS_index": 0.35,
                      "FDS_middle": 0.35, "FPL": 0.5, "EPL": 0.25, "APL": 0.3, "EDC_index": 0.3,
                      "EDC_middle": 0.3, "ECRB": 0.2, "ECRL": 0.2},
    }


def coactivation_matrix(muscle_names: tuple[str, ...]) -> np.ndarray:
    """(N_GRASP, M): co-activation of each muscle per grasp type, per unit of grip effort."""
    table = _coactivation_table()
    out = np.zeros((N_GRASP, len(muscle_names)))
    for g, name in enumerate(GRASP_TYPES):
        for m, muscle in enumerate(muscle_names):
            out[g, m] = table[name].get(muscle, 0.0)
    return out


# how much more (>1) or less of the finger and thumb torque the intrinsic hand muscles carry in
# each grasp type than on average: pinches are intrinsic-heavy, power grasps extrinsic-heavy
INTRINSIC_SCALE = np.array([1.6, 1.4, 0.7, 0.9, 1.4])


def finger_share(grasp: str) -> tuple[float, ...]:
    """The share of the thumb's opposing force each finger (index … little) carries in a
    grasp type (the grip-effort label's power-grip pattern uses it)."""
    return _FINGER_SHARE[grasp]

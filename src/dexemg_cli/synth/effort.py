"""Grip effort: the synthetic operator's total grip force as a share of their maximal grip.

The label a decoder learns for grip effort is the force the hand exerts, not the EMG (which
leads it by the electromechanical delay): the sum of the five fingertip normal forces, divided
by the user's maximal voluntary grip, so 1.0 is a maximal squeeze and 0 is no contact force.

The maximal grip is a per-user constant derived from the user's anatomy rather than drawn
separately: the total fingertip force of a power grip (the thumb opposing the four fingers,
`grasps.finger_share("power")`), held in the rest posture, at which the first long finger
flexor (FDS, FDP) reaches full activation in this user's muscle model (their strength and
co-contraction). A stronger forearm therefore has a larger maximum (77.5, 81.5 and 96.9 N for
users 0–2), and the protocol's grasps land mostly well below it, as the muscle model's
capacities are calibrated (everyday grasps at 5–50 % of maximal activation). The thumb's one
flexor is excluded: the model makes it saturate at a fifth of that force, which would put
most power grasps at 1. Forces above the maximum are clipped to 1.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.hands.human import HUMAN_REST_POSE_RAD
from dexemg_cli.synth import muscles as mus
from dexemg_cli.synth.grasps import finger_share
from dexemg_cli.synth.physiology import UserPhysiology

_FLEXORS = np.array([m.group == "finger_flexor" for m in mus.MUSCLES])


def power_grip_pattern() -> np.ndarray:
    """(5,) fingertip forces (thumb … little) of a power grip per newton of total force."""
    share = np.asarray(finger_share("power"))
    digits = np.concatenate([[share.sum()], share])  # the thumb opposes the fingers' sum
    return digits / digits.sum()


def max_grip_force_n(physiology: UserPhysiology) -> float:
    """The user's maximal total grip force (N): where a flexor of a power grip saturates."""
    pattern = power_grip_pattern()
    rest = np.asarray(HUMAN_REST_POSE_RAD)[None]
    zero = np.zeros_like(rest)

    def peak(total_n: float) -> float:
        force = pattern[None] * total_n
        torque = mus.joint_torques(rest, zero, zero, rest[0], force, np.ones(rest.shape[1]))
        a = mus.activations(torque, force.sum(axis=1), np.zeros(1), physiology.cocontraction,
                            np.zeros(len(mus.MUSCLES)), physiology.strength)
        return float(a[0, _FLEXORS].max())

    lo, hi = 0.0, 1000.0
    for _ in range(50):  # bisection: activation rises monotonically with force
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if peak(mid) < 1.0 else (lo, mid)
    return hi


def grip_effort(force_n: np.ndarray, max_grip_n: float) -> np.ndarray:
    """`(n,)` effort in [0, 1] from fingertip forces `(n, 5)` N."""
    total = np.asarray(force_n, np.float64).sum(axis=1)
    return np.clip(total / max_grip_n, 0.0, 1.0)

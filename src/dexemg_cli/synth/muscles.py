"""Forearm muscles: where they lie, what they move, and how joint torques become activations.

The drive is an inverse model: the motion program says what the hand does, joint torques follow
from passive stiffness toward rest, damping, inertia and the grip force, and each muscle is
activated in proportion to the share of the torque it produces (non-negative: muscles only
pull), plus co-contraction of its antagonists, grip-dependent wrist stabilisation and a small
tone. Intrinsic hand muscles (interossei, lumbricals, thenar) are not modelled, because a forearm
armband does not see them; finger ab/adduction and thumb opposition are therefore only weakly
observable, as in real recordings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.synth.grasps import INTRINSIC_SCALE, coactivation_matrix
from dexemg_cli.synth.numeric import mix

J = {name: i for i, name in enumerate(HUMAN_JOINT_NAMES)}
FINGER_KEYS = ("INDEX", "MIDDLE", "RING", "PINKY")


@dataclass(frozen=True)
class Muscle:
    """One muscle (or compartment) of the forearm.

    circumference: angular extent around the proximal forearm as fractions of the circumference
    (0 = palmar midline, increasing toward the radial then dorsal side, from a standard
    anatomical cross-section of the proximal forearm); depth_mm: centre depth under the skin;
    distal: lies mainly in the distal forearm (weaker under a proximal armband);
    flexes/extends: joint → moment arm share.
    """

    name: str
    group: str  # finger_flexor, finger_extensor, thumb_flexor, thumb_extensor, wrist_*
    digit: int  # 0 thumb … 4 pinky, −1 for wrist muscles
    circumference: tuple[float, float]
    depth_mm: float
    distal: bool
    action: tuple[tuple[str, float], ...]  # (joint, signed share): + flexion/abduction


def _finger(f: str, *pairs: tuple[str, float]) -> tuple[tuple[str, float], ...]:
    return tuple((f"{f}_{j}", s) for j, s in pairs)


MUSCLES: tuple[Muscle, ...] = (
    # Flexor digitorum superficialis: four compartments, MCP + PIP flexion.
    *(
        Muscle(f"FDS_{f.lower()}", "finger_flexor", d + 1, (0.15 + 0.02 * d, 0.17 + 0.02 * d),
               14.0 + 2.0 * d, False, _finger(f, ("MCP_FE", 0.35), ("PIP_FE", 0.6)))
        for d, f in enumerate(FINGER_KEYS)
    ),
    # Flexor digitorum profundus (deep): DIP, PIP and MCP flexion; ring and little share a belly.
    Muscle("FDP_index", "finger_flexor", 1, (0.20, 0.25), 26.0, False,
           _finger("INDEX", ("MCP_FE", 0.3), ("PIP_FE", 0.4), ("DIP_FE", 1.0))),
    Muscle("FDP_middle", "finger_flexor", 2, (0.14, 0.20), 27.0, False,
           _finger("MIDDLE", ("MCP_FE", 0.3), ("PIP_FE", 0.4), ("DIP_FE", 1.0))),
    Muscle("FDP_ringpinky", "finger_flexor", 3, (0.08, 0.14), 27.0, False,
           _finger("RING", ("MCP_FE", 0.3), ("PIP_FE", 0.4), ("DIP_FE", 1.0))
           + _finger("PINKY", ("MCP_FE", 0.3), ("PIP_FE", 0.4), ("DIP_FE", 1.0))),
    # Extensor digitorum communis: MCP extension (and PIP/DIP via the hood), slight spread.
    Muscle("EDC_index", "finger_extensor", 1, (0.56, 0.60), 9.0, False,
           _finger("INDEX", ("MCP_FE", -0.9), ("PIP_FE", -0.5), ("DIP_FE", -0.5),
                   ("MCP_AA", 0.15))),
    Muscle("EDC_middle", "finger_extensor", 2, (0.60, 0.64), 10.0, False,
           _finger("MIDDLE", ("MCP_FE", -0.9), ("PIP_FE", -0.5), ("DIP_FE", -0.5))),
    Muscle("EDC_ringpinky", "finger_extensor", 3, (0.64, 0.70), 11.0, False,
           _finger("RING", ("MCP_FE", -0.9), ("PIP_FE", -0.5), ("DIP_FE", -0.5),
                   ("MCP_AA", 0.15))
           + _finger("PINKY", ("MCP_FE", -0.9), ("PIP_FE", -0.5), ("DIP_FE", -0.5),
                     ("MCP_AA", 0.15))),
    # Thumb extrinsics.
    Muscle("FPL", "thumb_flexor", 0, (0.28, 0.36), 22.0, True,
           (("THUMB_IP_FE", 1.0), ("THUMB_MCP_FE", 0.4), ("THUMB_CMC_FE", 0.2))),
    Muscle("EPL", "thumb_extensor", 0, (0.40, 0.45), 14.0, True,
           (("THUMB_IP_FE", -1.0), ("THUMB_MCP_FE", -0.4), ("THUMB_CMC_FE", -0.3))),
    Muscle("EPB", "thumb_extensor", 0, (0.42, 0.46), 12.0, True,
           (("THUMB_MCP_FE", -0.6), ("THUMB_CMC_FE", -0.3))),
    Muscle("APL", "thumb_extensor", 0, (0.43, 0.48), 12.0, True,
           (("THUMB_CMC_AA", 1.0), ("THUMB_CMC_FE", -0.4))),
    # Wrist flexors and extensors: stabilise the wrist, co-contract with grip force.
    Muscle("FCR", "wrist_flexor", -1, (0.00, 0.05), 9.0, False, ()),
    Muscle("PL", "wrist_flexor", -1, (0.05, 0.10), 8.0, False, ()),
    Muscle("FCU", "wrist_flexor", -1, (0.79, 1.00), 11.0, False, ()),
    Muscle("ECRL", "wrist_extensor", -1, (0.46, 0.51), 11.0, False, ()),
    Muscle("ECRB", "wrist_extensor", -1, (0.49, 0.56), 16.0, False, ()),
    Muscle("ECU", "wrist_extensor", -1, (0.72, 0.78), 12.0, False, ()),
)
MUSCLE_NAMES: tuple[str, ...] = tuple(m.name for m in MUSCLES)

# Torque at full activation (N·m) per unit share, per muscle group — a strength scale chosen so
# everyday grasps land at roughly 5–50 % of maximal activation and rest at 1–5 %.
_CAPACITY_NM = {
    "finger_flexor": 0.7,
    "finger_extensor": 0.35,
    "thumb_flexor": 0.5,
    "thumb_extensor": 0.30,
}
# Joint mechanics (per joint class): effective stiffness toward rest (passive + postural tone,
# N·m/rad; holding a fist without load then takes ~10–20 % activation of the finger flexors),
# damping (N·m·s/rad), effective inertia (kg·m²) and the moment arm of fingertip force about
# the joint (m), roughly the joint-to-fingertip distance.
_MECH = {
    "MCP_FE": (0.16, 0.010, 2.0e-4, 0.060),
    "PIP_FE": (0.10, 0.006, 8.0e-5, 0.035),
    "DIP_FE": (0.06, 0.003, 2.0e-5, 0.015),
    "MCP_AA": (0.08, 0.004, 1.0e-4, 0.0),
    "THUMB_CMC_FE": (0.12, 0.010, 3.0e-4, 0.070),
    "THUMB_CMC_AA": (0.12, 0.010, 3.0e-4, 0.030),
    "THUMB_MCP_FE": (0.10, 0.006, 1.0e-4, 0.045),
    "THUMB_IP_FE": (0.06, 0.003, 3.0e-5, 0.020),
}


def _mech_of(joint: str) -> tuple[float, float, float, float]:
    if joint.startswith("THUMB"):
        return _MECH[joint]
    return _MECH[joint.split("_", 1)[1]]


STIFFNESS = np.array([_mech_of(j)[0] for j in HUMAN_JOINT_NAMES])
DAMPING = np.array([_mech_of(j)[1] for j in HUMAN_JOINT_NAMES])
INERTIA = np.array([_mech_of(j)[2] for j in HUMAN_JOINT_NAMES])
FORCE_ARM_M = np.array([_mech_of(j)[3] for j in HUMAN_JOINT_NAMES])
# which digit's fingertip force loads each joint
JOINT_DIGIT = np.array([0 if j.startswith("THUMB") else 1 + FINGER_KEYS.index(j.split("_")[0])
                        for j in HUMAN_JOINT_NAMES])


# Share of each joint's torque carried by intrinsic hand muscles, which the armband cannot see
# (thenar muscles for thumb CMC/MCP flexion and opposition, interossei/lumbricals for MCP
# flexion and all finger ab/adduction). Visible muscles carry the rest.
INTRINSIC_SHARE: dict[str, float] = {
    "THUMB_CMC_FE": 1.2,
    "THUMB_CMC_AA": 0.8,
    "THUMB_MCP_FE": 0.6,
    "MCP_FE": 0.3,
    "MCP_AA": 2.0,
}


def _share_matrices(intrinsic_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Flexor / extensor maps (M, 20): activation per N·m of positive / negative joint torque.

    Each joint's torque is split among the muscles acting on it in proportion to their share,
    then divided by the muscle's capacity. `intrinsic_scale` scales the hidden intrinsic share.
    """
    m, n = len(MUSCLES), len(HUMAN_JOINT_NAMES)
    pos, neg = np.zeros((m, n)), np.zeros((m, n))
    for i, mus in enumerate(MUSCLES):
        for joint, share in mus.action:
            (pos if share > 0 else neg)[i, J[joint]] = abs(share)
    hidden = intrinsic_scale * np.array([
        INTRINSIC_SHARE.get(j, INTRINSIC_SHARE.get(j.split("_", 1)[-1], 0.0))
        for j in HUMAN_JOINT_NAMES])
    for mat in (pos, neg):
        col = mat.sum(axis=0) + hidden
        col[col == 0] = 1.0
        mat /= col
    digits = np.array([2.0 if mus.name.endswith("ringpinky") else 1.0 for mus in MUSCLES])
    cap = np.array([_CAPACITY_NM.get(mus.group, 1.0) for mus in MUSCLES])[:, None]
    cap = cap * digits[:, None]
    return pos / cap, neg / cap


FLEX_MAP, EXT_MAP = _share_matrices()
# physiology v2: the same maps when intrinsic hand muscles carry less (power grasps) or more
# (pinches) of the finger and thumb torque than on average
_V2_SCALES = (0.7, 1.0, 1.6)
_V2_MAPS = [_share_matrices(s) for s in _V2_SCALES]


def _antagonist_matrix() -> np.ndarray:
    """(M, M): for each muscle, the mean over its antagonists (same digit, opposite action)."""
    m = len(MUSCLES)
    out = np.zeros((m, m))
    opposite = {
        "finger_flexor": "finger_extensor",
        "finger_extensor": "finger_flexor",
        "thumb_flexor": "thumb_extensor",
        "thumb_extensor": "thumb_flexor",
    }
    for i, a in enumerate(MUSCLES):
        if a.group not in opposite:
            continue
        idx = [j for j, b in enumerate(MUSCLES)
               if b.group == opposite[a.group]
               and (b.digit == a.digit or (a.digit >= 3 and b.digit >= 3))]
        if idx:
            out[i, idx] = 1.0 / len(idx)
    return out


ANTAGONISTS = _antagonist_matrix()
WRIST_MASK = np.array([m.group.startswith("wrist") for m in MUSCLES])
# Grip-related wrist co-activation weight per wrist muscle: the wrist extensors (ECRB most)
# stabilise the wrist against the finger flexors' moment during gripping.
_WRIST_GRIP = {"FCR": 0.25, "PL": 0.2, "FCU": 0.3, "ECRL": 0.3, "ECRB": 0.5, "ECU": 0.3}
WRIST_GRIP_WEIGHT = np.array([_WRIST_GRIP.get(m.name, 0.0) for m in MUSCLES])


def joint_torques(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, rest: np.ndarray,
                  force_n: np.ndarray, stiffness_scale: np.ndarray) -> np.ndarray:
    """Net muscle torque (n, 20) N·m the forearm must supply to move as the program says.

    q, qd, qdd: (n, 20) angle, velocity, acceleration; rest: (20,); force_n: (n, 5) fingertip
    force per digit; stiffness_scale: (20,) per-user factor.
    """
    grip = force_n[:, JOINT_DIGIT] * FORCE_ARM_M
    return INERTIA * qdd + DAMPING * qd + STIFFNESS * stiffness_scale * (q - rest) + grip


def activations(torque_nm: np.ndarray, grip_total_n: np.ndarray, wrist_speed: np.ndarray,
                cocontraction: float, tone: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """Muscle activations (n, M) in [0, 1] for joint torques (n, 20).

    grip_total_n: (n,) summed fingertip force; wrist_speed: (n,) wrist angular speed (rad/s),
    which recruits the wrist muscles for postural control; cocontraction: fraction of the
    antagonists' activation added to each muscle; tone: (M,) baseline; gain: (M,) per-user
    strength factor (weaker muscle → higher activation for the same torque).
    """
    a = mix(np.maximum(torque_nm, 0.0), FLEX_MAP.T) + mix(np.maximum(-torque_nm, 0.0), EXT_MAP.T)
    a = a + cocontraction * mix(a, ANTAGONISTS.T)
    wrist = (WRIST_GRIP_WEIGHT * (grip_total_n[:, None] / 40.0)
             + 0.04 * WRIST_MASK * np.minimum(wrist_speed[:, None], 3.0))
    a = (a + wrist) / gain + tone
    return np.clip(a, 0.0, 1.0)


def excitation(a: np.ndarray, a_prev: np.ndarray, dt_s: float, tau_act_s: float,
               tau_deact_s: float) -> np.ndarray:
    """Neural excitation u that first-order activation dynamics turn into activation a.

    Inverts da/dt = (u − a) / τ with τ = τ_act while rising and τ_deact while falling
    (Zajac 1989; Thelen 2003: 10–15 ms and 40–50 ms). a: (n, M); a_prev: (M,) the sample
    before the block. The EMG follows u, so EMG bursts lead and outlast the activation.
    """
    da = np.diff(a, axis=0, prepend=a_prev[None]) / dt_s
    tau = np.where(da > 0.0, tau_act_s, tau_deact_s)
    return np.clip(a + tau * da, 0.0, 1.0)


def activations_v2(torque_nm: np.ndarray, grip_total_n: np.ndarray, wrist_speed: np.ndarray,
                   grasp_weights: np.ndarray | None, cocontraction: float, tone: np.ndarray,
                   gain: np.ndarray) -> np.ndarray:
    """Physiology v2 activations (n, M): v1's torque split with a grasp-dependent intrinsic
    share, plus grasp-specific co-activation (`grasps.coactivation_matrix`).

    grasp_weights: (n, N_GRASP) grasp-type weights of the intent (None: no grasp known, e.g. an
    external motion without them). Co-activation per grasp grows with grip effort
    F / (F + 10 N) from a postural 4 % (holding the grasp shape) to ~50 % of the table value.
    """
    n = len(torque_nm)
    w = np.zeros((n, len(INTRINSIC_SCALE))) if grasp_weights is None else grasp_weights
    held = np.clip(w.sum(axis=1), 0.0, 1.0)
    scale = mix(w, INTRINSIC_SCALE[:, None])[:, 0] + (1.0 - held)
    pos_t, neg_t = np.maximum(torque_nm, 0.0), np.maximum(-torque_nm, 0.0)
    each = [mix(pos_t, f.T) + mix(neg_t, e.T) for f, e in _V2_MAPS]
    lo, mid, hi = _V2_SCALES
    below = np.clip((scale - lo) / (mid - lo), 0.0, 1.0)[:, None]
    above = np.clip((scale - mid) / (hi - mid), 0.0, 1.0)[:, None]
    a = np.where(scale[:, None] < mid, each[0] + (each[1] - each[0]) * below,
                 each[1] + (each[2] - each[1]) * above)
    a = a + cocontraction * mix(a, ANTAGONISTS.T)
    effort = grip_total_n / (grip_total_n + 10.0)
    a = a + mix(w, GRASP_COACTIVATION) * (0.04 + 0.5 * effort)[:, None]
    wrist = (WRIST_GRIP_WEIGHT * (grip_total_n[:, None] / 40.0)
             + 0.04 * WRIST_MASK * np.minimum(wrist_speed[:, None], 3.0))
    a = (a + wrist) / gain + tone
    return np.clip(a, 0.0, 1.0)


GRASP_COACTIVATION = coactivation_matrix(MUSCLE_NAMES)  # (N_GRASP, M)


def mean_flexion_rad(q: np.ndarray) -> np.ndarray:
    """(n, M): mean signed flexion of the joints each muscle crosses (0 for wrist muscles)."""
    return mix(q, _FLEXION_MAP)


def _flexion_map() -> np.ndarray:
    out = np.zeros((len(HUMAN_JOINT_NAMES), len(MUSCLES)))
    for i, mus in enumerate(MUSCLES):
        fe = [J[j] for j, _ in mus.action if j.endswith("_FE")]
        for j in fe:
            out[j, i] = 1.0 / len(fe)
    return out


_FLEXION_MAP = _flexion_map()

"""Motion programs: what the synthetic operator's hand and wrist do, and the task annotations.

A program is a list of keyframes (20 joint angles, five fingertip forces, wrist position and
rotation) joined by minimum-jerk transitions, plus `/task/segment` annotations that tile the
timeline. Blocks: grasp trials per object category (tiny → pinch, cylinder →
power wrap, sphere → spherical, irregular → tripod or lateral, deformable → squeeze with varying
force) in six phases, the same trials on the benchmark's trained objects with the postures the
simulator's operator intends for them (`objects`, `synth.benchmark_objects`), in-hand
rotation by thumb–index–middle gaiting, free motion (synergy postures, individuated fingers,
gestures) and rest. The program is built lazily, ahead of the
time asked for, so a live stream can run forever; evaluation is a pure function of time, so any
block of samples can be computed independently and identically.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.hands.human import (
    HUMAN_JOINT_LOWER_RAD,
    HUMAN_JOINT_NAMES,
    HUMAN_JOINT_UPPER_RAD,
    HumanHand,
)
from dexemg_cli.hands.skeletons import NON_THUMB_FINGERS, SKELETONS
from dexemg_cli.rotations import matrix_to_quat_xyzw, quat_multiply_xyzw, rotvec_to_quat_xyzw
from dexemg_cli.synth.benchmark_objects import ProtocolObject, trained_objects
from dexemg_cli.synth.grasps import (
    GRASP_TYPES,
    N_GRASP,
    GraspObject,
    grip_forces_n,
    sample_object,
)
from dexemg_cli.synth.numeric import min_jerk, mix

OBJECT_CATEGORIES: tuple[str, ...] = ("tiny", "cylinder", "sphere", "irregular", "deformable")
GRASP_PHASES: tuple[str, ...] = ("reach", "grasp", "lift", "transport", "place", "release")
N_Q, N_F = 20, 5
SLICE_Q, SLICE_F, SLICE_P, SLICE_R = slice(0, 20), slice(20, 25), slice(25, 28), slice(28, 31)
SLICE_G = slice(31, 31 + N_GRASP)  # grasp-type weights (GRASP_TYPES order), 0 when not holding
DIM = 31 + N_GRASP
# grasp type of each object category (irregular: tripod → precision or key pinch → lateral)
CATEGORY_GRASP = {"tiny": "pinch", "cylinder": "power", "sphere": "spherical",
                  "irregular": "precision", "deformable": "power"}
_J = {n: i for i, n in enumerate(HUMAN_JOINT_NAMES)}
_FINGERS = tuple(f.upper() for f in NON_THUMB_FINGERS)  # as in HUMAN_JOINT_NAMES
_K = SKELETONS["manus-25"]

# Wrist-frame → world at "palm down, fingers forward": hand z → world x, hand y (dorsal) → up.
R_PALM_DOWN = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
HOME_M = np.array([0.30, -0.12, 0.82])  # resting on the table edge, table top at 0.75 m
OBJECT_M = np.array([0.48, -0.10, 0.83])
PLACE_M = np.array([0.46, 0.16, 0.83])


def pose_deg(base_rad: np.ndarray, **deg: float) -> np.ndarray:
    """A posture: `base_rad` with the named joints set (degrees). FINGERS_X sets all fingers."""
    q = base_rad.copy()
    for key, value in deg.items():
        if key.startswith("FINGERS_"):
            for f in _FINGERS:
                q[_J[f"{f}_{key[8:]}"]] = np.deg2rad(value)
        else:
            q[_J[key]] = np.deg2rad(value)
    return q


def _vec_deg(**deg: float) -> np.ndarray:
    return pose_deg(np.zeros(N_Q), **deg)


# Postural synergies (Santello 1998): the first closes all digits together, the second trades
# thumb–index opposition against ring/little flexion, the third spreads and extends, the fourth
# trades MCP against PIP/DIP (flat vs hook).
SYNERGIES = np.stack([
    _vec_deg(FINGERS_MCP_FE=45, FINGERS_PIP_FE=55, FINGERS_DIP_FE=30, THUMB_CMC_FE=20,
             THUMB_CMC_AA=10, THUMB_MCP_FE=20, THUMB_IP_FE=20),
    _vec_deg(THUMB_CMC_AA=25, THUMB_CMC_FE=15, THUMB_MCP_FE=10, THUMB_IP_FE=15,
             INDEX_MCP_FE=25, INDEX_PIP_FE=20, MIDDLE_MCP_FE=10, RING_MCP_FE=-15,
             RING_PIP_FE=-20, PINKY_MCP_FE=-20, PINKY_PIP_FE=-25),
    _vec_deg(FINGERS_MCP_AA=10, FINGERS_MCP_FE=-15, THUMB_CMC_AA=20, THUMB_CMC_FE=-10),
    _vec_deg(FINGERS_MCP_FE=-25, FINGERS_PIP_FE=30, FINGERS_DIP_FE=25),
])
SYNERGY_SD = np.array([0.55, 0.35, 0.3, 0.25])


@dataclass(frozen=True)
class MotionStyle:
    """How one person moves: speed, thumb lead, habitual posture, tremor."""

    speed: float  # >1 = faster transitions
    thumb_lead_s: float  # the thumb starts this much before the fingers
    rest_pose_rad: np.ndarray  # (20,)
    posture_bias_rad: np.ndarray  # (20,) habitual offset in every grasp
    drift_rad: float  # amplitude of slow posture wander
    tremor_rad: float  # physiological tremor amplitude (8–12 Hz)

    def to_dict(self) -> dict:
        return {
            "speed": self.speed,
            "thumb_lead_s": self.thumb_lead_s,
            "rest_pose_rad": self.rest_pose_rad.tolist(),
            "posture_bias_rad": self.posture_bias_rad.tolist(),
            "drift_rad": self.drift_rad,
            "tremor_rad": self.tremor_rad,
        }


@dataclass(frozen=True)
class MotionSegment:
    """One annotation in motion time (s from session start)."""

    start_s: float
    end_s: float
    label: str
    object_category: str = ""
    trial: int = 0
    phase: str = ""
    grasp: str = ""  # grasp type (GRASP_TYPES) of a grasp trial or rotation
    benchmark_object: str = ""  # the trained benchmark object grasped (`objects` block), or ""


class _ThumbSolver:
    """Thumb angles that put the thumb tip at a target, by vectorised search (no optimiser loop).

    Why: a pinch or tripod looks right only if the thumb actually meets the fingers, and a
    batch forward-kinematics search over the thumb's four angles is fast and deterministic.
    """

    def __init__(self, hand: HumanHand, rng: np.random.Generator) -> None:
        self.hand = hand
        lo, hi = HUMAN_JOINT_LOWER_RAD[:4], HUMAN_JOINT_UPPER_RAD[:4]
        self.samples = rng.uniform(lo, hi, size=(4000, 4))
        q = np.zeros((len(self.samples), N_Q))
        q[:, :4] = self.samples
        self.tips = hand.forward_kinematics(q)[:, _K.index("thumb_tip")]
        self.lo, self.hi = lo, hi
        self.rng = rng

    def solve(self, target_m: np.ndarray, gap_m: float) -> np.ndarray:
        cost = (np.linalg.norm(self.tips - target_m, axis=1) - gap_m) ** 2
        best = self.samples[np.argmin(cost)]
        local = np.clip(best + self.rng.normal(0.0, 0.05, size=(400, 4)), self.lo, self.hi)
        q = np.zeros((len(local), N_Q))
        q[:, :4] = local
        tips = self.hand.forward_kinematics(q)[:, _K.index("thumb_tip")]
        cost = (np.linalg.norm(tips - target_m, axis=1) - gap_m) ** 2
        return local[np.argmin(cost)]


def sample_style(rng: np.random.Generator, rest_rad: np.ndarray) -> MotionStyle:
    """Per-user movement style."""
    return MotionStyle(
        speed=float(rng.uniform(0.85, 1.2)),
        thumb_lead_s=float(rng.uniform(0.03, 0.08)),
        rest_pose_rad=np.clip(rest_rad + rng.normal(0.0, 0.06, N_Q),
                              HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD),
        posture_bias_rad=rng.normal(0.0, 0.05, N_Q),
        drift_rad=float(rng.uniform(0.01, 0.03)),
        tremor_rad=float(rng.uniform(0.001, 0.004)),
    )


class MotionProgram:
    """Keyframes + annotations for a protocol, extended on demand, evaluated at any times."""

    def __init__(self, protocol: tuple[str, ...], hand: HumanHand, style: MotionStyle,
                 rng: np.random.Generator, objects: np.random.Generator | None = None) -> None:
        """`objects`: when given, each grasp draws an object (mass, friction, fragility) from
        this generator and grips it with the force it needs (`grasps.grip_forces_n`) instead
        of the per-category force ranges; every other draw is unchanged."""
        self.protocol = protocol
        self._objects = objects
        self.hand = hand
        self.style = style
        self.rng = rng
        self.segments: list[MotionSegment] = []
        self._t: list[float] = [-1.0, 0.0]
        rest = self._rest_value()
        self._v: list[np.ndarray] = [rest, rest.copy()]
        self._times = np.array(self._t)
        self._values = np.stack(self._v)
        self._dirty = False
        self._trial = {"grasp": 0, "rotate": 0, "free": 0, "rest": 0}
        self._thumb = _ThumbSolver(hand, np.random.default_rng(rng.integers(1 << 63)))
        self._block_index = 0
        # smooth posture wander and tremor: sums of sinusoids, evaluable at any time.
        k_slow, k_trem = 6, 4
        self._freq_hz = np.concatenate([rng.uniform(0.1, 1.5, k_slow), rng.uniform(8, 12, k_trem)])
        self._phase = rng.uniform(0, 2 * np.pi, k_slow + k_trem)
        mix = rng.normal(0.0, 1.0, (k_slow + k_trem, N_Q))
        mix[:k_slow] *= style.drift_rad / np.sqrt(k_slow / 2)
        mix[k_slow:] *= style.tremor_rad / np.sqrt(k_trem / 2)
        self._mix = mix
        self._wrist_mix = rng.normal(0.0, 1.0, (k_slow, 6)) * np.array(
            [0.002] * 3 + [0.02] * 3) / np.sqrt(k_slow / 2)
        self._start_rest()

    # ---- keyframe plumbing -------------------------------------------------------------
    @property
    def end_s(self) -> float:
        return self._t[-1]

    def _rest_value(self) -> np.ndarray:
        v = np.zeros(DIM)
        v[SLICE_Q] = self.style.rest_pose_rad
        v[SLICE_P] = HOME_M
        v[SLICE_R] = [0.15, 0.05, 0.0]
        return v

    def _key(self, dt_s: float, value: np.ndarray) -> None:
        dt_s = max(dt_s / self.style.speed, 0.05)
        self._t.append(self._t[-1] + dt_s)
        value = value.copy()
        value[SLICE_Q] = np.clip(value[SLICE_Q], HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD)
        value[SLICE_F] = np.maximum(value[SLICE_F], 0.0)
        self._v.append(value)
        self._dirty = True

    def _hold(self, dt_s: float) -> None:
        self._key(dt_s, self._v[-1])

    def _segment(self, start_s: float, label: str, category: str = "", phase: str = "",
                 trial: int | None = None, grasp: str = "", benchmark_object: str = "") -> None:
        self.segments.append(MotionSegment(
            start_s, self._t[-1], label, category,
            self._trial[label] if trial is None else trial, phase, grasp, benchmark_object))

    def _with(self, q: np.ndarray | None = None, force: np.ndarray | None = None,
              pos: np.ndarray | None = None, rot: np.ndarray | None = None,
              grasp: str | None = None) -> np.ndarray:
        v = self._v[-1].copy()
        if grasp is not None:
            v[SLICE_G] = [float(g == grasp) for g in GRASP_TYPES]
        if q is not None:
            v[SLICE_Q] = q
        if force is not None:
            v[SLICE_F] = force
        if pos is not None:
            v[SLICE_P] = pos
        if rot is not None:
            v[SLICE_R] = rot
        return v

    # ---- blocks ------------------------------------------------------------------------
    def extend_until(self, t_s: float) -> None:
        """Append protocol blocks until the program covers `t_s` (plus a margin)."""
        while self._t[-1] < t_s + 1.0:
            block = self.protocol[self._block_index % len(self.protocol)]
            self._block_index += 1
            {"grasp": self._grasp_block, "objects": self._objects_block,
             "rotate": self._rotate_block, "free": self._free_block,
             "rest": self._rest_block}[block]()
            if block != "rest":
                self._rest(self.rng.uniform(1.5, 2.5))

    def _start_rest(self) -> None:
        self._rest(self.rng.uniform(2.0, 3.0))

    def _rest(self, duration_s: float) -> None:
        t0 = self._t[-1]
        go = self.rng.uniform(0.6, 1.0)
        q = self.style.rest_pose_rad + self.rng.normal(0.0, 0.03, N_Q)
        self._key(go, self._with(q=q, force=np.zeros(N_F), pos=HOME_M + self.rng.normal(0, 0.01, 3),
                                 rot=np.array([0.15, 0.05, 0.0]) + self.rng.normal(0, 0.05, 3)))
        self._hold(max(duration_s - go, 0.2))
        self._segment(t0, "rest")
        self._trial["rest"] += 1

    def _rest_block(self) -> None:
        self._rest(self.rng.uniform(3.0, 5.0))

    def _grasp_block(self) -> None:
        for category in self.rng.permutation(OBJECT_CATEGORIES):
            self._grasp_trial(str(category))
            self._rest(self.rng.uniform(0.6, 1.2))

    def _objects_block(self) -> None:
        """One grasp-and-place of every trained benchmark object, in random order."""
        objects = trained_objects()
        for k in self.rng.permutation(len(objects)):
            self._grasp_trial(objects[int(k)].category, objects[int(k)])
            self._rest(self.rng.uniform(0.6, 1.2))

    def _object_posture(self, obj: ProtocolObject
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
        """`_grasp_posture` for a benchmark object: the simulator operator's intent (open as
        the preshape, closed as the grasp) with this person's habitual offset and the same
        trial-to-trial variation as every grasp; the hand comes from above, palm down, as in
        the simulator; the grip its mass needs (friction drawn per trial)."""
        rng = self._objects if self._objects is not None else self.rng
        q = obj.closed_rad + self.style.posture_bias_rad + self._higher_order(0.04)
        pre = obj.open_rad + self.style.posture_bias_rad + self._higher_order(0.03)
        rot = self.rng.normal(0.0, 0.08, 3)
        target = GraspObject(obj.category, obj.mass_kg, float(rng.uniform(0.3, 1.2)), 0.0)
        return q, pre, grip_forces_n(target, obj.grasp, rng), rot, obj.grasp

    def _grasp_posture(self, category: str, size: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, str]:
        """(grasp posture, preshape, fingertip forces N (5,), wrist rotation vector, grasp
        type)."""
        rng, base = self.rng, self.style.rest_pose_rad
        grasp = CATEGORY_GRASP[category]
        c = 1.0 - size  # closure: small objects → more flexion
        hand = self.hand
        if category == "cylinder":
            q = pose_deg(base, FINGERS_MCP_AA=0, FINGERS_MCP_FE=50 + 25 * c,
                         FINGERS_PIP_FE=60 + 35 * c, FINGERS_DIP_FE=30 + 25 * c,
                         THUMB_CMC_FE=25 + 15 * c, THUMB_CMC_AA=35, THUMB_MCP_FE=20 + 20 * c,
                         THUMB_IP_FE=15 + 25 * c)
            force = np.concatenate([[rng.uniform(4, 8)], rng.uniform(3, 6, 4)])
            rot = np.array([1.3, 0.1, 0.0])
        elif category == "sphere":
            q = pose_deg(base, INDEX_MCP_AA=12, MIDDLE_MCP_AA=0, RING_MCP_AA=10, PINKY_MCP_AA=15,
                         FINGERS_MCP_FE=30 + 20 * c, FINGERS_PIP_FE=35 + 25 * c,
                         FINGERS_DIP_FE=20 + 20 * c, THUMB_CMC_FE=15 + 10 * c, THUMB_CMC_AA=45,
                         THUMB_MCP_FE=15, THUMB_IP_FE=15)
            force = rng.uniform(2, 5, 5)
            rot = np.array([0.3, 0.5, 0.0])
        elif category == "tiny":
            q = pose_deg(base, INDEX_MCP_FE=40, INDEX_PIP_FE=50, INDEX_DIP_FE=25,
                         MIDDLE_MCP_FE=35, MIDDLE_PIP_FE=45, MIDDLE_DIP_FE=20, RING_MCP_FE=45,
                         RING_PIP_FE=60, RING_DIP_FE=30, PINKY_MCP_FE=50, PINKY_PIP_FE=65,
                         PINKY_DIP_FE=30)
            tip = hand.forward_kinematics(q)[_K.index("index_tip")]
            q[:4] = self._thumb.solve(tip, 0.004 + 0.012 * size)
            force = np.array([rng.uniform(1.5, 4), rng.uniform(1.5, 4), 0.3, 0.0, 0.0])
            rot = np.array([0.2, 0.45, 0.0])
        elif category == "irregular" and rng.uniform() < 0.5:  # tripod
            q = pose_deg(base, INDEX_MCP_FE=45, INDEX_PIP_FE=45, INDEX_DIP_FE=20,
                         MIDDLE_MCP_FE=45, MIDDLE_PIP_FE=50, MIDDLE_DIP_FE=20, RING_MCP_FE=55,
                         RING_PIP_FE=70, RING_DIP_FE=35, PINKY_MCP_FE=60, PINKY_PIP_FE=70,
                         PINKY_DIP_FE=35)
            p = hand.forward_kinematics(q)
            mid = 0.5 * (p[_K.index("index_tip")] + p[_K.index("middle_tip")])
            q[:4] = self._thumb.solve(mid, 0.015 + 0.025 * size)
            force = np.array([rng.uniform(3, 6), rng.uniform(2, 3.5), rng.uniform(2, 3.5), 0, 0])
            rot = np.array([rng.uniform(0.3, 1.0), 0.3, 0.0])
        elif category == "irregular":  # lateral (key) pinch
            grasp = "lateral"
            q = pose_deg(base, FINGERS_MCP_FE=60, FINGERS_PIP_FE=85, FINGERS_DIP_FE=40,
                         THUMB_CMC_FE=30, THUMB_CMC_AA=5, THUMB_MCP_FE=20, THUMB_IP_FE=25)
            force = np.array([rng.uniform(4, 8), rng.uniform(4, 8), 1.0, 0.5, 0.5])
            rot = np.array([1.1, 0.2, 0.0])
        else:  # deformable: a soft ball or sponge, squeezed harder and softer
            q = pose_deg(base, FINGERS_MCP_FE=40 + 15 * c, FINGERS_PIP_FE=45 + 20 * c,
                         FINGERS_DIP_FE=25 + 15 * c, THUMB_CMC_FE=20, THUMB_CMC_AA=40,
                         THUMB_MCP_FE=20, THUMB_IP_FE=20)
            force = rng.uniform(1.5, 3.0, 5)
            rot = np.array([1.0, 0.2, 0.0])
        q = q + self.style.posture_bias_rad + self._higher_order(0.04)
        q[:4] = np.clip(q[:4], HUMAN_JOINT_LOWER_RAD[:4], HUMAN_JOINT_UPPER_RAD[:4])
        open_deg = 10 + 25 * size
        pre = pose_deg(base, FINGERS_MCP_FE=open_deg - 5, FINGERS_PIP_FE=open_deg,
                       FINGERS_DIP_FE=0.4 * open_deg, THUMB_CMC_AA=45 + 10 * size,
                       THUMB_CMC_FE=0, THUMB_MCP_FE=5, THUMB_IP_FE=5)
        if category == "sphere":
            pre[[_J[f"{f}_MCP_AA"] for f in _FINGERS]] = q[[_J[f"{f}_MCP_AA"] for f in _FINGERS]]
        pre = pre + self._higher_order(0.03)
        rot = rot + self.rng.normal(0.0, 0.08, 3)
        if self._objects is not None:  # the grip the drawn object needs
            force = grip_forces_n(sample_object(category, self._objects), grasp, self._objects)
        return q, pre, force, rot, grasp

    def _higher_order(self, sd_rad: float) -> np.ndarray:
        """Small posture components beyond the first synergies."""
        return self.rng.normal(0.0, sd_rad, N_Q)

    def _grasp_trial(self, category: str, benchmark: ProtocolObject | None = None) -> None:
        """One grasp-and-place of an object of `category`, or of the benchmark object
        `benchmark`."""
        rng = self.rng
        trial = self._trial["grasp"]
        if benchmark is None:
            size = float(rng.uniform())
            q, pre, force, rot, grasp = self._grasp_posture(category, size)
        else:
            q, pre, force, rot, grasp = self._object_posture(benchmark)
        obj = OBJECT_M + np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0.0])
        place = PLACE_M + np.array([rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), 0.0])
        lift = rng.uniform(0.08, 0.15)
        squeeze = category == "deformable"
        extra_flex = np.zeros(N_Q)
        if squeeze:  # the object gives: more force → more flexion
            extra_flex[4:] = np.tile(np.deg2rad([0.0, 12.0, 15.0, 8.0]), 4)

        def phase(name: str, t0: float) -> None:
            self._segment(t0, "grasp", category, name, trial, grasp,
                          "" if benchmark is None else benchmark.name)

        t0 = self._t[-1]
        start_pos = self._v[-1][SLICE_P]
        d = rng.uniform(0.7, 1.1)
        via = start_pos + 0.7 * (obj + [0, 0, 0.06] - start_pos)
        self._key(0.55 * d, self._with(q=pre, pos=via, rot=0.7 * rot))
        self._key(0.45 * d, self._with(q=pre + 0.3 * (q - pre), pos=obj + [0, 0, 0.03], rot=rot))
        phase("reach", t0)

        t0 = self._t[-1]
        self._key(rng.uniform(0.3, 0.55), self._with(q=q, force=0.8 * force, pos=obj,
                                                     grasp=grasp))
        self._key(0.12, self._with(force=force))
        phase("grasp", t0)

        t0 = self._t[-1]
        self._key(rng.uniform(0.5, 0.8), self._with(force=1.15 * force, pos=obj + [0, 0, lift]))
        phase("lift", t0)

        t0 = self._t[-1]
        dur = rng.uniform(0.9, 1.5)
        yaw = rng.uniform(-0.3, 0.3)
        if squeeze:
            n = max(2, int(dur / 0.35))
            for k in range(n):
                level = rng.uniform(2.5, 6.0) if k % 2 == 0 else rng.uniform(0.4, 1.0)
                frac = (k + 1) / n
                pos = obj + [0, 0, lift] + frac * (place - obj)
                self._key(dur / n, self._with(q=q + extra_flex * min(level / 6.0, 1.0),
                                              force=force * level, pos=pos,
                                              rot=rot + [0, 0, yaw * frac]))
        else:
            self._key(dur, self._with(pos=place + [0, 0, lift], rot=rot + [0, 0, yaw]))
        phase("transport", t0)

        t0 = self._t[-1]
        self._key(rng.uniform(0.5, 0.8), self._with(q=q, force=0.7 * force, pos=place))
        phase("place", t0)

        t0 = self._t[-1]
        self._key(rng.uniform(0.3, 0.5), self._with(q=pre, force=np.zeros(N_F),
                                                    pos=place + [0, 0, 0.03], grasp=""))
        phase("release", t0)
        self._trial["grasp"] += 1

    def _rotate_block(self) -> None:
        rng = self.rng
        t0 = self._t[-1]
        category = str(rng.choice(("cylinder", "sphere", "irregular")))
        base = pose_deg(self.style.rest_pose_rad, INDEX_MCP_FE=40, INDEX_PIP_FE=45,
                        INDEX_DIP_FE=20, MIDDLE_MCP_FE=40, MIDDLE_PIP_FE=50, MIDDLE_DIP_FE=20,
                        RING_MCP_FE=50, RING_PIP_FE=60, RING_DIP_FE=30, PINKY_MCP_FE=55,
                        PINKY_PIP_FE=65, PINKY_DIP_FE=30)
        p = self.hand.forward_kinematics(base)
        mid = 0.5 * (p[_K.index("index_tip")] + p[_K.index("middle_tip")])
        base[:4] = self._thumb.solve(mid, rng.uniform(0.025, 0.045))
        base = base + self.style.posture_bias_rad
        hold_pos = np.array([0.36, -0.02, 0.95]) + rng.normal(0, 0.02, 3)
        hold_rot = np.array([0.9, -0.3, 0.0]) + rng.normal(0, 0.1, 3)
        f0 = np.array([3.0, 2.0, 2.0, 0.3, 0.2])
        if self._objects is not None:  # a small object of the category, held by three digits
            obj = sample_object(category, self._objects)
            f0 = grip_forces_n(obj, "precision", self._objects)
            f0[3:] = np.maximum(f0[3:], [0.3, 0.2])  # ring and little rest on it lightly
        self._key(rng.uniform(0.6, 0.9), self._with(q=base, force=0.6 * f0, pos=hold_pos,
                                                    rot=hold_rot, grasp="precision"))
        # gaiting: alternately lift the index and the middle while the thumb rolls the object.
        gait_a = _vec_deg(INDEX_MCP_FE=-15, INDEX_PIP_FE=-20, MIDDLE_MCP_FE=10, MIDDLE_PIP_FE=15,
                          THUMB_CMC_AA=10, THUMB_CMC_FE=-8, THUMB_IP_FE=10)
        gait_b = _vec_deg(INDEX_MCP_FE=10, INDEX_PIP_FE=15, MIDDLE_MCP_FE=-15, MIDDLE_PIP_FE=-20,
                          THUMB_CMC_AA=-8, THUMB_CMC_FE=8, THUMB_IP_FE=-5)
        duration = rng.uniform(8.0, 12.0)
        k = 0
        roll = 0.0
        while self._t[-1] - t0 < duration:
            gait = gait_a if k % 2 == 0 else gait_b
            amp = rng.uniform(0.6, 1.2)
            lifted = 1 if k % 2 == 0 else 2
            f = f0 * rng.uniform(0.8, 1.3)
            f[lifted] = 0.4
            roll += rng.uniform(0.05, 0.15)
            self._key(rng.uniform(0.25, 0.4), self._with(
                q=base + amp * gait + self._higher_order(0.02), force=f,
                rot=hold_rot + [0, 0, 0.3 * np.sin(roll)]))
            self._key(rng.uniform(0.2, 0.35), self._with(q=base + self._higher_order(0.02),
                                                         force=f0 * rng.uniform(0.9, 1.2)))
            self._hold(rng.uniform(0.05, 0.2))
            k += 1
        self._key(0.4, self._with(force=np.zeros(N_F), grasp=""))
        self._segment(t0, "rotate", category, grasp="precision")
        self._trial["rotate"] += 1

    def _free_posture(self) -> tuple[np.ndarray, np.ndarray]:
        """A free-motion target: synergy mix, one finger on its own, or a gesture."""
        rng, rest = self.rng, self.style.rest_pose_rad
        force = np.zeros(N_F)
        kind = rng.choice(("synergy", "finger", "gesture"), p=(0.45, 0.3, 0.25))
        if kind == "synergy":
            coeff = rng.normal(0.0, SYNERGY_SD)
            q = rest + coeff @ SYNERGIES + self._higher_order(0.05)
        elif kind == "finger":
            d = int(rng.integers(0, 5))
            level = rng.uniform(0.4, 1.0)
            q = rest + self._higher_order(0.02)
            if d == 0:
                move = _vec_deg(THUMB_CMC_FE=40, THUMB_CMC_AA=20, THUMB_MCP_FE=40, THUMB_IP_FE=60)
            else:
                f = _FINGERS[d - 1]
                move = pose_deg(np.zeros(N_Q), **{f"{f}_MCP_FE": 70, f"{f}_PIP_FE": 90,
                                                  f"{f}_DIP_FE": 50})
                # enslaving: neighbours follow by 10–30 % (Zatsiorsky et al. 2000)
                for nb in (d - 2, d):
                    if 0 <= nb < 4:
                        g = _FINGERS[nb]
                        move += rng.uniform(0.1, 0.3) * pose_deg(
                            np.zeros(N_Q), **{f"{g}_MCP_FE": 70, f"{g}_PIP_FE": 90,
                                              f"{g}_DIP_FE": 50})
            q = q + level * move
        else:
            name = rng.choice(("fist", "open", "point", "peace", "thumbs_up", "ok"))
            if name == "fist":
                q = pose_deg(rest, FINGERS_MCP_FE=85, FINGERS_PIP_FE=100, FINGERS_DIP_FE=60,
                             FINGERS_MCP_AA=0, THUMB_CMC_FE=35, THUMB_CMC_AA=20,
                             THUMB_MCP_FE=45, THUMB_IP_FE=40)
                force = rng.uniform(1.0, 5.0, N_F)
            elif name == "open":
                q = pose_deg(rest, FINGERS_MCP_FE=-10, FINGERS_PIP_FE=0, FINGERS_DIP_FE=0,
                             FINGERS_MCP_AA=15, THUMB_CMC_FE=-10, THUMB_CMC_AA=50,
                             THUMB_MCP_FE=-5, THUMB_IP_FE=-5)
            elif name in ("point", "peace"):
                q = pose_deg(rest, FINGERS_MCP_FE=80, FINGERS_PIP_FE=95, FINGERS_DIP_FE=55,
                             THUMB_CMC_FE=30, THUMB_CMC_AA=10, THUMB_MCP_FE=40, THUMB_IP_FE=35,
                             INDEX_MCP_FE=0, INDEX_PIP_FE=5, INDEX_DIP_FE=5)
                if name == "peace":
                    q = pose_deg(q, MIDDLE_MCP_FE=0, MIDDLE_PIP_FE=5, MIDDLE_DIP_FE=5,
                                 INDEX_MCP_AA=12, MIDDLE_MCP_AA=-8)
            elif name == "thumbs_up":
                q = pose_deg(rest, FINGERS_MCP_FE=85, FINGERS_PIP_FE=100, FINGERS_DIP_FE=55,
                             THUMB_CMC_FE=-10, THUMB_CMC_AA=30, THUMB_MCP_FE=-5, THUMB_IP_FE=-10)
            else:  # ok: thumb–index ring, others extended
                q = pose_deg(rest, INDEX_MCP_FE=45, INDEX_PIP_FE=60, INDEX_DIP_FE=35,
                             MIDDLE_MCP_FE=5, RING_MCP_FE=5, PINKY_MCP_FE=5, FINGERS_PIP_FE=10)
                q = pose_deg(q, INDEX_PIP_FE=60)
                tip = self.hand.forward_kinematics(q)[_K.index("index_tip")]
                q[:4] = self._thumb.solve(tip, 0.003)
            q = q + self._higher_order(0.03)
        return q, force

    def _free_block(self) -> None:
        rng = self.rng
        t0 = self._t[-1]
        duration = rng.uniform(8.0, 12.0)
        center = np.array([0.38, -0.05, 0.95])
        while self._t[-1] - t0 < duration:
            q, force = self._free_posture()
            fast = rng.uniform() < 0.15  # quick pinch-like moves of ~100–150 ms
            move = rng.uniform(0.1, 0.16) if fast else rng.uniform(0.25, 0.9)
            pos = center + rng.uniform(-0.08, 0.08, 3)
            rot = np.array([rng.uniform(-0.3, 1.2), rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3)])
            self._key(move, self._with(q=q, force=force, pos=pos, rot=rot))
            self._hold(rng.uniform(0.1, 0.8))
        self._key(0.3, self._with(force=np.zeros(N_F)))
        self._segment(t0, "free")
        self._trial["free"] += 1

    # ---- evaluation ----------------------------------------------------------------------
    def _arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if self._dirty:
            self._times = np.asarray(self._t)
            self._values = np.stack(self._v)
            self._dirty = False
        return self._times, self._values

    def _interp(self, t_s: np.ndarray) -> np.ndarray:
        times, values = self._arrays()
        i = np.clip(np.searchsorted(times, t_s, side="right") - 1, 0, len(times) - 2)
        span = times[i + 1] - times[i]
        b = min_jerk((t_s - times[i]) / span)[:, None]
        return values[i] + (values[i + 1] - values[i]) * b

    def evaluate(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Motion at times t_s (n,) seconds: q (n, 20) rad, force_n (n, 5), wrist pos (n, 3) m,
        wrist rotation vector (n, 3) rad (world frame, applied on top of palm-down)."""
        t_s = np.asarray(t_s, dtype=np.float64)
        self.extend_until(float(t_s.max()) if t_s.size else 0.0)
        lead = self.style.thumb_lead_s
        v = self._interp(t_s)
        late = self._interp(t_s - lead)  # fingers (and their forces) follow the thumb
        q = np.concatenate([v[:, :4], late[:, 4:20]], axis=1)
        force = np.concatenate([v[:, 20:21], late[:, 21:25]], axis=1)
        waves = np.sin(2 * np.pi * self._freq_hz * t_s[:, None] + self._phase)
        q = np.clip(q + mix(waves, self._mix), HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD)
        sway = mix(waves[:, :6], self._wrist_mix)
        return {
            "q": q,
            "force_n": force,
            "wrist_pos_m": v[:, SLICE_P] + sway[:, :3],
            "wrist_rotvec": v[:, SLICE_R] + sway[:, 3:],
            "grasp_weights": v[:, SLICE_G],
        }


_Q_PALM_DOWN = matrix_to_quat_xyzw(R_PALM_DOWN)


def wrist_quaternions(rotvec: np.ndarray) -> np.ndarray:
    """World orientation (n, 4) xyzw of the wrist frame for rotation vectors (n, 3):
    q(rotvec) ⊗ q_palm_down."""
    return quat_multiply_xyzw(rotvec_to_quat_xyzw(rotvec), _Q_PALM_DOWN)

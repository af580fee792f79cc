"""Decoded grip effort → closure beyond the decoded pose, for the fingers in contact.

Why: a position-controlled hand has no force input. Its servos press with a torque that grows
with the error between the commanded and the reached angle (the simulated hand's servos reach
full torque at 0.15 rad of error, `hands.mjcf.SERVO_FULL_EFFORT_ERROR_RAD`), so on a hand whose
fingers already touch an object, grip force *is* closure beyond contact. The pose decoder
cannot express it (glove-trained labels stop where the fingers meet the object), so the
model's effort output (0 = relaxed, 1 = the user's maximal squeeze) is mapped here:

    extra_rad = min(max_closure_rad, gain_rad · max(0, effort_smoothed − baseline))

added along the flexion direction of every flexion joint of the fingers the *decoded pose*
puts in contact. The mapping runs before the safety layer, so the joint limits, the velocity
and acceleration bounds, the one-tick step cap and the self-collision projection all apply to
its output exactly as to a decoded pose.

Contact rule (decoded pose only, no sensing): a finger is in contact when its closure — the
mean over its flexion joints of how far the joint sits from straight toward its flexion limit,
0 straight, 1 at the limit — reaches `contact_closure` (default 0.2). The open hand sits at
0.02; every grasping finger of the simulated benchmark's planned grasps sits at 0.22–0.50 and
the idle ring and little fingers of a pinch at 0.15, so 0.2 separates a closed grasp from an
approach. The thumb opposes every grasp: it counts as in contact when any other finger does.
How the thumb closes depends on the grasp: opposing a pinch (at most `pinch_fingers` fingers in
contact, default 2) it closes at every flexion joint, its base bringing the tip onto the
fingertips; in a grasp of more fingers (a power or spherical grasp, the thumb wrapped around
the object) only its distal joint closes — sweeping the thumb's base across the palm pushes a
wrapped object out of the hand (benchmarks/teleop/teleop_effort.py: a 66 mm can, held at every
effort this way, slipped out at a maximal squeeze with the whole thumb closing, and a 20 mm cube
pinched without the thumb's base was never held).
Flexion joints are a finger's joints with lopsided ranges (flex far, extend little: the
`*_FE`, `*_PIP`, `*_DIP`, `*_IP` and CMC joints of wave22); ad/abduction joints, with
symmetric ranges, never move. The flexion direction is the side of the larger range.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.teleop.config import EffortConfig

_TOKENS = {
    "thumb": ("thumb", "th"),
    "index": ("index", "ff"),
    "middle": ("middle", "mf"),
    "ring": ("ring", "rf"),
    "pinky": ("pinky", "little", "lf"),
}
SYMMETRY_TOLERANCE = 0.25  # |upper + lower| / span below this: an ad/abduction joint


def finger_of(joint_name: str) -> str | None:
    """The digit a joint belongs to by its name's `_`-separated tokens (None: none)."""
    tokens = set(joint_name.lower().replace("-", "_").split("_"))
    for digit in FINGERS:
        if tokens & set(_TOKENS[digit]):
            return digit
    return None


@dataclass(frozen=True)
class FlexionJoints:
    """The flexion joints of a hand, robot order: indices (K,), their digit (K,) as an index
    into FINGERS, flexion sign (K,) (+1: flexion is toward the upper limit), the straight angle
    (K,) (0 clipped into the range) and the travel from straight to the flexion limit (K,)."""

    index: np.ndarray
    digit: np.ndarray
    sign: np.ndarray
    straight_rad: np.ndarray
    travel_rad: np.ndarray
    # flexion joints per digit (5,) float64, FINGERS order: fixed per hand, so counted once
    # here rather than on every tick's `finger_closure`
    count: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "count", np.bincount(self.digit, minlength=len(FINGERS))
                           .astype(np.float64))

    @property
    def empty(self) -> bool:
        return len(self.index) == 0


def flexion_joints(joint_names: Sequence[str], lower_rad: np.ndarray,
                   upper_rad: np.ndarray) -> FlexionJoints:
    """Every joint with a digit in its name and a lopsided range (see the module's rule)."""
    lower = np.asarray(lower_rad, np.float64)
    upper = np.asarray(upper_rad, np.float64)
    rows = []
    for i, name in enumerate(joint_names):
        digit = finger_of(name)
        span = upper[i] - lower[i]
        if digit is None or span <= 1e-6:
            continue
        if abs(upper[i] + lower[i]) / span < SYMMETRY_TOLERANCE:
            continue  # symmetric range: ad/abduction
        sign = 1.0 if abs(upper[i]) >= abs(lower[i]) else -1.0
        straight = float(np.clip(0.0, lower[i], upper[i]))
        limit = upper[i] if sign > 0 else lower[i]
        travel = abs(limit - straight)
        if travel > 1e-6:
            rows.append((i, FINGERS.index(digit), sign, straight, travel))
    if not rows:
        z = np.zeros(0)
        return FlexionJoints(np.zeros(0, np.intp), np.zeros(0, np.intp), z, z, z)
    table = np.array(rows, np.float64)  # (K, 5): index, digit, sign, straight, travel
    return FlexionJoints(table[:, 0].astype(np.intp), table[:, 1].astype(np.intp),
                         table[:, 2], table[:, 3], table[:, 4])


def finger_closure(q_rad: np.ndarray, joints: FlexionJoints) -> np.ndarray:
    """(5,) closure per digit in FINGERS order, 0 straight … 1 at the flexion limits (NaN for
    a digit without flexion joints)."""
    q = np.asarray(q_rad, np.float64)[joints.index]
    frac = np.clip((q - joints.straight_rad) * joints.sign / joints.travel_rad, 0.0, 1.0)
    total = np.bincount(joints.digit, frac, minlength=len(FINGERS))
    with np.errstate(invalid="ignore", divide="ignore"):
        return total / joints.count


def contact_fingers(q_rad: np.ndarray, joints: FlexionJoints,
                    contact_closure: float) -> np.ndarray:
    """(5,) bool, FINGERS order: the digits the pose `q_rad` puts in contact (module rule)."""
    closed = finger_closure(q_rad, joints) >= contact_closure  # NaN compares False
    closed[0] = bool(closed[1:].any())  # the thumb opposes any closed finger
    return closed


class EffortMapper:
    """Per tick: smooth the decoded effort, decide contact from the decoded pose, add the
    closure. Buffers are allocated once; `apply` writes into its own target array."""

    def __init__(self, cfg: EffortConfig, joint_names: Sequence[str], lower_rad: np.ndarray,
                 upper_rad: np.ndarray, tick_s: float) -> None:
        self.cfg = cfg
        self.joints = flexion_joints(joint_names, lower_rad, upper_rad)
        tau = cfg.smoothing_s
        self._alpha = 1.0 if tau <= 0 else float(1.0 - np.exp(-tick_s / tau))
        self.effort = 0.0  # the newest decoded value (mean of the tick's frames)
        self.smoothed = 0.0
        self.extra_rad = 0.0  # closure added this tick, per flexion joint of a contact finger
        self.contact = np.zeros(len(FINGERS), bool)
        self.rejected = 0  # effort values that were not finite (ignored)
        self._target = np.zeros(len(joint_names))
        self._mask = np.zeros(len(self.joints.index), bool)
        thumb = self.joints.digit == 0
        # the thumb's distal flexion joint: its last one in chain (robot) order
        distal = self.joints.index == (self.joints.index[thumb].max() if thumb.any() else -1)
        self._thumb_base = thumb & ~distal
        self._not_thumb_base = ~self._thumb_base  # fixed per hand: not inverted every tick
        self._seen = False

    @property
    def usable(self) -> bool:
        """Whether this hand has flexion joints to close (else the mapping is a no-op)."""
        return not self.joints.empty

    def reset(self) -> None:
        """The model restarted: forget the effort (a fresh start is relaxed)."""
        self.effort = self.smoothed = self.extra_rad = 0.0
        self._seen = False

    def update(self, effort: np.ndarray) -> None:
        """This tick's decoded effort values (m,) (one per pose frame); non-finite values are
        ignored and counted, the rest clipped to [0, 1] and averaged."""
        e = np.asarray(effort, np.float64).ravel()
        finite = np.isfinite(e)
        if not finite.all():
            self.rejected += int((~finite).sum())
            e = e[finite]
        if not len(e):
            return
        self.effort = float(np.clip(e, 0.0, 1.0).mean())
        if not self._seen:  # start from the first value, not from 0
            self.smoothed, self._seen = self.effort, True
        else:
            self.smoothed += self._alpha * (self.effort - self.smoothed)

    def apply(self, target_rad: np.ndarray) -> np.ndarray:
        """`target_rad` (J,) plus the effort's closure (a new array owned by the mapper)."""
        out = self._target
        out[:] = target_rad
        if self.joints.empty:  # a hand without flexion joints: nothing is added, or reported
            self.extra_rad = 0.0
            self.contact[:] = False
            return out
        self.extra_rad = min(self.cfg.max_closure_rad,
                             self.cfg.gain_rad * max(0.0, self.smoothed - self.cfg.baseline))
        self.contact[:] = contact_fingers(target_rad, self.joints, self.cfg.contact_closure)
        if self.extra_rad <= 0.0 or not self.contact.any():
            return out
        np.take(self.contact, self.joints.digit, out=self._mask)
        if int(self.contact[1:].sum()) > self.cfg.pinch_fingers:  # thumb wrapped: tip only
            self._mask &= self._not_thumb_base
        idx = self.joints.index[self._mask]
        out[idx] += self.extra_rad * self.joints.sign[self._mask]
        return out

    def contact_names(self) -> list[str]:
        return [d for d, c in zip(FINGERS, self.contact, strict=True) if c]

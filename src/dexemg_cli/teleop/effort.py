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
Which joints close depends on the grasp. Opposing a pinch (at most `pinch_fingers` fingers in
contact, default 2) every flexion joint of the fingers in contact closes, the thumb's base
bringing its tip onto the fingertips (a 20 mm cube pinched without the thumb's base was never
held, benchmarks/teleop/teleop_effort.py). In a wrap (more fingers: a power or spherical grasp,
and the retargeter's wrapped grasps) only each digit's distal flexion joint closes
(`wrap_closes = "distal"`): the fingertips then press the object into the palm, while closing
the proximal joints of wrapped fingers levers it out of the hand. Measured on the retrained
sample model (benchmarks/sim/sim_effort_cause.py): with every finger joint closing
(`wrap_closes = "all"`, and the thumb's tip) the operator's corrective squeeze raised the decoded
effort to ~0.15 while a cylinder slipped, the mapping added ~0.1 rad to 12 finger joints and
the unseen cylinders went from 2/6 placed to 0/6, at any gain of 1 rad or more per unit; the
whole thumb closing had already pushed a 66 mm can out of a power grasp.
Flexion joints are those of the one rule teleop's grasp layers share, by joint name
(`teleop.flexion`: the `*_CMC_FE`, `*_MCP_FE`, `*_PIP`, `*_DIP` and `*_IP` joints of wave22 and
of hands named like it; the grasp latch holds exactly these); ad/abduction and the pinky's palm
arch never move. The flexion direction is the side of the joint's larger range.

The torque bound (`torque_bound`, off by default). Closure beyond contact presses harder, but
a decoded pose that already over-closes on an object (the labels wrap and press, and an
operator who sees an object not rise closes the hand further) presses as hard as the servos
can, whatever the effort says: an egg is crushed by the same grip that lifts a 2.3 kg ball.
With the robot's measured joint angles (an output that reports them, `JointStateOutput`) the
decoded effort can bound the grip itself. A position servo's torque grows with the lead of its
command over the measured angle and saturates at `full_torque_lead_rad`, so each flexion
joint's command is held to at most

    measured + sign · full_torque_lead_rad · clip(max(torque_floor, effort / full_torque_effort))

along its flexion direction: the decoded effort sets the share of the servo torque that the
grip may use (the floor keeps a light object held at a relaxed effort). A servo also needs a
lead to move against its own damping, so the bound adds `damping_lead_s` times the joint's
measured closing speed (between ticks): what it holds is the torque that presses, not the one
that moves the finger. Without that term a freely closing finger would crawl under the bound;
a finger that an object stops closes at about 0 and gets the bound alone. Opening is never
bounded. The bound is applied after the closure, before the safety layer, and only when the
effort is mapped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.teleop.config import EffortConfig
from dexemg_cli.teleop.flexion import finger_of, is_flexion_joint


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
    """The flexion joints by name (`teleop.flexion`), each flexing toward its larger range."""
    lower = np.asarray(lower_rad, np.float64)
    upper = np.asarray(upper_rad, np.float64)
    rows = []
    for i, name in enumerate(joint_names):
        if not is_flexion_joint(name) or upper[i] - lower[i] <= 1e-6:
            continue
        sign = 1.0 if abs(upper[i]) >= abs(lower[i]) else -1.0
        straight = float(np.clip(0.0, lower[i], upper[i]))
        limit = upper[i] if sign > 0 else lower[i]
        travel = abs(limit - straight)
        if travel > 1e-6:
            rows.append((i, FINGERS.index(str(finger_of(name))), sign, straight, travel))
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
        self.bounded_rad = 0.0  # the largest closure the torque bound took back this tick
        self._measured_before: np.ndarray | None = None  # the torque bound's last reading
        self._tick_s = float(tick_s)
        self.contact = np.zeros(len(FINGERS), bool)
        self.rejected = 0  # effort values that were not finite (ignored)
        self._target = np.zeros(len(joint_names))
        self._mask = np.zeros(len(self.joints.index), bool)
        # each digit's distal flexion joint: its last one in chain (robot) order
        j = self.joints
        distal = np.zeros(len(j.index), bool)
        for d in np.unique(j.digit):
            distal |= (j.digit == d) & (j.index == j.index[j.digit == d].max())
        # what may close in a wrap, fixed per hand: every digit's distal joint ("distal"), or
        # every flexion joint but the thumb's base ("all")
        self._wrap_mask = distal if cfg.wrap_closes == "distal" else ~((j.digit == 0) & ~distal)
        self._seen = False

    @property
    def usable(self) -> bool:
        """Whether this hand has flexion joints to close (else the mapping is a no-op)."""
        return not self.joints.empty

    def reset(self) -> None:
        """The model restarted: forget the effort (a fresh start is relaxed)."""
        self.effort = self.smoothed = self.extra_rad = self.bounded_rad = 0.0
        self._seen = False
        self._measured_before = None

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
        if int(self.contact[1:].sum()) > self.cfg.pinch_fingers:  # a wrap (module rule)
            self._mask &= self._wrap_mask
        idx = self.joints.index[self._mask]
        out[idx] += self.extra_rad * self.joints.sign[self._mask]
        return out

    def bound(self, target_rad: np.ndarray, measured_rad: np.ndarray) -> np.ndarray:
        """`target_rad` (J,) with each flexion joint's closure held to the torque bound's lead
        over `measured_rad` (J,) (module docstring); writes into the mapper's own array and
        sets `bounded_rad`, the largest closure it took back this tick."""
        out = self._target
        if out is not target_rad:
            out[:] = target_rad
        j = self.joints
        if j.empty:
            self.bounded_rad = 0.0
            return out
        cfg = self.cfg
        share = min(1.0, max(cfg.torque_floor, self.smoothed / cfg.full_torque_effort))
        lead_rad = cfg.full_torque_lead_rad * share
        measured = np.asarray(measured_rad, np.float64)[j.index]
        previous = self._measured_before
        self._measured_before = measured
        # closure beyond the bound, along each joint's flexion direction (≤ 0: within it)
        excess = (out[j.index] - measured) * j.sign - lead_rad
        if previous is not None:  # the lead that moves the finger is not bounded (docstring)
            closing_rad_s = (measured - previous) * j.sign / self._tick_s
            excess -= cfg.damping_lead_s * np.maximum(closing_rad_s, 0.0)
        # a joint whose reading is not finite (a robot's fault) is not bounded: the command
        # stays the decoded one and the safety layer bounds it as ever
        excess[~np.isfinite(excess)] = 0.0
        np.maximum(excess, 0.0, out=excess)
        out[j.index] -= excess * j.sign
        self.bounded_rad = float(excess.max())
        return out

    def contact_names(self) -> list[str]:
        return [d for d, c in zip(FINGERS, self.contact, strict=True) if c]

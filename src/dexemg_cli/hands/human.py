"""A human hand kinematic model: 20 joint angles (emg2pose convention) → manus-25 keypoints.

The synthetic operator drives it to produce glove keypoints, and retargeting benchmarks use it
to make realistic human targets. Frame: the wrist frame of the session contract — origin at the
wrist joint centre, +z distal along the middle metacarpal, +x radial (toward the thumb) for the
right hand, +y dorsal; flexion moves fingers toward −y. The left hand mirrors x.

Angle conventions (radians, 0 = straight fingers in the palm plane, thumb radially abducted):
- `*_FE` positive = flexion (toward the palm);
- finger `MCP_AA` positive = abduction (spreading away from the middle finger; the middle finger
  itself moves radially);
- `THUMB_CMC_AA` positive = palmar abduction (thumb away from the palm);
  `THUMB_CMC_FE` positive = flexion across the palm toward the little finger.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import NON_THUMB_FINGERS
from dexemg_cli.hands.spec import vec3
from dexemg_cli.rotations import axis_rotation

HUMAN_JOINT_NAMES: tuple[str, ...] = (
    "THUMB_CMC_FE",
    "THUMB_CMC_AA",
    "THUMB_MCP_FE",
    "THUMB_IP_FE",
    *(f"{f.upper()}_{j}" for f in NON_THUMB_FINGERS
      for j in ("MCP_AA", "MCP_FE", "PIP_FE", "DIP_FE")),
)

# Active range of motion of an adult hand (rad), used to keep synthetic motion physiological:
# typical clinical active ranges (MCP −20..90°, PIP 0..110°, DIP 0..80°, thumb MCP −10..60°,
# IP −15..80°), spread ±20°.
_LIMITS_DEG: dict[str, tuple[float, float]] = {
    "THUMB_CMC_FE": (-15.0, 50.0),
    "THUMB_CMC_AA": (-10.0, 60.0),
    "THUMB_MCP_FE": (-10.0, 60.0),
    "THUMB_IP_FE": (-15.0, 80.0),
    **{f"{f.upper()}_MCP_AA": (-20.0, 20.0) for f in NON_THUMB_FINGERS},
    **{f"{f.upper()}_MCP_FE": (-20.0, 90.0) for f in NON_THUMB_FINGERS},
    **{f"{f.upper()}_PIP_FE": (0.0, 110.0) for f in NON_THUMB_FINGERS},
    **{f"{f.upper()}_DIP_FE": (0.0, 80.0) for f in NON_THUMB_FINGERS},
}
HUMAN_JOINT_LOWER_RAD = np.deg2rad([_LIMITS_DEG[n][0] for n in HUMAN_JOINT_NAMES])
HUMAN_JOINT_UPPER_RAD = np.deg2rad([_LIMITS_DEG[n][1] for n in HUMAN_JOINT_NAMES])

# A relaxed hand: fingers slightly flexed, increasingly toward the little finger.
_REST_DEG: dict[str, float] = {
    "THUMB_CMC_FE": 5.0,
    "THUMB_CMC_AA": 15.0,
    "THUMB_MCP_FE": 10.0,
    "THUMB_IP_FE": 10.0,
    **{f"{f.upper()}_MCP_AA": 3.0 for f in NON_THUMB_FINGERS},
    "INDEX_MCP_FE": 20.0,
    "MIDDLE_MCP_FE": 25.0,
    "RING_MCP_FE": 28.0,
    "PINKY_MCP_FE": 30.0,
    "INDEX_PIP_FE": 30.0,
    "MIDDLE_PIP_FE": 35.0,
    "RING_PIP_FE": 38.0,
    "PINKY_PIP_FE": 40.0,
    **{f"{f.upper()}_DIP_FE": 15.0 for f in NON_THUMB_FINGERS},
}
HUMAN_REST_POSE_RAD = np.deg2rad([_REST_DEG[n] for n in HUMAN_JOINT_NAMES])


def joint_index(name: str) -> int:
    """Column of a human joint in the 20-angle vector; unknown names list the valid ones."""
    try:
        return HUMAN_JOINT_NAMES.index(name)
    except ValueError:
        raise DexemgError(
            f"unknown human joint {name!r}; valid joints: {', '.join(HUMAN_JOINT_NAMES)}"
        ) from None


def clip_to_limits(angles_rad: np.ndarray) -> np.ndarray:
    """Clamp (..., 20) angles into the human range of motion."""
    return np.clip(angles_rad, HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD)


# Angles that turn about the bone's local y (thumb CMC_AA, each finger's MCP_AA) and about x
# (the rest). Abduction spreads away from the middle finger: +y for index and middle, −y for
# ring and pinky.
_Y_JOINTS = np.array([1, 4, 8, 12, 16])
_Y_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0])
_X_JOINTS = np.setdiff1d(np.arange(20), _Y_JOINTS)


@dataclass(frozen=True)
class HumanHand:
    """One person's hand: bone lengths (m) and the fixed geometry of the palm.

    Digit-indexed tuples run thumb, index, middle, ring, pinky; finger-only tuples run index →
    pinky. Defaults are a mid-sized adult hand (hand length ≈ 187 mm; bone lengths after the
    segment proportions of Buryanov & Kotiuk 2010; palm geometry chosen so that the thumb can
    oppose the index and middle fingertips).
    """

    side: str = "right"
    # base of each metacarpal (thumb: the CMC joint), wrist frame, right hand.
    metacarpal_base_m: tuple[tuple[float, float, float], ...] = (
        (0.028, -0.016, 0.032),
        (0.013, 0.0, 0.028),
        (0.0, 0.0, 0.030),
        (-0.012, -0.001, 0.028),
        (-0.022, -0.004, 0.024),
    )
    metacarpal_m: tuple[float, ...] = (0.046, 0.068, 0.064, 0.058, 0.053)
    proximal_m: tuple[float, ...] = (0.032, 0.040, 0.045, 0.042, 0.033)
    intermediate_m: tuple[float, ...] = (0.023, 0.027, 0.026, 0.018)
    # thumb distal / finger distal phalanx, to the fingertip pad.
    distal_m: tuple[float, ...] = (0.027, 0.020, 0.021, 0.021, 0.019)
    # fan of the metacarpals: radial (+) angle of each finger's axis from +z.
    splay_rad: tuple[float, ...] = (0.12, 0.0, -0.10, -0.20)
    # roll of each finger's flexion axis about its own axis, so flexed fingertips converge.
    flexion_roll_rad: tuple[float, ...] = (0.05, 0.0, -0.08, -0.16)
    # zero-angle thumb metacarpal direction: radial abduction in, and palmar tilt out of, the
    # palm plane; pronation of its flexion plane toward the palm.
    thumb_radial_rad: float = 0.61
    thumb_palmar_rad: float = 0.20
    thumb_pronation_rad: float = 0.60

    def __post_init__(self) -> None:
        if self.side not in ("right", "left"):
            raise DexemgError(f"hand side must be 'right' or 'left', got {self.side!r}")
        lengths = (*self.metacarpal_m, *self.proximal_m, *self.intermediate_m, *self.distal_m)
        if len(self.metacarpal_m) != 5 or len(self.proximal_m) != 5 or len(self.distal_m) != 5:
            raise DexemgError("HumanHand needs 5 metacarpal, proximal and distal lengths")
        if len(self.intermediate_m) != 4 or len(self.metacarpal_base_m) != 5:
            raise DexemgError("HumanHand needs 4 intermediate lengths and 5 metacarpal bases")
        if min(lengths) <= 0.0 or max(lengths) > 0.2:
            raise DexemgError(f"bone lengths must lie in (0, 0.2] m, got {lengths}")

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def sample(cls, rng: np.random.Generator, side: str = "right") -> HumanHand:
        """A random adult hand: overall size ±6 % (1 SD) and each bone ±3 % on top.

        Why: hand length varies with a coefficient of variation of ≈ 5–6 % in adults
        (Greiner 1991), and bone proportions vary less than overall size.
        """
        base = cls(side=side)
        scale = float(np.clip(rng.normal(1.0, 0.06), 0.85, 1.18))

        def jitter(values: tuple[float, ...]) -> tuple[float, ...]:
            v = np.asarray(values) * scale * np.clip(rng.normal(1.0, 0.03, len(values)), 0.9, 1.1)
            return tuple(float(x) for x in v)

        bases = np.asarray(base.metacarpal_base_m) * scale
        bases = bases + rng.normal(0.0, 0.001, bases.shape)
        return replace(
            base,
            metacarpal_base_m=tuple(vec3(row) for row in bases),
            metacarpal_m=jitter(base.metacarpal_m),
            proximal_m=jitter(base.proximal_m),
            intermediate_m=jitter(base.intermediate_m),
            distal_m=jitter(base.distal_m),
            splay_rad=tuple(float(s + rng.normal(0.0, 0.02)) for s in base.splay_rad),
            thumb_radial_rad=float(base.thumb_radial_rad + rng.normal(0.0, 0.05)),
            thumb_palmar_rad=float(base.thumb_palmar_rad + rng.normal(0.0, 0.04)),
        )

    @classmethod
    def for_user(cls, user: int, side: str = "right", population_seed: int = 0) -> HumanHand:
        """The hand of synthetic user `user`: the same person gets the same hand every session."""
        rng = np.random.default_rng(np.random.SeedSequence([population_seed, 0x4A4D, int(user)]))
        return cls.sample(rng, side)

    def to_dict(self) -> dict:
        """JSON-able description, stored in session metadata."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> HumanHand:
        """Inverse of `to_dict`; bad fields raise DexemgError."""
        try:
            fields: dict[str, Any] = {
                k: (tuple(tuple(r) if isinstance(r, list) else r for r in v)
                    if isinstance(v, list) else v)
                for k, v in data.items()
            }
            return cls(**fields)
        except TypeError as exc:
            raise DexemgError(f"invalid human hand description: {exc}") from None

    @property
    def hand_length_m(self) -> float:
        """Wrist joint centre → middle fingertip with straight fingers."""
        tip = self.forward_kinematics(np.zeros((1, 20)))[0, 14]
        return float(np.linalg.norm(tip))

    # ---- kinematics ---------------------------------------------------------------------
    @cached_property
    def _metacarpal_rotations(self) -> np.ndarray:
        """(4, 3, 3) fixed metacarpal rotations of the fingers: built once per hand, not per
        forward-kinematics call (fields are frozen)."""
        return (axis_rotation("y", np.asarray(self.splay_rad))
                @ axis_rotation("z", np.asarray(self.flexion_roll_rad)))

    def _thumb_frame(self) -> np.ndarray:
        """Rotation whose z is the zero-angle thumb metacarpal and whose −y is its flexion side."""
        a, p = self.thumb_radial_rad, self.thumb_palmar_rad
        z = np.array([np.sin(a) * np.cos(p), -np.sin(p), np.cos(a) * np.cos(p)])
        # flexion direction: across the palm (−x), tilted palmar (−y) by the pronation angle.
        flex = np.array([-np.cos(self.thumb_pronation_rad), -np.sin(self.thumb_pronation_rad), 0.0])
        flex = flex - flex.dot(z) * z
        y = -flex / np.linalg.norm(flex)
        x = np.cross(y, z)
        return np.stack([x, y, z], axis=1)

    def forward_kinematics(self, angles_rad: np.ndarray) -> np.ndarray:
        """Keypoints of the manus-25 layout for each frame.

        angles_rad: (n, 20) in HUMAN_JOINT_NAMES order (or (20,)). Returns (n, 25, 3) metres in
        the wrist frame (or (25, 3) for a single pose).
        """
        q = np.asarray(angles_rad, dtype=np.float64)
        single = q.ndim == 1
        if single:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != 20:
            raise DexemgError(
                f"forward_kinematics expects (n, 20) angles, got {np.shape(angles_rad)}"
            )
        n = q.shape[0]
        out = np.zeros((n, 25, 3))
        bases = np.asarray(self.metacarpal_base_m)

        # Every joint's rotation in two scipy calls (hot: the synthetic operator runs this per
        # planning step): rx[:, j] about local x by angle j, ry[:, j] about local y.
        rx = np.empty((n, 20, 3, 3))
        ry = np.empty((n, 20, 3, 3))
        rx[:, _X_JOINTS] = axis_rotation("x", q[:, _X_JOINTS])
        ry[:, _Y_JOINTS] = axis_rotation("y", q[:, _Y_JOINTS] * _Y_SIGN)

        # thumb: CMC (FE about local x, then AA about the flexed local y), MCP, IP.
        r0 = self._thumb_frame()
        out[:, 1] = bases[0]
        r = r0 @ rx[:, 0] @ ry[:, 1]
        out[:, 2] = out[:, 1] + r[:, :, 2] * self.metacarpal_m[0]
        r = r @ rx[:, 2]
        out[:, 3] = out[:, 2] + r[:, :, 2] * self.proximal_m[0]
        r = r @ rx[:, 3]
        out[:, 4] = out[:, 3] + r[:, :, 2] * self.distal_m[0]

        # fingers: fixed metacarpal, MCP (AA then FE), PIP, DIP.
        metacarpals = self._metacarpal_rotations
        for i in range(4):
            col = 4 + 4 * i
            node = 5 + 5 * i
            d = i + 1
            rf = metacarpals[i]
            out[:, node] = bases[d]
            out[:, node + 1] = bases[d] + rf[:, 2] * self.metacarpal_m[d]
            r = rf @ ry[:, col] @ rx[:, col + 1]
            out[:, node + 2] = out[:, node + 1] + r[:, :, 2] * self.proximal_m[d]
            r = r @ rx[:, col + 2]
            out[:, node + 3] = out[:, node + 2] + r[:, :, 2] * self.intermediate_m[i]
            r = r @ rx[:, col + 3]
            out[:, node + 4] = out[:, node + 3] + r[:, :, 2] * self.distal_m[d]

        if self.side == "left":
            out[..., 0] *= -1.0
        return out[0] if single else out

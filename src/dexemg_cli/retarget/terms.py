"""Objective terms of the per-step QP on Δq, and the contract every term meets.

A term returns its contribution `Objective(H, c)` to the cost ½ΔqᵀHΔq + cᵀΔq at the current
configuration (the `Kinematics` snapshot and q, pinocchio order), or None when it has nothing
to add this step; the solver sums the contributions of its terms. A new term is a new small
class with that one method: the solver never changes.

Units: positions in millimetres inside the QP, so weights read as "mm² of residual" and the
problem stays well scaled for OSQP.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dexemg_cli.retarget.kinematics import Kinematics

MM_PER_M = 1000.0


@dataclass(frozen=True)
class Objective:
    """Cost ½ΔqᵀHΔq + cᵀΔq: H (nv, nv) symmetric positive semi-definite, c (nv,)."""

    H: np.ndarray
    c: np.ndarray


class Term(Protocol):
    """An objective term of the step QP."""

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None: ...


class _Diagonal:
    """Cached weight·I for the damping terms (no allocation per step)."""

    def __init__(self) -> None:
        self._H: np.ndarray | None = None
        self._weight = 0.0

    def eye(self, nv: int, weight: float) -> np.ndarray:
        if self._H is None or self._H.shape[0] != nv or self._weight != weight:
            self._H = weight * np.eye(nv)
            self._weight = weight
        return self._H


class KeypointTerm:
    """Σᵢ wᵢ ‖pᵢ(q) + Jᵢ Δq − tᵢ‖²: robot frames pulled onto (scaled) human keypoints."""

    def __init__(self, kin: Kinematics, frame_names: tuple[str, ...], weights: np.ndarray) -> None:
        self.joints, self.offsets = kin.frame_anchors(frame_names)
        self.weights = np.asarray(weights, float)
        self._w3x2 = 2.0 * np.repeat(self.weights, 3)
        self.targets_m = np.zeros((len(frame_names), 3))
        self.linearised: tuple[np.ndarray, np.ndarray] = (np.zeros((len(frame_names), 3)),
                                                          np.zeros((3 * len(frame_names), kin.nv)))

    def set_targets(self, targets_m: np.ndarray) -> None:
        """Targets (K, 3) in the robot base frame, metres."""
        self.targets_m = targets_m

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective:
        p = kin.points(self.joints, self.offsets)
        jac = kin.point_jacobians(self.joints, p).reshape(-1, kin.nv) * MM_PER_M
        err = (p - self.targets_m).reshape(-1) * MM_PER_M
        self.linearised = (p, jac)
        wj = jac * self._w3x2[:, None]
        return Objective(jac.T @ wj, wj.T @ err)

    def linearisation_error_m(self, kin: Kinematics, dq: np.ndarray) -> float:
        """Largest distance (m) between where the last step's linearisation put the frames
        (p + JΔq) and where they are at `kin` (the step's end pose)."""
        p, jac = self.linearised
        predicted = p + (jac @ dq).reshape(-1, 3) / MM_PER_M
        d = kin.points(self.joints, self.offsets) - predicted
        return float(np.sqrt((d * d).sum(axis=1).max()))

    def residuals_m(self, kin: Kinematics) -> np.ndarray:
        """Per-keypoint distance (K,) at the last `kin.update`."""
        p = kin.points(self.joints, self.offsets)
        return np.linalg.norm(p - self.targets_m, axis=1)


class PreviousFrameTerm:
    """λ ‖q + Δq − q_prev‖²: temporal smoothness, each frame's change from the previous
    solution penalised (and a unique solution along directions the keypoints leave free).

    Why: glove keypoints carry millimetres of noise per frame, a tenth of a radian over a short
    phalanx; fitted exactly, the joints chatter from frame to frame. With λ each frame is a
    weighted compromise between the new fit and the last solution (`[solver]
    previous_frame_weight`; see docs/retargeting.md for the measured trade-off).
    """

    def __init__(self, weight: float) -> None:
        self.weight = weight
        self.q_prev: np.ndarray | None = None
        self._eye = _Diagonal()

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None:
        if self.q_prev is None or self.weight == 0:
            return None
        w2 = 2.0 * self.weight
        d = q - self.q_prev
        d *= w2
        return Objective(self._eye.eye(kin.nv, w2), d)


class StepDampingTerm:
    """μ ‖Δq‖²: Levenberg damping so a step near a singular pose stays short."""

    def __init__(self, weight: float) -> None:
        self.weight = weight
        self._eye = _Diagonal()
        self._zero = np.zeros(0)

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None:
        if self.weight == 0:
            return None
        if self._zero.shape[0] != kin.nv:
            self._zero = np.zeros(kin.nv)
        return Objective(self._eye.eye(kin.nv, 2.0 * self.weight), self._zero)


class FingertipPairTerm:
    """Σₖ wₖ ‖(p_bₖ − p_aₖ) + (J_bₖ − J_aₖ)Δq − v*ₖ‖²: fingertip-pair vectors (DexPilot style).

    Why: keypoints alone reproduce the human fingertip positions, so a human pinch around an
    object becomes a robot pinch whose fingertips stop where the human's were, which on a robot
    with other proportions touches the object and never squeezes it. On a position-controlled
    hand grip force *is* closure beyond contact, so while a human thumb–finger pair is closer
    than `project_m` (hysteresis: released above `escape_m`), the robot pair's target vector
    keeps the human direction but shrinks to `contact_m`: the pair closes through whatever lies
    between the fingertips, and self-collision (the constraint's margin) is what stops it when
    nothing does. Two fingers that are both in contact with the thumb keep at least `spacing_m`
    apart (their human spacing when wider), so a tripod does not fold the fingers onto each
    other. While some pair is in contact (the hand grasps), every other finger whose human tip
    is within `wrap_m` of the thumb's *wraps*: its pair target keeps the human direction and is
    `squeeze_m` shorter than the human distance. Why: in a wrap or five-finger grasp the ring
    and pinky (and a tripod's middle finger) stay beyond `project_m` of the thumb, so without
    it they stop where the glove's fingers stopped, on the object's surface, and press on
    nothing (the sim's glove row dropped soft blocks and rocks with those fingers at 0 N).
    `squeeze_ramp` (off by default) grows each wrapping finger's squeeze with its human pair
    distance, from 0 at `project_m` to `squeeze_m` at `wrap_m`, so that fingers near the
    thumb (a large object's power wrap) are not over-closed while the far fingers of a soft
    block still squeeze; measured in the sim's glove row it loses as many grasps as it wins
    (docs/retargeting.md), so it is an experiment, not a default.
    `squeeze_m` is one value or one per finger (a finger given 0 does not wrap): one scale maps
    every human finger, and a robot finger whose proportions differ from the human's (wave22's
    pinky, its knuckle further from the wrist) needs a larger squeeze to close as far.
    `pinch_squeeze_m` (0, off, by default) bounds the pinch's depth: a pair in contact is sent
    to its human distance (this frame's, also inside the hysteresis band) less
    `pinch_squeeze_m`, never below `contact_m`, instead of to `contact_m`: a pinch then squeezes
    a set depth beyond the human's fingertips, as a wrapping finger does, rather than closing
    through the object until the fingers meet. Why: a thumb that cannot reach forward leaves
    the closure to the finger, which then drags the object and meets it off its centre.
    Wrapping fingers count as in contact for the spacing pairs. Outside contact the pair
    vectors equal the keypoints' differences, which the keypoint term already fits;
    `track_weight` > 0 adds them anyway.

    Pairs are rows of the keypoint targets (the same scaled human keypoints), given as
    (thumb row, finger rows); the state is per stream: `reset()` releases every pair.
    """

    def __init__(self, kin: Kinematics, frame_names: tuple[str, ...], thumb: int,
                 fingers: tuple[int, ...], *, project_m: float, escape_m: float,
                 contact_m: float, weight: float, spacing_m: float, spacing_weight: float,
                 finger_pairs: bool, track_weight: float = 0.0, wrap_m: float = 0.0,
                 squeeze_m: float | Sequence[float] = 0.0, squeeze_ramp: bool = False,
                 pinch_squeeze_m: float = 0.0) -> None:
        rows = (thumb, *fingers)
        self.joints, self.offsets = kin.frame_anchors([frame_names[r] for r in rows])
        self.rows = np.array(rows)
        self.project_m, self.escape_m, self.contact_m = project_m, escape_m, contact_m
        self._project2, self._escape2 = project_m**2, escape_m**2
        # per finger; a finger whose squeeze is 0 does not wrap
        self.squeeze_m = np.broadcast_to(np.asarray(squeeze_m, float), (len(fingers),)).copy()
        self.wrap_m = wrap_m
        self._squeezes = self.squeeze_m > 0
        self._wrap2 = wrap_m**2 if self._squeezes.any() else 0.0
        # finger rows as a slice when contiguous (the usual layout): a view, not a gather
        f = np.asarray(fingers)
        contiguous = len(f) > 0 and np.array_equal(f, np.arange(f[0], f[0] + len(f)))
        self._fingers = slice(int(f[0]), int(f[0]) + len(f)) if contiguous else f
        self.weight, self.track_weight = weight, track_weight
        self.spacing_m, self.spacing_weight = spacing_m, spacing_weight
        nf = len(fingers)
        # pair k joins point a[k] to point b[k] (0 = thumb, 1.. = fingers)
        thumb_pairs = [(0, 1 + i) for i in range(nf)]
        finger_pairs_ab = ([(1 + i, 1 + j) for i in range(nf) for j in range(i + 1, nf)]
                           if finger_pairs else [])
        ab = np.array(thumb_pairs + finger_pairs_ab, dtype=np.int64).reshape(-1, 2)
        self.a, self.b = ab[:, 0], ab[:, 1]
        self.n_thumb = nf
        self.in_contact = np.zeros(nf, bool)  # per thumb–finger pair, carried between frames
        self.wrapping = np.zeros(nf, bool)  # fingers closing around the grasp (this frame)
        self._target_v = np.zeros((len(ab), 3))
        self._w = np.zeros(len(ab))
        self._none = np.zeros(0, np.int64)
        self._active = self._none
        self.squeeze_ramp = squeeze_ramp
        self.pinch_squeeze_m = pinch_squeeze_m

    def reset(self) -> None:
        """A new stream: every pair released."""
        self.in_contact = np.zeros(self.n_thumb, bool)
        self.wrapping = np.zeros(self.n_thumb, bool)
        self._active = self._none

    @property
    def pair_count(self) -> int:
        return len(self.a)

    def _thumb_d2(self, targets_m: np.ndarray) -> np.ndarray:
        """(fingers,) squared thumb-to-fingertip distances of keypoint targets (K, 3)."""
        vt = targets_m[self._fingers] - targets_m[self.rows[0]]
        return np.einsum("ij,ij->i", vt, vt)

    def thumb_distances_m(self, targets_m: np.ndarray) -> np.ndarray:
        """(fingers,) thumb-to-fingertip distances of a frame's keypoint targets (K, 3), in
        finger order: what the contact and wrap thresholds compare."""
        return np.sqrt(self._thumb_d2(targets_m))

    def set_targets(self, targets_m: np.ndarray) -> None:
        """The frame's keypoint targets (K, 3), robot frame, metres: updates the contact state
        (once per frame) and each pair's target vector."""
        nt = self.n_thumb
        d2 = self._thumb_d2(targets_m)
        # enter below project, stay up to escape; NaN compares False: a missing keypoint
        # releases its pair
        contact = d2 < self._project2
        contact |= self.in_contact & (d2 <= self._escape2)
        self.in_contact = contact
        # a grasping hand (some pair in contact) wraps the other fingers within wrap_m of the
        # thumb: each closes squeeze_m beyond the human's
        self.wrapping = (~contact & (d2 < self._wrap2) & self._squeezes if contact.any()
                         else contact)
        if self.track_weight == 0 and not contact.any():
            self._active = self._none  # the common frame: nothing to add, nothing more to do
            return
        pts = targets_m[self.rows]
        v = pts[self.b] - pts[self.a]  # human pair vectors, scaled like the keypoints
        d = np.sqrt(np.einsum("ij,ij->i", v, v))
        unit = v / np.maximum(d, 1e-9)[:, None]
        w = np.full(len(d), self.track_weight)
        target = v
        c = np.flatnonzero(self.in_contact)
        w[c] = self.weight
        if self.pinch_squeeze_m > 0:  # a bounded depth beyond the human's, not to contact_m
            target[c] = np.maximum(d[c] - self.pinch_squeeze_m, self.contact_m)[:, None] * unit[c]
        else:
            target[c] = self.contact_m * unit[c]
        r = np.flatnonzero(self.wrapping)
        w[r] = self.weight
        squeeze = self.squeeze_m[r]
        if self.squeeze_ramp:  # 0 at project_m, the full squeeze at wrap_m (and beyond)
            ramp = (d[r] - self.project_m) / max(self.wrap_m - self.project_m, 1e-9)
            squeeze = squeeze * np.clip(ramp, 0.0, 1.0)
        target[r] = np.maximum(d[r] - squeeze, self.contact_m)[:, None] * unit[r]
        if len(d) > nt:
            member = self.in_contact | self.wrapping
            both = member[self.a[nt:] - 1] & member[self.b[nt:] - 1]
            ff = np.flatnonzero(both) + nt
            w[ff] = self.spacing_weight
            target[ff] = np.maximum(d[ff], self.spacing_m)[:, None] * unit[ff]
        self._w = w
        self._target_v = target
        self._active = np.flatnonzero((w > 0) & np.isfinite(d))

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective | None:
        act = self._active
        if len(act) == 0:
            return None
        p = kin.points(self.joints, self.offsets)
        jac = kin.point_jacobians(self.joints, p)
        a, b = self.a[act], self.b[act]
        jv = (jac[b] - jac[a]).reshape(-1, kin.nv) * MM_PER_M
        err = ((p[b] - p[a]) - self._target_v[act]).reshape(-1) * MM_PER_M
        wj = jv * (2.0 * np.repeat(self._w[act], 3))[:, None]
        return Objective(jv.T @ wj, wj.T @ err)

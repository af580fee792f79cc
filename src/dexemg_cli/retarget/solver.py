"""Keypoint retargeting as successive differential-IK QPs.

Per frame, from the previous solution: a few Gauss-Newton steps, each one QP on x = [Δq, s]:

    min  Σᵢ wᵢ‖pᵢ + JᵢΔq − s·hᵢ‖² + Σₖ ωₖ‖vₖ + J_vₖΔq − v*ₖ‖² + λ‖q + Δq − q_prev‖²
         + μ‖Δq‖² + ρ‖s‖²
    s.t. joint limits, |q + Δq − q_prev| ≤ v_max·dt, |Δq| ≤ trust region,
         dₖ + nₖᵀ(J_b − J_a)Δq + sₖ ≥ d_min  for the close collision pairs,  s ≥ 0.

(vₖ: the fingertip-pair vectors of `[grasp]`, whose targets close a human pinch into a robot
pinch that squeezes; λ: temporal smoothness.)

The solver composes: each objective term (`terms.Term`) returns its (H, c), each constraint
(`constraints.Constraint`) its box or rows, and the sums go to one QP back-end (`qp`): by default
OSQP, assembled once per row capacity and updated warm per step; any other solver qpsolvers has
installed on request. Extra terms and constraints written against those two contracts plug in
through `Retargeter(terms=..., constraints=...)`.

Each step is first solved without collision rows; when the exact coal check of its end pose
finds shapes closer than the margin, it is re-solved with one row per pair near the start pose
(the same optimum whenever no clearance binds, at a fraction of the cost). After the steps, the
exact check over every checked pair: a frame still in collision is repaired (more steps from the
last collision-free pose, every pair within reach constrained, doubled margin; then, if needed,
a least-motion push-out linearised at the penetrating pose, or the furthest collision-free
fraction of the way from the last safe pose) or held at that pose, and flagged. A step QP the
back-end cannot solve (infeasible, iteration limit, non-finite data) holds the frame at the
last safe pose too, flagged `qp_failed` with the solver's status (a repair's failed QP first
tries that partial step).
An emitted pose is never in collision.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import Robot, load_robot
from dexemg_cli.hands.skeletons import get_skeleton
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.config import RetargetConfig
from dexemg_cli.retarget.constraints import (
    CollisionConstraint,
    Constraint,
    JointLimits,
    TrustRegion,
    VelocityBound,
)
from dexemg_cli.retarget.coupling import CoupledBackend, free_size
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import QPBackend, make_backend
from dexemg_cli.retarget.step import StepProblem, assemble, solve_step
from dexemg_cli.retarget.terms import (
    FingertipPairTerm,
    KeypointTerm,
    Objective,
    PreviousFrameTerm,
    StepDampingTerm,
    Term,
)
from dexemg_cli.rotations import rpy_to_matrix

_REPAIR_ACTIVATION_M = 0.015
_RELEASE_M = 0.003  # leave the sticky working set once every pair clears margin + this
# A repair constrains this many times the configured pairs: in a fist or with crossed fingers
# more pairs than max_pairs lie within reach, and one left out is the one that collides.
_REPAIR_PAIRS = 3
# A repair that still ends in collision falls back to the furthest of these fractions of its
# step from the last collision-free pose that clears the exact check (a partial step, not a hold).
_BACKTRACK = (0.5, 0.25, 0.125)
_PUSH_OUT_STEPS = 3
# A frame ends on one long step only with every pair at least this fraction of the margin apart
_STOP_CLEARANCE = 0.5


@dataclass(frozen=True)
class FrameResult:
    """One retargeted frame.

    q_rad: (n,) in `Retargeter.joint_names` order. residual_m: mean keypoint distance.
    in_collision: the pose the QP steps reached was in collision (it was then repaired or held;
        the emitted `q_rad` never is).
    held: the emitted pose is the last safe one (collision, missing keypoints or a failed QP).
    qp_failed: a step QP had no solution (`qp_status` says why); the frame is held.
    """

    q_rad: np.ndarray
    residual_m: float
    in_collision: bool
    held: bool
    repaired: bool
    missing: bool
    iterations: int
    min_distance_m: float
    qp_failed: bool = False
    qp_status: str = "solved"


class _LeastMotion:
    """‖Δq‖² (H = I, c = 0): the push-out's objective, the smallest step that clears."""

    def __init__(self, nv: int) -> None:
        self._objective = Objective(np.eye(nv), np.zeros(nv))

    def qp_objective(self, kin: Kinematics, q: np.ndarray) -> Objective:
        return self._objective


def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """np.clip for finite arrays in the hot loop, at a third of its call overhead."""
    return np.minimum(np.maximum(x, lo), hi)


def _pair_term(config: RetargetConfig, kin: Kinematics, frames: tuple[str, ...]
               ) -> FingertipPairTerm | None:
    """The fingertip-pair term of `[grasp]`, on the keypoint rows it names (None when off)."""
    rows = config.grasp_rows()
    if rows is None:
        return None
    g = config.grasp
    return FingertipPairTerm(kin, frames, rows[0], rows[1], project_m=g.project_dist_m,
                             escape_m=g.escape_dist_m, contact_m=g.contact_m, weight=g.weight,
                             spacing_m=g.spacing_m, spacing_weight=g.spacing_weight,
                             finger_pairs=g.finger_pairs, track_weight=g.track_weight,
                             wrap_m=g.wrap_dist_m, squeeze_m=config.wrap_squeezes_m(rows[1]),
                             squeeze_ramp=g.wrap_squeeze_ramp,
                             pinch_squeeze_m=g.pinch_squeeze_m)


class Retargeter:
    """Human keypoints → robot joint angles, one frame at a time, warm started.

    `step(keypoints_m, valid, dt_s)` takes a whole skeleton frame (Nskel, 3) in the wrist frame;
    `solve_targets(targets_m, dt_s)` takes robot-frame targets (K, 3) already scaled.
    `terms` and `constraints` are added to the configured ones (keypoints, damping; joint
    limits, velocity, trust region, self-collision); `qp_solver` overrides the config's: a
    back-end name, or any object meeting `qp.QPBackend`.
    """

    def __init__(self, config: RetargetConfig, side: str = "right", robot: Robot | None = None,
                 use_cache: bool = True, terms: Sequence[Term] = (),
                 constraints: Sequence[Constraint] = (),
                 qp_solver: str | QPBackend | None = None) -> None:
        self.config = config
        self.side = side
        self.robot = robot or load_robot(
            config.robot, side, config.package_dirs, config.joint_order or None
        )
        self.joint_names = self.robot.joint_names
        self.skeleton = get_skeleton(config.skeleton)
        frames = config.robot_frames(side)
        for f in frames:
            self.robot.frame_id(f)  # unknown frames → DexemgError listing valid ones
        n_kp = len(self.skeleton)
        self._mix = np.zeros((len(frames), n_kp))  # targets = mix @ keypoints (means of lists)
        for i, pair in enumerate(config.pairs):
            idx = self.skeleton.indices(pair.human)
            self._mix[i, idx] = 1.0 / len(idx)
        self._needed = np.flatnonzero(self._mix.any(axis=0))
        self.frames = frames
        self.kin = Kinematics(self.robot)
        model = self.robot.model
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        sc = config.solver
        self.keypoints = KeypointTerm(self.kin, frames, np.array([p.weight for p in config.pairs]))
        self.previous = PreviousFrameTerm(sc.previous_frame_weight)
        self.terms: list[Term] = [self.keypoints, self.previous,
                                  StepDampingTerm(sc.step_damping), *terms]
        self.grasp = _pair_term(config, self.kin, frames)
        if self.grasp is not None:
            self.terms.append(self.grasp)
        self.limits = JointLimits(self.lower, self.upper)
        self.velocity = VelocityBound(sc.max_velocity_rad_s)
        self.trust = TrustRegion(sc.max_step_rad)
        self.constraints: list[Constraint] = [self.limits, self.velocity, self.trust,
                                              *constraints]
        cc = config.collision
        checks = cc.enabled and len(self.robot.collision_model.geometryObjects) > 1
        m = cc.max_pairs if checks else 0
        n = model.nv
        # Before the collision model (~0.5 s to sample uncached): a wrong solver name fails at once.
        # A few QP sizes, each built once: most frames need 0-4 collision rows, and the KKT
        # refactorisation cost grows with every row kept in the structure.
        self.qp: QPBackend = (
            make_backend(qp_solver or sc.qp_solver, free_size(self.robot),
                         (0, min(4, m), m, _REPAIR_PAIRS * m), sc.osqp_eps, sc.osqp_max_iter)
            if qp_solver is None or isinstance(qp_solver, str) else qp_solver
        )
        if self.robot.couplings:  # mimic joints: the QP solves in the free joints only
            self.qp = CoupledBackend(self.qp, self.robot)
        self.collision: CollisionModel | None = None
        self.collision_rows: CollisionConstraint | None = None
        if checks:
            self.collision = CollisionModel(self.robot, cc.samples, cc.keep_within_m,
                                            use_cache=use_cache)
            self.collision_rows = CollisionConstraint(self.collision, cc.margin_m,
                                                      cc.activation_m, cc.max_pairs)
        self._H = np.zeros((n, n))
        self._c = np.zeros(n)
        # The step problems, built once (they share the term and constraint lists)
        self._problem = StepProblem(self.terms, self.constraints)
        self._least_motion = StepProblem((_LeastMotion(n),), self.constraints)
        self.scale = config.scale.value
        self._base_R = rpy_to_matrix(*config.wrist_in_base_rpy)
        self._base_t = np.asarray(config.wrist_in_base_xyz_m, float)
        self._q0 = self.robot.to_pin(self.robot.neutral())
        if self.collision is not None and self._distance(self._q0) < 0:
            closest = self.collision.exact_min_distance(self.kin)[1]
            raise DexemgError(
                f"robot {self.robot.name!r} is in self-collision at its neutral pose "
                f"({' / '.join(closest or ())}); fix the collision shapes, disable [collision], "
                "or import the hand (`dexemg hand import`) to allow pairs that touch by design"
            )
        self.reset()

    # ---- state -----------------------------------------------------------------------------
    def reset(self, q0_rad: np.ndarray | None = None) -> None:
        """Forget the previous frame; start the next solve from `q0_rad` (default neutral)."""
        q = self._q0.copy() if q0_rad is None else self.robot.to_pin(self.robot.couple(q0_rad))
        self._q_prev: np.ndarray | None = None
        self._q_start = np.clip(q, self.lower, self.upper)
        self._q_safe = self._q0.copy()
        if q0_rad is not None and (self.collision is None or self._distance(self._q_start) >= 0):
            self._q_safe = self._q_start.copy()
        self._smoothed: np.ndarray | None = None
        self._in_contact = False
        if self.grasp is not None:
            self.grasp.reset()
        if self.collision is not None:
            self.collision.reset()
        self.qp.reset()  # a warm-started back-end forgets its start

    # ---- scale -----------------------------------------------------------------------------
    def calibrate_scale(self, keypoints_m: np.ndarray, valid: np.ndarray | None = None) -> float:
        """Set and return the human → robot scale from the configured chains (median over frames).

        keypoints_m: (n, Nskel, 3); valid: (n, Nskel). Fixed-scale configs return their value.
        """
        sc = self.config.scale
        if sc.mode == "fixed":
            self.scale = sc.value
            return self.scale
        hidx = self.skeleton.indices(sc.human_chain)
        robot_chain = [f.format(side=self.side) for f in sc.robot_chain]
        pr = self.robot.frame_positions(self.robot.neutral(), robot_chain)
        robot_len = float(np.linalg.norm(np.diff(pr, axis=0), axis=1).sum())
        kp = np.asarray(keypoints_m, float)[:, hidx]
        ok = np.all(np.isfinite(kp), axis=(1, 2))
        if valid is not None:
            ok &= np.asarray(valid, bool)[:, hidx].all(axis=1)
        if not ok.any():
            raise DexemgError("cannot calibrate the scale: no frame has every chain keypoint valid")
        human_len = np.linalg.norm(np.diff(kp[ok], axis=1), axis=2).sum(axis=1)
        self.scale = robot_len / float(np.median(human_len))
        return self.scale

    # ---- solving ---------------------------------------------------------------------------
    def targets_from_keypoints(self, keypoints_m: np.ndarray) -> np.ndarray:
        """Robot-frame targets (K, 3) of a skeleton frame (Nskel, 3)."""
        return (self.scale * (self._mix @ keypoints_m)) @ self._base_R.T + self._base_t

    def step(self, keypoints_m: np.ndarray, valid: np.ndarray | None = None,
             dt_s: float | None = None) -> FrameResult:
        """Retarget one skeleton frame; missing or non-finite keypoints hold the last pose."""
        kp = np.asarray(keypoints_m, float)
        ok = bool(np.all(np.isfinite(kp[self._needed])))
        if valid is not None:
            ok &= bool(np.all(np.asarray(valid, bool)[self._needed]))
        if not ok:
            return self._hold(missing=True)
        targets = self.targets_from_keypoints(kp)
        alpha = self.config.smoothing_alpha
        if alpha < 1.0 and self._smoothed is not None:
            targets = alpha * targets + (1.0 - alpha) * self._smoothed
        self._smoothed = targets
        return self.solve_targets(targets, dt_s)

    def _hold(self, missing: bool) -> FrameResult:
        q = self._q_prev if self._q_prev is not None else self._q_safe
        return FrameResult(self.robot.from_pin(q), float("nan"), False, True, False, missing, 0,
                           float("nan"))

    def solve_targets(self, targets_m: np.ndarray, dt_s: float | None = None) -> FrameResult:
        """Retarget robot-frame targets (K, 3), metres."""
        sc = self.config.solver
        first = self._q_prev is None
        self.keypoints.set_targets(np.asarray(targets_m, float))
        if self.grasp is not None:
            self.grasp.set_targets(self.keypoints.targets_m)
        self.previous.q_prev = self._q_prev
        self.velocity.q_prev = self._q_prev
        self.velocity.dt_s = dt_s if (dt_s is not None and dt_s > 0) else None
        q0 = self._q_start if self._q_prev is None else self._q_prev  # None: the first frame
        iterations = sc.first_frame_iterations if first else sc.max_iterations
        q, used, status = self._iterate(q0, iterations, self.config.collision.margin_m, 1.0)
        collided = repaired = held = False
        if status is None and self.collision is not None:
            dmin = self._distance(q)
            if dmin < 0:
                collided = True
                cc = self.config.collision
                # Repair from the last collision-free pose with every pair within reach of the
                # frame's motion constrained: a linearisation taken outside contact holds up.
                q_hit = q
                q, extra, status = self._iterate(self._q_safe, sc.repair_iterations,
                                                 2 * cc.margin_m, 100.0, widen=True)
                used += extra
                if status is not None:
                    # The repair's QP failed (many rows at once can exhaust OSQP's iterations):
                    # a partial step toward the frame's pose that clears the exact check
                    # still beats a hold.
                    q, dmin = self._backtrack(self._q_safe, q_hit)
                    if dmin >= 0:
                        status = None
                        repaired = True
                else:
                    dmin = self._distance(q)
                    if dmin < 0:
                        q, dmin = self._push_out(q, 2 * cc.margin_m)
                    if dmin < 0:
                        q, dmin = self._backtrack(self._q_safe, q)
                    repaired = dmin >= 0
                    held = not repaired
        else:
            dmin = float("inf")
        if status is not None or held:
            # No trustworthy pose this frame (a failed QP, or a collision the repair could not
            # clear): hold the last collision-free one.
            q, held, repaired = self._q_safe.copy(), True, False
            dmin = self._distance(q) if self.collision is not None else float("inf")
        self._q_prev = q
        if not held:
            self._q_safe = q
        if self.collision is None or held:
            self.kin.update(q)  # otherwise _distance(q) left kin at q
        residual = float(np.mean(self.keypoints.residuals_m(self.kin)))
        return FrameResult(self.robot.from_pin(q), residual, collided, held, repaired, False, used,
                           float(dmin), status is not None, status or "solved")

    def _push_out(self, q: np.ndarray, margin_m: float) -> tuple[np.ndarray, float]:
        """Up to `_PUSH_OUT_STEPS` QPs that move q the least (‖Δq‖²) to clear the margin on
        every pair within reach, linearised at the penetrating pose itself (coal's EPA
        witnesses), under the same joint, velocity and trust bounds; the pose and its exact
        distance."""
        rows = self.collision_rows
        assert rows is not None
        cc = self.config.collision
        rows.margin_m = margin_m
        rows.activation_m = max(2.0 * cc.activation_m, _REPAIR_ACTIVATION_M)
        rows.capacity = cc.max_pairs * _REPAIR_PAIRS
        slack_w = cc.slack_weight * 100.0
        d = self._distance(q)
        for _ in range(_PUSH_OUT_STEPS):
            step = assemble(self._least_motion, self.kin, q)
            soft = rows.qp_constraint(self.kin, q)
            if soft is None:
                break
            sol, dq = solve_step(step, self.qp, soft, slack_w)
            if not sol.ok:
                break
            q = _clip(q + dq, self.lower, self.upper)
            d = self._distance(q)
            if d >= 0:
                break
        return q, d

    def _backtrack(self, q_safe: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, float]:
        """The furthest `_BACKTRACK` fraction of the way from q_safe to q that is collision-free
        (exact check), with its distance; (q, its negative distance) when none is."""
        for alpha in _BACKTRACK:
            qa = q_safe + alpha * (q - q_safe)
            d = self._distance(qa)
            if d >= 0:
                return qa, d
        return q, self._distance(q)

    def _iterate(self, q: np.ndarray, iterations: int, margin_m: float, slack_scale: float,
                 widen: bool = False) -> tuple[np.ndarray, int, str | None]:
        """Gauss-Newton steps from q: the new q, the number of QP solves, and the back-end's
        status if a step QP failed (the steps stop there), else None."""
        sc = self.config.solver
        rows = self.collision_rows
        if rows is not None:
            rows.margin_m = margin_m
            act = self.config.collision.activation_m
            rows.activation_m = max(2.0 * act, _REPAIR_ACTIVATION_M) if widen else act
            rows.capacity = self.config.collision.max_pairs * (_REPAIR_PAIRS if widen else 1)
        slack_w = self.config.collision.slack_weight * slack_scale
        q = q.copy()
        done = 0
        for _ in range(iterations):
            self.kin.update(q)
            step = assemble(self._problem, self.kin, q, self._H, self._c)
            if rows is not None and self._in_contact:
                # Sticky working set: while shapes stay within reach of each other, a step
                # without rows would only be thrown away.
                if rows.collision.exact_min_distance(self.kin)[0] > margin_m + _RELEASE_M:
                    self._in_contact = False
            if rows is not None and (widen or self._in_contact):
                sol, dq = solve_step(step, self.qp, rows.qp_constraint(self.kin, q), slack_w)
            else:
                # Lazy constraints: take the step without collision rows and keep it when its
                # end pose clears the margin (exact check). Only a step that would bring shapes
                # too close is re-solved with rows linearised at its start: the same optimum
                # whenever no clearance constraint binds, at a fraction of the cost.
                sol, dq = solve_step(step, self.qp, None, slack_w)
                if sol.ok and rows is not None and self.collision is not None:
                    self.kin.update(_clip(q + dq, self.lower, self.upper))
                    if self.collision.exact_min_distance(self.kin)[0] < margin_m:
                        self.kin.update(q)
                        sol, dq = solve_step(step, self.qp, rows.qp_constraint(self.kin, q),
                                             slack_w)
                        self._in_contact = True
            if not sol.ok:
                return np.clip(q, self.lower, self.upper), done + 1, sol.status
            q = q + dq
            done += 1
            if np.max(np.abs(dq)) < sc.tolerance_rad or self._converged(q, dq, margin_m):
                break
        return np.clip(q, self.lower, self.upper), done, None

    def _converged(self, q: np.ndarray, dq: np.ndarray, margin_m: float) -> bool:
        """Whether a further step from q (just reached by dq) would stay under the tolerances.

        Why: it would correct three things only. The step damping μ held dq short of the
        linearised optimum; with the previous-frame weight λ making the Hessian ⪰ 2λI, the
        shortfall is at most μ/(μ+λ)·‖dq‖₂ (the bound compared with `tolerance_rad`). The
        keypoints' linearisation error, which the next step can move the frames by about as
        much (compared with `linearisation_tolerance_m`). And the clearance rows'
        linearisation error: shapes closer than half the margin at q (the exact check, which
        the frame needs at q anyway) get rows linearised there by another step. Without that
        check, one-step frames ended in collision and went to the costly repair 30 % more
        often on the vendor-like glove session, and 33 of its frames were held. With λ = 1000
        and μ = 200 one step a frame usually meets all three; a weakly smoothed config (small
        λ) keeps iterating.
        """
        sc = self.config.solver
        if sc.linearisation_tolerance_m <= 0:
            return False
        lam = sc.previous_frame_weight if self._q_prev is not None else 0.0
        mu = sc.step_damping
        if mu > 0 and mu / (mu + lam) * float(np.sqrt(dq @ dq)) >= sc.tolerance_rad:
            return False
        self.kin.update(q)  # the next step, or the exact check, starts here anyway
        if self.keypoints.linearisation_error_m(self.kin, dq) >= sc.linearisation_tolerance_m:
            return False
        return (self.collision is None
                or self.collision.exact_min_distance(self.kin)[0] >= _STOP_CLEARANCE * margin_m)

    def _distance(self, q: np.ndarray) -> float:
        """Exact minimum distance over every checked pair (inf when all clear 0 by the bound)."""
        assert self.collision is not None
        self.kin.update(q)
        d, _ = self.collision.exact_min_distance(self.kin)
        return d

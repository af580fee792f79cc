"""Keypoint retargeting as successive differential-IK QPs solved with OSQP.

Per frame, from the previous solution: a few Gauss-Newton steps, each one QP on x = [Δq, s]:

    min  Σᵢ wᵢ‖pᵢ + JᵢΔq − s·hᵢ‖² + λ‖q + Δq − q_prev‖² + μ‖Δq‖² + ρ‖s‖²
    s.t. joint limits, |q + Δq − q_prev| ≤ v_max·dt, |Δq| ≤ trust region,
         dₖ + nₖᵀ(J_b − J_a)Δq + sₖ ≥ d_min  for the close collision pairs,  s ≥ 0.

Each step is first solved without collision rows; when the exact coal check of its end pose
finds shapes closer than the margin, it is re-solved with one row per pair near the start pose
(the same optimum whenever no clearance binds, at a fraction of the cost). The sparse structures
(dense Δq Hessian block, 0 / 4 / max_pairs collision rows) are built once; each step only
updates their values and re-solves warm. After the steps, the exact check over every checked
pair: a frame still in collision is repaired (more steps from the last collision-free pose,
every pair within reach constrained, doubled margin) or held at that pose, and flagged. An
emitted pose is never in collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import Robot, load_robot
from dexemg_cli.hands.skeletons import get_skeleton
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.config import RetargetConfig
from dexemg_cli.retarget.constraints import (
    CollisionConstraint,
    JointLimits,
    TrustRegion,
    VelocityBound,
)
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.terms import KeypointTerm, PreviousFrameTerm, StepDampingTerm

_REPAIR_ACTIVATION_M = 0.015
_RELEASE_M = 0.003  # leave the sticky working set once every pair clears margin + this
_INF = 1e30  # OSQP's own infinity; bounds beyond it are "no bound"


@dataclass(frozen=True)
class FrameResult:
    """One retargeted frame.

    q_rad: (n,) in `Retargeter.joint_names` order. residual_m: mean keypoint distance.
    in_collision: the pose the QP steps reached was in collision (it was then repaired or held;
        the emitted `q_rad` never is).
    held: the emitted pose is the last safe one (collision or missing keypoints).
    """

    q_rad: np.ndarray
    residual_m: float
    in_collision: bool
    held: bool
    repaired: bool
    missing: bool
    iterations: int
    min_distance_m: float


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, spi, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                               np.cos(yaw), np.sin(yaw))
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, spi], [0.0, 1.0, 0.0], [-spi, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


class _QP:
    """OSQP problem with a fixed sparsity pattern: n joint steps and m collision slacks."""

    def __init__(self, n: int, m: int, eps: float, scaling: int = 2) -> None:
        self.n, self.m = n, m
        nx = n + m
        # P: full upper triangle of the Δq block, diagonal for the slacks (CSC, column order).
        rows, cols = [], []
        for j in range(n):
            rows += list(range(j + 1))
            cols += [j] * (j + 1)
        for c in range(m):
            rows.append(n + c)
            cols.append(n + c)
        self.p_rows = np.array(rows[: n * (n + 1) // 2])
        self.p_cols = np.array(cols[: n * (n + 1) // 2])
        P = sp.csc_matrix((np.ones(len(rows)), (rows, cols)), shape=(nx, nx))
        # A: identity on Δq (box), identity on slacks (s ≥ 0), then m rows [a_k, e_k].
        a_rows, a_cols = [], []
        for j in range(n):
            a_rows += [j] + [n + m + c for c in range(m)]
            a_cols += [j] * (1 + m)
        for c in range(m):
            a_rows += [n + c, n + m + c]
            a_cols += [n + c, n + c]
        A = sp.csc_matrix((np.ones(len(a_rows)), (a_rows, a_cols)), shape=(n + 2 * m, nx))
        self.Ax = np.ones(A.nnz)
        self._Ax_block = self.Ax[: n * (1 + m)].reshape(n, 1 + m)  # view: [1, a_0j … a_mj]
        self.l = np.zeros(n + 2 * m)
        self.u = np.zeros(n + 2 * m)
        self.qv = np.zeros(nx)
        self.solver = osqp.OSQP()
        # Two Ruiz passes: the QP is already in balanced units (mm, rad), and each pass is paid
        # again at every matrix update (10 passes cost ~3x the solve itself).
        self.solver.setup(
            P, self.qv, A, -np.ones(n + 2 * m), np.ones(n + 2 * m),
            verbose=False, eps_abs=eps, eps_rel=eps, polishing=False, warm_starting=True,
            max_iter=400, check_termination=5, adaptive_rho=True, scaling=scaling,
        )
        self.Px = np.ones(P.nnz)
        # The wrapper's update()/solve() re-validate and build a result namespace on every
        # call (~25 µs of a ~60 µs solve); use the extension object directly when it exists.
        self._raw = getattr(self.solver, "_solver", None)
        self.iterations = 0

    def solve(self, H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray,
              A_c: np.ndarray, lb_c: np.ndarray, n_rows: int, slack_weight: float) -> np.ndarray:
        n, m = self.n, self.m
        self.Px[: len(self.p_rows)] = 2.0 * H[self.p_rows, self.p_cols]
        self.Px[len(self.p_rows):] = 2.0 * slack_weight

        self.qv[:n] = 2.0 * g
        # Quadratic slack penalty only: a linear term makes ADMM converge ~10x slower here.
        self.qv[n:] = 0.0
        self.l[:n], self.u[:n] = lo, hi
        if m:
            self._Ax_block[:, 1:] = A_c.T
            self.l[n : n + m] = 0.0
            self.u[n : n + m] = _INF
            # unused rows have no bound, so their slack sits at zero by its own cost
            self.l[n + m :] = lb_c
            self.u[n + m :] = _INF
        np.clip(self.l, -_INF, _INF, out=self.l)
        raw = self._raw
        if raw is not None:
            raw.update_data_vec(q=self.qv, l=self.l, u=self.u)
            raw.update_data_mat(P_x=self.Px, P_i=None, A_x=self.Ax, A_i=None)
            raw.solve()
            x = raw.solution.x
            self.iterations = raw.info.iter
        else:
            self.solver.update(q=self.qv, l=self.l, u=self.u, Px=self.Px, Ax=self.Ax)
            res = self.solver.solve(raise_error=False)
            x = res.x
            self.iterations = res.info.iter
        if x is None or not np.all(np.isfinite(x[:n])):
            return np.zeros(n)
        return np.array(x[:n])


class Retargeter:
    """Human keypoints → robot joint angles, one frame at a time, warm started.

    `step(keypoints_m, valid, dt_s)` takes a whole skeleton frame (Nskel, 3) in the wrist frame;
    `solve_targets(targets_m, dt_s)` takes robot-frame targets (K, 3) already scaled.
    """

    def __init__(self, config: RetargetConfig, side: str = "right", robot: Robot | None = None,
                 use_cache: bool = True) -> None:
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
        self.objective = [self.keypoints, self.previous, StepDampingTerm(sc.step_damping)]
        self.limits = JointLimits(self.lower, self.upper)
        self.velocity = VelocityBound(sc.max_velocity_rad_s)
        self.trust = TrustRegion(sc.max_step_rad)
        cc = config.collision
        self.collision: CollisionModel | None = None
        self.collision_rows: CollisionConstraint | None = None
        if cc.enabled and len(self.robot.collision_model.geometryObjects) > 1:
            self.collision = CollisionModel(self.robot, cc.samples, cc.keep_within_m,
                                            use_cache=use_cache)
            self.collision_rows = CollisionConstraint(self.collision, cc.margin_m,
                                                      cc.activation_m, cc.max_pairs)
        m = cc.max_pairs if self.collision_rows is not None else 0
        n = model.nv
        # A few QP sizes, each built once: most frames need 0-4 collision rows, and the KKT
        # refactorisation cost grows with every row kept in the structure.
        self._qps = {cap: _QP(n, cap, sc.osqp_eps) for cap in sorted({0, min(4, m), m})}
        self._H = np.zeros((n, n))
        self._g = np.zeros(n)
        self._A0 = np.zeros((0, n))
        self._lb0 = np.zeros(0)
        self.scale = config.scale.value
        r, p, y = config.wrist_in_base_rpy
        self._base_R = _rpy_matrix(r, p, y)
        self._base_t = np.asarray(config.wrist_in_base_xyz_m, float)
        self._q0 = self.robot.to_pin(self.robot.neutral())
        if self.collision is not None and self._distance(self._q0) < 0:
            pair = self.collision.exact_min_distance(self.kin)[1]
            raise DexemgError(
                f"robot {self.robot.name!r} is in self-collision at its neutral pose "
                f"({' / '.join(pair or ())}); fix the collision shapes, disable [collision], "
                "or import the hand (`dexemg hand import`) to allow pairs that touch by design"
            )
        self.reset()

    # ---- state -----------------------------------------------------------------------------
    def reset(self, q0_rad: np.ndarray | None = None) -> None:
        """Forget the previous frame; start the next solve from `q0_rad` (default neutral)."""
        q = self._q0.copy() if q0_rad is None else self.robot.to_pin(np.asarray(q0_rad, float))
        self._q_prev: np.ndarray | None = None
        self._q_start = np.clip(q, self.lower, self.upper)
        self._q_safe = self._q0.copy()
        if q0_rad is not None and (self.collision is None or self._distance(self._q_start) >= 0):
            self._q_safe = self._q_start.copy()
        self._smoothed: np.ndarray | None = None
        self._in_contact = False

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
        self.previous.q_prev = self._q_prev
        self.velocity.q_prev = self._q_prev
        self.velocity.dt_s = dt_s if (dt_s is not None and dt_s > 0) else None
        q0 = self._q_start if first else self._q_prev
        iterations = sc.first_frame_iterations if first else sc.max_iterations
        q, used = self._iterate(q0, iterations, self.config.collision.margin_m, 1.0)
        collided = repaired = held = False
        dmin = self._distance(q) if self.collision is not None else float("inf")
        if dmin < 0:
            collided = True
            cc = self.config.collision
            # Repair from the last collision-free pose with every pair within reach of the
            # frame's motion constrained: a linearisation taken outside contact holds up.
            q, extra = self._iterate(self._q_safe, sc.repair_iterations, 2 * cc.margin_m,
                                     100.0, widen=True)
            used += extra
            dmin = self._distance(q)
            if dmin < 0:
                q, held = self._q_safe.copy(), True
                dmin = self._distance(q)
            else:
                repaired = True
        self._q_prev = q
        if not held:
            self._q_safe = q
        if self.collision is None or held:
            self.kin.update(q)  # otherwise _distance(q) left kin at q
        residual = float(np.mean(self.keypoints.residuals_m(self.kin)))
        return FrameResult(self.robot.from_pin(q), residual, collided, held, repaired, False, used,
                           float(dmin))

    def _iterate(self, q: np.ndarray, iterations: int, margin_m: float, slack_scale: float,
                 widen: bool = False) -> tuple[np.ndarray, int]:
        """Gauss-Newton steps from q; returns the new q and the number of QP solves."""
        sc = self.config.solver
        rows = self.collision_rows
        if rows is not None:
            rows.margin_m = margin_m
            act = self.config.collision.activation_m
            rows.activation_m = max(2.0 * act, _REPAIR_ACTIVATION_M) if widen else act
        slack_w = self.config.collision.slack_weight * slack_scale
        H, g = self._H, self._g
        q = q.copy()
        done = 0
        for _ in range(iterations):
            self.kin.update(q)
            H.fill(0.0)
            g.fill(0.0)
            for term in self.objective:
                term.add(self.kin, q, H, g)
            lo, hi = self.limits.bounds(q)
            for c in (self.velocity, self.trust):
                b = c.bounds(q)
                if b is not None:
                    lo, hi = np.maximum(lo, b[0]), np.minimum(hi, b[1])
            hi = np.maximum(hi, lo)
            if rows is not None and self._in_contact:
                # Sticky working set: while shapes stay within reach of each other, a step
                # without rows would only be thrown away.
                if self.collision.exact_min_distance(self.kin)[0] > margin_m + _RELEASE_M:
                    self._in_contact = False
            if rows is not None and (widen or self._in_contact):
                dq = self._solve_with_rows(H, g, lo, hi, slack_w)
            else:
                # Lazy constraints: take the step without collision rows and keep it when its
                # end pose clears the margin (exact check). Only a step that would bring shapes
                # too close is re-solved with rows linearised at its start: the same optimum
                # whenever no clearance constraint binds, at a fraction of the cost.
                dq = np.clip(self._qps[0].solve(H, g, lo, hi, self._A0, self._lb0, 0, slack_w),
                             lo, hi)
                if rows is not None:
                    self.kin.update(np.clip(q + dq, self.lower, self.upper))
                    if self.collision.exact_min_distance(self.kin)[0] < margin_m:
                        self.kin.update(q)
                        dq = self._solve_with_rows(H, g, lo, hi, slack_w)
                        self._in_contact = True
            dq = np.clip(dq, lo, hi)
            q = q + dq
            done += 1
            if np.max(np.abs(dq)) < sc.tolerance_rad:
                break
        return np.clip(q, self.lower, self.upper), done

    def _solve_with_rows(self, H: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                         slack_w: float) -> np.ndarray:
        """The step with clearance rows for every pair within the activation distance of the
        current configuration (`self.kin`)."""
        assert self.collision_rows is not None
        A_c, lb_c, n_rows = self.collision_rows.rows(self.kin)
        cap = next(c for c in self._qps if c >= n_rows)
        return self._qps[cap].solve(H, g, lo, hi, A_c[:cap], lb_c[:cap], n_rows, slack_w)

    def _distance(self, q: np.ndarray) -> float:
        """Exact minimum distance over every checked pair (inf when all clear 0 by the bound)."""
        assert self.collision is not None
        self.kin.update(q)
        d, _ = self.collision.exact_min_distance(self.kin)
        return d

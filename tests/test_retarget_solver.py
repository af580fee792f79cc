"""The retarget solver: recovers its own FK, never emits a colliding or out-of-limit pose."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.config import load_config
from dexemg_cli.retarget.constraints import Box
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.qp import Rows
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.retarget.terms import Objective

DATA = Path(__file__).parent / "data"
DT_S = 1.0 / 90.0


@pytest.fixture(scope="module")
def wave() -> Retargeter:
    return Retargeter(load_config("wave22-manus-25"), use_cache=False)


@pytest.fixture(scope="module")
def quad() -> Retargeter:
    return Retargeter(load_config(DATA / "quad16-manus-25.toml"), use_cache=False)


def _independent_collisions(rt: Retargeter):
    """pinocchio's own C++ collision loop over every pair the solver must keep apart."""
    robot = rt.robot
    geom = robot.collision_model.copy()
    geom.removeAllCollisionPairs()
    assert rt.collision is not None
    for a, b in rt.collision.pairs.checked:
        geom.addCollisionPair(pin.CollisionPair(int(a), int(b)))
    gdata = pin.GeometryData(geom)
    data = robot.model.createData()

    def colliding(q_rad: np.ndarray) -> bool:
        return bool(pin.computeCollisions(robot.model, data, geom, gdata, robot.to_pin(q_rad),
                                          False))

    return colliding


def _collision_free_poses(rt: Retargeter, n: int, seed: int) -> list[np.ndarray]:
    colliding = _independent_collisions(rt)
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(rt.robot.lower_rad, rt.robot.upper_rad)
        if not colliding(q):
            out.append(q)
    return out


def _own_fk_recovery(rt: Retargeter, seed: int) -> list[float]:
    """Glide through reachable collision-free poses; residual once settled at each (a second
    per pose: the smoothness term makes weakly determined directions settle over ~0.5 s)."""
    rt.reset()
    settled = []
    q_from = rt.robot.neutral()
    for q_to in _collision_free_poses(rt, 4, seed):
        for k in range(90):
            s = min(1.0, k / 25)
            q = q_from + (0.5 - 0.5 * np.cos(np.pi * s)) * (q_to - q_from)
            r = rt.solve_targets(rt.robot.frame_positions(q, rt.frames), DT_S)
        settled.append(r.residual_m)
        q_from = q_to
    return settled


def test_recovers_targets_from_its_own_forward_kinematics(wave: Retargeter) -> None:
    assert max(_own_fk_recovery(wave, seed=3)) < 1e-3


def test_foreign_16_dof_hand_recovers_its_own_forward_kinematics(quad: Retargeter) -> None:
    assert quad.robot.n_joints == 16
    assert quad.collision is not None and len(quad.collision.pairs.checked) > 0
    assert max(_own_fk_recovery(quad, seed=4)) < 1e-3


def _adversarial_targets(rt: Retargeter, n: int, seed: int) -> np.ndarray:
    """Targets that drive fingertips through each other: pinches, crossed fingers, fists."""
    rng = np.random.default_rng(seed)
    names = rt.frames
    tips = [i for i, f in enumerate(names) if "tip" in f]
    base = rt.robot.frame_positions(rt.robot.neutral(), names)
    out = np.empty((n, len(names), 3))
    t = base.copy()
    for i in range(n):
        if i % 30 == 0:
            t = base.copy()
            a, b = rng.choice(tips, 2, replace=False)
            mode = rng.integers(3)
            if mode == 0:  # pinch: both tips to the same point (or past it)
                mid = 0.5 * (base[a] + base[b]) + rng.normal(0, 0.01, 3)
                t[a], t[b] = mid, mid + rng.normal(0, 0.003, 3)
            elif mode == 1:  # crossed: swap two fingertips
                t[a], t[b] = base[b].copy(), base[a].copy()
            else:  # fist: every target into the palm
                t[:] = base.mean(axis=0) * 0.6 + rng.normal(0, 0.01, (len(names), 3))
        out[i] = t + rng.normal(0, 0.002, t.shape)
    return out


@pytest.mark.parametrize("name", ["wave", "quad"])
def test_no_emitted_frame_collides_or_leaves_limits(name: str, request) -> None:
    shared: Retargeter = request.getfixturevalue(name)
    # a fresh solver (warm starts included), so the counts below do not depend on test order
    rt = Retargeter(shared.config, shared.side, robot=shared.robot, use_cache=False)
    colliding = _independent_collisions(rt)
    lo, hi = rt.robot.lower_rad, rt.robot.upper_rad
    vmax = rt.config.solver.max_velocity_rad_s
    free = Retargeter(replace(rt.config, collision=replace(rt.config.collision, enabled=False)),
                      rt.side, use_cache=False)
    free.scale = rt.scale
    prev = None
    unconstrained_collisions = failed = 0
    for targets in _adversarial_targets(rt, 240, seed=7):
        r = rt.solve_targets(targets, DT_S)
        assert not colliding(r.q_rad)
        assert np.all(r.q_rad >= lo - 1e-12) and np.all(r.q_rad <= hi + 1e-12)
        if prev is not None:
            assert np.max(np.abs(r.q_rad - prev)) <= vmax * DT_S + 1e-9
        prev = r.q_rad
        assert r.min_distance_m >= 0
        # a frame whose steps reached a colliding pose, or whose step QP found no solution, was
        # repaired or held, never emitted as is
        assert not r.in_collision or r.repaired or r.held
        assert not r.qp_failed or (r.held and not r.repaired)
        failed += r.qp_failed
        unconstrained_collisions += colliding(free.solve_targets(targets, DT_S).q_rad)
    # the stream really pushed fingers together: the same targets solved without the
    # collision constraint collide on most frames
    assert unconstrained_collisions >= 120
    # ADMM in hard contact can run out of iterations; that is rare and each such frame is held
    assert failed <= 3


def test_collision_constraint_keeps_crossed_fingers_apart(wave: Retargeter) -> None:
    """Index and middle tips swapped: without the constraint they would pass through."""
    wave.reset()
    names = wave.frames
    i, m = names.index("right_index_fingertip"), names.index("right_middle_fingertip")
    base = wave.robot.frame_positions(wave.robot.neutral(), names)
    t = base.copy()
    t[i], t[m] = base[m], base[i]
    for _ in range(60):
        r = wave.solve_targets(t, DT_S)
    assert r.min_distance_m >= 0
    assert r.residual_m > 1e-3  # it cannot reach both without passing through


def test_missing_or_nan_keypoints_hold_the_last_pose(wave: Retargeter) -> None:
    from dexemg_cli.hands.human import HUMAN_REST_POSE_RAD, HumanHand

    wave.reset()
    kp = HumanHand().forward_kinematics(HUMAN_REST_POSE_RAD)
    wave.calibrate_scale(kp[None])
    first = wave.step(kp, np.ones(25, bool), None)
    assert not first.held and np.isfinite(first.residual_m)
    bad = kp.copy()
    bad[4] = np.nan
    held = wave.step(bad, None, DT_S)
    assert held.held and held.missing and np.isnan(held.residual_m)
    np.testing.assert_array_equal(held.q_rad, first.q_rad)
    valid = np.ones(25, bool)
    valid[9] = False
    held2 = wave.step(kp, valid, DT_S)
    assert held2.held and held2.missing
    # an unused keypoint (a finger metacarpal) missing does not matter
    valid = np.ones(25, bool)
    valid[5] = False
    assert not wave.step(kp, valid, DT_S).held


def test_scale_calibration_is_pose_invariant(wave: Retargeter) -> None:
    from dexemg_cli.hands.human import HUMAN_JOINT_UPPER_RAD, HUMAN_REST_POSE_RAD, HumanHand

    hand = HumanHand()
    rest = hand.forward_kinematics(HUMAN_REST_POSE_RAD)[None]
    fist = hand.forward_kinematics(HUMAN_JOINT_UPPER_RAD * 0.9)[None]
    s1 = wave.calibrate_scale(rest)
    s2 = wave.calibrate_scale(fist)
    assert s1 == pytest.approx(s2, rel=1e-9)
    robot_len = 0.203 - 0.0  # wave22 wrist → middle tip along the chain at q = 0
    assert s1 == pytest.approx(robot_len / hand.hand_length_m, rel=0.05)


def test_point_jacobians_match_finite_differences() -> None:
    robot = load_robot("wave22")
    kin = Kinematics(robot)
    q = robot.to_pin(np.random.default_rng(1).uniform(robot.lower_rad, robot.upper_rad))
    kin.update(q)
    joints, offsets = kin.frame_anchors(["right_thumb_fingertip", "right_pinky_DIP"])
    p = kin.points(joints, offsets)
    jac = kin.point_jacobians(joints, p)
    eps = 1e-7
    for v in range(robot.model.nv):
        dq = np.zeros(robot.model.nv)
        dq[v] = eps
        kin.update(q + dq)
        np.testing.assert_allclose((kin.points(joints, offsets) - p) / eps, jac[:, :, v],
                                   atol=1e-6)


def test_closed_form_capsule_distances_agree_with_coal() -> None:
    robot = load_robot("wave22")
    col = CollisionModel(robot, samples=200, use_cache=False)
    col.set_pairs(col.pairs.checked)
    data = robot.model.createData()
    rng = np.random.default_rng(2)
    for _ in range(20):
        pin.forwardKinematics(robot.model, data, robot.to_pin(
            rng.uniform(robot.lower_rad, robot.upper_rad)))
        col.update_from_data(data)
        lb = col.lower_bounds()
        pairs, dist, wa, wb, normal = col.closest(np.inf, len(lb))
        for k, p in enumerate(pairs):
            d, pa, pb, n = col.distance(int(p))
            assert lb[p] <= d + 1e-9  # the broad phase is a true lower bound
            assert dist[k] == pytest.approx(d, abs=1e-7)
            if d > 1e-6:
                np.testing.assert_allclose(wa[k], pa, atol=1e-6)
                np.testing.assert_allclose(wb[k], pb, atol=1e-6)
                np.testing.assert_allclose(normal[k], (pb - pa) / np.linalg.norm(pb - pa),
                                           atol=1e-5)


def test_pair_pruning_drops_neighbours_and_far_pairs() -> None:
    robot = load_robot("wave22")
    col = CollisionModel(robot, use_cache=False)
    names = col.names
    checked = {(names[a], names[b]) for a, b in col.pairs.checked}
    active = {(names[a], names[b]) for a, b in col.pairs.active}
    assert col.pairs.adjacent >= 16  # every phalanx with its parent, the palm with its fingers
    assert not any("index_proximal" in a and "index_intermediate" in b for a, b in checked)
    assert active < checked
    assert any("thumb_distal" in a + b and "index_distal" in a + b for a, b in active)


_FLOATS = st.one_of(
    st.floats(min_value=-1e3, max_value=1e3, width=32),  # millimetres, near and far
    st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e9]),
)


@settings(max_examples=40, deadline=None)
@given(frames=st.lists(st.lists(st.tuples(_FLOATS, _FLOATS, _FLOATS), min_size=25, max_size=25),
                       min_size=1, max_size=4),
       drop=st.lists(st.booleans(), min_size=25, max_size=25))
def test_any_keypoints_give_a_safe_pose_or_a_hold(wave: Retargeter, frames, drop) -> None:
    """Garbage in (NaN, inf, kilometres away, dropped points) never crashes or collides."""
    colliding = _independent_collisions(wave)
    lo, hi = wave.robot.lower_rad, wave.robot.upper_rad
    valid = ~np.array(drop)
    for f in frames:
        kp = np.array(f, dtype=float) * 1e-3
        r = wave.step(kp, valid, DT_S)
        assert r.q_rad.shape == (22,) and np.all(np.isfinite(r.q_rad))
        assert np.all(r.q_rad >= lo - 1e-12) and np.all(r.q_rad <= hi + 1e-12)
        assert not colliding(r.q_rad)
        if not np.all(np.isfinite(kp[wave._needed])) or not valid[wave._needed].all():
            assert r.held and r.missing


# ---- the term and constraint contracts -------------------------------------------------------

def _pin_index(rt: Retargeter, joint: str) -> int:
    """Index of a named joint in the solver's (pinocchio) order."""
    one_hot = np.zeros(rt.robot.n_joints)
    one_hot[rt.robot.joint_names.index(joint)] = 1.0
    return int(np.argmax(rt.robot.to_pin(one_hot)))


class _JointPull:
    """A term written against the Term protocol alone: w (q_j + Δq_j − target)²."""

    def __init__(self, index: int, target_rad: float, weight: float) -> None:
        self.index, self.target_rad, self.weight = index, target_rad, weight

    def qp_objective(self, kin, q):
        H = np.zeros((kin.nv, kin.nv))
        c = np.zeros(kin.nv)
        H[self.index, self.index] = 2.0 * self.weight
        c[self.index] = 2.0 * self.weight * (q[self.index] - self.target_rad)
        return Objective(H, c)


class _Coupled:
    """A constraint written against the Constraint protocol alone: two joints move as one
    (q_a + Δq_a = q_b + Δq_b, an equality row); `contradict` adds a row that cannot hold."""

    def __init__(self, a: int, b: int) -> None:
        self.a, self.b = a, b
        self.contradict = False

    def qp_constraint(self, kin, q):
        A = np.zeros((1, kin.nv))
        A[0, self.a], A[0, self.b] = 1.0, -1.0
        gap = q[self.b] - q[self.a]
        if not self.contradict:
            return Rows(A, np.array([gap]), np.array([gap]))
        # the same difference asked to be both ≥ 0.2 and ≤ −0.2 rad away from equal
        return Rows(np.vstack([A, A]), np.array([gap + 0.2, -np.inf]),
                    np.array([np.inf, gap - 0.2]))


class _JointCap:
    """A box constraint written against the Constraint protocol alone: one joint kept inside a
    narrower range than the URDF's (a worn joint, say); every other joint unbounded (±inf)."""

    def __init__(self, index: int, lower_rad: float, upper_rad: float) -> None:
        self.index, self.lower_rad, self.upper_rad = index, lower_rad, upper_rad

    def qp_constraint(self, kin, q):
        lower, upper = np.full(kin.nv, -np.inf), np.full(kin.nv, np.inf)
        lower[self.index] = self.lower_rad - q[self.index]
        upper[self.index] = self.upper_rad - q[self.index]
        return Box(lower, upper)


def _plain_config(previous_frame_weight: float | None = None):
    cfg = load_config("wave22-manus-25")
    solver = cfg.solver if previous_frame_weight is None else replace(
        cfg.solver, previous_frame_weight=previous_frame_weight)
    return replace(cfg, collision=replace(cfg.collision, enabled=False), solver=solver)


def _glide_targets(rt: Retargeter, n: int, seed: int) -> np.ndarray:
    """Targets (n, K, 3) of a smooth motion between random poses, from the robot's own FK."""
    rng = np.random.default_rng(seed)
    a, b = (rng.uniform(rt.robot.lower_rad, rt.robot.upper_rad) * 0.6 for _ in range(2))
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n))
    return np.array([rt.robot.frame_positions(a + si * (b - a), rt.frames) for si in s])


def test_a_new_term_and_constraint_written_against_the_protocols_are_honoured() -> None:
    plain = Retargeter(_plain_config(), use_cache=False)
    mcp, pip, dip = (_pin_index(plain, f"right_index_{j}") for j in ("MCP_FE", "PIP", "DIP"))
    coupled = _Coupled(pip, dip)
    rt = Retargeter(_plain_config(), robot=plain.robot, use_cache=False,
                    terms=[_JointPull(mcp, 1.2, 1e6)], constraints=[coupled])
    names = plain.robot.joint_names
    mcp_j, pip_j, dip_j = (names.index(f"right_index_{j}") for j in ("MCP_FE", "PIP", "DIP"))
    for targets in _glide_targets(plain, 30, seed=5):
        free, shaped = plain.solve_targets(targets, DT_S), rt.solve_targets(targets, DT_S)
        assert not shaped.held and not shaped.qp_failed
        # the equality row holds to the QP tolerance on every emitted frame
        assert abs(shaped.q_rad[pip_j] - shaped.q_rad[dip_j]) < 2e-3
    assert abs(free.q_rad[pip_j] - free.q_rad[dip_j]) > 0.05  # it would not hold by itself
    # the pulled joint sits at the term's target, far from where the keypoints alone put it
    assert shaped.q_rad[mcp_j] == pytest.approx(1.2, abs=0.02)
    assert abs(free.q_rad[mcp_j] - 1.2) > 0.1


def test_a_new_box_constraint_is_intersected_with_the_joint_limits() -> None:
    # Little smoothness, so the free solver follows the glide closely and the cap binds.
    plain = Retargeter(_plain_config(0.5), use_cache=False)
    j = plain.robot.joint_names.index("right_middle_PIP")
    capped = Retargeter(_plain_config(0.5), robot=plain.robot, use_cache=False,
                        constraints=[_JointCap(_pin_index(plain, "right_middle_PIP"), 0.1, 0.4)])
    reached = []
    for targets in _glide_targets(plain, 30, seed=10):
        free, r = plain.solve_targets(targets, DT_S), capped.solve_targets(targets, DT_S)
        assert not r.qp_failed
        assert 0.1 - 1e-9 <= r.q_rad[j] <= 0.4 + 1e-9
        reached.append(free.q_rad[j])
    assert max(reached) > 0.6 or min(reached) < 0.0  # the cap binds somewhere on the way


def test_an_infeasible_step_qp_holds_the_frame_and_says_why() -> None:
    plain = Retargeter(_plain_config(), use_cache=False)
    coupled = _Coupled(_pin_index(plain, "right_index_PIP"), _pin_index(plain, "right_index_DIP"))
    rt = Retargeter(_plain_config(), robot=plain.robot, use_cache=False, constraints=[coupled])
    targets = _glide_targets(rt, 12, seed=6)
    for t in targets[:4]:
        good = rt.solve_targets(t, DT_S)
        assert not good.qp_failed and good.qp_status == "solved"
    coupled.contradict = True
    for t in targets[4:8]:
        r = rt.solve_targets(t, DT_S)
        assert r.qp_failed and r.held and not r.missing
        assert r.qp_status == "primal_infeasible"
        np.testing.assert_array_equal(r.q_rad, good.q_rad)  # the last good pose, not a guess
    coupled.contradict = False
    after = rt.solve_targets(targets[8], DT_S)
    assert not after.qp_failed and not after.held  # it recovers by itself


def test_an_iteration_limit_counts_as_a_failed_qp() -> None:
    cfg = _plain_config()
    rt = Retargeter(replace(cfg, solver=replace(cfg.solver, osqp_max_iter=1)), use_cache=False)
    r = rt.solve_targets(_glide_targets(rt, 1, seed=7)[0], DT_S)
    assert r.qp_failed and r.held and r.qp_status == "max_iter_reached"
    np.testing.assert_array_equal(r.q_rad, rt.robot.neutral())


def test_non_finite_targets_fail_the_qp_instead_of_moving(wave: Retargeter) -> None:
    wave.reset()
    t = _glide_targets(wave, 1, seed=8)[0]
    first = wave.solve_targets(t, DT_S)
    t[0, 0] = np.inf
    with np.errstate(invalid="ignore"):  # inf · 0 in the Jacobian products
        r = wave.solve_targets(t, DT_S)
    assert r.qp_failed and r.held and "non-finite" in r.qp_status
    np.testing.assert_array_equal(r.q_rad, first.q_rad)


def test_unknown_qp_solver_lists_the_installed_ones() -> None:
    with pytest.raises(DexemgError, match=r"'nope' is not available; installed: osqp"):
        Retargeter(_plain_config(), qp_solver="nope", use_cache=False)


@pytest.mark.parametrize("name", ["daqp", "proxqp"])
def test_a_qpsolvers_backend_gives_the_osqp_solution(wave: Retargeter, name: str) -> None:
    """The same stream, collisions on, through qpsolvers: the same poses within OSQP's tolerance
    (ADMM at eps 1e-3 against an active-set / interior-point solve)."""
    pytest.importorskip(name if name != "proxqp" else "proxsuite")
    other = Retargeter(wave.config, robot=wave.robot, use_cache=False, qp_solver=name)
    assert other.qp.name == name
    wave.reset()
    names = wave.frames
    i, m = names.index("right_index_fingertip"), names.index("right_middle_fingertip")
    targets = list(_glide_targets(wave, 40, seed=9))
    crossed = targets[-1].copy()  # then cross two fingertips: the clearance rows bind
    crossed[i], crossed[m] = targets[-1][m], targets[-1][i]
    targets += [crossed] * 20
    worst = 0.0
    for t in targets:
        a, b = wave.solve_targets(t, DT_S), other.solve_targets(t, DT_S)
        assert not b.qp_failed and b.min_distance_m >= 0
        worst = max(worst, float(np.max(np.abs(a.q_rad - b.q_rad))))
        assert b.residual_m == pytest.approx(a.residual_m, abs=2e-4)
    assert worst < 0.02


def test_a_reset_retargeter_solves_as_a_fresh_one() -> None:
    """reset() forgets the QP's warm start as well as the previous frame and the grasp
    contacts: a retargeter reused across trials (the simulator caches one per hand) gives each
    trial exactly what a new one would, whatever it solved before."""
    used = Retargeter(load_config("wave22-manus-25"), use_cache=False)
    rng = np.random.default_rng(7)
    for q in _collision_free_poses(used, 3, seed=11):  # an unrelated history
        for _ in range(20):
            used.solve_targets(used.robot.frame_positions(q, used.frames), DT_S)
    used.reset()
    fresh = Retargeter(load_config("wave22-manus-25"), use_cache=False)
    q_goal = rng.uniform(fresh.robot.lower_rad, fresh.robot.upper_rad) * 0.5
    targets = fresh.robot.frame_positions(q_goal, fresh.frames)
    for _ in range(30):
        a = used.solve_targets(targets, DT_S)
        b = fresh.solve_targets(targets, DT_S)
        np.testing.assert_array_equal(a.q_rad, b.q_rad)


@pytest.mark.parametrize("smoothness", [None, 0.5])  # the shipped λ, and almost none
def test_a_frame_ends_early_only_when_a_further_step_stays_under_the_tolerance(
        smoothness: float | None) -> None:
    """The stop rule's promise, checked by taking the step it skipped: wherever a frame ends
    before max_iterations, one more step of that frame's QP (same targets, same previous
    frame) moves no joint by tolerance_rad or more. With little smoothness the damping's
    shortfall is most of a step, and the rule must keep iterating."""
    from dexemg_cli.retarget.step import assemble, solve_step

    rt = Retargeter(_plain_config(smoothness), use_cache=False)
    sc = rt.config.solver
    early = 0
    glides = [_glide_targets(rt, 12, seed) for seed in (3, 4, 5)]  # fast: long steps
    for targets in np.concatenate(glides):
        q_start = None if rt._q_prev is None else rt._q_prev.copy()
        r = rt.solve_targets(targets, DT_S)
        if q_start is None or r.iterations >= sc.max_iterations:
            continue
        q_end = rt._q_prev.copy()
        rt.previous.q_prev = rt.velocity.q_prev = q_start  # that frame's problem again
        rt.kin.update(q_end)
        sol, dq = solve_step(assemble(rt._problem, rt.kin, q_end), rt.qp)
        assert sol.ok
        assert np.max(np.abs(dq)) < sc.tolerance_rad
        early += r.iterations == 1 and np.max(np.abs(q_end - q_start)) >= sc.tolerance_rad
    if smoothness is None:
        assert early > 0  # some frames ended on a single step longer than the tolerance


def test_a_frame_left_closer_than_half_the_margin_takes_another_step(wave: Retargeter) -> None:
    """The clearance rows are linearised at a step's start: a frame that ends on one long step
    must end with its shapes at least half the margin apart (else the next step relinearises
    them), so the stop rule never trades clearance for speed."""
    rt = Retargeter(wave.config, wave.side, robot=wave.robot, use_cache=False)
    sc, margin = rt.config.solver, rt.config.collision.margin_m
    early = 0
    q_prev = None
    for targets in _adversarial_targets(rt, 240, seed=11):
        r = rt.solve_targets(targets, DT_S)
        long_step = q_prev is not None and np.max(np.abs(r.q_rad - q_prev)) >= sc.tolerance_rad
        if r.iterations == 1 and long_step and not (r.held or r.repaired):
            early += 1
            assert r.min_distance_m >= 0.5 * margin
        q_prev = r.q_rad
    assert early > 0

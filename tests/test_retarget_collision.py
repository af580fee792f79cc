"""Collision layer on a vendor-like hand (convex proxies, fingers ~2 mm apart, fingertip pads):
branch and bound finds the exact minimum, and a contact-rich stream is retargeted with no frame
emitted in collision and few held."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.hands.acm import MeshJudge
from dexemg_cli.hands.imported import import_hand
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.config import load_config
from dexemg_cli.retarget.kinematics import Kinematics
from dexemg_cli.retarget.solver import Retargeter

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks" / "retarget"))
from retarget_bench import DT_S, contact_stream, human_stream  # noqa: E402
from vendor_like import geometry_statistics, write_vendor_like_package  # noqa: E402


@pytest.fixture(scope="module")
def vendor_like(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(URDF, imported hand folder) of a coarse vendor-like package (fast to judge)."""
    root = tmp_path_factory.mktemp("vendorlike")
    urdf = write_vendor_like_package(root, sections=20)
    import_hand(urdf, root / "hand", samples=300)
    return urdf, root / "hand"


def test_vendor_like_geometry(vendor_like: tuple[Path, Path]) -> None:
    urdf, hand = vendor_like
    stats = geometry_statistics(urdf, hand)
    assert stats["proxy_types"].get("Convex", 0) >= 12  # not capsules: the hard case
    gaps = stats["neutral_gap_on_meshes_mm"]
    assert 1.0 < gaps["index_proximal/middle_proximal"] < 3.0
    assert 1.0 < gaps["palm/thumb_proximal"] < 4.0


def test_branch_and_bound_finds_the_exact_minimum(vendor_like: tuple[Path, Path]) -> None:
    """A random walk (small steps, as between Gauss-Newton iterates, and some jumps): every
    pair's bound is below its coal distance, and branch and bound returns the true minimum."""
    robot = load_robot(vendor_like[1])
    cm = CollisionModel(robot, use_cache=False, samples=200)
    assert cm.narrow  # convex proxies: the branch-and-bound path
    kin = Kinematics(robot)
    rng = np.random.default_rng(3)
    q = robot.neutral()
    for k in range(60):
        step = 0.3 if k % 10 == 0 else 0.03
        q = np.clip(q + rng.normal(0.0, step, q.shape), robot.lower_rad, robot.upper_rad)
        kin.update(robot.to_pin(q))
        d_min, _ = cm.exact_min_distance(kin)
        lb = cm.lower_bounds()
        exact = np.array([cm.distance(p)[0] for p in range(len(cm.current))])
        assert np.all(lb <= exact + 1e-9)
        assert d_min == pytest.approx(exact.min(), abs=1e-7)


def test_pair_queries_through_pinocchio_equal_coal_on_the_same_poses(
        vendor_like: tuple[Path, Path]) -> None:
    """The per-configuration pair cache (pinocchio's C++ queries on placements written once)
    gives bitwise coal.distance's answers on Python-built transforms: the minimum, its pair and
    every close pair's distance, witness points and normal, on random poses (many in contact,
    some interpenetrating) and on the poses a contact stream's retargeting passes through."""
    robot = load_robot(vendor_like[1])
    cm = CollisionModel(robot, use_cache=False, samples=200)
    kin = Kinematics(robot)
    rng = np.random.default_rng(11)
    poses = [robot.to_pin(q) for q in rng.uniform(robot.lower_rad, robot.upper_rad, (40, 22))]
    rt = Retargeter(load_config(vendor_like[1] / "retarget-manus-25.toml"), use_cache=False)
    for t in [rt.targets_from_keypoints(k) for k in contact_stream(60)]:
        poses.append(robot.to_pin(rt.solve_targets(t, DT_S).q_rad))
    touching = 0
    for q in poses:
        kin.update(q)
        d_min, names = cm.exact_min_distance(kin)
        pairs, dist, wa, wb, normal = cm.close_pairs(kin, 0.01, 24)
        # coal, uncached; copied at once (its result object is reused by the next query)
        reference = [(d, np.array(pa), np.array(pb), np.array(n))
                     for d, pa, pb, n in map(cm.distance, range(len(cm.current)))]
        d_ref = np.array([r[0] for r in reference])
        assert d_min == d_ref.min()
        a, b = cm.current[int(np.argmin(d_ref))]
        assert names == (cm.names[a], cm.names[b])
        for k, p in enumerate(pairs):
            d, pa, pb, n = reference[p]
            assert dist[k] == d
            np.testing.assert_array_equal(wa[k], pa)
            np.testing.assert_array_equal(wb[k], pb)
            np.testing.assert_array_equal(normal[k], n)
        assert set(pairs.tolist()) <= set(np.flatnonzero(d_ref < 0.01).tolist())
        touching += d_min < 0.002
    assert touching >= 20  # the comparison covered poses in contact, not only clear ones


def test_contact_stream_never_collides_and_rarely_holds(vendor_like: tuple[Path, Path]) -> None:
    """Pinches pushed through the fingertips, crossed fingers and a fist into the palm: every
    emitted frame is clear on the original meshes (minus allowed pairs) and on the proxies,
    and fewer than 5 % are held (the repair pushes out instead)."""
    hand = vendor_like[1]
    rt = Retargeter(load_config(hand / "retarget-manus-25.toml"), use_cache=False)
    rt.calibrate_scale(human_stream(300))
    judge = MeshJudge(rt.robot)
    frames = contact_stream(480)[::2]  # every contact kind, at twice the speed
    held = collided = 0
    for kp in frames:
        r = rt.solve_targets(rt.targets_from_keypoints(kp), 2 * DT_S)
        held += r.held
        collided += r.in_collision
        assert r.min_distance_m >= 0.0
        assert not judge(r.q_rad)
    assert collided > 10  # the stream does press shapes together
    assert held < 0.05 * len(frames)

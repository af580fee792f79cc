"""Mesh hands: the vendor-style export, proxies that contain their meshes, signed collision
checks that catch interpenetration, and the sampled allowed-collision matrix as SRDF."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import proxies as px
from dexemg_cli.hands import wave22
from dexemg_cli.hands.acm import compute_acm, read_srdf, write_srdf
from dexemg_cli.hands.robot import load_robot, load_urdf_robot, read_urdf
from dexemg_cli.hands.tessellate import write_mesh_package
from dexemg_cli.retarget.collision import CollisionModel
from dexemg_cli.retarget.kinematics import Kinematics
from tests.mesh_support import MeshJudge, mesh_hand, mesh_urdf  # noqa: F401

PALM_THUMB = ("right_palm", "right_thumb_proximal")
PINKY_RING = ("right_pinky_metacarpal", "right_ring_proximal")


def _crossed(robot) -> np.ndarray:
    """Index and middle abducted into each other: their proximal phalanges interpenetrate."""
    q = robot.neutral()
    q[robot.joint_names.index("right_index_MCP_AA")] = 0.3491
    q[robot.joint_names.index("right_middle_MCP_AA")] = -0.3491
    return q


def test_export_is_a_vendor_style_mesh_package(mesh_urdf: Path) -> None:  # noqa: F811
    root = ET.parse(mesh_urdf).getroot()
    uris = [m.get("filename") for m in root.iter("mesh")]
    assert uris and all(u.startswith("package://wave22_description/meshes/") for u in uris)
    assert not list(root.iter("cylinder")) and not list(root.iter("box"))
    model, geom = read_urdf(mesh_urdf)  # package:// found through the URDF's parent folders
    assert model.nq == 22
    tris = [o.geometry.num_tris for o in geom.geometryObjects]
    assert len(tris) == 17 and min(tris) >= 1000 and max(tris) <= 10000
    # the designed overlaps really overlap on the meshes at the neutral pose
    geom.addAllCollisionPairs()
    gdata = pin.GeometryData(geom)
    pin.computeCollisions(model, model.createData(), geom, gdata, pin.neutral(model), False)
    hit = {tuple(sorted((model.frames[geom.geometryObjects[cp.first].parentFrame].name,
                         model.frames[geom.geometryObjects[cp.second].parentFrame].name)))
           for cp, r in zip(geom.collisionPairs, gdata.collisionResults, strict=True)
           if r.isCollision()}
    assert PALM_THUMB in hit and PINKY_RING in hit


@pytest.mark.parametrize("kind", ["convex", "capsule"])
def test_proxies_contain_their_meshes(mesh_urdf: Path, kind: str) -> None:  # noqa: F811
    _, geom = read_urdf(mesh_urdf)
    proxies = px.fit_proxies(geom, kind, max_vertices=24)
    for obj in geom.geometryObjects:
        p = proxies[obj.name]
        verts = px.mesh_vertices(obj.geometry)
        if kind == "convex":
            assert 4 <= len(p.vertices_m) <= 24
            eq = ConvexHull(p.vertices_m).equations
            assert (verts @ eq[:, :3].T + eq[:, 3]).max() < 1e-7, obj.name
        else:
            d, _, _ = _segment_distance(verts, p.a_m, p.b_m)
            assert d.max() <= p.radius_m + 1e-9, obj.name
        assert 0.0 <= p.gap_m < 0.05
    gaps = {n: p.gap_m for n, p in proxies.items()}
    if kind == "convex":
        assert max(gaps.values()) < 0.005  # 24 vertices: within 5 mm of every mesh
    else:  # capsules fit phalanges almost exactly, the box palm badly
        assert gaps["right_index_proximal_0"] < 0.0005 and gaps["right_palm_0"] > 0.01


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray):
    d = b - a
    t = np.clip(((p - a) @ d) / max(d @ d, 1e-18), 0.0, 1.0)
    c = a + t[:, None] * d
    return np.linalg.norm(p - c, axis=1), t, c


def test_millimetre_meshes_with_a_scale_give_metre_proxies(tmp_path: Path,
                                                           mesh_urdf: Path) -> None:  # noqa: F811
    mm = write_mesh_package(wave22.spec("right"), tmp_path, units_per_m=1000.0)
    assert 'scale="0.001 0.001 0.001"' in mm.read_text()
    a = px.fit_proxies(read_urdf(mm)[1], "capsule")
    b = px.fit_proxies(read_urdf(mesh_urdf)[1], "capsule")
    for name in a:
        assert a[name].radius_m == pytest.approx(b[name].radius_m, abs=1e-6)
        ends_a, ends_b = np.stack([a[name].a_m, a[name].b_m]), np.stack([b[name].a_m, b[name].b_m])
        assert min(np.abs(ends_a - ends_b).max(), np.abs(ends_a[::-1] - ends_b).max()) < 1e-6


def test_proxy_files_round_trip(mesh_urdf: Path, tmp_path: Path) -> None:  # noqa: F811
    _, geom = read_urdf(mesh_urdf)
    proxies = {**px.fit_proxies(geom, "convex", 16)}
    proxies["right_palm_0"] = px.fit_proxies(geom, "capsule")["right_palm_0"]
    px.save_proxies(proxies, tmp_path / "p.json", 16)
    back = px.load_proxies(tmp_path / "p.json")
    assert set(back) == set(proxies)
    np.testing.assert_allclose(back["right_index_distal_0"].vertices_m,
                               proxies["right_index_distal_0"].vertices_m, atol=1e-6)
    assert back["right_palm_0"].kind == "capsule"
    (tmp_path / "bad.json").write_text('{"proxies": [{"name": "x", "kind": "sphere"}]}')
    with pytest.raises(DexemgError, match="unknown kind"):
        px.load_proxies(tmp_path / "bad.json")


def test_raw_meshes_never_reach_the_exact_check(mesh_urdf: Path) -> None:  # noqa: F811
    """coal's mesh-mesh distance is unsigned: the checker refuses BVH geometry outright."""
    robot = load_urdf_robot(mesh_urdf, "raw")
    model, geom = read_urdf(mesh_urdf)
    robot.collision_model = geom  # the raw meshes, as a naive loader would keep them
    with pytest.raises(DexemgError, match="no signed distance"):
        CollisionModel(robot, samples=10, use_cache=False)


@pytest.mark.parametrize("kind", ["convex", "capsule"])
def test_interpenetration_is_detected_on_proxies_and_meshes(mesh_urdf: Path,  # noqa: F811
                                                            kind: str) -> None:
    _, geom = read_urdf(mesh_urdf)
    robot = load_urdf_robot(mesh_urdf, "m", proxies=px.fit_proxies(geom, kind, 32))
    acm = compute_acm(robot, samples=300)
    robot.allowed_pairs = acm.disabled()
    col = CollisionModel(robot, samples=300, use_cache=False)
    kin = Kinematics(robot)
    q = _crossed(robot)
    kin.update(robot.to_pin(q))
    d, names = col.exact_min_distance(kin)
    assert d < -0.002, (d, names)  # signed: millimetres of penetration, not 0
    assert {"right_index_proximal_0", "right_middle_proximal_0"} >= set(names) or d < 0
    judge = MeshJudge(robot)
    assert ("right_index_proximal", "right_middle_proximal") in judge.colliding_pairs(q)
    # the unsigned mesh distance alone says 0 here: the sign comes from the proxies
    mesh = {o.name: o for o in geom.geometryObjects}
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.to_pin(q))
    res = coal.DistanceResult()
    tfs = []
    for n in ("right_index_proximal_0", "right_middle_proximal_0"):
        o = mesh[n]
        m = data.oMi[o.parentJoint] * o.placement
        tfs.append(coal.Transform3s(m.rotation, m.translation))
    coal.distance(mesh["right_index_proximal_0"].geometry, tfs[0],
                  mesh["right_middle_proximal_0"].geometry, tfs[1], coal.DistanceRequest(), res)
    assert res.min_distance >= 0.0
    # apart again: both agree it is free
    kin.update(robot.to_pin(robot.neutral()))
    assert col.exact_min_distance(kin)[0] > 0 and not judge(robot.neutral())


def test_exact_check_matches_coal_over_every_pair(mesh_urdf: Path) -> None:  # noqa: F811
    """Branch and bound over bounding capsules returns the true minimum of all checked pairs."""
    robot = load_robot(mesh_urdf)  # convex proxies fitted on load
    assert robot.proxied and all(isinstance(o.geometry, coal.ConvexBase)
                                 for o in robot.collision_model.geometryObjects)
    col = CollisionModel(robot, samples=200, use_cache=False)
    kin = Kinematics(robot)
    rng = np.random.default_rng(3)
    for _ in range(40):
        kin.update(robot.to_pin(rng.uniform(robot.lower_rad, robot.upper_rad)))
        d, _ = col.exact_min_distance(kin)
        col.sync(kin)
        full = min(col.distance(p)[0] for p in range(len(col.pairs.checked)))
        assert d == pytest.approx(full, abs=1e-9)


def test_allowed_collision_matrix_as_srdf(mesh_urdf: Path, tmp_path: Path) -> None:  # noqa: F811
    robot = load_robot(mesh_urdf)
    acm = compute_acm(robot, samples=400, seed=1)
    assert set(acm.default) == {PALM_THUMB, PINKY_RING}
    assert ("right_index_proximal", "right_palm") in acm.adjacent
    assert ("right_index_distal", "right_index_intermediate") in acm.adjacent
    assert ("right_index_distal", "right_middle_distal") not in acm.disabled()
    assert len(acm.never) > 20
    srdf = tmp_path / "h.srdf"
    write_srdf(acm, "wave22_right", srdf)
    assert read_srdf(srdf) == acm.disabled()
    # pinocchio reads the file and removes exactly those pairs from the original meshes
    _, geom = read_urdf(mesh_urdf)
    geom.addAllCollisionPairs()
    before = len(geom.collisionPairs)
    pin.removeCollisionPairs(robot.model, geom, str(srdf))
    assert before - len(geom.collisionPairs) == len(acm.disabled())
    # random in-limit poses: nearly all collide under a naive all-pairs rule, few without
    # the allowed pairs (fingers do cross in uniform samples)
    naive = MeshJudge(robot)
    robot.allowed_pairs = acm.disabled()
    judged = MeshJudge(robot)
    rng = np.random.default_rng(0)
    qs = rng.uniform(robot.lower_rad, robot.upper_rad, size=(60, robot.n_joints))
    assert np.mean([naive(q) for q in qs]) > 0.9
    assert np.mean([judged(q) for q in qs]) < np.mean([naive(q) for q in qs])
    assert not judged(robot.neutral())


def test_bad_srdf_is_one_clear_error(tmp_path: Path) -> None:
    (tmp_path / "a.srdf").write_text("<robot><disable_collisions link1='a'/></robot>")
    with pytest.raises(DexemgError, match="link1 and link2"):
        read_srdf(tmp_path / "a.srdf")
    (tmp_path / "b.srdf").write_text("<robot>")
    with pytest.raises(DexemgError, match="cannot read SRDF"):
        read_srdf(tmp_path / "b.srdf")


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(12, 400),
       stretch=st.floats(0.2, 5.0), max_vertices=st.integers(8, 40))
@settings(max_examples=30, deadline=None)
def test_fitted_proxies_always_contain_the_points(seed: int, n: int, stretch: float,
                                                  max_vertices: int) -> None:
    """Any point cloud (elongated or flat-ish, any size): the convex proxy keeps its vertex
    bound and contains every point, and so does the capsule."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * np.array([0.01 * stretch, 0.01, 0.01 / stretch])
    pts = pts @ np.linalg.qr(rng.normal(size=(3, 3)))[0] + rng.uniform(-0.1, 0.1, 3)
    verts = px.fit_convex(pts, max_vertices)
    assert 4 <= len(verts) <= max_vertices
    eq = ConvexHull(verts).equations
    assert (pts @ eq[:, :3].T + eq[:, 3]).max() < 1e-9
    a, b, r = px.fit_capsule(pts)
    d, _, _ = _segment_distance(pts, a, b)
    assert d.max() <= r + 1e-12


def _sphere_points(triangles: int) -> np.ndarray:
    """Vertices of a UV sphere with about `triangles` triangles: every vertex on the hull."""
    import trimesh

    n = int(round(np.sqrt(triangles / 4)))
    return np.asarray(trimesh.creation.uv_sphere(radius=0.01, count=[n, n]).vertices)


def test_convex_fitting_memory_grows_linearly_with_the_mesh() -> None:
    """A sphere-like mesh (every vertex on its hull) is the worst case: the planes are streamed
    against the proxy's corners in chunks, so peak memory grows with the triangles, not with
    their square (4x the triangles: 20x the memory before, about 4x now)."""
    import tracemalloc

    from scipy.spatial import ConvexHull

    peaks = {}
    for tris in (2000, 8000):
        pts = _sphere_points(tris)
        assert len(ConvexHull(pts).simplices) > 1000  # more planes than one chunk holds rows
        tracemalloc.start()
        verts = px.fit_convex(pts, 32)
        peaks[tris] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert len(verts) <= 32
        # contains every point: each point is inside the proxy's hull
        hull = ConvexHull(verts)
        assert np.all(pts @ hull.equations[:, :3].T + hull.equations[:, 3] <= 1e-9)
    assert peaks[8000] < 8 * peaks[2000], peaks

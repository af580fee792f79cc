"""The viser views: scene nodes for real MuJoCo scenes, pose updates, joint plots, and the
`dexemg sim view` / `dexemg teleop --view` commands (no browser: the server's own state)."""

from __future__ import annotations

import importlib.util
import sys

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.viewer import capsule_mesh, cylinder_mesh, import_viser

needs_viser = pytest.mark.skipif(
    importlib.util.find_spec("viser") is None,
    reason="viser is not installed (pip install 'dexemg-cli[view]')",
)
runner = CliRunner()


@pytest.fixture
def server():
    from dexemg_cli.viewer import open_server, stop_server

    s = open_server(port=0)
    yield s
    stop_server(s)


def test_missing_viser_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "viser", None)  # makes `import viser` raise ImportError
    with pytest.raises(DexemgError, match=r"pip install 'dexemg-cli\[view\]'"):
        import_viser()


@pytest.mark.parametrize("make", [cylinder_mesh, capsule_mesh])
def test_primitive_meshes_have_the_mujoco_extent(make):
    vertices, faces = make(0.02, 0.05)
    radial = np.linalg.norm(vertices[:, :2], axis=1)
    assert radial.max() == pytest.approx(0.02, rel=1e-6)
    cap = 0.02 if make is capsule_mesh else 0.0
    assert vertices[:, 2].max() == pytest.approx(0.05 + cap)
    assert vertices[:, 2].min() == pytest.approx(-0.05 - cap)
    assert faces.min() >= 0 and faces.max() < len(vertices)
    # Closed and outward: the signed volume from the faces matches the solid's volume.
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    exact = np.pi * 0.02**2 * 0.1 + (4 / 3 * np.pi * 0.02**3 if cap else 0.0)
    assert volume == pytest.approx(exact, rel=0.1)


@needs_viser
def test_scene_view_mirrors_a_real_scene_and_follows_the_hand(server):
    from dexemg_cli.sim.objects import get_object
    from dexemg_cli.sim.scene import Placement, SceneConfig, build_scene
    from dexemg_cli.viewer import SceneView

    scene = build_scene(SceneConfig(objects=(
        Placement(get_object("rock_A"), (0.0, -0.1)),  # a mesh geom
        Placement(get_object("sponge"), (0.15, 0.0)),  # a flex body
    )))
    model, data = scene.model, scene.data
    view = SceneView(server, model, data, max_rate_hz=1000.0)
    nodes = server.scene._handle_from_node_name
    drawn = [g for g in range(model.ngeom) if model.geom_rgba[g][3] > 0 or model.geom_matid[g] >= 0]
    assert set(view.geom_nodes) == set(drawn) and not view.skipped_geoms
    for g in view.geom_nodes:
        assert f"/scene/b{model.geom_bodyid[g]}/g{g}" in nodes
    assert len(view.flex_nodes) == 1
    mesh_geom = int(np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_MESH)[0])
    assert len(view.geom_nodes[mesh_geom].vertices) == model.mesh_vertnum[0]
    tip = model.body("hand/right_index_distal").id
    node = view.body_nodes[tip]
    np.testing.assert_allclose(node.position, data.xpos[tip], atol=1e-6)
    before = node.position.copy()
    scene.set_joint_targets(scene.joint_names, np.full(len(scene.joint_names), 0.8))
    scene.set_wrist(data.mocap_pos[scene.mocap_id] + [0.0, 0.0, 0.05],
                    data.mocap_quat[scene.mocap_id])
    for _ in range(3):
        scene.step(50)
        assert view.update(data, force=True)
    assert np.linalg.norm(node.position - before) > 0.01
    np.testing.assert_allclose(node.position, data.xpos[tip], atol=1e-6)
    np.testing.assert_allclose(view.body_nodes[tip].wxyz, data.xquat[tip], atol=1e-6)
    f0, n = int(model.flex_vertadr[0]), int(model.flex_vertnum[0])
    np.testing.assert_allclose(view.flex_nodes[0].points, data.flexvert_xpos[f0:f0 + n],
                               atol=1e-3)  # sent as float16
    view.remove()
    assert "/scene" not in server.scene._handle_from_node_name


@needs_viser
def test_updates_are_throttled(server):
    from dexemg_cli.sim.robot import SimRobot
    from dexemg_cli.viewer import SceneView

    robot = SimRobot(scene="empty", realtime=False)
    view = SceneView(server, robot.scene.model, robot.scene.data, max_rate_hz=2.0)
    assert not view.due()
    published = sum(view.update(robot.scene.data) for _ in range(50))
    assert published == 0 and view.publishes == 1  # only the initial frame
    with pytest.raises(DexemgError, match="rate must be positive"):
        SceneView(server, robot.scene.model, robot.scene.data, max_rate_hz=0)


@needs_viser
def test_joint_plot_keeps_the_last_window_in_order(server):
    from dexemg_cli.hands import wave22
    from dexemg_cli.viewer import JointPlot

    names = wave22.joint_names("right")
    plot = JointPlot(server, names, window_s=1.0, sample_rate_hz=10.0, max_rate_hz=1e6)
    assert "right_index_MCP_FE" in plot.joints and len(plot.joints) == 6
    k = names.index("right_index_MCP_FE")
    for i in range(25):
        q = np.zeros(len(names))
        q[k] = i * 0.01
        plot.push(i * 0.1, q)
    t, *series = plot.handle.data
    np.testing.assert_allclose(t, np.arange(15, 25) * 0.1)
    np.testing.assert_allclose(series[plot.joints.index("right_index_MCP_FE")],
                               np.arange(15, 25) * 0.01)
    with pytest.raises(DexemgError, match="unknown joints"):
        JointPlot(server, names, joints=["nope"])


@needs_viser
def test_viewed_output_poses_the_kinematic_hand():
    from dexemg_cli.hands import wave22
    from dexemg_cli.teleop.outputs import open_output

    names = wave22.joint_names("right")
    out = open_output("none", names, 50.0, view=True, view_port=0)
    try:
        assert out.url.startswith("http://localhost:")
        model, data = out.hand.model, out.hand.data
        tip = model.body("right_index_distal").id
        node = out.scene_view.body_nodes[tip]
        before = node.position.copy()
        lower, upper = wave22.joint_limits("right")
        out.scene_view.min_period_s = 0.0
        out.send(0, names, (lower + upper) / 2, None)
        out.send(20_000_000, names, upper, None)
        assert np.linalg.norm(node.position - before) > 0.01
        np.testing.assert_allclose(node.position, data.xpos[tip], atol=1e-6)
        assert len(out.plot.series()[0]) == 2
    finally:
        out.close()


@needs_viser
def test_sim_view_cli_serves_and_ends():
    result = runner.invoke(app, ["sim", "view", "--duration", "1s", "--port", "0",
                                 "--category", "sphere"])
    assert result.exit_code == 0, result.output
    assert "viewer at http://localhost:" in result.output
    assert "frames sent" in result.output
    bad = runner.invoke(app, ["sim", "view", "--category", "blob", "--duration", "1s"])
    assert bad.exit_code == 2 and "blob" in bad.output
    port = runner.invoke(app, ["sim", "view", "--port", "70000", "--duration", "1s"])
    assert port.exit_code == 2 and "--port must be in [0, 65535]" in port.output


@needs_viser
@pytest.mark.parametrize("robot", ["none", "sim"])
def test_teleop_view_cli(tmp_path, robot):
    from tests.teleop_support import write_checkpoint, write_session

    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    result = runner.invoke(app, [
        "teleop", "--model", str(ckpt), "--emg", f"replay:{session}", "--robot", robot,
        "--view", "--view-port", "0", "--duration", "0.5s", "--no-panel",
    ])
    assert result.exit_code == 0, result.output
    assert "viewer at http://localhost:" in result.output
    assert "teleop summary" in result.output


@needs_viser
def test_the_page_is_served_offline_from_the_bundled_client(server):
    import urllib.request

    from dexemg_cli.viewer import server_url

    with urllib.request.urlopen(server_url(server) + "/", timeout=5) as response:
        body = response.read().decode("utf-8", errors="replace")
    assert response.status == 200 and "<html" in body.lower()
    assert 'src="http' not in body and 'href="http' not in body  # nothing fetched from outside


def test_framing_fits_the_focus_in_the_view():
    from dexemg_cli.viewer import CAMERA_FOV_RAD, MIN_ASPECT, framing_for

    centres = np.array([[0.1, -0.2, 0.7], [0.3, 0.0, 0.9], [0.2, -0.1, 1.0]])
    radii = np.array([0.02, 0.05, 0.03])
    f = framing_for(centres, radii)
    low, high = (centres - radii[:, None]).min(0), (centres + radii[:, None]).max(0)
    np.testing.assert_allclose(f.look_at_m, (low + high) / 2)
    assert f.position_m[2] > f.look_at_m[2] and f.position_m[1] < f.look_at_m[1]  # above, front
    # Every sphere projects inside the view (vertical fov, width ≥ MIN_ASPECT × height), and
    # one reaches near the edge: the focus fills the view.
    forward = (f.look_at_m - f.position_m) / np.linalg.norm(f.look_at_m - f.position_m)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = centres - f.position_m
    depth = rel @ forward
    tan_v = np.tan(CAMERA_FOV_RAD / 2)
    extent = np.maximum((np.abs(rel @ up) + radii) / (depth * tan_v),
                        (np.abs(rel @ right) + radii) / (depth * MIN_ASPECT * tan_v))
    assert extent.max() < 1.0 and extent.max() > 0.75


@needs_viser
def test_the_camera_opens_on_the_hand_and_follows_it(server):
    from dexemg_cli.sim.robot import SimRobot
    from dexemg_cli.sim.view import scene_focus
    from dexemg_cli.viewer import SceneView, bodies_bounds

    robot = SimRobot(scene="default", realtime=False)
    scene = robot.scene
    focus, points = scene_focus(scene)
    hand = sorted(scene.hand_body_ids)
    assert set(hand) < set(focus) and scene.model.body("target").id not in focus
    view = SceneView(server, scene.model, scene.data, focus_bodies=hand, follow_bodies=hand,
                     max_rate_hz=1000.0)
    low, high = bodies_bounds(scene.model, scene.data, hand)
    camera = server.initial_camera
    np.testing.assert_allclose(camera.look_at, (low + high) / 2)
    assert view.framing.radius_m < 0.2  # the hand, not the table and the floor
    start_eye, start_target = camera.position.copy(), camera.look_at.copy()
    before = scene.data.xpos[hand].mean(axis=0)
    scene.set_wrist(scene.data.mocap_pos[scene.mocap_id] + [0.0, 0.1, 0.05],
                    scene.data.mocap_quat[scene.mocap_id])
    scene.step(300)
    assert view.update(scene.data, force=True)
    moved = scene.data.xpos[hand].mean(axis=0) - before
    assert np.linalg.norm(moved) > 0.05
    np.testing.assert_allclose(camera.position - start_eye, moved, atol=1e-9)
    np.testing.assert_allclose(camera.look_at - start_target, moved, atol=1e-9)
    view.follow_toggle.value = False  # the user turned following off: the camera stays
    eye = camera.position.copy()
    scene.set_wrist(scene.data.mocap_pos[scene.mocap_id] + [0.0, -0.1, 0.0],
                    scene.data.mocap_quat[scene.mocap_id])
    scene.step(300)
    assert view.update(scene.data, force=True)
    np.testing.assert_allclose(camera.position, eye)
    view.remove()

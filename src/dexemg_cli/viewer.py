"""A live 3D view of a MuJoCo model in the browser (viser), plus a joint-plot panel.

Why viser: it serves its bundled web client from the Python process, so the page works offline
and on machines without a display (unlike MuJoCo's native viewer). viser is an optional extra
(`pip install 'dexemg-cli[view]'`) and is imported only when a view is opened.

Scene layout: one viser frame per MuJoCo body (world pose from `data.xpos` / `data.xquat`), with
that body's geoms as children at their fixed local poses; flex bodies (soft objects) are drawn
as point clouds of their vertices. `SceneView.update` is throttled to `max_rate_hz` and only
sends the bodies that moved, so a control loop can call it every tick.

Camera: a page opens framed on what matters (`focus_bodies`: the hand and the object), not on
the whole ground plane; `frame_camera` sets viser's initial camera (also what "Reset View"
returns to) and moves the cameras of pages already open. With `follow_bodies` the cameras
translate with the hand, so a hand driven around by a wrist tracker stays in view (a checkbox
on the page turns following off, to orbit freely).
"""

from __future__ import annotations

import contextlib
import io
import time
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError

DEFAULT_PORT = 8080
DEFAULT_HOST = "127.0.0.1"
MOVE_TOLERANCE = 1e-6  # position (m) / quaternion component change below which a body is unsent
PLANE_HALF_SIZE_M = 2.0  # drawn half size of an infinite plane (size 0)
REPRESENTATIVE_JOINTS = ("thumb_CMC_FE", "thumb_MCP_FE", "index_MCP_FE", "index_PIP",
                         "middle_MCP_FE", "pinky_MCP_FE")
PLOT_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
# Camera: from the focus toward the eye — in front of the hand (−y), to its side and above.
VIEW_DIRECTION = (-0.45, -0.75, 0.55)
CAMERA_FOV_RAD = float(np.deg2rad(45.0))
FRAME_MARGIN = 1.15  # distance beyond the one that just fits the focus box in the view
MIN_ASPECT = 0.75  # the 3-D view's width / height we plan for (a narrow window, controls docked)
MIN_FOCUS_RADIUS_M = 0.05
FOLLOW_TOLERANCE_M = 0.01  # the hand moves this far before the cameras follow


def import_viser() -> Any:
    """The viser module, or a DexemgError saying how to install it."""
    try:
        import viser
    except ImportError:
        raise DexemgError("install the view extra: pip install 'dexemg-cli[view]'") from None
    return viser


def open_server(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Any:
    """Start a viser server (the next free port from `port`; 0 = any free port)."""
    viser = import_viser()
    if not 0 <= int(port) <= 65535:
        raise DexemgError(f"--port must be between 0 and 65535, got {port}")
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner; we print a URL
            server = viser.ViserServer(host=host, port=int(port), verbose=False)
    except OSError as exc:
        raise DexemgError(f"cannot start the viewer on {host}:{port} ({exc})") from exc
    server.scene.set_up_direction("+z")
    # Dock the controls (joint plot, trial info) at the right edge so they do not cover the
    # scene: the 3-D view's centre, where the camera aims, is then the centre of what is seen.
    panel = getattr(server.gui, "main_panel", None)
    if panel is not None and hasattr(panel, "dock_right"):
        panel.dock_right()
    return server


def stop_server(server: Any) -> None:
    """Stop the server quietly (viser prints a line on shutdown)."""
    with contextlib.redirect_stdout(io.StringIO()):
        server.stop()


def server_url(server: Any) -> str:
    """The page's address as a user types it."""
    host = server.get_host()
    shown = "localhost" if host in ("127.0.0.1", "0.0.0.0", "localhost") else host
    return f"http://{shown}:{server.get_port()}"


# -- meshes for the primitives viser lacks ------------------------------------------------------
def _ring_faces(n: int, start_a: int, start_b: int) -> list[tuple[int, int, int]]:
    """Quads between two rings of n vertices as triangles (outward normals for a→b along +z)."""
    faces = []
    for k in range(n):
        a0, a1 = start_a + k, start_a + (k + 1) % n
        b0, b1 = start_b + k, start_b + (k + 1) % n
        faces += [(a0, a1, b1), (a0, b1, b0)]
    return faces


def cylinder_mesh(radius_m: float, half_length_m: float,
                  segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder along z centred at the origin: vertices (V, 3), faces (F, 3)."""
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius_m * np.cos(angle), radius_m * np.sin(angle)], axis=1)
    bottom = np.column_stack([ring, np.full(segments, -half_length_m)])
    top = np.column_stack([ring, np.full(segments, half_length_m)])
    centres = np.array([[0.0, 0.0, -half_length_m], [0.0, 0.0, half_length_m]])
    vertices = np.vstack([bottom, top, centres])
    cb, ct = 2 * segments, 2 * segments + 1
    faces = _ring_faces(segments, 0, segments)
    for k in range(segments):
        k1 = (k + 1) % segments
        faces += [(cb, k1, k), (ct, segments + k, segments + k1)]
    return vertices, np.asarray(faces, np.uint32)


def capsule_mesh(radius_m: float, half_length_m: float, segments: int = 16,
                 rings: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A capsule along z (a cylinder of half length `half_length_m` with hemispherical caps)."""
    angle = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    layers = []
    # From the bottom pole upward: bottom hemisphere rings, then top hemisphere rings.
    for polar in np.linspace(-np.pi / 2, 0.0, rings + 1)[1:]:
        layers.append((radius_m * np.cos(polar), -half_length_m + radius_m * np.sin(polar)))
    for polar in np.linspace(0.0, np.pi / 2, rings + 1)[:-1]:
        layers.append((radius_m * np.cos(polar), half_length_m + radius_m * np.sin(polar)))
    vertices = [np.column_stack([r * np.cos(angle), r * np.sin(angle), np.full(segments, z)])
                for r, z in layers]
    poles = np.array([[0.0, 0.0, -half_length_m - radius_m], [0.0, 0.0, half_length_m + radius_m]])
    all_vertices = np.vstack(vertices + [poles])
    faces: list[tuple[int, int, int]] = []
    for i in range(len(layers) - 1):
        faces += _ring_faces(segments, i * segments, (i + 1) * segments)
    south, north = len(layers) * segments, len(layers) * segments + 1
    last = (len(layers) - 1) * segments
    for k in range(segments):
        k1 = (k + 1) % segments
        faces += [(south, k1, k), (north, last + k, last + k1)]
    return all_vertices, np.asarray(faces, np.uint32)


@dataclass(frozen=True)
class Framing:
    """A camera pose that shows the focus: eye `position_m` looking at `look_at_m` (world, m);
    `radius_m` is half the diagonal of the focus box."""

    look_at_m: np.ndarray
    position_m: np.ndarray
    radius_m: float


def geoms_of(model: Any, body_ids: Sequence[int]) -> np.ndarray:
    """Indices of the geoms attached to `body_ids`."""
    return np.flatnonzero(np.isin(np.asarray(model.geom_bodyid), np.asarray(body_ids, int)))


def focus_spheres(model: Any, data: Any, body_ids: Sequence[int],
                  points_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Bounding spheres (centres (n, 3) m, radii (n,) m) of the geoms of `body_ids`, plus any
    extra points (e.g. a soft body's vertices, radius 0); needs current geom poses."""
    geoms = geoms_of(model, body_ids)
    centres = np.asarray(data.geom_xpos, float)[geoms].reshape(-1, 3)
    radii = np.asarray(model.geom_rbound, float)[geoms].reshape(-1)
    if points_m is not None and len(points_m):
        centres = np.vstack([centres, np.asarray(points_m, float).reshape(-1, 3)])
        radii = np.concatenate([radii, np.zeros(len(points_m))])
    if not len(centres):
        raise DexemgError("nothing to frame: the focus bodies have no geoms")
    return centres, radii


def bodies_bounds(model: Any, data: Any, body_ids: Sequence[int],
                  points_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned box (low, high) around `focus_spheres`."""
    centres, radii = focus_spheres(model, data, body_ids, points_m)
    return (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)


def framing_for(centres_m: np.ndarray, radii_m: np.ndarray,
                direction: Sequence[float] = VIEW_DIRECTION,
                fov_rad: float = CAMERA_FOV_RAD, aspect: float = MIN_ASPECT) -> Framing:
    """Aim at the centre of the spheres' box from along `direction`, as near as sees every
    sphere whole in a view `fov_rad` high and at least `aspect` × as wide (+ `FRAME_MARGIN`)."""
    centres = np.asarray(centres_m, float).reshape(-1, 3)
    radii = np.asarray(radii_m, float).reshape(-1)
    low, high = (centres - radii[:, None]).min(axis=0), (centres + radii[:, None]).max(axis=0)
    target = (low + high) / 2
    radius = max(float(np.linalg.norm(high - low)) / 2, MIN_FOCUS_RADIUS_M)
    back = np.asarray(direction, float) / np.linalg.norm(direction)  # target → eye
    forward = -back
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = centres - target
    depth = rel @ forward  # beyond the target, seen from the eye
    tan_v = np.tan(fov_rad / 2)
    # A sphere's silhouette half-width at depth d is ≤ r / cos(half fov): conservative.
    pad = radii / np.cos(fov_rad / 2)
    need = np.maximum((np.abs(rel @ up) + pad) / tan_v,
                      (np.abs(rel @ right) + pad) / (aspect * tan_v)) - depth
    distance = max(FRAME_MARGIN * float(need.max()), 2 * MIN_FOCUS_RADIUS_M)
    return Framing(target, target + back * distance, radius)


_AIMED_ON_CONNECT: weakref.WeakSet = weakref.WeakSet()


def _aim(client: Any, position_m: np.ndarray, look_at_m: np.ndarray, fov_rad: float) -> None:
    with contextlib.suppress(AssertionError, ValueError):  # a page closing meanwhile
        client.camera.fov = fov_rad
        client.camera.position = position_m
        client.camera.look_at = look_at_m


def frame_camera(server: Any, framing: Framing, fov_rad: float = CAMERA_FOV_RAD) -> None:
    """Open new pages (and "Reset View") on `framing`, and move the pages already open."""
    camera = server.initial_camera
    camera.fov = fov_rad
    camera.up = (0.0, 0.0, 1.0)
    camera.position = framing.position_m
    camera.look_at = framing.look_at_m
    for client in server.get_clients().values():
        _aim(client, framing.position_m, framing.look_at_m, fov_rad)
    if server not in _AIMED_ON_CONNECT:
        # A page's first camera report can predate the initial camera it was sent; aiming it
        # explicitly on connect puts it on the current framing whatever it reported.
        _AIMED_ON_CONNECT.add(server)
        server.on_client_connect(lambda client: _aim(
            client, server.initial_camera.position, server.initial_camera.look_at,
            server.initial_camera.fov))


def _shift_cameras(server: Any, offset_m: np.ndarray) -> None:
    """Move the framing by `offset_m` and put every open page's camera on it.

    Absolute, not relative to what a page last reported: reports lag the messages sent to
    the page, and shifting from a stale one would drift away from the hand. So a page that
    follows shows the framing's angle; unticking "camera follows the hand" frees the camera.
    """
    camera = server.initial_camera
    camera.position = camera.position + offset_m
    camera.look_at = camera.look_at + offset_m
    for client in server.get_clients().values():
        _aim(client, camera.position, camera.look_at, camera.fov)


def _rgb(rgba: np.ndarray) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgba[:3])  # type: ignore[return-value]


class SceneView:
    """Viser nodes mirroring a MuJoCo model; `update(data)` moves them to data's poses.

    Why bodies, not geoms, are the moving nodes: a hand has several geoms per link, and a
    body pose is what MuJoCo computes anyway, so an update sends one pose per moved body.
    """

    def __init__(self, server: Any, model: Any, data: Any, root: str = "/scene",
                 max_rate_hz: float = 30.0, geom_groups: Sequence[int] = (0, 1, 2),
                 focus_bodies: Sequence[int] | None = None,
                 focus_points_m: np.ndarray | None = None,
                 follow_bodies: Sequence[int] | None = None) -> None:
        """focus_bodies (+ focus_points_m): what the camera opens framed on (None: leave the
        camera alone). follow_bodies: the cameras translate as the centre of their box moves."""
        import mujoco

        if max_rate_hz <= 0:
            raise DexemgError(f"viewer rate must be positive, got {max_rate_hz}")
        self.server = server
        self.model = model
        self.root = root.rstrip("/")
        self.min_period_s = 1.0 / float(max_rate_hz)
        self._last_publish_s = -np.inf
        self.publishes = 0
        self.skipped_geoms: list[str] = []
        scene = server.scene
        self._root_node = scene.add_frame(self.root, show_axes=False)
        self.body_nodes: dict[int, Any] = {}
        self.geom_nodes: dict[int, Any] = {}
        for g in range(model.ngeom):
            if int(model.geom_group[g]) not in geom_groups:
                continue
            body = int(model.geom_bodyid[g])
            rgba = (model.mat_rgba[model.geom_matid[g]] if model.geom_matid[g] >= 0
                    else model.geom_rgba[g])
            if float(rgba[3]) <= 0.0:
                continue
            if body not in self.body_nodes:
                self.body_nodes[body] = scene.add_frame(f"{self.root}/b{body}", show_axes=False)
            node = self._add_geom(scene, f"{self.root}/b{body}/g{g}", g, rgba, mujoco)
            if node is not None:
                self.geom_nodes[g] = node
        self.flex_nodes: dict[int, Any] = {}
        self._flex_ranges: list[tuple[int, int, int]] = []
        for f in range(model.nflex):
            start, count = int(model.flex_vertadr[f]), int(model.flex_vertnum[f])
            colour = np.array(_rgb(model.flex_rgba[f]), np.uint8)
            self.flex_nodes[f] = scene.add_point_cloud(
                f"{self.root}/flex{f}", points=np.asarray(data.flexvert_xpos[start:start + count],
                                                          np.float32),
                colors=colour, point_size=0.012, point_shape="circle")
            self._flex_ranges.append((f, start, count))
        self._bodies = np.array(sorted(self.body_nodes), dtype=np.int64)
        self._sent_pos = np.full((len(self._bodies), 3), np.nan)
        self._sent_quat = np.full((len(self._bodies), 4), np.nan)
        self.framing: Framing | None = None
        if focus_bodies is not None:
            self.framing = framing_for(*focus_spheres(model, data, focus_bodies, focus_points_m))
            frame_camera(server, self.framing)
        self._follow = None if follow_bodies is None else geoms_of(model, follow_bodies)
        if self._follow is not None and not len(self._follow):
            raise DexemgError("nothing to follow: the follow bodies have no geoms")
        self._followed_m = None if self._follow is None else self._follow_centre(data)
        self.follow_toggle = None if self._follow is None else server.gui.add_checkbox(
            "camera follows the hand", initial_value=True)
        self.update(data, force=True)

    def _follow_centre(self, data: Any) -> np.ndarray:
        """Centre of the followed bodies' box: with the hand and the object both followed, the
        camera keeps both in view as the hand reaches, lifts and carries."""
        centres = np.asarray(data.geom_xpos)[self._follow]
        radii = np.asarray(self.model.geom_rbound)[self._follow][:, None]
        return ((centres - radii).min(axis=0) + (centres + radii).max(axis=0)) / 2

    def _add_geom(self, scene: Any, name: str, g: int, rgba: np.ndarray, mujoco: Any) -> Any:
        model = self.model
        kind = int(model.geom_type[g])
        size = np.asarray(model.geom_size[g], float)
        pose = {"position": np.asarray(model.geom_pos[g], float),
                "wxyz": np.asarray(model.geom_quat[g], float)}
        colour = _rgb(rgba)
        opacity = None if float(rgba[3]) >= 1.0 else float(rgba[3])
        T = mujoco.mjtGeom
        if kind == T.mjGEOM_BOX:
            return scene.add_box(name, color=colour, dimensions=2 * size, opacity=opacity, **pose)
        if kind == T.mjGEOM_SPHERE:
            return scene.add_icosphere(name, radius=float(size[0]), color=colour, subdivisions=2,
                                       opacity=opacity, **pose)
        if kind == T.mjGEOM_ELLIPSOID:
            return scene.add_icosphere(name, radius=1.0, color=colour, subdivisions=2,
                                       scale=tuple(size), opacity=opacity, **pose)
        if kind in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE):
            make = cylinder_mesh if kind == T.mjGEOM_CYLINDER else capsule_mesh
            vertices, faces = make(float(size[0]), float(size[1]))
        elif kind == T.mjGEOM_PLANE:
            hx = float(size[0]) or PLANE_HALF_SIZE_M
            hy = float(size[1]) or PLANE_HALF_SIZE_M
            vertices = np.array([[-hx, -hy, 0.0], [hx, -hy, 0.0], [hx, hy, 0.0], [-hx, hy, 0.0]])
            faces = np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
        elif kind == T.mjGEOM_MESH:
            mesh = int(model.geom_dataid[g])
            v0, nv = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
            f0, nf = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
            vertices = np.asarray(model.mesh_vert[v0:v0 + nv], float)
            faces = np.asarray(model.mesh_face[f0:f0 + nf], np.uint32)
        else:  # heightfields, SDFs: not drawn
            self.skipped_geoms.append(f"geom {g} ({T(kind).name})")
            return None
        return scene.add_mesh_simple(name, vertices=vertices, faces=faces, color=colour,
                                     opacity=opacity, flat_shading=kind == T.mjGEOM_MESH, **pose)

    def due(self) -> bool:
        """Whether the next `update` would publish (callers skip computing poses otherwise)."""
        return time.perf_counter() - self._last_publish_s >= self.min_period_s

    def update(self, data: Any, force: bool = False) -> bool:
        """Send the poses of the bodies that moved; at most `max_rate_hz` times per second.

        Returns whether it published. `data` must have current xpos/xquat (after mj_step,
        mj_forward or mj_kinematics).
        """
        now = time.perf_counter()
        if not force and now - self._last_publish_s < self.min_period_s:
            return False
        self._last_publish_s = now
        pos = np.asarray(data.xpos)[self._bodies]
        quat = np.asarray(data.xquat)[self._bodies]
        moved = (np.abs(pos - self._sent_pos).max(axis=1, initial=0.0) > MOVE_TOLERANCE) | (
            np.abs(quat - self._sent_quat).max(axis=1, initial=0.0) > MOVE_TOLERANCE)
        moved |= np.isnan(self._sent_pos[:, 0])
        with self.server.atomic():
            for i in np.flatnonzero(moved):
                node = self.body_nodes[int(self._bodies[i])]
                node.position = pos[i]
                node.wxyz = quat[i]
            for f, start, count in self._flex_ranges:
                self.flex_nodes[f].points = np.asarray(
                    data.flexvert_xpos[start:start + count], np.float32)
            if self._follow is not None:
                centre = self._follow_centre(data)
                offset = centre - self._followed_m
                if np.linalg.norm(offset) > FOLLOW_TOLERANCE_M:
                    if self.follow_toggle is not None and self.follow_toggle.value:
                        _shift_cameras(self.server, offset)
                    self._followed_m = centre
        self._sent_pos[moved] = pos[moved]
        self._sent_quat[moved] = quat[moved]
        self.publishes += 1
        return True

    def remove(self) -> None:
        """Take this model's nodes off the page (e.g. before showing the next trial's world)."""
        self._root_node.remove()
        if self.follow_toggle is not None:
            self.follow_toggle.remove()


class JointPlot:
    """A uPlot chart of the last `window_s` seconds of a few commanded joints.

    `push` only writes one row into a ring buffer (constant work per tick); the chart is re-sent
    at most `max_rate_hz` times per second.
    """

    def __init__(self, server: Any, joint_names: Sequence[str], window_s: float = 10.0,
                 sample_rate_hz: float = 50.0, max_rate_hz: float = 10.0,
                 joints: Sequence[str] | None = None) -> None:
        names = list(joint_names)
        chosen = list(joints) if joints is not None else [
            n for n in names if any(n.endswith(suffix) for suffix in REPRESENTATIVE_JOINTS)
        ] or names[:4]
        missing = [j for j in chosen if j not in names]
        if missing:
            raise DexemgError(f"cannot plot unknown joints {missing}")
        self.joints = tuple(chosen)
        self._index = np.array([names.index(j) for j in chosen], np.int64)
        self._capacity = max(2, int(np.ceil(window_s * sample_rate_hz)))
        self._t_s = np.zeros(self._capacity)
        self._values = np.zeros((self._capacity, len(chosen)))
        self._n = 0
        self.min_period_s = 1.0 / float(max_rate_hz)
        self._last_publish_s = -np.inf
        self.publishes = 0
        series = [{"label": "t (s)"}] + [
            {"label": j, "stroke": PLOT_COLOURS[i % len(PLOT_COLOURS)], "width": 1.5}
            for i, j in enumerate(chosen)
        ]
        empty = tuple(np.zeros(2) for _ in range(len(chosen) + 1))
        self.handle = server.gui.add_uplot(
            data=empty, series=tuple(series), title="commanded joints (rad)",
            scales={"x": {"time": False}}, aspect=1.6,
        )

    def push(self, t_s: float, positions_rad: np.ndarray) -> bool:
        """Record one command (positions in `joint_names` order); returns whether it re-sent."""
        i = self._n % self._capacity
        self._t_s[i] = t_s
        self._values[i] = np.asarray(positions_rad)[self._index]
        self._n += 1
        now = time.perf_counter()
        if now - self._last_publish_s < self.min_period_s:
            return False
        self._last_publish_s = now
        self.handle.data = self.series()
        self.publishes += 1
        return True

    def series(self) -> tuple[np.ndarray, ...]:
        """(t_s (n,), joint_0 (n,), ...) oldest first, the chart's data."""
        n = min(self._n, self._capacity)
        order = (np.arange(n) + (self._n - n)) % self._capacity
        return (self._t_s[order].copy(),) + tuple(self._values[order, k].copy()
                                                  for k in range(len(self.joints)))

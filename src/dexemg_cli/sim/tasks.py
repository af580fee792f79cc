"""Long-horizon tasks: desktop packaging (pick an object, put it in a box, push the box) and
table wiping (grasp a sponge and sweep a marked region with it).

Scored like the published sub-phase table: Grasp (the first grasp lifts the object),
Execution (packaging: the object ends in the box and the box is pushed to its goal; wiping:
the held sponge wiped ≥ `WIPE_COVERAGE_THRESHOLD` of the region's cells), One-shot (on the
first attempt) and With-retry (success when one re-grasp is allowed after a failed grasp or
a drop, while the object still lies on the table). Both tasks share the attempt loop.

Each task's goal has one judge here (`PackagingJudge`, `SweepJudge`; the picks are judged by
`sim.judges.GraspJudge`), used alike by the scripted drivers below and by the teleop loop's
(`loop_tasks.run_loop_packaging`, `run_loop_wiping`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace

import mujoco
import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.spec import vec3
from dexemg_cli.rotations import matrix_to_quat_wxyz, matrix_to_rpy
from dexemg_cli.sim.bench import CONTROL_PERIOD_S, place_hand, play
from dexemg_cli.sim.bench_types import TaskResult
from dexemg_cli.sim.controllers import Controller, FingerSource, TaskRun, oracle_fingers
from dexemg_cli.sim.judges import SLIP_DISTANCE_M, grasp_judge, in_wrist_frame
from dexemg_cli.sim.objects import objects_for
from dexemg_cli.sim.scene import (
    TABLE_TOP_Z_M,
    Placement,
    Scene,
    SceneConfig,
    build_scene,
)
from dexemg_cli.sim.script import (
    GRASPS,
    PLACE_CLEARANCE_M,
    PUSH_TIP_CLEARANCE_M,
    TrialScript,
    hand_kinematics,
    plan_trial,
)

TASKS = ("packaging", "wiping")
BOX_INNER_HALF_M = 0.075
BOX_WALL_M = 0.005
BOX_WALL_HEIGHT_M = 0.03
BOX_FLOOR_M = 0.004
BOX_DROP_M = 0.012  # objects are let go this far above the box floor, clear of the walls
BOX_MASS_KG = 0.8
BOX_XY_M = (0.0, 0.17)
PUSH_DISTANCE_M = 0.10
PUSH_GOAL_M = 0.07  # the box counts as pushed once it moved this far along +x
UNUSED_TARGET_XY_M = (0.33, 0.29)  # the grasp benchmark's tray, out of the way in a corner
PACKAGING_CATEGORIES = ("sphere", "cylinder", "irregular", "tiny", "deformable")
# Wiping: the trained sponge (a soft flexcomp block) is the wiping cloth; the marked region
# lies beside the box's spot, split into square cells.
WIPING_CATEGORY = "deformable"
WIPE_REGION_CENTRE_M = (0.0, 0.10)
WIPE_REGION_HALF_M = (0.08, 0.05)
WIPE_CELL_M = 0.01
WIPE_ROWS_Y_M = (-0.032, 0.0, 0.032)  # stroke rows, relative to the region's centre
WIPE_STROKE_INSET_M = 0.01  # strokes start/end this far inside the region's x edges
WIPE_PRESS_M = 0.004  # the sponge is pressed this far into the region while sweeping
WIPE_STROKE_S = 1.0
WIPE_SHIFT_S = 0.3
WIPE_COVERAGE_THRESHOLD = 0.8
# The sponge is held level and high: fingertips aimed at its mid-height, not under it, so
# they clear the surface while the underside wipes (the packaging squeeze curls them under).
WIPE_GRASP = replace(GRASPS[WIPING_CATEGORY], name="wipe-hold", pitch_rad=0.0, aim_below=0.5,
                     palm_gap_m=0.0)
WIPE_REGION_FRICTION = 0.4
WIPE_REGION_THICK_M = 0.001
WIPE_LET_GO_S = 0.1  # not held this long (no contact, or the hand opened) = let go
WIPE_MIN_CLOSURE = 0.6  # measured closure (see `hand_closure`) below which the hand is open
WIPE_CONTACT_RADIUS_M = 0.012  # about half the sponge's node spacing (28 x 40 mm)


def box_mjcf(xy_m: tuple[float, float]) -> str:
    """An open box (floor + four walls) free to slide on the table."""
    hi, wt, wh, ft = BOX_INNER_HALF_M, BOX_WALL_M, BOX_WALL_HEIGHT_M, BOX_FLOOR_M
    ho = hi + wt
    wall_mass = 0.6 * BOX_MASS_KG / 4
    geoms = [
        f'<geom name="box_floor" type="box" size="{ho} {ho} {ft / 2}" pos="0 0 {ft / 2}" '
        f'mass="{0.4 * BOX_MASS_KG}" rgba="0.72 0.55 0.35 1" friction="0.5 0.01 0.0001"/>'
    ]
    for sx, sy, size in ((1, 0, (wt / 2, ho, wh / 2)), (-1, 0, (wt / 2, ho, wh / 2)),
                         (0, 1, (hi, wt / 2, wh / 2)), (0, -1, (hi, wt / 2, wh / 2))):
        geoms.append(
            f'<geom type="box" size="{size[0]} {size[1]} {size[2]}" '
            f'pos="{sx * (hi + wt / 2)} {sy * (hi + wt / 2)} {wh / 2}" mass="{wall_mass}" '
            f'rgba="0.66 0.5 0.3 1"/>'
        )
    return (
        f'<body name="box" pos="{xy_m[0]} {xy_m[1]} {TABLE_TOP_Z_M + 0.0005}">'
        f'<freejoint name="box_free"/>{"".join(geoms)}</body>'
    )


def _execute(scene: Scene, script: TrialScript, source: FingerSource, monitor=None) -> None:
    """Play one script on the scene: wrist via mocap, fingers from the source."""
    for t_s in play(scene, script, source):
        if monitor is not None:
            monitor(t_s + CONTROL_PERIOD_S)


def push_script(scene: Scene, pick: TrialScript, box_xy: np.ndarray) -> TrialScript:
    """From wherever the hand is: the flat hand, fingers down and palm toward +x, goes behind
    the box and pushes it along +x (the hand stays open: `closed_rad` is the open posture)."""
    # columns: hand x (thumb) → −y, hand y (dorsal) → −x, hand z (fingers) → −z
    rotation = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    quat = matrix_to_quat_wxyz(rotation)
    kin = hand_kinematics(scene.hand)
    reach_m = float(kin.tip("middle", {})[2])  # wrist to the straight middle fingertip
    ho = BOX_INNER_HALF_M + BOX_WALL_M
    z = TABLE_TOP_Z_M + PUSH_TIP_CLEARANCE_M + reach_m
    start = np.asarray(scene.data.mocap_pos[scene.mocap_id]).copy()
    behind = np.array([box_xy[0] - ho - 0.035, box_xy[1], z])
    above = behind + np.array([-0.04, 0.0, 0.12])
    pushed = behind + np.array([0.035 + PUSH_DISTANCE_M, 0.0, 0.0])
    away = pushed + np.array([-0.06, 0.0, 0.10])
    phases = (("reposition", 1.0), ("lower", 0.6), ("push", 1.4), ("withdraw", 0.5),
              ("settle", 0.4))
    starts = np.concatenate([[0.0], np.cumsum([d for _, d in phases])[:-1]])
    waypoints = np.stack([start, above, behind, pushed, away, away])
    return TrialScript(
        waypoints_m=waypoints,
        quats_wxyz=np.stack([scene.data.mocap_quat[scene.mocap_id]] + [quat] * 5),
        phase_names=tuple(n for n, _ in phases),
        phase_starts_s=tuple(float(s) for s in starts),
        duration_s=float(sum(d for _, d in phases)),
        open_rad=pick.open_rad,
        closed_rad=pick.open_rad,
    )


def _object_pose(scene: Scene) -> tuple[np.ndarray, float]:
    """Centre and yaw of the task object now."""
    centre = scene.object_position()
    body = scene.data.body(scene.object_body_names[0])
    _, _, yaw = matrix_to_rpy(np.asarray(body.xmat).reshape(3, 3))
    return centre, yaw


def in_box(scene: Scene) -> bool:
    """Whether the task object's centre lies inside the box (between its walls, above its
    floor, below a little over its rim)."""
    box = scene.data.body("box")
    rotation = np.asarray(box.xmat).reshape(3, 3)
    local = rotation.T @ (scene.object_position() - box.xpos)
    return bool(abs(local[0]) < BOX_INNER_HALF_M and abs(local[1]) < BOX_INNER_HALF_M
                and BOX_FLOOR_M - 0.005 < local[2] < BOX_WALL_HEIGHT_M + 0.05)


@dataclass
class PackagingJudge:
    """Execution of a packaging trial, whichever driver plays it (the oracle's `run_packaging`,
    the loop's `loop_tasks.run_loop_packaging`): a pick ends with the object in the box
    (`placed`), then the push (`start_push` when it begins) moves the box ≥ `PUSH_GOAL_M`
    along +x with the object still in it (`done`)."""

    box_x0_m: float | None = None  # the box's x (m) when the push began; None: no push

    def placed(self, scene: Scene) -> bool:
        """Whether the pick that just ended left the object in the box."""
        return in_box(scene)

    def start_push(self, scene: Scene) -> None:
        self.box_x0_m = float(scene.data.body("box").xpos[0])

    def done(self, scene: Scene) -> bool:
        """The task's execution at its end: placed, pushed to the goal, still in the box."""
        if self.box_x0_m is None:
            return False
        pushed = float(scene.data.body("box").xpos[0]) - self.box_x0_m >= PUSH_GOAL_M
        return bool(pushed and in_box(scene))


def _attempts(scene: Scene, obj, xy: tuple[float, float], yaw: float,
              rng: np.random.Generator, plan, attempt) -> tuple[bool, bool, int, TrialScript]:
    """Up to two grasp attempts of `obj` (the second only when the first did not finish).

    `plan(centre_xy, yaw_rad, approach_error_m (3,), start_m) -> TrialScript` plans one attempt;
    `attempt(script, rest_z_m) -> (grasped, done)` plays it. A retry re-plans from where the
    object lies now, and only while it still lies on the table. Returns (first attempt
    grasped, done, attempts used, last script).
    """
    rest_z = 0.0
    first_grasp = done = False
    attempts = 0
    script = None
    start = scene.config.wrist_start_m
    while attempts < 2 and not done:
        attempts += 1
        centre, obj_yaw = (np.array([*xy, 0.0]), yaw) if attempts == 1 else _object_pose(scene)
        if attempts > 1 and abs(centre[2] - rest_z) > 0.02:
            break  # the object is not lying on the table any more: no re-grasp possible
        error = rng.normal(0.0, 0.002, 3)
        script = plan((float(centre[0]), float(centre[1])), obj_yaw, error, start)
        if attempts == 1:
            place_hand(scene, script)
            rest_z = float(scene.object_position()[2])
        grasped, done = attempt(script, rest_z)
        if attempts == 1:
            first_grasp = grasped
        start = vec3(scene.data.mocap_pos[scene.mocap_id])
    assert script is not None
    return first_grasp, done, attempts, script


def _lift_judge(scene: Scene, script: TrialScript, rest_z: float):
    """The pick's grasp judge (grasped at the end of the lift; half a tick early, as this
    driver's float tick times need) and the monitor that feeds it."""
    judge = grasp_judge(script, 0.0, rest_z, early_s=CONTROL_PERIOD_S / 2)
    wrist = scene.data.body("wrist")

    def monitor(t_after: float) -> None:
        obj_m = scene.object_position()
        judge.observe(t_after, obj_m, in_wrist_frame(wrist, obj_m))

    return judge, monitor


def task_scene(trial: int, seed: int, category: str, side: str, extra_mjcf: str):
    """The trial's object (trained set of `category`) at a random spot in front, and its rng."""
    obj = objects_for(category, "trained")[0]
    rng = np.random.default_rng([seed, 7, trial])
    xy = (float(rng.uniform(-0.06, 0.06)), float(rng.uniform(-0.14, -0.08)))
    yaw = float(rng.uniform(-0.3, 0.3))
    scene = build_scene(SceneConfig(objects=(Placement(obj, xy, yaw),), side=side,
                                    target_xy_m=UNUSED_TARGET_XY_M,
                                    extra_bodies_mjcf=extra_mjcf))
    return obj, rng, xy, yaw, scene


def _source(source_for, category: str, trial: int):
    return source_for(category, trial) if source_for else oracle_fingers


def run_packaging(trial: int, source_for=None, controller: str = "oracle", seed: int = 0,
                  side: str = "right") -> TaskResult:
    """One packaging trial: up to two pick-and-place attempts, then the push."""
    wall0 = time.perf_counter()
    category = PACKAGING_CATEGORIES[trial % len(PACKAGING_CATEGORIES)]
    obj, rng, xy, yaw, scene = task_scene(trial, seed, category, side, box_mjcf(BOX_XY_M))
    kin = hand_kinematics(scene.hand)
    source = _source(source_for, category, trial)

    def plan(centre_xy, obj_yaw, error, start) -> TrialScript:
        return plan_trial(obj, centre_xy, obj_yaw, BOX_XY_M, scene.joint_names, side, start,
                          kin, error, BOX_FLOOR_M + BOX_DROP_M)

    judge = PackagingJudge()

    def attempt(script: TrialScript, rest_z: float) -> tuple[bool, bool]:
        grasp, monitor = _lift_judge(scene, script, rest_z)
        _execute(scene, script, source, monitor)
        return grasp.grasped, judge.placed(scene)

    first_grasp, placed, attempts, script = _attempts(scene, obj, xy, yaw, rng, plan, attempt)
    if placed:
        judge.start_push(scene)
        _execute(scene, push_script(scene, script, np.array(scene.data.body("box").xpos[:2])),
                 source)
    done = judge.done(scene)
    return TaskResult(
        task="packaging", controller=controller, trial=trial, object_name=obj.name,
        grasp=bool(first_grasp), execution=bool(done), one_shot=bool(done and attempts == 1),
        with_retry=bool(done), attempts=attempts, sim_time_s=float(scene.data.time),
        wall_time_s=time.perf_counter() - wall0,
    )


def region_mjcf() -> str:
    """The marked region: a thin glossy patch on the table (a wipe-clean surface).

    Why its own friction: with the table's 1.0 a sponge pressed onto it is dragged out of
    the grasp; a wipe-clean surface is slick (`WIPE_REGION_FRICTION`), and `priority`
    makes its value, not the larger of the pair, govern the sponge's contact.
    """
    (cx, cy), (hx, hy) = WIPE_REGION_CENTRE_M, WIPE_REGION_HALF_M
    # one cell's margin so strokes that overshoot the edge do not catch on the table
    mx, my = hx + WIPE_CELL_M, hy + WIPE_CELL_M
    return (
        f'<geom name="wipe_region" type="box" size="{mx} {my} {WIPE_REGION_THICK_M / 2}" '
        f'pos="{cx} {cy} {TABLE_TOP_Z_M + WIPE_REGION_THICK_M / 2}" priority="1" '
        f'friction="{WIPE_REGION_FRICTION} 0.005 0.0001" condim="3" rgba="0.2 0.45 0.85 1"/>'
    )


def region_cells() -> np.ndarray:
    """Centres (n, 2) of the region's `WIPE_CELL_M` square cells (world xy)."""
    (cx, cy), (hx, hy) = WIPE_REGION_CENTRE_M, WIPE_REGION_HALF_M
    nx, ny = int(round(2 * hx / WIPE_CELL_M)), int(round(2 * hy / WIPE_CELL_M))
    xs = cx - hx + WIPE_CELL_M * (np.arange(nx) + 0.5)
    ys = cy - hy + WIPE_CELL_M * (np.arange(ny) + 0.5)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


def stroke_rows() -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, end) sponge-centre xy (2,) of each stroke: boustrophedon along x, one row per
    `WIPE_ROWS_Y_M` offset, `WIPE_STROKE_INSET_M` inside the region's x edges."""
    (cx, cy), (hx, _) = WIPE_REGION_CENTRE_M, WIPE_REGION_HALF_M
    x0, x1 = cx - hx + WIPE_STROKE_INSET_M, cx + hx - WIPE_STROKE_INSET_M
    rows = []
    for row, dy in enumerate(WIPE_ROWS_Y_M):
        a, b = (x0, x1) if row % 2 == 0 else (x1, x0)
        rows.append((np.array([a, cy + dy]), np.array([b, cy + dy])))
    return rows


def sweep_start_xy() -> tuple[float, float]:
    """Where the sponge's centre first touches down: the first stroke's start."""
    (cx, cy), (hx, _) = WIPE_REGION_CENTRE_M, WIPE_REGION_HALF_M
    return (cx - hx + WIPE_STROKE_INSET_M, cy + WIPE_ROWS_Y_M[0])


def pick_for_wiping(pick: TrialScript) -> TrialScript:
    """The pick script cut where the sponge is pressed down on the first stroke's start."""
    place_end = pick.phase_names.index("release")  # waypoint index where the sponge is down
    return TrialScript(
        waypoints_m=np.array(pick.waypoints_m[:place_end + 1]),
        quats_wxyz=np.array(pick.quats_wxyz[:place_end + 1]),
        phase_names=pick.phase_names[:place_end],
        phase_starts_s=pick.phase_starts_s[:place_end],
        duration_s=pick.phase_starts_s[place_end],
        open_rad=pick.open_rad,
        closed_rad=pick.closed_rad,
    )


def _segment(scene: Scene, pick: TrialScript, phases, goals, reference_z_m: float):
    """One stretch of the sweep from the hand's current pose: `phases` ((name, duration_s),
    ...) carry the sponge's centre to `goals` ((3,) each, world).

    The operator watches the sponge: each goal is turned into a wrist goal by the offset
    between where the sponge is now and where the wrist is now, and the sponge's height is
    brought back to `reference_z_m` (its height when first pressed down), so a sponge that
    crept up in the grip is pressed down again.
    """
    start = np.asarray(scene.data.mocap_pos[scene.mocap_id]).copy()
    quat = np.asarray(scene.data.mocap_quat[scene.mocap_id]).copy()
    now = scene.object_position()
    now[2] -= reference_z_m  # goals give heights relative to the reference
    waypoints = [start] + [start + (np.asarray(g) - now) for g in goals]
    starts = np.concatenate([[0.0], np.cumsum([d for _, d in phases])[:-1]])
    return TrialScript(
        waypoints_m=np.stack(waypoints),
        quats_wxyz=np.tile(quat, (len(waypoints), 1)),
        phase_names=tuple(n for n, _ in phases),
        phase_starts_s=tuple(float(v) for v in starts),
        duration_s=float(sum(d for _, d in phases)),
        open_rad=pick.open_rad,
        closed_rad=pick.closed_rad,
    )


def sweep_segments(scene: Scene, pick: TrialScript, reference_z_m: float):
    """The sweep as a sequence of segment planners (each called when its turn comes, so it
    plans from the sponge's pose then): the first stroke, then shift + stroke per row. The
    trial ends with the last stroke, the sponge still pressed on the region in the hand."""
    for row, (begin, end) in enumerate(stroke_rows()):
        phases = [("shift", WIPE_SHIFT_S), ("sweep", WIPE_STROKE_S)] if row else [
            ("sweep", WIPE_STROKE_S)]
        goals = [np.array([*p, 0.0]) for p in ((begin, end) if row else (end,))]
        yield lambda _p=phases, _g=goals: _segment(scene, pick, _p, _g, reference_z_m)


def hand_closure(scene: Scene, script: TrialScript) -> float:
    """How far the measured hand is closed, from 0 (the open posture) to 1 (the commanded
    grasp posture): the projection of the joint angles onto the open → closed direction.

    Why measured, not commanded: it is what the fingers do to the sponge. The oracle's grip
    reads 0.95–1.0 (its posture is solved to the sponge's surface); a hand opened while its
    fingers rest on the sponge falls to about 0.4.
    """
    direction = script.closed_rad - script.open_rad
    norm2 = float(direction @ direction)
    if norm2 <= 0.0:
        return 0.0
    return float((scene.joint_positions() - script.open_rad) @ direction / norm2)


def footprint_cells(scene: Scene, cells_xy: np.ndarray) -> np.ndarray:
    """Which cells (n,) lie under the sponge's contact with the region right now.

    The footprint is the convex hull of the points where the sponge touches the region's
    surface (MuJoCo's contact list, one contact per touching flex vertex), plus a disc of
    `WIPE_CONTACT_RADIUS_M` around each: a node of the coarse grid stands for a patch of the
    sponge's underside about one node spacing wide.
    """
    from scipy.spatial import ConvexHull, QhullError

    name = scene.object_body_names[0]
    flex_id = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_FLEX, name)
    surface = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "wipe_region")
    contacts = scene.data.contact  # arrays over the ncon active contacts
    flex, geom = contacts.flex, contacts.geom
    mine = (((flex[:, 0] == flex_id) & (geom[:, 1] == surface))
            | ((flex[:, 1] == flex_id) & (geom[:, 0] == surface)))
    if not mine.any():
        return np.zeros(len(cells_xy), dtype=bool)
    contact_xy = contacts.pos[mine, :2]
    distance = np.linalg.norm(cells_xy[:, None, :] - contact_xy[None, :, :], axis=-1)
    covered = distance.min(axis=1) <= WIPE_CONTACT_RADIUS_M
    if len(contact_xy) >= 3:
        try:
            hull = ConvexHull(contact_xy)
        except QhullError:  # collinear contact points (an edge): their discs only
            return covered
        # inside = on the inner side of every hull edge (equations: normal · p + offset ≤ 0)
        signed = cells_xy @ hull.equations[:, :2].T + hull.equations[:, 2]
        covered |= (signed <= 1e-9).all(axis=1)
    return covered


@dataclass
class SweepJudge:
    """One sweep of the region with the sponge held, whichever driver plays it (the oracle's
    `run_wiping`, the loop's `loop_tasks.run_loop_wiping`): feed it every tick (`observe`).

    Held means the hand touches the sponge and is closed on it (`hand_closure` ≥
    `WIPE_MIN_CLOSURE`). The sweep is lost when the sponge slipped `SLIP_DISTANCE_M` from where
    it sat in the hand when the sweep began, or was not held for `WIPE_LET_GO_S`; while held,
    the cells under its contact are wiped. A sweep succeeds when it was finished (every
    stroke) without a loss and wiped ≥ `WIPE_COVERAGE_THRESHOLD` of the cells."""

    cells_xy_m: np.ndarray  # (n, 2) the region's cell centres (`region_cells`)
    pick: TrialScript  # the grasp that holds the sponge (its open → closed direction)
    held_offset_m: np.ndarray  # (3,) the sponge in the wrist frame when the sweep began
    covered: np.ndarray = field(init=False)  # (n,) bool
    free_s: float = 0.0
    drift_m: float = 0.0  # the sponge's distance from `held_offset_m` at the last tick
    lost_how: str | None = None  # slip | let go | released (the driver's operator let go)
    finished: bool = False

    def __post_init__(self) -> None:
        self.covered = np.zeros(len(self.cells_xy_m), dtype=bool)

    @classmethod
    def start(cls, scene: Scene, pick: TrialScript) -> SweepJudge:
        """A sweep beginning now, the sponge in the hand as `pick` grasped it."""
        return cls(region_cells(), pick,
                   in_wrist_frame(scene.data.body("wrist"), scene.object_position()))

    def observe(self, scene: Scene, dt_s: float) -> None:
        """One tick, `dt_s` (s) after the previous one."""
        if self.lost_how is not None:
            return
        in_wrist = in_wrist_frame(scene.data.body("wrist"), scene.object_position())
        touching = (scene.hand_touches_object()
                    and hand_closure(scene, self.pick) >= WIPE_MIN_CLOSURE)
        self.free_s = 0.0 if touching else self.free_s + dt_s
        self.drift_m = float(np.linalg.norm(in_wrist - self.held_offset_m))
        if self.drift_m >= SLIP_DISTANCE_M or self.free_s >= WIPE_LET_GO_S:
            # slipped out of the hand or let go: the wipe is over
            self.lost_how = "slip" if self.drift_m >= SLIP_DISTANCE_M else "let go"
            return
        if touching:
            self.covered[footprint_cells(scene, self.cells_xy_m)] = True

    def release(self, drift_m: float) -> None:
        """The operator gave the sponge up before the sweep was judged lost."""
        self.lost_how, self.drift_m = "released", drift_m

    @property
    def lost(self) -> bool:
        return self.lost_how is not None

    @property
    def ended(self) -> bool:
        return self.finished or self.lost

    @property
    def coverage(self) -> float:
        return float(self.covered.mean())

    def succeeded(self) -> bool:
        return self.finished and not self.lost and self.coverage >= WIPE_COVERAGE_THRESHOLD


def best_coverage(sweeps) -> float:
    """A wiping trial's coverage: the best of its ended sweeps (0 without one)."""
    return max((s.coverage for s in sweeps if s.ended), default=0.0)


def run_wiping(trial: int, source_for=None, controller: str = "oracle", seed: int = 0,
               side: str = "right") -> TaskResult:
    """One wiping trial: grasp the sponge, sweep the region; one re-grasp after a failure."""
    wall0 = time.perf_counter()
    obj, rng, xy, yaw, scene = task_scene(trial, seed, WIPING_CATEGORY, side, region_mjcf())
    kin = hand_kinematics(scene.hand)
    source = _source(source_for, WIPING_CATEGORY, trial)
    sweeps: list[SweepJudge] = []

    def plan(centre_xy, obj_yaw, error, start) -> TrialScript:
        floor = WIPE_REGION_THICK_M - PLACE_CLEARANCE_M - WIPE_PRESS_M  # pressed in
        pick = plan_trial(obj, centre_xy, obj_yaw, sweep_start_xy(), scene.joint_names, side,
                          start, kin, error, floor, WIPE_GRASP)
        return pick_for_wiping(pick)

    def attempt(script: TrialScript, rest_z: float) -> tuple[bool, bool]:
        grasp, monitor = _lift_judge(scene, script, rest_z)
        _execute(scene, script, source, monitor)
        if not grasp.grasped:
            return False, False
        sweep = SweepJudge.start(scene, script)
        sweeps.append(sweep)
        reference_z = float(scene.object_position()[2])
        for plan_segment in sweep_segments(scene, script, reference_z):
            _execute(scene, plan_segment(), source,
                     lambda _t: sweep.observe(scene, CONTROL_PERIOD_S))
            if sweep.lost:
                break
        sweep.finished = not sweep.lost
        return True, sweep.succeeded()

    first_grasp, done, attempts, _ = _attempts(scene, obj, xy, yaw, rng, plan, attempt)
    return TaskResult(
        task="wiping", controller=controller, trial=trial, object_name=obj.name,
        grasp=bool(first_grasp), execution=bool(done), one_shot=bool(done and attempts == 1),
        with_retry=bool(done), attempts=attempts, sim_time_s=float(scene.data.time),
        wall_time_s=time.perf_counter() - wall0, coverage=best_coverage(sweeps),
    )


_RUNNERS = {"packaging": run_packaging, "wiping": run_wiping}


def run_task_trial(task: str, trial: int, source_for=None, controller: str = "oracle",
                   seed: int = 0) -> TaskResult:
    """Trial `trial` of `task` played by the script with the fingers of
    `source_for(category, trial)` (the oracle's when None)."""
    if task not in TASKS:
        raise DexemgError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    return _RUNNERS[task](trial, source_for, controller, seed)


def run_task_trials(task: str, trials: int, controllers: Mapping[str, Controller],
                    seed: int = 0, progress=None) -> list[TaskRun]:
    """Every trial of `task` per controller, in order (`Controller.task_trial`)."""
    if task not in TASKS:
        raise DexemgError(f"unknown task {task!r}; choose one of {', '.join(TASKS)}")
    work = [(name, k) for name in controllers for k in range(trials)]
    runs = []
    for done, (name, k) in enumerate(work):
        runs.append(controllers[name].task_trial(name, task, k, seed))
        if progress:
            progress(done + 1, len(work))
    return runs


def task_payload(task: str, results: Sequence[TaskResult]) -> dict:
    """The report of scripted trials of `task`: counts per controller in the published layout
    (and the mean coverage for wiping), the speed, every trial."""
    table = {}
    for name in dict.fromkeys(r.controller for r in results):
        rows = [r for r in results if r.controller == name]
        table[name] = {
            key: sum(getattr(r, key) for r in rows)
            for key in ("grasp", "execution", "one_shot", "with_retry")
        }
        table[name]["trials"] = len(rows)
        if task == "wiping":
            table[name]["mean_coverage"] = float(np.mean([r.coverage for r in rows]))
    sim_s = sum(r.sim_time_s for r in results)
    wall_s = sum(r.wall_time_s for r in results)
    return {"task": task, "table": table, "speed_x_realtime": sim_s / wall_s if wall_s else 0.0,
            "trials": [asdict(r) for r in results]}


def run_task(task: str, trials: int, controllers: Mapping[str, Controller], seed: int = 0,
             progress=None) -> dict:
    """All trials of `task` per scripted controller; returns counts in the published layout
    (`task_payload`)."""
    runs = run_task_trials(task, trials, controllers, seed, progress)
    return task_payload(task, [r.result for r in runs])

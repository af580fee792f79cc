"""The trial script: where the wrist goes and how the fingers close in one grasp-and-place.

A `TrialScript` is the plan, not the one who follows it: the scripted drivers (the oracle,
error replay) play it as is, and the operator in the EMG loop (`sim.reaction.ReactiveOperator`)
starts from it and re-plans.

A trial is reach → grasp → lift → transport → place → release → retreat (the phase names of
the recording protocol). The wrist follows minimum-jerk segments between waypoints planned from
the object's pose and the target; the fingers follow a per-category grasp of the robot hand
(pinch, power wrap, spherical, tripod, squeeze) that closes and opens with minimum-jerk timing.
Postures are given by joint name (without the side prefix), never by index.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.rotations import axis_rotation, matrix_to_quat_wxyz
from dexemg_cli.sim.hand import SimHand, hand_model_spec, sim_hand
from dexemg_cli.sim.objects import GRASP_CATEGORY, SimObject
from dexemg_cli.sim.scene import TABLE_TOP_Z_M, TRAY_FLOOR_M
from dexemg_cli.synth.numeric import min_jerk

# Phase durations (s). Long enough that the servos track, short enough to keep trials cheap.
PHASES_S: tuple[tuple[str, float], ...] = (
    ("reach", 1.0),
    ("grasp", 0.7),
    ("lift", 0.7),
    ("transport", 1.1),
    ("place", 0.7),
    ("release", 0.5),
    ("retreat", 0.5),
    ("settle", 0.4),
)
LIFT_HEIGHT_M = 0.10
PLACE_CLEARANCE_M = 0.006
# the pushing hand's lowest point (its straight fingertips) this far above the table: a box is
# pushed at the foot of its wall, as low as the hand clears the table (a set-down's clearance)
PUSH_TIP_CLEARANCE_M = PLACE_CLEARANCE_M


@dataclass(frozen=True)
class GraspPlan:
    """How the robot hand takes one category of object: from above, palm down.

    The hand comes down over the object with its fingers straight and the thumb out of the
    way, stops with the palm `palm_gap_m` above the object's top, then closes: every fingertip
    in `fingers` is sent toward the grasp point (solved by inverse kinematics) — the object's
    centre, or `grasp_depth_m` below its top for tall objects — so contact stops each finger on
    the surface and the servos press with the joint efforts. The grasp adapts to the object's
    size the way a person's closing hand does. The grasp point sits at x = `centre_x_m`,
    z = `centre_z_m` in the wrist frame (x radial, z distal); the fingers are tilted down by
    `pitch_rad`; `yaw_offset_rad` turns the hand relative to the object (e.g. across a bar);
    `aim_below` moves the fingertips' aim that fraction of the half height further from the
    palm, so the fingers curl past the equator of round objects instead of pushing on top.
    Joints not solved take `open_rad` and, while holding, `idle_rad`. Names are unprefixed.
    """

    name: str
    pitch_rad: float
    centre_x_m: float
    centre_z_m: float
    palm_gap_m: float
    grasp_depth_m: float
    fingers: tuple[str, ...]
    open_rad: dict[str, float]
    idle_rad: dict[str, float]
    yaw_offset_rad: float = 0.0
    aim_below: float = 0.0
    approach_distance_m: float = 0.06


_FINGERS4 = ("index", "middle", "ring", "pinky")
FINGER_JOINTS: dict[str, tuple[str, ...]] = {
    "thumb": ("thumb_CMC_FE", "thumb_CMC_AA", "thumb_MCP_FE", "thumb_MCP_AA", "thumb_IP"),
    "index": ("index_MCP_FE", "index_MCP_AA", "index_PIP", "index_DIP"),
    "middle": ("middle_MCP_FE", "middle_MCP_AA", "middle_PIP", "middle_DIP"),
    "ring": ("ring_MCP_FE", "ring_MCP_AA", "ring_PIP", "ring_DIP"),
    "pinky": ("pinky_CMC", "pinky_MCP_FE", "pinky_MCP_AA", "pinky_PIP", "pinky_DIP"),
}


def _fingers(mcp: float, pip: float, dip: float, fingers=_FINGERS4, **extra: float) -> dict:
    out = {}
    for f in fingers:
        out[f"{f}_MCP_FE"] = mcp
        out[f"{f}_PIP"] = pip
        out[f"{f}_DIP"] = dip
    out.update(extra)
    return out


# Open hand: fingers nearly straight, thumb extended and abducted out of the palm's way (its
# tip dorsal of the palm), so a palm-first approach does not push the object over.
_OPEN = {"thumb_CMC_FE": -0.17, "thumb_CMC_AA": 0.34, "thumb_MCP_FE": -0.5,
         "thumb_MCP_AA": 0.0, **_fingers(0.05, 0.05, 0.0)}

_ALL = ("thumb", "index", "middle", "ring", "pinky")
GRASPS: dict[str, GraspPlan] = {
    "tiny": GraspPlan(
        name="pinch", pitch_rad=0.1, centre_x_m=0.03, centre_z_m=0.15, palm_gap_m=0.025,
        grasp_depth_m=0.03, fingers=("thumb", "index", "middle"), open_rad=_OPEN,
        idle_rad=_fingers(0.2, 0.3, 0.2, ("ring", "pinky")), aim_below=1.0,
        yaw_offset_rad=np.pi / 4,  # thumb and fingers on opposite edges of a small cube
    ),
    "cylinder": GraspPlan(
        name="power", pitch_rad=0.0, centre_x_m=0.0, centre_z_m=0.125, palm_gap_m=0.003,
        grasp_depth_m=0.055, fingers=_ALL, open_rad=_OPEN, idle_rad={},
    ),
    "sphere": GraspPlan(
        name="spherical", pitch_rad=0.5, centre_x_m=0.005, centre_z_m=0.12, palm_gap_m=0.0,
        grasp_depth_m=0.05, fingers=_ALL, open_rad=_OPEN, idle_rad={}, aim_below=1.0,
    ),
    "irregular": GraspPlan(
        name="five-finger", pitch_rad=0.5, centre_x_m=0.015, centre_z_m=0.145, palm_gap_m=0.01,
        grasp_depth_m=0.03, fingers=_ALL, open_rad=_OPEN, idle_rad={}, aim_below=1.0,
    ),
    "deformable": GraspPlan(
        name="squeeze", pitch_rad=0.2, centre_x_m=0.015, centre_z_m=0.135, palm_gap_m=0.015,
        grasp_depth_m=0.03, fingers=_ALL, open_rad=_OPEN, idle_rad={}, aim_below=1.0,
    ),
}


@functools.lru_cache(maxsize=4)
def hand_kinematics(hand: SimHand) -> HandKinematics:
    """One cached kinematic model per simulated hand."""
    return HandKinematics(hand)


class HandKinematics:
    """Forward and inverse kinematics of the hand alone (MuJoCo), for planning grasps.

    Joint names drop the side prefix where the hand has one (wave22: `index_PIP`), so the
    grasp plans read the same for both sides; the palm and fingertips are the hand's own
    (`SimHand.palm_body`, `SimHand.fingertips`)."""

    def __init__(self, hand: SimHand):
        import mujoco

        self.hand = hand
        self.side = hand.side
        self.model = hand_model_spec(hand).compile()
        self.data = mujoco.MjData(self.model)
        self._mujoco = mujoco
        prefix = f"{hand.side}_"
        self.joint_id = {}
        for j in range(self.model.njnt):
            name = self.model.joint(j).name
            self.joint_id[name[len(prefix):] if name.startswith(prefix) else name] = j
        self.qpos_adr = {n: int(self.model.jnt_qposadr[j]) for n, j in self.joint_id.items()}
        self.lower = {n: float(self.model.jnt_range[j][0]) for n, j in self.joint_id.items()}
        self.upper = {n: float(self.model.jnt_range[j][1]) for n, j in self.joint_id.items()}
        self.palm_surface_y_m, self.palm_centre_m = palm_surface_y_m(self.model, self.data,
                                                                     hand)

    def tip(self, finger: str, posture: dict[str, float]) -> np.ndarray:
        """Fingertip position (3,) in the wrist frame for a posture (unprefixed names)."""
        self.data.qpos[:] = 0.0
        for name, value in posture.items():
            self.data.qpos[self.qpos_adr[name]] = value
        self._mujoco.mj_kinematics(self.model, self.data)
        return self.data.site(self.hand.fingertip(finger)).xpos.copy()

    def reach(self, finger: str, target_m: np.ndarray, seed: dict[str, float]) -> dict[str, float]:
        """Joint angles of `finger` that bring its tip closest to `target_m` (wrist frame).

        Bounded least squares with a light pull toward `seed` so redundant joints (ad/abduction,
        the pinky CMC) stay near a natural posture.
        """
        from scipy.optimize import least_squares

        joints = FINGER_JOINTS[finger]
        x0 = np.array([np.clip(seed.get(j, 0.3), self.lower[j], self.upper[j]) for j in joints])
        lo = np.array([self.lower[j] for j in joints])
        hi = np.array([self.upper[j] for j in joints])
        x0 = np.clip(x0, lo + 1e-6, hi - 1e-6)

        def residual(x: np.ndarray) -> np.ndarray:
            posture = dict(seed)
            posture.update(zip(joints, x, strict=True))
            return np.concatenate([(self.tip(finger, posture) - target_m) / 0.005,
                                   0.3 * (x - x0)])

        solution = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-6, max_nfev=200)
        return dict(zip(joints, (float(v) for v in solution.x), strict=True))


def palm_surface_y_m(model, data, hand: SimHand) -> tuple[float, np.ndarray]:
    """The palmar surface of the palm (y in the wrist frame, y dorsal) with the hand straight:
    where a line along y through the palm's centre leaves the palm body's geometry on the
    palmar side. The centre is the mean of the palm origin and the fingers' bases (index to
    pinky), as wave22's palm-centre frame is defined, so a thenar pad or a knuckle ridge does
    not count as the palm; each shape is taken as the convex hull of its mesh vertices or of
    its bounding box (wave22's palm box gives its lower face exactly). Returns (surface y,
    the centre (3,))."""
    import mujoco
    from scipy.spatial import ConvexHull

    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, hand.palm_body)
    if body < 0:
        raise DexemgError(f"the hand model has no palm body {hand.palm_body!r}")
    data.qpos[:] = 0.0
    mujoco.mj_kinematics(model, data)
    points = [data.xpos[body]]
    for finger, frame in hand.fingertips:
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, frame)
        if finger == "thumb" or site < 0:
            continue
        child = int(model.site_bodyid[site])  # walk up to the palm: the finger's first body
        while child > 0 and int(model.body_parentid[child]) != body:
            child = int(model.body_parentid[child])
        if child > 0:
            points.append(data.xpos[child])
    cx, _, cz = np.mean(points, axis=0)
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    lowest = np.inf
    for g in np.flatnonzero(model.geom_bodyid == body):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            local = model.mesh_vert[model.mesh_vertadr[m]:model.mesh_vertadr[m]
                                    + model.mesh_vertnum[m]]
        else:
            local = model.geom_aabb[g, :3] + corners * model.geom_aabb[g, 3:]
        pts = local @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        # the line (cx, y, cz) inside the hull: n·p + offset ≤ 0 for every facet
        eq = ConvexHull(pts).equations
        rhs = -(eq[:, 3] + eq[:, 0] * cx + eq[:, 2] * cz)
        ny = eq[:, 1]
        if np.any((np.abs(ny) < 1e-12) & (rhs < -1e-12)):
            continue  # the line misses this shape
        low = rhs[ny < -1e-12] / ny[ny < -1e-12]
        high = rhs[ny > 1e-12] / ny[ny > 1e-12]
        if low.size and high.size and low.max() <= high.min():
            lowest = min(lowest, float(low.max()))
    if not np.isfinite(lowest):
        raise DexemgError(f"no geometry of the palm body {hand.palm_body!r} lies under the "
                          "palm's centre; the grasp plans need the palm's palmar surface")
    return lowest, np.array([cx, 0.0, cz])


_SEED = {"thumb_CMC_FE": 1.0, "thumb_MCP_FE": 0.4, "thumb_IP": 0.4,
         **_fingers(0.8, 0.8, 0.5, ("index", "middle", "ring", "pinky")),
         **{j: -0.3 for j in ("thumb_CMC_AA", "thumb_MCP_AA", "index_MCP_AA", "middle_MCP_AA",
                              "ring_MCP_AA", "pinky_MCP_AA")}}


def object_in_hand(plan: GraspPlan, obj: SimObject, kin: HandKinematics) -> np.ndarray:
    """Where the object's centre sits in the wrist frame at the grasp (3,)."""
    y = kin.palm_surface_y_m - plan.palm_gap_m - obj.half_height_m
    return np.array([plan.centre_x_m, y, plan.centre_z_m])


def grasp_point(plan: GraspPlan, obj: SimObject, kin: HandKinematics) -> np.ndarray:
    """Where the fingertips aim (3,): the centre, or `grasp_depth_m` under a tall object's top."""
    centre = object_in_hand(plan, obj, kin)
    rise = max(0.0, obj.half_height_m - plan.grasp_depth_m)
    return centre + np.array([0.0, rise - plan.aim_below * obj.half_height_m, 0.0])


def closed_posture(plan: GraspPlan, point_m: np.ndarray, kin: HandKinematics) -> dict[str, float]:
    """Every participating fingertip aimed at the grasp point; the others at `idle_rad`."""
    posture = dict(plan.open_rad)
    posture.update(plan.idle_rad)
    for finger in plan.fingers:
        posture.update(kin.reach(finger, point_m, _SEED))
    # Rounded so that last-bit differences of the solver (BLAS threads) cannot change a trial.
    return {name: round(value, 5) for name, value in posture.items()}


def grasp_plan(category: str) -> GraspPlan:
    """The grasp every trial script (and so every driver) uses for `category` (a force
    category: its shape's grasp)."""
    try:
        return GRASPS[GRASP_CATEGORY.get(category, category)]
    except KeyError:
        raise DexemgError(f"no grasp defined for category {category!r}") from None


def posture_vector(
    posture: dict[str, float], joint_names: tuple[str, ...], side: str
) -> np.ndarray:
    """A posture dict (unprefixed names) as a (22,) array in `joint_names` order."""
    prefix = f"{side}_"
    known = {n[len(prefix):] for n in joint_names}
    for name in posture:
        if name not in known:
            raise DexemgError(f"posture names unknown joint {name!r}")
    return np.array([posture.get(n[len(prefix):], 0.0) for n in joint_names])


def hand_rotation(plan: GraspPlan, yaw_rad: float) -> np.ndarray:
    """World ← wrist rotation at the grasp (columns: the hand's x, y, z in the world).

    Fingers along world +x, palm down (−y_hand = −z_world), thumb toward world +y; then the
    fingers tilt down by `pitch_rad` (about the hand's x) and the hand turns by `yaw_rad`.
    """
    base = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return axis_rotation("z", yaw_rad) @ base @ axis_rotation("x", -plan.pitch_rad)


@dataclass(frozen=True)
class TrialScript:
    """The plan of one trial, sampled by time: wrist path, phases, open and closed postures.

    `phase_starts_s` maps a phase name to its start time; `duration_s` ends the trial.
    """

    waypoints_m: np.ndarray  # (n_phases + 1, 3) wrist positions at phase boundaries
    quats_wxyz: np.ndarray  # (n_phases + 1, 4)
    phase_names: tuple[str, ...]
    phase_starts_s: tuple[float, ...]
    duration_s: float
    open_rad: np.ndarray  # (J,) the scene hand's joints
    closed_rad: np.ndarray  # (J,)
    # The plan in the planning hand's joints (wave22), when the scene hand is
    # another: the operator's human intent is read from it (`sim.reaction`). Empty: the plan
    # is `open_rad` / `closed_rad` itself.
    plan_joint_names: tuple[str, ...] = ()
    plan_open_rad: np.ndarray | None = None
    plan_closed_rad: np.ndarray | None = None

    def plan(self, joint_names: tuple[str, ...]) -> tuple[tuple[str, ...], np.ndarray,
                                                          np.ndarray]:
        """(joint names, open, closed) of the plan; `joint_names` are the scene's."""
        if self.plan_open_rad is None or self.plan_closed_rad is None:
            return tuple(joint_names), self.open_rad, self.closed_rad
        return self.plan_joint_names, self.plan_open_rad, self.plan_closed_rad

    def phase_at(self, t_s: float) -> tuple[int, float]:
        """(phase index, fraction of that phase elapsed) at time `t_s`."""
        starts = self.phase_starts_s
        for i in range(len(starts) - 1, -1, -1):
            if t_s >= starts[i]:
                end = starts[i + 1] if i + 1 < len(starts) else self.duration_s
                return i, min(1.0, (t_s - starts[i]) / max(end - starts[i], 1e-9))
        return 0, 0.0

    def wrist(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Wrist position (3,) and quaternion (4,) at `t_s` (minimum-jerk between waypoints)."""
        i, s = self.phase_at(t_s)
        a = float(min_jerk(s))
        position = (1 - a) * self.waypoints_m[i] + a * self.waypoints_m[i + 1]
        q0, q1 = self.quats_wxyz[i], self.quats_wxyz[i + 1]
        if np.dot(q0, q1) < 0:
            q1 = -q1
        quat = (1 - a) * q0 + a * q1
        return position, quat / np.linalg.norm(quat)

    def closure(self, t_s: float) -> float:
        """Grasp closure in [0, 1]: closes during `grasp`, opens during `release`."""
        i, s = self.phase_at(t_s)
        name = self.phase_names[i]
        if name in ("reach", "approach", "retreat", "settle"):
            return 0.0
        if name == "grasp":
            return float(min_jerk(s))
        if name == "release":
            return 1.0 - float(min_jerk(s))
        return 1.0

    def oracle_fingers(self, t_s: float) -> np.ndarray:
        """The oracle's finger command (22,) at `t_s`."""
        c = self.closure(t_s)
        return (1 - c) * self.open_rad + c * self.closed_rad


def plan_trial(
    obj: SimObject,
    object_xy_m: tuple[float, float],
    object_yaw_rad: float,
    target_xy_m: tuple[float, float],
    joint_names: tuple[str, ...],
    side: str,
    start_m: tuple[float, float, float],
    kinematics: HandKinematics,
    approach_error_m: np.ndarray | None = None,
    place_floor_m: float = TRAY_FLOOR_M,
    grasp: GraspPlan | None = None,
) -> TrialScript:
    """Waypoints and finger schedule for one grasp-and-place of `obj`.

    `approach_error_m` (3,) shifts where the operator puts the hand relative to the object (the
    arm-level placement error a real operator makes); it is not corrected during the trial.
    `place_floor_m`: height of the surface the object is set down on above the table.
    `grasp`: a task's own grasp instead of the category's (wiping holds the sponge high).
    """
    plan = grasp or grasp_plan(obj.category)
    yaw = _grasp_yaw(obj, object_yaw_rad, plan)
    rotation = hand_rotation(plan, yaw)
    quat = matrix_to_quat_wxyz(rotation)
    com = axis_rotation("z", object_yaw_rad)[:2, :2] @ np.asarray(obj.com_offset_m)
    centre = np.array([object_xy_m[0] + com[0], object_xy_m[1] + com[1],
                       TABLE_TOP_Z_M + obj.half_height_m])
    centre_in_hand = object_in_hand(plan, obj, kinematics)
    offset = rotation @ centre_in_hand
    error = np.zeros(3) if approach_error_m is None else np.asarray(approach_error_m, float)
    grasp = centre - offset + error
    back = np.array([0.0, 0.0, plan.approach_distance_m])
    pre = grasp + back
    lift = grasp + np.array([0.0, 0.0, LIFT_HEIGHT_M])
    place_centre = np.array(
        [target_xy_m[0], target_xy_m[1],
         TABLE_TOP_Z_M + place_floor_m + obj.half_height_m + PLACE_CLEARANCE_M]
    )
    place = place_centre - offset + error
    carry = place + np.array([0.0, 0.0, LIFT_HEIGHT_M])
    retreat = place + back + np.array([0.0, 0.0, 0.05])
    start = np.asarray(start_m, float)
    # Boundaries: start →reach→ grasp pose (via pre-grasp) →grasp→ same →lift→ lifted
    # →transport→ above target →place→ placed →release→ same →retreat→ away →settle→ same.
    waypoints = np.stack([start, grasp, grasp, lift, carry, place, place, retreat, retreat])
    names = tuple(n for n, _ in PHASES_S)
    starts = np.concatenate([[0.0], np.cumsum([d for _, d in PHASES_S])[:-1]])
    postures = plan_postures(plan, grasp_point(plan, obj, kinematics), kinematics, joint_names,
                             side)
    script = TrialScript(
        waypoints_m=waypoints,
        quats_wxyz=np.tile(quat, (len(waypoints), 1)),
        phase_names=names,
        phase_starts_s=tuple(float(s) for s in starts),
        duration_s=float(sum(d for _, d in PHASES_S)),
        **postures,
    )
    return _with_pregrasp(script, pre)


def _with_pregrasp(script: TrialScript, pre_m: np.ndarray) -> TrialScript:
    """Split `reach` so the hand first goes to the pre-grasp pose, then straight in."""
    names = list(script.phase_names)
    starts = list(script.phase_starts_s)
    reach_end = starts[1]
    names.insert(1, "approach")
    starts.insert(1, 0.6 * reach_end)
    waypoints = np.insert(script.waypoints_m, 1, pre_m, axis=0)
    quats = np.insert(script.quats_wxyz, 1, script.quats_wxyz[0], axis=0)
    return dataclasses.replace(script, waypoints_m=waypoints, quats_wxyz=quats,
                               phase_names=tuple(names), phase_starts_s=tuple(starts))


def plan_postures(plan: GraspPlan, point_m: np.ndarray, kinematics: HandKinematics,
                  joint_names: tuple[str, ...], side: str) -> dict[str, Any]:
    """The open and closed finger postures of a trial (TrialScript fields) for the scene hand.

    The grasp plans are written in wave22's joints. On wave22 they are the postures. On any
    other hand the script plans the same grasp (wave22's fingertips aimed at the same point
    of the wrist frame, where the object sits against this hand's palm), and the hand gets
    that plan's human intent retargeted onto it by its own retargeter, as a glove would
    deliver it (`sim.intent.retarget_plan`)."""
    if kinematics.hand.native_plans:
        return {"open_rad": posture_vector(plan.open_rad, joint_names, side),
                "closed_rad": posture_vector(closed_posture(plan, point_m, kinematics),
                                             joint_names, side)}
    from dexemg_cli.sim.intent import operator_hand, retarget_plan

    planner = hand_kinematics(sim_hand("wave22", side))
    names = planner.hand.joint_names
    plan_open = posture_vector(plan.open_rad, names, side)
    plan_closed = posture_vector(closed_posture(plan, point_m, planner), names, side)
    open_q, closed_q = retarget_plan(plan_open, plan_closed, names, kinematics.hand,
                                     operator_hand(side))
    index = {n: i for i, n in enumerate(kinematics.hand.joint_names)}
    order = [index[n] for n in joint_names]
    return {"open_rad": open_q[order], "closed_rad": closed_q[order],
            "plan_joint_names": names, "plan_open_rad": plan_open,
            "plan_closed_rad": plan_closed}


def _grasp_yaw(obj: SimObject, object_yaw_rad: float, plan: GraspPlan) -> float:
    """Hand yaw: free for round things; aligned with the faces of boxes, brackets and blocks."""
    if obj.shape in ("sphere", "cylinder", "hull"):
        return plan.yaw_offset_rad
    if obj.shape == "compound":  # not symmetric: turn with the bracket, fingers along its bar
        yaw = object_yaw_rad + plan.yaw_offset_rad
        return float((yaw + np.pi) % (2 * np.pi) - np.pi)
    # boxes and soft blocks look the same after a half turn (a quarter turn when square):
    # take the equivalent alignment nearest the default hand yaw.
    square = abs(obj.size_m[0] - obj.size_m[1]) < 1e-6
    period = np.pi / 2 if square else np.pi
    aligned = (object_yaw_rad + period / 2) % period - period / 2
    return float(aligned + plan.yaw_offset_rad)

"""The MuJoCo world: a hand (wave22 or an imported one) on a mocap-driven wrist, a table, a
place target, objects.

The world (table, target, lights, cameras, objects, clutter) is written as an MJCF string so it
reads like a scene file; the hand is attached in code from its MJCF (`sim.hand.SimHand.mjcf`)
through `mujoco.MjSpec`, on a free-floating wrist body that a weld constraint ties to a mocap body.
Moving the mocap body is how the operator's (or tracker's) wrist pose drives the hand: the
weld is soft, so collisions push back instead of teleporting the hand through the table.

Solver settings (documented in docs/sim.md): 2 ms timestep, implicitfast integrator (stable
with stiff position servos), elliptic friction cones with impratio 10 (grasps that do not creep),
Newton solver.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.hand import SimHand, hand_model_spec, sim_hand
from dexemg_cli.sim.objects import (
    OBJECT_FRICTION,
    OBJECT_SOLIMP,
    OBJECT_SOLREF,
    SURFACE_CONDIM,
    SURFACE_ROLLING_M,
    SURFACE_TORSION,
    SimObject,
    mjcf_numbers,
)

TABLE_TOP_Z_M = 0.75
TABLE_HALF_SIZE_M = (0.45, 0.40)
TARGET_RADIUS_M = 0.07  # inner radius of the place target, a shallow tray
TRAY_FLOOR_M = 0.002
TRAY_RIM_M = 0.010  # rim height: stops a released bead or ball from rolling off the target
TRAY_WALL_M = 0.004
DEFAULT_OBJECT_XY_M = (0.0, -0.10)
DEFAULT_TARGET_XY_M = (0.0, 0.16)
HAND_PREFIX = "hand/"
TIMESTEP_S = 0.002
# Collision bits (a pair collides if contype_a & conaffinity_b or contype_b & conaffinity_a):
# world geoms keep the MJCF default 1/1; hand geoms are 2/1, so hand-world pairs collide
# (1 & 1) and hand-hand pairs do not (2 & 1 = 0 both ways).
HAND_CONTYPE = 2
HAND_SOLREF = (0.01, 1.0)
HAND_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
HAND_CONAFFINITY = 1
# The surfaces objects rest and roll on, with their contact softness written out (MuJoCo's
# defaults): `_surface_pairs_mjcf` mixes them with the objects' as MuJoCo mixes a geom pair.
SURFACE_GEOMS = ("table", "target_floor")
SURFACE_SOLREF = (0.02, 1.0)
SURFACE_SOLIMP = (0.9, 0.95, 0.001)


@dataclass(frozen=True)
class Placement:
    """An object and where it starts on the table (xy in the world frame, yaw about +z)."""

    obj: SimObject
    xy_m: tuple[float, float] = DEFAULT_OBJECT_XY_M
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class SceneConfig:
    """What to put in the world. `objects[0]` is the one the benchmark manipulates."""

    objects: tuple[Placement, ...] = ()
    clutter: tuple[Placement, ...] = ()
    target_xy_m: tuple[float, float] = DEFAULT_TARGET_XY_M
    side: str = "right"
    timestep_s: float = TIMESTEP_S
    hand: str = "wave22"  # wave22 or an imported hand folder (`sim.hand.sim_hand`)
    hand_mjcf: Path | None = None  # older form: an imported folder's hand.xml (its folder wins)
    wrist_start_m: tuple[float, float, float] = (-0.25, 0.0, TABLE_TOP_Z_M + 0.30)
    extra_bodies_mjcf: str = ""  # worldbody XML for task props (the packaging box)
    # objects that roll meet the table and the tray with rolling resistance
    # (`_surface_pairs_mjcf`); False: the world before it, for a paired comparison
    rolling_resistance: bool = True


@dataclass
class Scene:
    """A compiled world plus the names the benchmark and the teleop output need.

    Joints and actuators are looked up by the robot's joint names (never by index).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    config: SceneConfig
    joint_names: tuple[str, ...]
    actuator_ids: dict[str, int]
    qpos_adr: dict[str, int]
    mocap_id: int
    hand_body_ids: frozenset[int]
    object_body_names: tuple[str, ...] = field(default_factory=tuple)
    hand: SimHand | None = None
    _ctrl_index: dict[tuple[str, ...], np.ndarray] = field(default_factory=dict, repr=False)
    _force6: np.ndarray = field(default_factory=lambda: np.zeros(6), repr=False)
    _qpos_index: dict[tuple[str, ...], np.ndarray] = field(default_factory=dict, repr=False)
    _hand_geoms: np.ndarray | None = field(default=None, repr=False)

    # -- driving -------------------------------------------------------------------------------
    def set_wrist(self, position_m: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """Move the mocap body; the weld pulls the hand after it."""
        self.data.mocap_pos[self.mocap_id] = position_m
        self.data.mocap_quat[self.mocap_id] = quat_wxyz

    def set_joint_targets(
        self, names: tuple[str, ...] | list[str], positions_rad: np.ndarray
    ) -> None:
        """Command the position servos by joint name; unknown names are a clear error.

        Names resolve to actuator indices once per distinct name list (teleop sends the same
        list every tick), then one clipped array assignment sets them all.
        """
        key = tuple(names)
        index = self._ctrl_index.get(key)
        if index is None:
            unknown = [n for n in key if n not in self.actuator_ids]
            if unknown:
                raise DexemgError(
                    f"joint {unknown[0]!r} is not a joint of the simulated hand "
                    f"({self.config.side} {self.config.hand})"
                )
            index = self._ctrl_index[key] = np.array([self.actuator_ids[n] for n in key], int)
        values = np.asarray(positions_rad, dtype=float)
        if values.shape != index.shape:
            raise DexemgError(f"{len(index)} joint names but {values.shape} positions")
        lo, hi = self.model.actuator_ctrlrange[index].T
        self.data.ctrl[index] = np.minimum(np.maximum(values, lo), hi)

    def step(self, n_steps: int = 1) -> None:
        """Advance the physics by `n_steps` timesteps."""
        mujoco.mj_step(self.model, self.data, nstep=n_steps)

    # -- reading -------------------------------------------------------------------------------
    def joint_positions(self) -> np.ndarray:
        """Measured hand joint angles (22,) in `joint_names` order."""
        return np.array([self.data.qpos[self.qpos_adr[n]] for n in self.joint_names])

    def joint_positions_of(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Measured angles (J,) of the named hand joints, in that order (the index is resolved
        once per distinct name list, as for `set_joint_targets`)."""
        key = tuple(names)
        index = self._qpos_index.get(key)
        if index is None:
            unknown = [n for n in key if n not in self.qpos_adr]
            if unknown:
                raise DexemgError(f"joint {unknown[0]!r} is not a joint of the simulated hand "
                                  f"({self.config.side} {self.config.hand})")
            index = self._qpos_index[key] = np.array([self.qpos_adr[n] for n in key], int)
        return self.data.qpos[index].copy()

    def object_position(self, index: int = 0) -> np.ndarray:
        """Centre of object `index` (3,): the body origin, or the vertex mean of a soft body."""
        name = self.object_body_names[index]
        flex_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, name)
        if flex_id >= 0:
            start = self.model.flex_vertadr[flex_id]
            count = self.model.flex_vertnum[flex_id]
            return self.data.flexvert_xpos[start : start + count].mean(axis=0)
        return self.data.body(name).xpos.copy()

    def object_speed(self, index: int = 0) -> float:
        """Linear speed (m/s) of object `index`'s centre (soft bodies: mean vertex velocity)."""
        name = self.object_body_names[index]
        flex_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, name)
        if flex_id >= 0:
            start = self.model.flex_vertadr[flex_id]
            count = self.model.flex_vertnum[flex_id]
            bodies = self.model.flex_vertbodyid[start : start + count]
            vel = np.array([self.data.cvel[b][3:] for b in bodies]).mean(axis=0)
            return float(np.linalg.norm(vel))
        velocity = np.zeros(6)
        body_id = self.model.body(name).id
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body_id, velocity, 0
        )
        return float(np.linalg.norm(velocity[3:]))

    def hand_touches_object(self, index: int = 0) -> bool:
        """Whether any hand geom is in contact with object `index` (rigid or soft)."""
        return next(self._hand_contacts(index), None) is not None

    def hand_lowest_points_m(self) -> np.ndarray:
        """(n, 3) world: the lowest point of each of the hand's colliding geoms, as posed now:
        what comes down first onto a surface as the hand is lowered (a digit curled beneath
        what it holds, or one beside it). Exact for capsules and spheres (the simulated hands'
        digits), the lowest corner of the oriented bounding box for other geoms."""
        ids = self._hand_geom_ids()
        rot = self.data.geom_xmat[ids].reshape(-1, 3, 3)  # geom frame → world
        centre = self.data.geom_xpos[ids]
        size = self.model.geom_size[ids]
        kind = self.model.geom_type[ids]
        box = self.model.geom_aabb[ids]  # (n, 6): centre and half-sizes, geom frame
        down = -np.sign(rot[:, 2, :])  # per geom axis: the way that lowers the corner
        corner_local = box[:, :3] + down * box[:, 3:]
        low = centre + np.einsum("nij,nj->ni", rot, corner_local)
        capsule = kind == mujoco.mjtGeom.mjGEOM_CAPSULE
        sphere = kind == mujoco.mjtGeom.mjGEOM_SPHERE
        axis = rot[:, :, 2]  # the capsule's axis, world
        lower_end = centre - np.sign(axis[:, 2:3]) * size[:, 1:2] * axis
        low[capsule] = (lower_end - size[:, 0:1] * np.array([0.0, 0.0, 1.0]))[capsule]
        low[sphere] = (centre - size[:, 0:1] * np.array([0.0, 0.0, 1.0]))[sphere]
        return low

    def hand_parts_touching(self, index: int = 0) -> np.ndarray:
        """(n,) bool, in `hand_lowest_points_m`'s order: which of the hand's colliding geoms
        touch object `index` (rigid or soft) now."""
        touching = {g for _, g in self._hand_contacts(index)}
        return np.array([int(g) in touching for g in self._hand_geom_ids()], dtype=bool)

    def grip_force_n(self, index: int = 0) -> float:
        """Summed normal force (N) of the hand's contacts on object `index`: the load the grip
        puts on it (`mj_contactForce` per contact). The table's support is left out: it is the
        object's weight, or the arm pressing down, not the grip the operator controls."""
        force = self._force6
        total_n = 0.0
        for i, _ in self._hand_contacts(index):
            mujoco.mj_contactForce(self.model, self.data, i, force)
            total_n += float(force[0])
        return total_n

    def _hand_contacts(self, index: int = 0) -> Iterator[tuple[int, int]]:
        """(contact index, hand geom) of each contact between the hand and object `index` (rigid
        or soft), in MuJoCo's order: the one reading of the contact list that the touch, the
        touching parts and the grip force share."""
        name = self.object_body_names[index]
        flex_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, name)
        object_bodies = self._object_bodies(index)
        body_of = self.model.geom_bodyid
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            for k in (0, 1):
                geom, other = int(contact.geom[k]), int(contact.geom[1 - k])
                if geom < 0 or int(body_of[geom]) not in self.hand_body_ids:
                    continue
                if (int(body_of[other]) in object_bodies if other >= 0
                        else flex_id >= 0 and int(contact.flex[1 - k]) == flex_id):
                    yield i, geom
                    break

    def _hand_geom_ids(self) -> np.ndarray:
        """The hand's colliding geoms (ids, model order), found once."""
        if self._hand_geoms is None:
            m = self.model
            self._hand_geoms = np.array([
                g for g in range(m.ngeom)
                if int(m.geom_bodyid[g]) in self.hand_body_ids
                and (m.geom_contype[g] or m.geom_conaffinity[g])
            ], dtype=np.int64)
        return self._hand_geoms

    def palm_position(self) -> np.ndarray:
        """World position of the hand's palm-centre frame (3,)."""
        assert self.hand is not None
        return self.data.site(HAND_PREFIX + self.hand.palm_site).xpos.copy()

    @property
    def hand_mjcf(self) -> Path:
        """The MJCF the hand was built from."""
        assert self.hand is not None
        return self.hand.mjcf

    # -- helpers -------------------------------------------------------------------------------
    def _object_bodies(self, index: int) -> frozenset[int]:
        name = self.object_body_names[index]
        flex_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_FLEX, name)
        if flex_id >= 0:
            start = self.model.flex_vertadr[flex_id]
            count = self.model.flex_vertnum[flex_id]
            return frozenset(int(b) for b in self.model.flex_vertbodyid[start : start + count])
        return frozenset({int(self.model.body(name).id)})


def _tray_rim_mjcf(segments: int = 16) -> str:
    """The target tray's low rim as box segments (a ring MuJoCo can collide cheaply)."""
    radius = TARGET_RADIUS_M + TRAY_WALL_M / 2
    half_len = radius * np.tan(np.pi / segments) + 0.001
    geoms = []
    for k in range(segments):
        angle = 2 * np.pi * k / segments
        geoms.append(
            f'<geom type="box" size="{TRAY_WALL_M / 2:.4f} {half_len:.4f} {TRAY_RIM_M / 2:.4f}" '
            f'pos="{radius * np.cos(angle):.4f} {radius * np.sin(angle):.4f} '
            f'{TRAY_RIM_M / 2:.4f}" euler="0 0 {angle:.4f}" rgba="0.1 0.55 0.15 1"/>'
        )
    return "".join(geoms)


def _mean(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, ...]:
    return tuple((x + y) / 2 for x, y in zip(a, b, strict=True))


def _surface_pairs_mjcf(object_geoms: list[str]) -> str:
    """Each geom of an object that rolls (`SimObject.rolls`) against each surface it rests on,
    as an explicit contact pair that resists rolling (`objects.SURFACE_CONDIM`,
    `SURFACE_ROLLING_M`).

    Why pairs: a geom's condim and friction apply to every contact it takes part in, so
    raising the table's or the objects' would also change how the hand touches them; an
    explicit pair replaces MuJoCo's own contact for just that geom pair. Everything else is
    what MuJoCo's mix of the two geoms gives (the larger sliding friction, the mean of the
    solver softness): only rolling is added.
    """
    if not object_geoms:
        return ""
    slide = OBJECT_FRICTION[0]  # the table's is the objects' (the larger of the two in a mix)
    friction = mjcf_numbers((slide, slide, SURFACE_TORSION, SURFACE_ROLLING_M,
                             SURFACE_ROLLING_M))
    solref = mjcf_numbers(_mean(OBJECT_SOLREF, SURFACE_SOLREF))
    solimp = mjcf_numbers(_mean(OBJECT_SOLIMP, SURFACE_SOLIMP))
    pairs = "".join(
        f'<pair geom1="{surface}" geom2="{geom}" condim="{SURFACE_CONDIM}" '
        f'friction="{friction}" solref="{solref}" solimp="{solimp}"/>'
        for geom in object_geoms for surface in SURFACE_GEOMS)
    return f"<contact>{pairs}</contact>"


def _world_mjcf(config: SceneConfig) -> tuple[str, tuple[str, ...]]:
    """The scene file minus the hand: table, target, cameras, objects, clutter, mocap."""
    assets: list[str] = []
    bodies: list[str] = []
    names: list[str] = []
    rolling_geoms: list[str] = []
    for prefix, placements in (("object", config.objects), ("clutter", config.clutter)):
        for i, placement in enumerate(placements):
            name = f"{prefix}{i}_{placement.obj.name}"
            pos = np.array(
                [placement.xy_m[0], placement.xy_m[1], TABLE_TOP_Z_M + placement.obj.half_height_m
                 + 0.0005]
            )
            asset, body = placement.obj.mjcf(name, pos, placement.yaw_rad)
            if placement.obj.rolls and config.rolling_resistance:
                rolling_geoms.extend(placement.obj.geom_names(name))
            assets.append(asset)
            bodies.append(body)
            names.append(name)
    tx, ty = config.target_xy_m
    hx, hy = TABLE_HALF_SIZE_M
    wx, wy, wz = config.wrist_start_m
    friction = mjcf_numbers(OBJECT_FRICTION)
    surface = f'solref="{mjcf_numbers(SURFACE_SOLREF)}" solimp="{mjcf_numbers(SURFACE_SOLIMP)}"'
    return f"""
<mujoco model="dexemg_sim">
  <compiler angle="radian"/>
  <option timestep="{config.timestep_s}" integrator="implicitfast" cone="elliptic" impratio="10"
          solver="Newton"/>
  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.82 0.80 0.76" rgb2="0.76 0.74 0.70"/>
    <material name="table" texture="grid" texrepeat="6 6"/>
    {"".join(assets)}
  </asset>
  <worldbody>
    <light pos="0.3 -0.6 2.2" dir="-0.2 0.4 -1" diffuse="0.8 0.8 0.8" castshadow="true"/>
    <light pos="-0.6 0.6 2.0" dir="0.4 -0.3 -1" diffuse="0.35 0.35 0.35" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.3 0.32 0.35 1"/>
    <geom name="table" type="box" size="{hx} {hy} 0.02" pos="0 0 {TABLE_TOP_Z_M - 0.02}"
          material="table" friction="{friction}" condim="3" {surface}/>
    <geom name="table_leg" type="box" size="0.05 0.05 {(TABLE_TOP_Z_M - 0.04) / 2}"
          pos="0 0 {(TABLE_TOP_Z_M - 0.04) / 2}" rgba="0.4 0.35 0.3 1"/>
    <body name="target" pos="{tx} {ty} {TABLE_TOP_Z_M}">
      <geom name="target_floor" type="cylinder"
            size="{TARGET_RADIUS_M + TRAY_WALL_M} {TRAY_FLOOR_M / 2}" pos="0 0 {TRAY_FLOOR_M / 2}"
            rgba="0.1 0.7 0.2 1" friction="{friction}" {surface}/>
      {_tray_rim_mjcf()}
    </body>
    <camera name="overview" pos="-0.42 -0.55 1.15" xyaxes="0.810 -0.587 0.000 0.233 0.322 0.918"/>
    <camera name="side" pos="0 -0.9 1.0" xyaxes="1 0 0 0 0.25 0.97"/>
    <body name="wrist_target" mocap="true" pos="{wx} {wy} {wz}"/>
    <body name="wrist" pos="{wx} {wy} {wz}" gravcomp="1">
      <freejoint name="wrist_free"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.0005 0.0005 0.0005"/>
    </body>
    {"".join(bodies)}
    {config.extra_bodies_mjcf}
  </worldbody>
  {_surface_pairs_mjcf(rolling_geoms)}
  <equality>
    <weld name="wrist_weld" body1="wrist_target" body2="wrist" solref="0.01 1"
          solimp="0.95 0.99 0.001"/>
  </equality>
</mujoco>
""", tuple(names)


def _attach_hand(spec: mujoco.MjSpec, hand: mujoco.MjSpec, hand_path: Path) -> None:
    """Attach the hand under the scene's `wrist` body, with the world's solver options."""
    # The world's solver options win; copy them so attaching does not warn about conflicts.
    for attr in ("timestep", "integrator", "cone", "impratio", "solver", "iterations",
                 "ls_iterations"):
        setattr(hand.option, attr, getattr(spec.option, attr))
    root = hand.worldbody.first_body()
    if root is None:
        raise DexemgError(f"hand model {hand_path} has no bodies")
    frame = spec.body("wrist").add_frame()
    frame.attach_body(root, HAND_PREFIX, "")


def _check_servos(spec: mujoco.MjSpec, names: tuple[str, ...], hand_path: Path) -> None:
    """The hand model brings its servos (hands/mjcf.py: gains from the joint efforts); the
    scene only checks that every joint has one."""
    for name in names:
        if spec.joint(HAND_PREFIX + name) is None:
            raise DexemgError(f"hand model {hand_path} lacks joint {name}")
        if spec.actuator(HAND_PREFIX + name) is None:
            raise DexemgError(f"hand model {hand_path} has no servo for joint {name}")


def _set_hand_contacts(spec: mujoco.MjSpec, own_contacts: bool) -> None:
    """Hand bodies carried by the arm (gravity compensated), hand geoms touching the world but
    not each other; the project's contact softness unless the hand brings calibrated contacts
    of its own (a vendor MJCF)."""
    for body in spec.bodies:
        if not body.name.startswith(HAND_PREFIX):
            continue
        body.gravcomp = 1.0  # the arm carries the hand's weight, as a real arm would
        for geom in body.geoms:
            if not (geom.contype or geom.conaffinity):
                continue  # a visual-only geom stays out of contact
            # The teleop safety layer already keeps commands collision-free, and
            # finger-finger contacts only add stiff constraints (and cost) to every step.
            geom.contype = HAND_CONTYPE
            geom.conaffinity = HAND_CONAFFINITY
            if not own_contacts:
                geom.solref = HAND_SOLREF
                geom.solimp = HAND_SOLIMP


def build_scene(config: SceneConfig) -> Scene:
    """Compile the world with the hand attached (with its per-joint position servos)."""
    hand_info = sim_hand(config.hand if config.hand_mjcf is None
                         else Path(config.hand_mjcf).parent, config.side)
    hand_path = hand_info.mjcf
    if not hand_path.exists():
        raise DexemgError(f"hand model {hand_path} not found; reinstall the package")
    xml, object_names = _world_mjcf(config)
    spec = mujoco.MjSpec.from_string(xml)
    _attach_hand(spec, hand_model_spec(hand_info), hand_path)
    names = hand_info.joint_names
    _check_servos(spec, names, hand_path)
    _set_hand_contacts(spec, own_contacts=hand_info.reference_mjcf is not None)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise DexemgError(f"could not build the simulation scene: {exc}") from exc
    data = mujoco.MjData(model)
    hand_bodies = frozenset(
        b for b in range(model.nbody)
        if model.body(b).name.startswith(HAND_PREFIX) or model.body(b).name == "wrist"
    )
    scene = Scene(
        model=model,
        data=data,
        config=config,
        joint_names=names,
        actuator_ids={n: model.actuator(HAND_PREFIX + n).id for n in names},
        qpos_adr={n: int(model.jnt_qposadr[model.joint(HAND_PREFIX + n).id]) for n in names},
        mocap_id=int(model.body_mocapid[model.body("wrist_target").id]),
        hand_body_ids=hand_bodies,
        object_body_names=object_names,
        hand=hand_info,
    )
    mujoco.mj_forward(model, data)
    return scene

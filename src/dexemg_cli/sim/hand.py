"""Which hand the simulator runs, and the few names it needs from it.

The simulator never names a hand's geometry: everything it needs comes from the hand's own
description. `sim_hand("wave22")` is the built-in hand; `sim_hand(HAND_DIR)` a folder written by
`dexemg hand import` (its `hand.toml`, the fingers and palm read off the kinematics by
`hands.anatomy`, and its retarget config for the manus-25 glove layout).

What a `SimHand` carries:
- `mjcf`: the MJCF the scene attaches (an imported hand's `[hand] mjcf`, which may name the
  vendor's own MJCF; the scene adds position servos when it has none);
- `joint_names`: the controlled joints in controller order (wave22's, or the folder's
  `joint_order`);
- `palm_body`: the link whose geometry is the palm (the grasp plans stand the object off its
  palmar surface); `palm_site`: a frame at the palm (the scene's `palm_position`);
- `fingertips`: finger name → fingertip frame (a site of the MJCF);
- `retarget_config`: the retargeter that maps the operator's glove onto this hand;
- `native_plans`: whether the oracle's grasp plans are written in this hand's joint space
  (wave22 only). Any other hand gets its plans from the operator's human intent, retargeted
  onto it by `retarget_config` (`sim.intent.retarget_plan`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.mjcf import SERVO_DAMPRATIO, SERVO_FULL_EFFORT_ERROR_RAD
from dexemg_cli.hands.skeletons import FINGERS

BUILTIN = "wave22"
KINEMATIC_TOLERANCE_M = 0.001  # a vendor MJCF's joint anchors against the URDF's
KINEMATIC_CHECK_POSTURES = 8
GLOVE_SKELETON = "manus-25"  # the operator's human hand streams this layout


@dataclass(frozen=True)
class SimHand:
    """A hand the simulator can run (see the module docstring)."""

    name: str
    hand: str  # what `load_robot` and `teleop --hand` take: "wave22" or the folder path
    side: str
    mjcf: Path
    joint_names: tuple[str, ...]
    palm_body: str
    palm_site: str
    fingertips: tuple[tuple[str, str], ...]  # (finger, frame) pairs
    retarget_config: str
    native_plans: bool
    # the project's own MJCF of an imported hand (`hand.xml`) when `mjcf` is another (the
    # vendor's): where the root goes and what the kinematics must match
    reference_mjcf: Path | None = None

    def fingertip(self, finger: str) -> str:
        """The fingertip frame of `finger` (thumb, index, middle, ring, pinky)."""
        for name, frame in self.fingertips:
            if name == finger:
                return frame
        raise DexemgError(f"hand {self.name} has no {finger} (fingers: "
                          f"{', '.join(n for n, _ in self.fingertips)})")


def sim_hand(hand: str | Path = BUILTIN, side: str = "right") -> SimHand:
    """The simulator's view of `hand`: wave22, or an imported hand folder (cached)."""
    text = str(hand)
    if text == BUILTIN:
        return _builtin(side)
    path = Path(text)
    from dexemg_cli.hands.robot import HAND_FILE

    if not (path.is_dir() and (path / HAND_FILE).is_file()):
        raise DexemgError(
            f"the simulator needs wave22 or an imported hand folder (with {HAND_FILE}); {text!r} "
            "is neither: run `dexemg hand import URDF -o HAND_DIR` first"
        )
    return _imported(str(path.resolve()), side)


@functools.lru_cache(maxsize=4)
def _builtin(side: str) -> SimHand:
    from dexemg_cli.hands import wave22

    s = f"{side}_"
    return SimHand(
        name=BUILTIN, hand=BUILTIN, side=side, mjcf=Path(wave22.mjcf_path(side)),
        joint_names=tuple(wave22.joint_names(side)), palm_body=f"{s}palm",
        palm_site=f"{s}palm_center",
        fingertips=tuple((f, f"{s}{f}_fingertip") for f in FINGERS),
        retarget_config=f"{BUILTIN}-{GLOVE_SKELETON}", native_plans=True,
    )


@functools.lru_cache(maxsize=4)
def _imported(hand_dir: str, side: str) -> SimHand:
    from dexemg_cli.hands.anatomy import detect
    from dexemg_cli.hands.imported import MJCF_FILE, read_hand_file
    from dexemg_cli.hands.robot import load_robot

    path = Path(hand_dir)
    table = read_hand_file(path)
    if table.side != side:
        raise DexemgError(f"{path} is a {table.side} hand; the simulated trials use the {side} "
                          f"hand (pass --side {table.side} or import the {side} hand)")
    mjcf = (path / table.mjcf).resolve()
    reference = (path / MJCF_FILE).resolve()
    vendor = table.vendor_mjcf
    if table.mjcf == MJCF_FILE and vendor is not None and vendor.kinematics_match:
        # the package's own MJCF, checked against the URDF at import: its calibrated
        # dynamics and contacts are the better model of the real hand
        mjcf = (path / vendor.path).resolve()
    if not mjcf.is_file():
        raise DexemgError(f"{path}: the MJCF {table.mjcf} named in hand.toml does not exist; "
                          "re-import the hand (`dexemg hand import ... --force`)")
    config = path / f"retarget-{GLOVE_SKELETON}.toml"
    if not config.is_file():
        raise DexemgError(f"{path} has no {config.name}: the simulated operator wears a "
                          f"{GLOVE_SKELETON} glove; re-import the hand to write it")
    robot = load_robot(str(path), side)
    anatomy = detect(robot)
    missing = [f for f in ("thumb", "index") if anatomy.finger(f) is None]
    if missing:
        raise DexemgError(f"{path}: no {' or '.join(missing)} chain found in the kinematics; "
                          "the grasp benchmark needs a thumb and an index finger")
    return SimHand(
        name=path.name, hand=str(path), side=side, mjcf=mjcf, joint_names=robot.joint_names,
        palm_body=anatomy.root, palm_site=anatomy.root,
        fingertips=tuple((f.name, f.tip) for f in anatomy.fingers),
        retarget_config=str(config), native_plans=False,
        reference_mjcf=reference if mjcf != reference and reference.is_file() else None,
    )


def hand_model_spec(hand: SimHand) -> mujoco.MjSpec:
    """The hand's MJCF as an `MjSpec` ready to attach: a vendor MJCF (`reference_mjcf` set) is
    rooted in the wrist frame like the project's `hand.xml` and checked against its
    kinematics; a model without actuators gets the project's position servos; the palm and
    fingertip frames become sites where the model has bodies of those names and no sites."""
    try:
        spec = mujoco.MjSpec.from_file(str(hand.mjcf))
    except ValueError as exc:
        raise DexemgError(f"could not read the hand model {hand.mjcf}: {exc}") from None
    root = spec.worldbody.first_body()
    if root is None:
        raise DexemgError(f"hand model {hand.mjcf} has no bodies")
    if hand.reference_mjcf is not None:
        _root_like(spec, mujoco.MjSpec.from_file(str(hand.reference_mjcf)))
    _adopt_servos(spec, hand.joint_names, hand.mjcf)
    for name in {hand.palm_site, *(frame for _, frame in hand.fingertips)}:
        body = spec.body(name)
        if body is not None and spec.site(name) is None:
            body.add_site(name=name, size=[0.002, 0, 0], group=4)
    if hand.reference_mjcf is not None:
        check_kinematics(spec, hand)
    return spec


def _root_like(spec: mujoco.MjSpec, reference: mujoco.MjSpec) -> None:
    """Put `spec`'s root where the reference's root is (the base in the wrist frame), composed
    with the root's own pose in its file."""
    ref = reference.worldbody.first_body()
    root = spec.worldbody.first_body()
    pos, quat = np.zeros(3), np.zeros(4)
    mujoco.mju_mulPose(pos, quat, np.asarray(ref.pos, float), np.asarray(ref.quat, float),
                       np.asarray(root.pos, float), np.asarray(root.quat, float))
    root.pos, root.quat = pos, quat


def check_kinematics(spec: mujoco.MjSpec, hand: SimHand) -> None:
    """Refuse a vendor MJCF whose joints sit elsewhere than the URDF's (the project's
    `hand.xml`, compiled from it): joint anchors compared in the wrist frame over a few
    postures within the joint limits."""
    assert hand.reference_mjcf is not None
    model = spec.copy().compile()
    ref = mujoco.MjSpec.from_file(str(hand.reference_mjcf)).compile()
    data, ref_data = mujoco.MjData(model), mujoco.MjData(ref)
    missing = [n for n in hand.joint_names
               if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) < 0]
    if missing:
        raise DexemgError(f"hand model {hand.mjcf} lacks joints of the URDF: "
                          f"{', '.join(missing[:4])}")
    rng = np.random.default_rng(0)
    worst, where = 0.0, ""
    for k in range(KINEMATIC_CHECK_POSTURES):
        for n in hand.joint_names:
            j, jr = model.joint(n).id, ref.joint(n).id
            lo, hi = ref.jnt_range[jr]
            value = 0.0 if k == 0 else float(rng.uniform(lo, hi))
            data.qpos[model.jnt_qposadr[j]] = value
            ref_data.qpos[ref.jnt_qposadr[jr]] = value
        mujoco.mj_kinematics(model, data)
        mujoco.mj_kinematics(ref, ref_data)
        for n in hand.joint_names:
            gap = float(np.linalg.norm(data.xanchor[model.joint(n).id]
                                       - ref_data.xanchor[ref.joint(n).id]))
            if gap > worst:
                worst, where = gap, n
    if worst > KINEMATIC_TOLERANCE_M:
        raise DexemgError(
            f"hand model {hand.mjcf} does not match the URDF: joint {where} sits "
            f"{worst * 1e3:.1f} mm from the URDF's (tolerance {KINEMATIC_TOLERANCE_M * 1e3:g} "
            "mm); point [hand] mjcf in hand.toml at the MJCF of the same hand"
        )


def _adopt_servos(spec: mujoco.MjSpec, joint_names: tuple[str, ...], path: Path) -> None:
    """One servo per joint, named after it (the scene commands servos by joint name): a
    model's own actuator on a joint is kept with its gains and renamed to the joint; joints
    without one (a vendor MJCF without actuators, or its mimic joints) get the project's."""
    targets: dict[str, list] = {}
    for act in spec.actuators:
        if act.trntype == mujoco.mjtTrn.mjTRN_JOINT:
            targets.setdefault(act.target, []).append(act)
    missing = []
    for name in joint_names:
        own = targets.get(name, [])
        if len(own) > 1:
            raise DexemgError(f"hand model {path}: joint {name} has {len(own)} actuators; the "
                              "simulator commands one position servo per joint")
        if own:
            own[0].name = name
        else:
            missing.append(name)
    if missing:
        add_position_servos(spec, tuple(missing), path)


def add_position_servos(hand: mujoco.MjSpec, joint_names: tuple[str, ...], path: Path) -> None:
    """The project's position servo on every joint of a hand model that has none (a vendor
    MJCF): full force at `SERVO_FULL_EFFORT_ERROR_RAD` of error, critically damped, force
    capped at the joint's `actuatorfrcrange`, command range = the joint range (as the servos
    `hands.mjcf` writes for wave22 and `hands.mjcf_import` for imported URDFs)."""
    for name in joint_names:
        joint = hand.joint(name)
        if joint is None:
            raise DexemgError(f"hand model {path} lacks joint {name} (the hand's joint order)")
        effort = float(max(abs(v) for v in joint.actfrcrange))
        if effort <= 0.0:
            raise DexemgError(f"hand model {path}: joint {name} has no actuatorfrcrange and the "
                              "model no actuators; give either so the servos know the force")
        lo, hi = (float(v) for v in joint.range)
        if not lo < hi:
            raise DexemgError(f"hand model {path}: joint {name} has no range; the servos need "
                              "the joint limits")
        act = hand.add_actuator(name=name, target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=effort / SERVO_FULL_EFFORT_ERROR_RAD, dampratio=SERVO_DAMPRATIO)
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [lo, hi]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-effort, effort]

"""Retarget configuration: which robot, which glove layout, which keypoint drives which frame.

A config is a frozen dataclass loaded from TOML and validated on load (types and ranges by the
typed loader, `toml_config.load`, over the dataclasses below that mirror the file's tables);
every field has a documented default. Robot frame names may contain `{side}` (filled with the
session's hand side), so one config serves both hands. Names are checked against the robot and
the skeleton when the retargeter is built (`resolve`), and a wrong name lists the valid ones.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

from annotated_types import Interval, MinLen

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import load, read_toml

CONFIG_PACKAGE = "dexemg_cli.retarget.configs"
Angle_rad = Annotated[float, Interval(ge=-math.tau, le=math.tau)]
Offset_m = Annotated[float, Interval(ge=-1.0, le=1.0)]
Iterations = Annotated[int, Interval(ge=1, le=10_000)]


@dataclass(frozen=True)
class Pair:
    """One objective term: human keypoint(s) (a list means their mean) → robot frame."""

    human: tuple[str, ...]
    robot: str
    weight: Annotated[float, Interval(gt=0.0, le=1e6)] = 1.0


@dataclass(frozen=True)
class ScaleConfig:
    """Human → robot scale. `fixed`: multiply by `value`. `calibrate`: ratio of the summed
    segment lengths of `robot_chain` (robot at q = 0) to those of `human_chain` (median over the
    session's frames; segment lengths of a rigid chain do not depend on pose)."""

    mode: Literal["fixed", "calibrate"] = "fixed"
    value: Annotated[float, Interval(gt=0.0, le=100.0)] = 1.0
    human_chain: tuple[str, ...] = ()
    robot_chain: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.mode == "calibrate" and (
            len(self.human_chain) < 2 or len(self.human_chain) != len(self.robot_chain)
        ):
            raise DexemgError(
                "[scale] calibrate needs human_chain and robot_chain of equal length ≥ 2"
            )


@dataclass(frozen=True)
class CollisionConfig:
    """Self-collision handling.

    margin_m: clearance the QP asks for between every pair of collision shapes.
    activation_m: when a step would end closer than margin_m, it is re-solved with a
        linearised constraint for every pair closer than this at the step's start.
    max_pairs: capacity of constraint rows in the QP (closest pairs win).
    slack_weight: quadratic penalty (per mm²) on the slack that keeps the QP feasible.
    samples: random configurations used to prune pairs that always / never touch.
    keep_within_m: a pair is kept if its shapes come this close in any sample.
    """

    enabled: bool = True
    margin_m: Annotated[float, Interval(ge=0.0, le=0.05)] = 0.001
    activation_m: Annotated[float, Interval(gt=0.0, le=0.2)] = 0.01
    max_pairs: Annotated[int, Interval(ge=1, le=1000)] = 12
    slack_weight: Annotated[float, Interval(gt=0.0, le=1e12)] = 1.0e6
    samples: Annotated[int, Interval(ge=1, le=1_000_000)] = 2000
    keep_within_m: Annotated[float, Interval(gt=0.0, le=0.5)] = 0.02


Distance_m = Annotated[float, Interval(gt=0.0, le=0.2)]
PairWeight = Annotated[float, Interval(ge=0.0, le=1e6)]


@dataclass(frozen=True)
class GraspConfig:
    """[grasp]: fingertip-pair terms, so a human pinch becomes a robot pinch that squeezes.

    Distances are between scaled human keypoints (the robot's size), in metres.
    enabled: on by default; a config whose [[pairs]] have no `thumb` keypoint (or no finger
        tips) gets no pair terms unless the [grasp] table is written out, which then must match.
    thumb: the human keypoint of the thumb tip, as written in [[pairs]].
    fingers: the human keypoints of the finger tips; empty = every other single-keypoint
        [[pairs]] entry whose name ends in "_tip", in file order.
    project_dist_m: a thumb–finger pair closer than this enters contact: its robot target
        distance becomes contact_m (closure through whatever lies between the fingertips).
    escape_dist_m: a pair in contact leaves it above this (hysteresis; > project_dist_m).
    contact_m: the robot target distance of a pair in contact (self-collision still stops it
        at the collision margin).
    weight: of a pair in contact (mm² per mm², like the keypoint weights).
    finger_pairs: also finger–finger pairs; two fingers both in contact with the thumb keep at
        least spacing_m apart (their human spacing when wider), with spacing_weight.
    track_weight: weight of the human pair vectors outside contact (0: the keypoints alone).
    wrap_dist_m: while some pair is in contact (the hand grasps), every other finger whose
        tip is closer than this to the thumb's wraps: its robot pair target is the human
        distance less wrap_squeeze_m (at least contact_m), with `weight`, so the fingers of a
        wrap or five-finger grasp press on the object too, not only the pinching pair.
    wrap_squeeze_m: how much closer than the human's a wrapping finger is sent (0: no wrap,
        the pinching pairs alone).
    wrap_squeeze_by_finger_m: per finger tip keypoint (as named in `fingers` or [[pairs]]), that
        finger's wrap squeeze in place of wrap_squeeze_m; a finger not named keeps
        wrap_squeeze_m, one given 0 does not wrap. Empty (the default; wave22's shipped
        configs give the pinky 0.04): every finger wrap_squeeze_m. Why per finger: the human
        fingers are scaled by one factor (the middle finger's chain), and a finger whose robot
        proportions differ (wave22's pinky knuckle sits 8 mm further from the wrist than the
        sim operator's) gets a retargeted posture that stops short of where the robot's closes.
    wrap_squeeze_ramp: off (the default): every wrapping finger closes its full squeeze. On:
        the squeeze grows with the finger's human pair distance, from 0 at project_dist_m to
        the full squeeze at wrap_dist_m, so a finger already near the thumb (a large object's
        power wrap) is not over-closed while the far fingers of a soft block still squeeze (an
        experiment: measured in the sim's glove row it loses as many grasps as it wins).
    pinch_squeeze_m: 0 (the default): a pair in contact is sent to contact_m, closing through
        the object as far as the fingers go. > 0: a bounded pinch depth: the pair is sent to
        its human distance less this (at least contact_m), like a wrapping finger. Why: on a
        hand whose thumb cannot reach forward the pinch closes on contact_m by pulling the
        finger past the object (the sim's 22 mm bead: the index 0.46 rad beyond the grasp
        plan, and it rolls out). An experiment: measured in the sim's glove row it places the
        bead and the 20 mm cube but loses the 16 mm die, whose glove pinch reads wider than the
        bead's (the glove carries no object size).
    """

    enabled: bool = True
    thumb: Annotated[str, MinLen(1)] = "thumb_tip"
    fingers: tuple[Annotated[str, MinLen(1)], ...] = ()
    project_dist_m: Distance_m = 0.03
    escape_dist_m: Distance_m = 0.05
    contact_m: Annotated[float, Interval(ge=0.0, le=0.1)] = 1e-4
    weight: Annotated[float, Interval(gt=0.0, le=1e6)] = 5.0
    finger_pairs: bool = True
    spacing_m: Annotated[float, Interval(ge=0.0, le=0.2)] = 0.02
    spacing_weight: PairWeight = 1.0
    track_weight: PairWeight = 0.0
    wrap_dist_m: Distance_m = 0.07
    wrap_squeeze_m: Annotated[float, Interval(ge=0.0, le=0.1)] = 0.02
    wrap_squeeze_by_finger_m: dict[Annotated[str, MinLen(1)],
                                   Annotated[float, Interval(ge=0.0, le=0.1)]] = field(
        default_factory=dict)
    wrap_squeeze_ramp: bool = False
    pinch_squeeze_m: Annotated[float, Interval(ge=0.0, le=0.1)] = 0.0

    def __post_init__(self) -> None:
        if self.thumb in self.fingers or len(set(self.fingers)) != len(self.fingers):
            raise DexemgError(
                f"[grasp] fingers {list(self.fingers)} must name each finger tip once and not "
                f"the thumb ({self.thumb!r})"
            )
        if self.escape_dist_m <= self.project_dist_m:
            raise DexemgError(
                f"[grasp] escape_dist_m ({self.escape_dist_m}) must be larger than "
                f"project_dist_m ({self.project_dist_m}): a pair enters contact below "
                "project_dist_m and leaves it above escape_dist_m"
            )


@dataclass(frozen=True)
class SolverConfig:
    """Gauss-Newton / QP settings.

    max_iterations: QP solves per frame; a step smaller than tolerance_rad ends the frame (the
        next frame continues from there, so this is a tracking tolerance, not convergence).
    linearisation_tolerance_m: a longer step also ends the frame when a further one would be
        small: the step damping's shortfall, at most μ/(μ+λ)·‖Δq‖₂ (λ, μ below), is under
        tolerance_rad, the frames lie within this distance of where the step's linearisation
        put them, and every collision pair is at least half the margin apart. With the
        shipped λ and μ most frames then take one QP instead of two (vendor-like glove
        session: 1.90 → 1.11 solves a frame, residual +0.2 %); 0 turns the rule off.
    first_frame_iterations: solves for the first frame (cold start from the neutral pose).
    max_velocity_rad_s: per-joint speed bound between consecutive frames.
    previous_frame_weight: temporal smoothness, the penalty on each joint's change from the
        previous frame's solution (mm² of residual per rad²). Glove keypoints carry a few mm of
        noise per frame; fitted exactly, it makes the short phalanges chatter (largest joint
        step per frame 0.15 rad against the glove's 0.03). 1000 keeps it within 1.5x the
        glove's, and weakly determined directions then settle over ~0.5 s (0.5 = the old,
        unsmoothed behaviour).
    step_damping: Levenberg damping on each step (mm² per rad²); keeps steps short along
        directions the keypoints barely determine (an outstretched thumb chasing an unreachable
        target would otherwise cycle between frames).
    max_step_rad: trust region of one Gauss-Newton step.
    repair_iterations: extra solves with doubled margin for a frame found in collision.
    qp_solver: "osqp" (warm-started ADMM to osqp_eps, the default), "daqp" (dense active set,
        called directly: each step's exact optimum, faster on this problem size) or any QP
        solver qpsolvers has installed (proxqp, clarabel, piqp, ...); an unavailable name lists
        the installed ones.
    osqp_eps, osqp_max_iter: OSQP's tolerance and iteration limit; a step that hits the limit
        counts as a failed QP and holds the frame (most steps take under 100 iterations; on
        the tests' adversarial contact streams 400 left up to 10 % of frames unsolved, 1000 up
        to 6 %; see docs/retargeting.md).
    """

    max_iterations: Iterations = 3
    first_frame_iterations: Iterations = 40
    tolerance_rad: Annotated[float, Interval(gt=0.0, le=1.0)] = 0.03
    linearisation_tolerance_m: Annotated[float, Interval(ge=0.0, le=0.1)] = 3e-4
    max_velocity_rad_s: Annotated[float, Interval(gt=0.0, le=1000.0)] = 30.0
    previous_frame_weight: Annotated[float, Interval(ge=0.0, le=1e9)] = 1000.0
    step_damping: Annotated[float, Interval(ge=0.0, le=1e9)] = 200.0
    max_step_rad: Annotated[float, Interval(gt=0.0, le=10.0)] = 0.5
    repair_iterations: Annotated[int, Interval(ge=0, le=1000)] = 6
    osqp_eps: Annotated[float, Interval(gt=0.0, le=1.0)] = 1e-3
    osqp_max_iter: Annotated[int, Interval(ge=1, le=1_000_000)] = 1000
    qp_solver: Annotated[str, MinLen(1)] = "osqp"


@dataclass(frozen=True)
class RetargetConfig:
    """A whole retarget configuration (see docs/retargeting.md for the TOML reference)."""

    robot: str = "wave22"
    package_dirs: tuple[str, ...] = ()
    joint_order: tuple[str, ...] = ()
    # Pose of the human wrist frame in the robot base frame (URDF roll-pitch-yaw, metres): for
    # hands whose base is not the wrist frame (x radial, y dorsal, z distal).
    wrist_in_base_rpy: tuple[Angle_rad, Angle_rad, Angle_rad] = (0.0, 0.0, 0.0)
    wrist_in_base_xyz_m: tuple[Offset_m, Offset_m, Offset_m] = (0.0, 0.0, 0.0)
    skeleton: str = "manus-25"
    pairs: tuple[Pair, ...] = ()
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    grasp_given: bool = False  # the file has a [grasp] table (then its keypoints must exist)
    smoothing_alpha: Annotated[float, Interval(gt=0.0, le=1.0)] = 1.0  # 1 = no smoothing
    source: str = "<defaults>"

    def robot_frames(self, side: str) -> tuple[str, ...]:
        return tuple(p.robot.format(side=side) for p in self.pairs)

    def grasp_rows(self) -> tuple[int, tuple[int, ...]] | None:
        """[[pairs]] rows of the thumb tip and the finger tips for the pair terms, or None
        when they are off (disabled, or defaults that this config's pairs do not match)."""
        g = self.grasp
        if not g.enabled:
            return None
        single = {p.human[0]: i for i, p in enumerate(self.pairs) if len(p.human) == 1}
        names = g.fingers or tuple(k for k in single if k.endswith("_tip") and k != g.thumb)
        missing = [k for k in (g.thumb, *names) if k not in single]
        if missing or not names:
            if not self.grasp_given:
                return None
            what = (f"keypoint(s) {', '.join(missing)} are not" if missing
                    else "no finger tip keypoint is")
            raise DexemgError(
                f"{self.source}: [grasp] {what} the human side of a single-keypoint [[pairs]] "
                f"entry (those are: {', '.join(single) or 'none'}); fix thumb/fingers or set "
                "enabled = false"
            )
        unknown = [k for k in g.wrap_squeeze_by_finger_m if k not in names]
        if unknown:
            raise DexemgError(
                f"{self.source}: [grasp] wrap_squeeze_by_finger_m names {', '.join(unknown)}, "
                f"not a finger tip of the pair terms (those are: {', '.join(names)})"
            )
        return single[g.thumb], tuple(single[k] for k in names)

    def wrap_squeezes_m(self, finger_rows: tuple[int, ...]) -> tuple[float, ...]:
        """The wrap squeeze of each finger of `finger_rows` ([[pairs]] rows, `grasp_rows`)."""
        g = self.grasp
        return tuple(g.wrap_squeeze_by_finger_m.get(self.pairs[r].human[0], g.wrap_squeeze_m)
                     for r in finger_rows)

    def with_robot(self, robot: str) -> RetargetConfig:
        """The same config driving another robot (CLI --robot)."""
        return replace(self, robot=robot, joint_order=())


# ------------------------------------------------------------------- the file's tables
@dataclass(frozen=True)
class RobotTable:
    """[robot]: a built-in hand by `name`, a `urdf` path, or an imported `hand` folder
    (`dexemg hand import`); paths relative to the config file."""

    name: str | None = field(default=None, metadata={"doc_default": '`"wave22"` (without urdf)'})
    urdf: Annotated[str, MinLen(1)] | None = field(default=None, metadata={"doc_default": "none"})
    hand: Annotated[str, MinLen(1)] | None = field(default=None, metadata={"doc_default": "none"})
    package_dirs: tuple[str, ...] = ()
    joint_order: tuple[str, ...] = ()
    wrist_in_base_rpy: tuple[Angle_rad, Angle_rad, Angle_rad] = (0.0, 0.0, 0.0)
    wrist_in_base_xyz_m: tuple[Offset_m, Offset_m, Offset_m] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if sum(v is not None for v in (self.name, self.urdf, self.hand)) > 1:
            raise DexemgError("[robot] give either name or urdf (or hand), not several")


@dataclass(frozen=True)
class HumanTable:
    """[human]: the glove skeleton layout."""

    skeleton: str = "manus-25"


@dataclass(frozen=True)
class PairTable:
    """[[pairs]]: `human` is one keypoint name or a list of names (their mean)."""

    human: Annotated[str, MinLen(1)] | Annotated[tuple[str, ...], MinLen(1)]
    robot: Annotated[str, MinLen(1)]
    weight: Annotated[float, Interval(gt=0.0, le=1e6)] = 1.0


@dataclass(frozen=True)
class SmoothingTable:
    """[smoothing]: exponential smoothing of the keypoint targets."""

    alpha: Annotated[float, Interval(gt=0.0, le=1.0)] = 1.0  # 1 = no smoothing


@dataclass(frozen=True)
class RetargetFile:
    """A retarget TOML document, table by table."""

    pairs: Annotated[tuple[PairTable, ...], MinLen(1)]
    robot: RobotTable = field(default_factory=RobotTable)
    human: HumanTable = field(default_factory=HumanTable)
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    smoothing: SmoothingTable = field(default_factory=SmoothingTable)


def _beside(path: str, base_dir: Path | None) -> str:
    """A path from the config, relative to the config's folder."""
    p = Path(path)
    return str(base_dir / p) if base_dir is not None and not p.is_absolute() else path


def _robot(table: RobotTable, base_dir: Path | None) -> str:
    """The robot: a built-in name, or the URDF path resolved beside the config."""
    if table.urdf is not None:
        return _beside(table.urdf, base_dir)
    if table.hand is not None:
        return _beside(table.hand, base_dir)
    return table.name if table.name is not None else "wave22"


def _pair(table: PairTable) -> Pair:
    human = (table.human,) if isinstance(table.human, str) else table.human
    return Pair(human, table.robot, table.weight)


def parse_config(data: dict[str, Any], source: str = "<dict>", base_dir: Path | None = None
                 ) -> RetargetConfig:
    """Validate a parsed TOML document into a RetargetConfig."""
    if data.get("pairs", []) == []:
        raise DexemgError(f"{source}: needs at least one [[pairs]] entry (human, robot, weight)")
    doc = load(RetargetFile, data, source)
    return RetargetConfig(
        robot=_robot(doc.robot, base_dir),
        package_dirs=tuple(_beside(d, base_dir) for d in doc.robot.package_dirs),
        joint_order=doc.robot.joint_order,
        wrist_in_base_rpy=doc.robot.wrist_in_base_rpy,
        wrist_in_base_xyz_m=doc.robot.wrist_in_base_xyz_m,
        skeleton=doc.human.skeleton,
        pairs=tuple(_pair(p) for p in doc.pairs),
        scale=doc.scale,
        collision=doc.collision,
        solver=doc.solver,
        grasp=doc.grasp,
        grasp_given="grasp" in data,
        smoothing_alpha=doc.smoothing.alpha,
        source=source,
    )


def builtin_config_names() -> tuple[str, ...]:
    """Names of the shipped configs (`wave22-manus-25`, `wave22-mediapipe-21`)."""
    files = resources.files(CONFIG_PACKAGE).iterdir()
    return tuple(sorted(p.name.removesuffix(".toml") for p in files if p.name.endswith(".toml")))


def load_config(name_or_path: str | os.PathLike[str]) -> RetargetConfig:
    """A shipped config by name, or a TOML file."""
    text = str(name_or_path)
    if text in builtin_config_names():
        res = resources.files(CONFIG_PACKAGE) / f"{text}.toml"
        return parse_config(tomllib.loads(res.read_text()), source=text)
    path = Path(text)
    if not path.is_file():
        raise DexemgError(
            f"retarget config {text!r} is neither a shipped config "
            f"({', '.join(builtin_config_names())}) nor an existing TOML file"
        )
    data = read_toml(path, "retarget config")
    return parse_config(data, source=str(path), base_dir=path.parent)


def default_config_name(robot: str, skeleton: str) -> str:
    """The shipped config for a built-in robot and glove layout."""
    name = f"{robot}-{skeleton}"
    if name not in builtin_config_names():
        raise DexemgError(
            f"no shipped retarget config for robot {robot!r} and skeleton {skeleton!r}; "
            f"pass --config (shipped: {', '.join(builtin_config_names())})"
        )
    return name

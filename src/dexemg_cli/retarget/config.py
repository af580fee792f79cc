"""Retarget configuration: which robot, which glove layout, which keypoint drives which frame.

A config is a frozen dataclass loaded from TOML and validated on load; every field has a
documented default. Robot frame names may contain `{side}` (filled with the session's hand side),
so one config serves both hands. Names are checked against the robot and the skeleton when the
retargeter is built (`resolve`), and a wrong name lists the valid ones.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from dexemg_cli.errors import DexemgError
from dexemg_cli.toml_config import read_toml

CONFIG_PACKAGE = "dexemg_cli.retarget.configs"


@dataclass(frozen=True)
class Pair:
    """One objective term: human keypoint(s) (a list means their mean) → robot frame."""

    human: tuple[str, ...]
    robot: str
    weight: float = 1.0


@dataclass(frozen=True)
class ScaleConfig:
    """Human → robot scale. `fixed`: multiply by `value`. `calibrate`: ratio of the summed
    segment lengths of `robot_chain` (robot at q = 0) to those of `human_chain` (median over the
    session's frames; segment lengths of a rigid chain do not depend on pose)."""

    mode: str = "fixed"
    value: float = 1.0
    human_chain: tuple[str, ...] = ()
    robot_chain: tuple[str, ...] = ()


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
    margin_m: float = 0.001
    activation_m: float = 0.01
    max_pairs: int = 12
    slack_weight: float = 1.0e6
    samples: int = 2000
    keep_within_m: float = 0.02


@dataclass(frozen=True)
class SolverConfig:
    """Gauss-Newton / QP settings.

    max_iterations: QP solves per frame; a step smaller than tolerance_rad ends the frame (the
        next frame continues from there, so this is a tracking tolerance, not convergence).
    first_frame_iterations: solves for the first frame (cold start from the neutral pose).
    max_velocity_rad_s: per-joint speed bound between consecutive frames.
    previous_frame_weight: damping toward the previous frame (mm² of residual per rad²).
    step_damping: Levenberg damping on each step (mm² per rad²); keeps steps short along
        directions the keypoints barely determine (an outstretched thumb chasing an unreachable
        target would otherwise cycle between frames).
    max_step_rad: trust region of one Gauss-Newton step.
    repair_iterations: extra solves with doubled margin for a frame found in collision.
    """

    max_iterations: int = 3
    first_frame_iterations: int = 40
    tolerance_rad: float = 0.03
    max_velocity_rad_s: float = 30.0
    previous_frame_weight: float = 0.5
    step_damping: float = 200.0
    max_step_rad: float = 0.5
    repair_iterations: int = 6
    osqp_eps: float = 1e-3


@dataclass(frozen=True)
class RetargetConfig:
    """A whole retarget configuration (see docs/retargeting.md for the TOML reference)."""

    robot: str = "wave22"
    package_dirs: tuple[str, ...] = ()
    joint_order: tuple[str, ...] = ()
    # Pose of the human wrist frame in the robot base frame (URDF roll-pitch-yaw, metres): for
    # hands whose base is not the wrist frame (x radial, y dorsal, z distal).
    wrist_in_base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wrist_in_base_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    skeleton: str = "manus-25"
    pairs: tuple[Pair, ...] = ()
    scale: ScaleConfig = field(default_factory=ScaleConfig)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    smoothing_alpha: float = 1.0
    source: str = "<defaults>"

    def robot_frames(self, side: str) -> tuple[str, ...]:
        return tuple(p.robot.format(side=side) for p in self.pairs)

    def with_robot(self, robot: str) -> RetargetConfig:
        """The same config driving another robot (CLI --robot)."""
        from dataclasses import replace

        return replace(self, robot=robot, joint_order=())


def _take(table: dict[str, Any], cls: type, where: str) -> dict[str, Any]:
    """Check a TOML table against a dataclass: unknown keys and wrong types are errors."""
    known = {f.name: f for f in fields(cls)}
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise DexemgError(
                f"{where}: unknown key {key!r}; valid keys: {', '.join(sorted(known))}"
            )
        default = known[key].default
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise DexemgError(f"{where}.{key} must be true or false, got {value!r}")
        elif isinstance(default, int) and not isinstance(default, bool):
            if not isinstance(value, int) or isinstance(value, bool):
                raise DexemgError(f"{where}.{key} must be an integer, got {value!r}")
        elif isinstance(default, float):
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise DexemgError(f"{where}.{key} must be a number, got {value!r}")
            value = float(value)
        elif isinstance(default, str) and not isinstance(value, str):
            raise DexemgError(f"{where}.{key} must be a string, got {value!r}")
        elif isinstance(default, tuple):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise DexemgError(f"{where}.{key} must be a list of strings, got {value!r}")
            value = tuple(value)
        out[key] = value
    return out


def _positive(where: str, **values: float) -> None:
    for k, v in values.items():
        if not v > 0:
            raise DexemgError(f"{where}.{k} must be > 0, got {v}")


def parse_config(data: dict[str, Any], source: str = "<dict>", base_dir: Path | None = None
                 ) -> RetargetConfig:
    """Validate a parsed TOML document into a RetargetConfig."""
    top = {"robot", "human", "pairs", "scale", "collision", "solver", "smoothing"}
    for key in data:
        if key not in top:
            raise DexemgError(f"{source}: unknown section {key!r}; valid: {', '.join(sorted(top))}")
    robot_t = data.get("robot", {})
    if not isinstance(robot_t, dict):
        raise DexemgError(f"{source}: [robot] must be a table")
    allowed = {"name", "urdf", "hand", "package_dirs", "joint_order", "wrist_in_base_rpy",
               "wrist_in_base_xyz_m"}
    for key in robot_t:
        if key not in allowed:
            raise DexemgError(f"{source}: [robot] unknown key {key!r}; valid: {sorted(allowed)}")
    if sum(k in robot_t for k in ("name", "urdf", "hand")) > 1:
        raise DexemgError(f"{source}: [robot] give either name or urdf (or hand), not several")
    robot = robot_t.get("name", "wave22")
    for key in ("urdf", "hand"):  # hand: an imported hand's folder (`dexemg hand import`)
        if key not in robot_t:
            continue
        urdf = Path(str(robot_t[key]))
        if not urdf.is_absolute() and base_dir is not None:
            urdf = base_dir / urdf
        robot = str(urdf)
    package_dirs = tuple(
        str(base_dir / d) if base_dir is not None and not Path(d).is_absolute() else str(d)
        for d in robot_t.get("package_dirs", [])
    )
    joint_order = tuple(str(n) for n in robot_t.get("joint_order", []))
    pose = {}
    for key in ("wrist_in_base_rpy", "wrist_in_base_xyz_m"):
        v = robot_t.get(key, [0.0, 0.0, 0.0])
        if (not isinstance(v, list) or len(v) != 3
                or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)):
            raise DexemgError(f"{source}: [robot].{key} must be a list of 3 numbers, got {v!r}")
        pose[key] = tuple(float(x) for x in v)
    human_t = data.get("human", {})
    skeleton = human_t.get("skeleton", "manus-25") if isinstance(human_t, dict) else None
    if not isinstance(skeleton, str) or set(human_t) - {"skeleton"}:
        raise DexemgError(f"{source}: [human] takes one key, skeleton = \"manus-25\"")
    pairs_t = data.get("pairs", [])
    if not isinstance(pairs_t, list) or not pairs_t:
        raise DexemgError(f"{source}: needs at least one [[pairs]] entry (human, robot, weight)")
    pairs = []
    for i, p in enumerate(pairs_t):
        where = f"{source}: pairs[{i}]"
        if not isinstance(p, dict) or "human" not in p or "robot" not in p:
            raise DexemgError(f"{where} needs human = \"keypoint\" and robot = \"frame\"")
        extra = set(p) - {"human", "robot", "weight"}
        if extra:
            raise DexemgError(f"{where}: unknown key(s) {sorted(extra)}; use human, robot, weight")
        human = p["human"]
        human = (human,) if isinstance(human, str) else tuple(human)
        if not human or not all(isinstance(h, str) for h in human):
            raise DexemgError(f"{where}.human must be a keypoint name or a list of names")
        weight = p.get("weight", 1.0)
        if not isinstance(weight, int | float) or isinstance(weight, bool) or weight <= 0:
            raise DexemgError(f"{where}.weight must be a positive number, got {weight!r}")
        pairs.append(Pair(human, str(p["robot"]), float(weight)))
    scale = ScaleConfig(**_take(data.get("scale", {}), ScaleConfig, f"{source}: [scale]"))
    if scale.mode not in ("fixed", "calibrate"):
        raise DexemgError(f"{source}: [scale].mode must be 'fixed' or 'calibrate'")
    if scale.mode == "calibrate" and (
        len(scale.human_chain) < 2 or len(scale.human_chain) != len(scale.robot_chain)
    ):
        raise DexemgError(
            f"{source}: [scale] calibrate needs human_chain and robot_chain of equal length ≥ 2"
        )
    _positive(f"{source}: [scale]", value=scale.value)
    collision = CollisionConfig(
        **_take(data.get("collision", {}), CollisionConfig, f"{source}: [collision]")
    )
    _positive(f"{source}: [collision]", activation_m=collision.activation_m,
              max_pairs=collision.max_pairs, slack_weight=collision.slack_weight,
              samples=collision.samples, keep_within_m=collision.keep_within_m)
    if collision.margin_m < 0:
        raise DexemgError(f"{source}: [collision].margin_m must be ≥ 0")
    solver = SolverConfig(**_take(data.get("solver", {}), SolverConfig, f"{source}: [solver]"))
    _positive(f"{source}: [solver]", max_iterations=solver.max_iterations,
              first_frame_iterations=solver.first_frame_iterations,
              tolerance_rad=solver.tolerance_rad, max_velocity_rad_s=solver.max_velocity_rad_s,
              max_step_rad=solver.max_step_rad, osqp_eps=solver.osqp_eps)
    if solver.previous_frame_weight < 0 or solver.step_damping < 0:
        raise DexemgError(f"{source}: [solver] weights must be ≥ 0")
    smoothing_t = data.get("smoothing", {})
    alpha = smoothing_t.get("alpha", 1.0) if isinstance(smoothing_t, dict) else None
    if not isinstance(alpha, int | float) or not 0 < alpha <= 1:
        raise DexemgError(f"{source}: [smoothing].alpha must be in (0, 1] (1 = no smoothing)")
    return RetargetConfig(
        robot=robot,
        package_dirs=package_dirs,
        joint_order=joint_order,
        wrist_in_base_rpy=pose["wrist_in_base_rpy"],
        wrist_in_base_xyz_m=pose["wrist_in_base_xyz_m"],
        skeleton=skeleton,
        pairs=tuple(pairs),
        scale=scale,
        collision=collision,
        solver=solver,
        smoothing_alpha=float(alpha),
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

"""Retarget a whole session: /glove/keypoints in, a new session with /robot/joint_targets out."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.fingerprint import hand_fingerprint
from dexemg_cli.hands.robot import BUILTIN_HANDS
from dexemg_cli.hands.skeletons import get_skeleton
from dexemg_cli.io_utils import check_output_path
from dexemg_cli.retarget.config import RetargetConfig, default_config_name, load_config
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.session import Session, SessionWriter

TOPIC = "/robot/joint_targets"
# A median keypoint residual this large after scale calibration means the targets sit in the
# wrong place as a whole: nearly always the wrist orientation (a right fit is a few mm).
IMPLAUSIBLE_RESIDUAL_M = 0.02

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RetargetedFrames:
    """Per-frame results of a retarget run, joint order `names`."""

    t_ns: np.ndarray  # (n,)
    names: tuple[str, ...]
    positions_rad: np.ndarray  # (n, J)
    residual_m: np.ndarray  # (n,), NaN where held for missing keypoints
    in_collision: np.ndarray  # (n,) bool: the raw solution touched (then repaired or held)
    held: np.ndarray  # (n,) bool
    repaired: np.ndarray  # (n,) bool
    missing: np.ndarray  # (n,) bool: keypoints missing/NaN
    solve_s: np.ndarray  # (n,) wall time per frame
    qp_failed: np.ndarray  # (n,) bool: a step QP had no solution; the frame was held


@dataclass(frozen=True)
class RetargetSummary:
    """What the CLI prints."""

    output: Path
    robot: str
    config: str
    side: str
    skeleton: str
    scale: float
    frames: int
    residual_median_mm: float
    residual_p99_mm: float
    ms_per_frame_median: float
    ms_per_frame_p99: float
    held: int
    repaired: int
    missing: int
    collided: int  # frames whose raw solution touched (each then repaired or held)
    qp_failed: int = 0  # frames held because a step QP had no solution
    qp_solver: str = "osqp"
    warnings: tuple[str, ...] = ()


def retarget_frames(retargeter: Retargeter, t_ns: np.ndarray, positions_m: np.ndarray,
                    valid: np.ndarray | None,
                    progress: Callable[[int], None] | None = None) -> RetargetedFrames:
    """Run the retargeter over keypoint frames (n, K, 3) in order."""
    n = len(t_ns)
    q = np.zeros((n, len(retargeter.joint_names)))
    residual = np.full(n, np.nan)
    flags = np.zeros((5, n), dtype=bool)
    solve_s = np.zeros(n)
    prev_t: int | None = None
    for i in range(n):
        dt = None if prev_t is None else (int(t_ns[i]) - prev_t) * 1e-9
        t0 = time.perf_counter()
        r = retargeter.step(positions_m[i], None if valid is None else valid[i], dt)
        solve_s[i] = time.perf_counter() - t0
        if not r.missing:
            prev_t = int(t_ns[i])
        q[i] = r.q_rad
        residual[i] = r.residual_m
        flags[:, i] = (r.in_collision, r.held, r.repaired, r.missing, r.qp_failed)
        if progress is not None and (i % 64 == 63 or i == n - 1):
            progress(i + 1)
    return RetargetedFrames(np.asarray(t_ns, np.int64), retargeter.joint_names, q, residual,
                            flags[0], flags[1], flags[2], flags[3], solve_s, flags[4])


def default_output(input_path: Path) -> Path:
    return input_path.with_name(input_path.stem + ".retargeted.mcap")


def _pick_config(config: str | None, robot: str | None, skeleton: str) -> RetargetConfig:
    if robot is not None and robot not in BUILTIN_HANDS and not Path(robot).exists():
        raise DexemgError(
            f"--robot {robot!r} is neither a built-in hand ({', '.join(BUILTIN_HANDS)}), "
            "an imported hand folder nor an existing URDF file"
        )
    if config is not None:
        cfg = load_config(config)
    elif robot is not None and Path(robot).is_dir():  # an imported hand brings its configs
        own = Path(robot) / f"retarget-{skeleton}.toml"
        if not own.is_file():
            raise DexemgError(f"hand folder {robot} has no {own.name}; pass --config")
        cfg = load_config(own)
    else:
        cfg = load_config(default_config_name(robot or "wave22", skeleton))
    if robot is not None and config is not None:
        cfg = cfg.with_robot(robot)
    if cfg.skeleton != skeleton:
        raise DexemgError(
            f"the session's keypoints use skeleton {skeleton!r} but config {cfg.source!r} expects "
            f"{cfg.skeleton!r}; pass a --config written for {skeleton!r}"
        )
    return cfg


def retarget_session(
    input_path: str | Path,
    output_path: str | Path | None = None,
    config: str | None = None,
    robot: str | None = None,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    qp_solver: str | None = None,
) -> RetargetSummary:
    """Retarget SESSION's glove keypoints and write a copy of it with /robot/joint_targets.

    Every other topic is copied unchanged; an existing /robot/joint_targets is replaced.
    `qp_solver` overrides the config's `[solver] qp_solver`.
    """
    input_path = Path(input_path)
    out = Path(output_path) if output_path is not None else default_output(input_path)
    if out.resolve() == input_path.resolve():
        raise DexemgError("the output must differ from the input session; pass -o OUT.mcap")
    check_output_path(out, force)
    session = Session(input_path)
    session.check_data_crc()  # the whole file is copied: refuse a corrupt one before solving
    kp = session.keypoints()
    if len(kp.t_ns) == 0:
        raise DexemgError(f"{input_path} has no /glove/keypoints to retarget")
    cfg = _pick_config(config, robot, kp.skeleton)
    expected = len(get_skeleton(cfg.skeleton))
    if kp.positions_m.shape[1] != expected:
        raise DexemgError(
            f"{input_path}: /glove/keypoints has {kp.positions_m.shape[1]} points per frame but "
            f"skeleton {cfg.skeleton!r} has {expected}"
        )
    side = str(session.metadata.get("hand_side", "right"))
    if side not in ("right", "left"):
        raise DexemgError(f"session metadata hand_side={side!r}; expected 'right' or 'left'")
    retargeter = Retargeter(cfg, side=side, qp_solver=qp_solver)
    if retargeter.robot.hand_dir is not None and retargeter.robot.side != side:
        # an imported hand is one side; mirrored keypoints on it would fit nothing
        raise DexemgError(
            f"{input_path} is a {side} hand's session but {retargeter.robot.hand_dir} is a "
            f"{retargeter.robot.side} hand; import the {side} hand's URDF"
        )
    retargeter.calibrate_scale(kp.positions_m, kp.valid)
    n = len(kp.t_ns)
    frames = retarget_frames(
        retargeter, kp.t_ns, kp.positions_m.astype(np.float64), kp.valid,
        None if progress is None else (lambda i: progress(i, n)),
    )
    metadata = dict(session.metadata)
    metadata["retarget"] = {
        "robot": retargeter.robot.name,
        "urdf": str(retargeter.robot.urdf_path.name),
        # the labels' hand (joints, axes, limits): what a model trained on them is for
        "hand": hand_fingerprint(retargeter.robot),
        "config": cfg.source,
        "skeleton": cfg.skeleton,
        "side": side,
        "scale": retargeter.scale,
        "collision_margin_m": cfg.collision.margin_m if cfg.collision.enabled else None,
        "qp_solver": retargeter.qp.name,
        "software_version": __version__,
        # what the CLI prints as frame counts, kept with the output so it can be audited later
        "frames": {
            "total": n,
            "held": int(frames.held.sum()),
            "repaired": int(frames.repaired.sum()),
            "missing": int(frames.missing.sum()),
            "collided": int(frames.in_collision.sum()),
            "qp_failed": int(frames.qp_failed.sum()),
        },
    }
    with SessionWriter(out, metadata=metadata, force=force, derived=True) as w:
        w.copy_from(session, exclude_topics=(TOPIC,))
        # residual is NaN where keypoints were missing (the pose is held, nothing was fitted)
        w.write_joint_targets_batch(frames.t_ns, frames.names, frames.positions_rad,
                                    frames.residual_m, frames.in_collision, frames.held)
    ok = np.isfinite(frames.residual_m)
    res_mm = frames.residual_m[ok] * 1e3
    ms = frames.solve_s * 1e3
    warnings = []
    if ok.any() and np.median(res_mm) > IMPLAUSIBLE_RESIDUAL_M * 1e3:
        warnings.append(_residual_warning(float(np.median(res_mm)), cfg, retargeter))
        log.warning(warnings[-1])
    return RetargetSummary(
        output=out,
        robot=retargeter.robot.name,
        config=cfg.source,
        side=side,
        skeleton=cfg.skeleton,
        scale=retargeter.scale,
        frames=n,
        residual_median_mm=float(np.median(res_mm)) if ok.any() else float("nan"),
        residual_p99_mm=float(np.percentile(res_mm, 99)) if ok.any() else float("nan"),
        ms_per_frame_median=float(np.median(ms)),
        ms_per_frame_p99=float(np.percentile(ms, 99)),
        held=int(frames.held.sum()),
        repaired=int(frames.repaired.sum()),
        missing=int(frames.missing.sum()),
        collided=int(frames.in_collision.sum()),
        qp_failed=int(frames.qp_failed.sum()),
        qp_solver=retargeter.qp.name,
        warnings=tuple(warnings),
    )


def _rotation_angle_rad(rpy_a, rpy_b) -> float:
    """Angle of the rotation between two roll-pitch-yaw orientations (wrap-safe)."""
    from scipy.spatial.transform import Rotation

    a = Rotation.from_euler("xyz", rpy_a)  # extrinsic x-y-z = URDF rpy
    b = Rotation.from_euler("xyz", rpy_b)
    return float((a.inv() * b).magnitude())


def _residual_warning(median_mm: float, cfg: RetargetConfig, retargeter: Retargeter) -> str:
    """Say the residual is implausible and, when the kinematics disagree with the configured
    wrist orientation, which one they suggest."""
    from dexemg_cli.hands.imported import detected_wrist_rpy

    text = (f"median keypoint residual {median_mm:.1f} mm is implausible for a calibrated "
            "scale; check [robot].wrist_in_base_rpy and the pairs")
    detected = detected_wrist_rpy(retargeter.robot)
    if detected is not None and _rotation_angle_rad(detected, cfg.wrist_in_base_rpy) > 0.05:
        text += (f" (configured {[round(float(x), 4) for x in cfg.wrist_in_base_rpy]}; the "
                 "hand's kinematics suggest wrist_in_base_rpy = "
                 f"{[round(float(x), 4) for x in detected]})")
    return text

"""One EMG-in-the-loop trial saved as an episode file, for `dexemg export lerobot` / `ros2`.

An episode is a session MCAP: the teleop loop's own log of the trial (/emg/raw as decoded,
/model/prediction, /teleop/command after safety, /teleop/stats), plus what only the
simulator knows, sampled after each command's physics:
  /robot/joint_state  the hand's measured joint angles (MuJoCo qpos), at the command times;
  /wrist/pose         the hand base (the scene's `wrist` body) in the scene's world frame,
                      replacing the tracker's pose in its own world that the loop logged;
  /sim/qpos           the whole scene's MuJoCo qpos (wrist, hand, object, clutter, a soft
                      object's nodes), one name per coordinate (`qpos_names`);
and a metadata key `episode`: task text, the benchmark judge's verdict (success, outcome,
grasped, dropped), object, category, condition, trial, control, and `scene`: the trial's
world (object, placements, target, clutter, hand, side).

Why the whole qpos and the world: with them `replay_scene` rebuilds the trial's scene and
`mj_forward` puts every body where it was after each command, so camera video can be rendered
afterwards (at any size, by `dexemg export lerobot`) instead of slowing every trial by
rendering it as it runs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.export.video import FrameSource, VideoOptions
from dexemg_cli.hands.spec import vec3
from dexemg_cli.session import Session, SessionWriter
from dexemg_cli.sim import bench
from dexemg_cli.sim.bench_types import TrialSetup
from dexemg_cli.sim.objects import SimObject
from dexemg_cli.sim.scene import Placement, Scene

SCENE_STATE_TOPIC = "/sim/qpos"
_FREE = ("px", "py", "pz", "qw", "qx", "qy", "qz")
_BALL = ("qw", "qx", "qy", "qz")


def episode_name(control: str, setup: TrialSetup) -> str:
    return f"{control}-{setup.condition}-{setup.category}-{setup.trial:03d}.mcap"


def task_text(setup: TrialSetup) -> str:
    return (f"grasp the {setup.obj.name.replace('_', ' ')} ({setup.category}) and place it on "
            "the target")


def qpos_names(model) -> tuple[str, ...]:
    """One name per qpos coordinate: `joint` (hinge, slide), `joint/px … qz` (free),
    `joint/qw … qz` (ball); an unnamed joint (a soft object's node) is `body/jK`, its K-th."""
    import mujoco

    names: list[str] = []
    for j in range(model.njnt):
        body = int(model.jnt_bodyid[j])
        name = model.joint(j).name
        if not name:
            first = int(model.body_jntadr[body])
            name = f"{model.body(body).name or f'body{body}'}/j{j - first}"
        kind = int(model.jnt_type[j])
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            names += [f"{name}/{c}" for c in _FREE]
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            names += [f"{name}/{c}" for c in _BALL]
        else:
            names.append(name)
    return tuple(names)


def scene_record(setup: TrialSetup, side: str, hand: str) -> dict:
    """The trial's world as metadata: enough for `replay_scene` to build the same scene."""
    return {
        "object": dataclasses.asdict(setup.obj), "object_xy_m": list(setup.object_xy_m),
        "object_yaw_rad": setup.object_yaw_rad, "target_xy_m": list(setup.target_xy_m),
        "clutter": [{"object": dataclasses.asdict(c.obj), "xy_m": list(c.xy_m),
                     "yaw_rad": c.yaw_rad} for c in setup.clutter],
        "condition": setup.condition, "category": setup.category, "trial": setup.trial,
        "approach_error_m": list(setup.approach_error_m), "side": side, "hand": str(hand),
    }


def _object(record: dict[str, Any]) -> SimObject:
    """An object as recorded (by value, so a later change to the object tables does not change
    an old episode's scene)."""
    fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in record.items()}
    return SimObject(**fields)


def replay_scene(record: dict) -> Scene:
    """The scene `scene_record` describes, built afresh (its qpos at the start state)."""
    try:
        setup = TrialSetup(
            condition=str(record["condition"]), category=str(record["category"]),
            trial=int(record["trial"]), obj=_object(record["object"]),
            object_xy_m=(float(record["object_xy_m"][0]), float(record["object_xy_m"][1])),
            object_yaw_rad=float(record["object_yaw_rad"]),
            target_xy_m=(float(record["target_xy_m"][0]), float(record["target_xy_m"][1])),
            clutter=tuple(Placement(_object(c["object"]),
                                    (float(c["xy_m"][0]), float(c["xy_m"][1])),
                                    float(c["yaw_rad"])) for c in record["clutter"]),
            approach_error_m=vec3(record["approach_error_m"]),
        )
        side, hand = str(record["side"]), str(record["hand"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise DexemgError(f"the episode's scene record is incomplete ({exc!r}); export it "
                          "with --no-video") from None
    return bench.build_trial_scene(setup, side, hand)


def _check_rendering() -> None:
    """Refuse, before anything is written, where no offscreen GL context can be made."""
    from dexemg_cli.sim.render import rendering_unavailable_reason

    reason = rendering_unavailable_reason()
    if reason:
        raise DexemgError(f"{reason} (or, with a GPU or Mesa's EGL, MUJOCO_GL=egl); or "
                          "export without camera video (--no-video)")


def render_frames(src, t_ns: np.ndarray, options: VideoOptions) -> Iterator[np.ndarray]:
    """Frames (height, width, 3) uint8 of a simulated episode (an export.source.ExportSource)
    at the times `t_ns` (n,), each the scene state (/sim/qpos) held at that time, rendered
    from the scene rebuilt from its record; one scene and one GL context for the episode."""
    import mujoco

    from dexemg_cli.sim.render import FrameRenderer

    state = src.scene_state
    assert state is not None
    scene = replay_scene(src.episode["scene"])
    names = qpos_names(scene.model)
    if tuple(state.names) != names:
        raise DexemgError(f"{src.path}: its scene state does not fit the scene rebuilt from "
                          f"its record ({len(state.names)} coordinates, the scene has "
                          f"{len(names)}); export it with --no-video")
    idx = np.clip(np.searchsorted(state.t_ns, t_ns, side="right") - 1, 0, len(state.t_ns) - 1)
    # The shadow map dominates a software (llvmpipe) frame: 2048² for the scene's 640 × 480
    # views; ~4 texels per frame pixel suffice for dataset-sized frames (1024² at 128 × 128
    # halves the time, 0.05 grey levels mean difference). The buffer: the frame's size.
    vis = scene.model.vis
    vis.quality.shadowsize = min(int(vis.quality.shadowsize),
                                 max(1024, 4 * max(options.width, options.height)))
    vis.global_.offwidth, vis.global_.offheight = options.width, options.height
    renderer = FrameRenderer(scene.model, options.width, options.height, options.camera)
    data = scene.data
    try:
        for i in idx.tolist():
            data.qpos[:] = state.positions_rad[i]
            mujoco.mj_forward(scene.model, data)
            yield renderer.render(data)
    finally:
        renderer.close()


# What `dexemg export lerobot` renders camera video with.
SCENE_FRAMES = FrameSource(check=_check_rendering, frames=render_frames)


class _Recorder:
    """Measured joints, hand base pose and the scene's qpos after every command (the trial's
    on_tick)."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []
        self.pose: list[np.ndarray] = []
        self.qpos: list[np.ndarray] = []
        self.names: tuple[str, ...] = ()
        self.qpos_names: tuple[str, ...] = ()

    def __call__(self, scene, t_s: float) -> None:
        if not self.names:
            self.names = scene.joint_names
            self.qpos_names = qpos_names(scene.model)
        self.q.append(scene.joint_positions())
        self.qpos.append(scene.data.qpos.copy())
        body = scene.data.body("wrist")
        w, x, y, z = body.xquat
        self.pose.append(np.array([*body.xpos, x, y, z, w]))


def record_trial(setup: TrialSetup, spec, control: str, folder: Path):
    """Run one loop trial (`loop_trial.run_loop_trial`) and save it as folder/NAME.mcap;
    returns the trial's LoopTrialResult. Written beside its final name, then renamed."""
    from dexemg_cli.sim.loop_trial import run_loop_trial

    path = Path(folder) / episode_name(control, setup)
    log = path.with_name(f".{path.stem}.loop.mcap")
    for stale in (log, log.with_name(log.name + ".partial")):  # a crashed earlier run's
        stale.unlink(missing_ok=True)
    recorder = _Recorder()
    try:
        result = run_loop_trial(setup, spec, control, on_tick=recorder, log=log)
        with Session(log) as session:
            command = session.joint_positions("/teleop/command")
            if len(command.t_ns) != len(recorder.q):
                raise DexemgError(f"{log}: {len(command.t_ns)} commands but "
                                  f"{len(recorder.q)} simulator states; cannot align them")
            r = result.result
            episode = {
                "task": task_text(setup), "success": bool(r.success), "outcome": r.outcome,
                "grasped": bool(r.grasped), "dropped": bool(r.dropped),
                "attempts": int(result.attempts_used), "object": setup.obj.name,
                "category": setup.category, "condition": setup.condition,
                "trial": int(setup.trial), "control": control,
                "scene": scene_record(setup, spec.side, spec.hand),
            }
            meta = {**session.metadata, "session_id": path.stem, "episode": episode}
            pose = np.asarray(recorder.pose)
            column = {n: i for i, n in enumerate(recorder.names)}
            q = np.asarray(recorder.q)[:, [column[n] for n in command.names]]
            with SessionWriter(path, metadata=meta, force=True, derived=True) as w:
                w.copy_from(session, exclude_topics=("/wrist/pose",))
                w.write_joint_positions_batch("/robot/joint_state", command.t_ns,
                                              command.names, q)
                w.write_wrist_pose_batch(command.t_ns, pose[:, :3], pose[:, 3:], "world")
                w.write_joint_positions_batch(SCENE_STATE_TOPIC, command.t_ns,
                                              recorder.qpos_names, np.asarray(recorder.qpos))
    finally:
        log.unlink(missing_ok=True)
    return result

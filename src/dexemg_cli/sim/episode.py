"""One EMG-in-the-loop trial saved as an episode file, for `dexemg export lerobot` / `ros2`.

An episode is a session MCAP: the teleop loop's own log of the trial (/emg/raw as decoded,
/model/prediction, /teleop/command after safety, /teleop/stats), plus what only the
simulator knows, sampled after each command's physics:
  /robot/joint_state  the hand's measured joint angles (MuJoCo qpos), at the command times;
  /wrist/pose         the hand base (the scene's `wrist` body) in the scene's world frame,
                      replacing the tracker's pose in its own world that the loop logged;
and a metadata key `episode`: task text, the benchmark judge's verdict (success, outcome,
grasped, dropped), object, category, condition, trial, control.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session, SessionWriter
from dexemg_cli.sim import bench


def episode_name(control: str, setup: bench.TrialSetup) -> str:
    return f"{control}-{setup.condition}-{setup.category}-{setup.trial:03d}.mcap"


def task_text(setup: bench.TrialSetup) -> str:
    return (f"grasp the {setup.obj.name.replace('_', ' ')} ({setup.category}) and place it on "
            "the target")


class _Recorder:
    """Measured joints and hand base pose after every command (the trial's on_tick)."""

    def __init__(self) -> None:
        self.q: list[np.ndarray] = []
        self.pose: list[np.ndarray] = []
        self.names: tuple[str, ...] = ()

    def __call__(self, scene, t_s: float) -> None:
        self.names = scene.joint_names
        self.q.append(scene.joint_positions())
        body = scene.data.body("wrist")
        w, x, y, z = body.xquat
        self.pose.append(np.array([*body.xpos, x, y, z, w]))


def record_trial(setup: bench.TrialSetup, spec, control: str, folder: Path):
    """Run one loop trial (`emg_loop.run_loop_trial`) and save it as folder/NAME.mcap;
    returns the trial's LoopTrialResult. Written beside its final name, then renamed."""
    from dexemg_cli.sim.emg_loop import run_loop_trial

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
    finally:
        log.unlink(missing_ok=True)
    return result

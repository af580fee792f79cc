"""Small teleop logs and simulated-episode files for the export tests, written by the real
session writer and teleop log (no mocks), with values a test can check exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dexemg_cli.devices.base import Chunk
from dexemg_cli.hands.wave22 import joint_limits, joint_names
from dexemg_cli.session import SessionWriter
from dexemg_cli.teleop.outputs import TeleopLog

T0_NS = 1_700_000_000_123_456_789
RATE_HZ = 50.0
EMG_HZ = 500.0
CHANNELS = 8


def _arrays(seconds: float, side: str, seed: int):
    rng = np.random.default_rng(seed)
    names = joint_names(side)
    lo, hi = joint_limits(side)
    n = int(seconds * RATE_HZ)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * int(1e9 / RATE_HZ)
    phase = np.linspace(0, 2 * np.pi, n)[:, None] + rng.uniform(0, 6, len(names))[None]
    q = lo + (hi - lo) * (0.5 + 0.4 * np.sin(phase))
    emg = rng.normal(0, 30, (int(seconds * EMG_HZ), CHANNELS)).astype(np.float32)
    wrist_p = np.column_stack([0.3 + 0.1 * np.sin(phase[:, 0]), 0.01 * np.arange(n),
                               np.full(n, 0.9)])
    ang = 0.2 * np.sin(phase[:, 1])
    wrist_q = np.column_stack([np.zeros(n), np.zeros(n), np.sin(ang / 2), np.cos(ang / 2)])
    return names, t_ns, q, emg, wrist_p, wrist_q


def write_teleop_log(path: Path, seconds: float = 2.0, side: str = "right", seed: int = 0,
                     packet: int = 10, hand_fingerprint: dict | None = None) -> dict:
    """A teleop log as `dexemg teleop --log` writes it; returns the arrays it holds.
    hand_fingerprint: the driven hand's, recorded in the metadata as teleop does (None: a log
    from before teleop recorded it)."""
    names, t_ns, q, emg, wrist_p, wrist_q = _arrays(seconds, side, seed)
    teleop = {"rate_hz": RATE_HZ, "robot": "none", "hand": "wave22"}
    if hand_fingerprint is not None:
        teleop["hand_fingerprint"] = hand_fingerprint
    meta = {"session_id": path.stem, "hand_side": side, "source": "synthetic",
            "emg_sample_rate_hz": EMG_HZ, "emg_channel_count": CHANNELS, "emg_units": "uV",
            "teleop": teleop}
    log = TeleopLog(path, meta, names, flush_ticks=25)
    emg_t0 = T0_NS - int(0.2e9)  # EMG starts before the first command (the model's window)
    for k in range(0, len(emg), packet):
        block = emg[k:k + packet]
        times = emg_t0 + ((k + np.arange(len(block))) * 1e9 / EMG_HZ).astype(np.int64)
        log.emg(Chunk("emg", times, block, EMG_HZ, k // packet))
    for i, t in enumerate(t_ns.tolist()):
        log.wrist(t, np.concatenate([wrist_p[i], wrist_q[i]]))
        log.tick(t, q[i], q[i] + 0.01, tick=i, state=1)
    log.close()
    return {"names": names, "t_ns": t_ns, "command": q, "prediction": q + 0.01,
            "emg": emg, "emg_t0_ns": emg_t0, "packet": packet, "wrist_p": wrist_p,
            "wrist_q": wrist_q}


def write_sim_episode(path: Path, seconds: float = 2.0, side: str = "right", seed: int = 1,
                      success: bool | None = True, task: str = "grasp the mug") -> dict:
    """A simulated episode as `sim bench --loop --episodes` writes it (the teleop topics
    plus /robot/joint_state and the `episode` metadata)."""
    log = path.with_name(path.stem + ".log.mcap")
    data = write_teleop_log(log, seconds, side, seed)
    measured = data["command"] - 0.02
    episode = {"task": task, "outcome": "success" if success else "miss"}
    if success is not None:
        episode["success"] = success
    from dexemg_cli.session import Session

    with Session(log) as s:
        meta = {**s.metadata, "episode": episode}
        with SessionWriter(path, metadata=meta, derived=True) as w:
            w.copy_from(s)
            w.write_joint_positions_batch("/robot/joint_state", data["t_ns"], data["names"],
                                          measured)
    log.unlink()
    return {**data, "measured": measured, "task": task, "success": success}


def write_replayable_episode(path: Path, seconds: float = 1.0, seed: int = 2,
                             category: str = "cylinder") -> dict:
    """A simulated episode with its scene state, from real MuJoCo physics: the oracle's reach
    of a benchmark trial played at the teleop rate, each command's qpos, measured joints and
    hand base pose recorded after its physics (what `sim bench --loop --episodes` saves), with
    synthetic EMG. Returns the times, the scene record and the recorded qpos."""
    from dexemg_cli.session import Session
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.episode import SCENE_STATE_TOPIC, qpos_names, scene_record

    setup = bench.trial_setup(bench.BenchConfig(), "trained", category, 0)
    scene = bench.build_trial_scene(setup)
    script = bench.script_for(setup, scene)
    bench.place_hand(scene, script)
    steps = max(1, int(round(1 / RATE_HZ / scene.model.opt.timestep)))
    n = int(seconds * RATE_HZ)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * int(1e9 / RATE_HZ)
    command, measured, qpos, pose = [], [], [], []
    for i in range(n):
        position, quat_wxyz = script.wrist(i / RATE_HZ)
        scene.set_wrist(position, quat_wxyz)
        targets = script.oracle_fingers(i / RATE_HZ)
        scene.set_joint_targets(scene.joint_names, targets)
        scene.step(steps)
        command.append(targets)
        measured.append(scene.joint_positions())
        qpos.append(scene.data.qpos.copy())
        body = scene.data.body("wrist")
        w, x, y, z = body.xquat
        pose.append([*body.xpos, x, y, z, w])
    names = list(scene.joint_names)
    rng = np.random.default_rng(seed)
    emg = rng.normal(0, 30, (int(seconds * EMG_HZ), CHANNELS)).astype(np.float32)
    log = path.with_name(path.stem + ".log.mcap")
    meta = {"session_id": path.stem, "hand_side": "right", "source": "synthetic",
            "emg_sample_rate_hz": EMG_HZ, "emg_channel_count": CHANNELS, "emg_units": "uV",
            "teleop": {"rate_hz": RATE_HZ, "robot": "sim", "hand": "wave22"}}
    teleop = TeleopLog(log, meta, names, flush_ticks=25)
    for k in range(0, len(emg), 10):
        times = T0_NS + ((k + np.arange(10)) * 1e9 / EMG_HZ).astype(np.int64)
        teleop.emg(Chunk("emg", times, emg[k:k + 10], EMG_HZ, k // 10))
    for i, t in enumerate(t_ns.tolist()):
        teleop.tick(t, command[i], command[i], tick=i, state=1)
    teleop.close()
    record = scene_record(setup, "right", "wave22")
    episode = {"task": "reach for the mug", "success": False, "outcome": "miss",
               "scene": record}
    pose_a = np.asarray(pose)
    with Session(log) as s, SessionWriter(path, metadata={**s.metadata, "episode": episode},
                                          derived=True) as w:
        w.copy_from(s)
        w.write_joint_positions_batch("/robot/joint_state", t_ns, names, np.asarray(measured))
        w.write_wrist_pose_batch(t_ns, pose_a[:, :3], pose_a[:, 3:], "world")
        w.write_joint_positions_batch(SCENE_STATE_TOPIC, t_ns, qpos_names(scene.model),
                                      np.asarray(qpos))
    log.unlink()
    return {"t_ns": t_ns, "scene": record, "qpos": np.asarray(qpos), "n": n}

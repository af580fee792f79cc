"""Export speed: a teleop log as a ROS 2 bag and as a LeRobot dataset, as multiples of real time.

Writes a teleop log of `--minutes` the way `dexemg teleop --log` does (TeleopLog: 8-channel EMG
at 500 Hz in 20 ms packets, 50 Hz commands, predictions, stats and wrist poses), then times
`export_ros2` and `export_lerobot` on it (best of `--repeats`, each into a fresh output).
Speed = the log's duration / wall time of the export, reading the log included (the first
run, which also pays the imports, is reported beside the best). Target: at
least 50x real time for each, without video (a teleop log has no scene to render).

With video: one EMG-in-the-loop trial of the benchmark saved as a simulated episode
(`sim.episode.record_trial`, the shipped sample model), exported as a LeRobot dataset without
video and with camera video at 128x128 and 224x224 (rendered offscreen by replaying the
episode's scene state, H.264 through PyAV). Needs an offscreen GL backend, chosen before
MuJoCo is imported (MUJOCO_GL=egl or osmesa); without one the video rows say why they are
missing.

    MUJOCO_GL=egl .venv/bin/python benchmarks/export/export_bench.py     # 5 minutes of teleop
    .venv/bin/python benchmarks/export/export_bench.py --minutes 1 --repeats 1 --no-video
"""

from __future__ import annotations

import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dexemg_cli.devices.base import Chunk
from dexemg_cli.export.lerobot import export_lerobot
from dexemg_cli.export.ros2 import export_ros2
from dexemg_cli.export.source import load_source
from dexemg_cli.export.video import VideoOptions
from dexemg_cli.hands.wave22 import joint_limits, joint_names
from dexemg_cli.teleop.outputs import TeleopLog

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RATE_HZ = 50
EMG_HZ = 500.0
PACKET = 10
T0_NS = 1_700_000_000_000_000_000
TARGET_X = 50.0
SAMPLE_MODEL = common.ROOT / "sample_data" / "emg2pose-synthetic.pt"
VIDEO_SIZES = (128, 224)


def write_log(path: Path, minutes: float) -> float:
    """A teleop log of `minutes`; returns its duration in seconds."""
    rng = np.random.default_rng(0)
    names = joint_names("right")
    lo, hi = joint_limits("right")
    n = int(minutes * 60 * RATE_HZ)
    period = 1_000_000_000 // RATE_HZ
    phase = np.linspace(0, 40 * np.pi, n)[:, None] + rng.uniform(0, 6, len(names))[None]
    q = lo + (hi - lo) * (0.5 + 0.4 * np.sin(phase))
    emg = np.round(rng.normal(0, 60, (n * PACKET, 8)) / 0.6).astype(np.float32) * 0.6
    meta = {"session_id": "bench", "hand_side": "right", "source": "synthetic",
            "emg_sample_rate_hz": EMG_HZ, "emg_channel_count": 8, "emg_units": "uV",
            "teleop": {"rate_hz": float(RATE_HZ), "robot": "none", "hand": "wave22"}}
    log = TeleopLog(path, meta, names, flush_ticks=50)
    step = np.arange(PACKET) * int(1e9 / EMG_HZ)
    for i in range(n):
        t = T0_NS + i * period
        log.emg(Chunk("emg", t - period + step + int(1e9 / EMG_HZ), emg[i * PACKET:(i + 1)
                                                                         * PACKET], EMG_HZ, i))
        log.wrist(t, np.array([0.3, 0.01 * np.sin(i / 50), 0.9, 0.0, 0.0, 0.0, 1.0]))
        log.tick(t, q[i], q[i], tick=i, state=1)
    log.close()
    return (n - 1) / RATE_HZ


def _timed(fn, repeats: int) -> tuple[float, float]:
    """(best, first) wall time of `repeats` calls; the first pays the imports (pyarrow,
    rosbags' type store) once, as a `dexemg export` process does."""
    times = common.times_s(fn, repeats)
    return min(times), times[0]



def run(minutes: float, repeats: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        log = root / "teleop.mcap"
        duration_s = write_log(log, minutes)
        read_s, _ = _timed(lambda: load_source(log), repeats)

        def ros2() -> None:
            export_ros2(log, root / "bag.mcap", force=True)

        def lerobot() -> None:
            shutil.rmtree(root / "ds", ignore_errors=True)
            export_lerobot([log], root / "ds")

        ros2_s, ros2_first_s = _timed(ros2, repeats)
        lerobot_s, lerobot_first_s = _timed(lerobot, repeats)
        sizes = {"log_mb": log.stat().st_size / 2**20,
                 "ros2_mb": (root / "bag.mcap").stat().st_size / 2**20,
                 "lerobot_mb": sum(p.stat().st_size for p in (root / "ds").rglob("*")
                                   if p.is_file()) / 2**20}
    return {
        "log_duration_s": duration_s, "repeats": repeats,
        "read_s": read_s, "read_x_realtime": duration_s / read_s,
        "ros2_s": ros2_s, "ros2_x_realtime": duration_s / ros2_s,
        "ros2_first_s": ros2_first_s, "ros2_first_x_realtime": duration_s / ros2_first_s,
        "lerobot_s": lerobot_s, "lerobot_x_realtime": duration_s / lerobot_s,
        "lerobot_first_s": lerobot_first_s,
        "lerobot_first_x_realtime": duration_s / lerobot_first_s,
        "target_x_realtime": TARGET_X, "video": False,
        **{k: round(v, 2) for k, v in sizes.items()},
        "machine": f"{platform.machine()}, Python {platform.python_version()}",
    }


def run_video(repeats: int) -> dict:
    """A simulated episode exported without and with camera video: seconds and x real time."""
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.episode import SCENE_FRAMES, episode_name, record_trial
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.render import rendering_unavailable_reason

    reason = rendering_unavailable_reason()
    if reason:
        return {"skipped": reason}
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        record_trial(setup, LoopBench(model=SAMPLE_MODEL), "emg-closed", root)
        episode = root / episode_name("emg-closed", setup)
        rows: dict[str, dict] = {}
        duration_s = 0.0
        for size in (None, *VIDEO_SIZES):
            name = "no_video" if size is None else f"video_{size}"
            out = root / name

            def export(size: int | None = size, out: Path = out) -> None:
                nonlocal duration_s
                shutil.rmtree(out, ignore_errors=True)
                result = export_lerobot([episode], out, video=size is not None,
                                        video_options=VideoOptions(width=size or 128,
                                                                   height=size or 128),
                                        frame_source=SCENE_FRAMES)
                duration_s = result.duration_s

            cpu0 = time.process_time()
            best_s, first_s = _timed(export, repeats)
            cpu_s = (time.process_time() - cpu0) / repeats  # all threads (llvmpipe's too)
            mb = sum(p.stat().st_size for p in out.rglob("*.mp4")) / 2**20
            rows[name] = {"s": best_s, "x_realtime": duration_s / best_s,
                          "first_s": first_s, "first_x_realtime": duration_s / first_s,
                          "cpu_s": cpu_s, "cpu_x_realtime": duration_s / cpu_s,
                          "video_mb": round(mb, 3)}
    return {"episode": episode.name, "episode_duration_s": duration_s, "codec": "h264",
            "camera": "overview", "gl": os.environ.get("MUJOCO_GL", "default"),
            "load_average_1min_at_end": os.getloadavg()[0], **rows}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "a 1-minute log, 2 repeats, no simulated episode")
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-video", action="store_true",
                        help="skip the simulated episode with and without video")
    parser.add_argument("--out", type=Path, default=None,
                        help="results file (default benchmarks/results/.../export_bench.json)")
    args = common.parse(parser, {"minutes": 1.0, "repeats": 2, "no_video": True})
    result = run(args.minutes, args.repeats)
    for fmt in ("ros2", "lerobot"):
        x = result[f"{fmt}_x_realtime"]
        verdict = "meets" if x >= TARGET_X else "misses"
        print(f"{fmt}: {result[f'{fmt}_s']:.2f} s for {result['log_duration_s']:.0f} s of "
              f"teleop = {x:.0f}x real time ({verdict} the {TARGET_X:.0f}x target); first "
              f"run, imports included: {result[f'{fmt}_first_x_realtime']:.0f}x")
    print(f"reading the log alone: {result['read_x_realtime']:.0f}x real time")
    if not args.no_video:
        video = result["simulated_episode"] = run_video(args.repeats)
        if "skipped" in video:
            print(f"simulated episode: skipped ({video['skipped']})")
        for name in ("no_video", *(f"video_{s}" for s in VIDEO_SIZES)):
            if name in video:
                row = video[name]
                print(f"simulated episode ({video['episode_duration_s']:.1f} s), {name}: "
                      f"{row['s']:.2f} s = {row['x_realtime']:.2f}x real time (first run "
                      f"{row['first_x_realtime']:.2f}x; CPU time {row['cpu_s']:.2f} s = "
                      f"{row['cpu_x_realtime']:.2f}x)")
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), result, started)



if __name__ == "__main__":
    main()

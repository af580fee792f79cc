"""Teleop latency: per-tick model update (stream / window, 1 and 2 threads), end-to-end latency
from a sample's arrival to its command, and missed ticks at 50 Hz over a real-time replay.

    .venv/bin/python benchmarks/teleop/teleop_latency.py [--quick] [--model CKPT]
        [--replay-s SECONDS]

Update times run the real loop on a simulated clock (as fast as it goes, timing each model
update with perf_counter, and its CPU time with thread_time so that preemption by other
processes on a shared machine shows as the gap between the two); the end-to-end run replays
a session in real time on the system clock with the full safety layer (collision projection
included when installed) and the MCAP log on. Prints a table and writes
benchmarks/results/teleop/teleop_latency.json.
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
import torch

from dexemg_cli.clock import SimulatedClock, SystemClock
from dexemg_cli.hands import wave22
from dexemg_cli.model import Checkpoint, ModelConfig, save_checkpoint
from dexemg_cli.model.checkpoint import build_module
from dexemg_cli.session import SessionWriter
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.export import export_checkpoint
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.runner import TeleopOptions, build_loop

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RATE_HZ = 500.0


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def write_emg_session(path: Path, duration_s: float, seed: int = 0) -> Path:
    """EMG-like noise (8 ch, 500 Hz, 20 ms chunks) with slow amplitude bursts."""
    try:  # the synthetic operator, when installed, gives realistic EMG
        from dexemg_cli.synth import SynthConfig, generate

        with SessionWriter(path) as w:
            generate(SynthConfig(duration_s=duration_s, seed=seed), w)
        return path
    except ImportError:
        pass
    rng = np.random.default_rng(seed)
    n = int(duration_s * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    env = 20 + 60 * (0.5 + 0.5 * np.sin(2 * np.pi * 0.5 * t[:, None] + rng.uniform(0, 6, 8)))
    x = (env * np.diff(rng.standard_normal((n + 1, 8)), axis=0)).astype(np.float32)
    with SessionWriter(path, metadata={"emg_sample_rate_hz": RATE_HZ, "emg_channel_count": 8,
                                       "source": "synthetic"}) as w:
        for i in range(0, n, 10):
            w.write_emg(1_750_000_000_000_000_000 + i * 2_000_000, x[i:i + 10], RATE_HZ)
    return path


def default_checkpoint(path: Path) -> Path:
    """The default-size model with seeded weights: the same compute as a trained one."""
    torch.manual_seed(0)
    cfg = ModelConfig()
    names = wave22.joint_names("right")
    lower, upper = wave22.joint_limits("right")
    rest = np.clip(np.full(22, 0.2), lower, upper)
    ckpt = Checkpoint("emg2pose", cfg, names, np.zeros(8), np.full(8, 40.0), rest,
                      module=build_module(cfg, rest), info={"note": "untrained, for timing"})
    return save_checkpoint(ckpt, path)


def update_times(model: Path, session: Path, mode: str, threads: int, ticks: int) -> dict:
    cfg = load_config(loop__mode=mode, loop__threads=threads, safety__collision_check=False)
    opts = TeleopOptions(model=model, emg=f"replay:{session}", config=cfg)
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    summary = loop.run(max_ticks=ticks + 25)
    upd = summary.update_ns[25:] / 1e6  # skip warm-up ticks
    cpu = summary.update_cpu_ns[25:] / 1e6
    return {"mode": mode, "threads": threads, "ticks": int(len(upd)),
            "update_ms_p50": float(np.median(upd)), "update_ms_p99": float(np.percentile(upd, 99)),
            "update_ms_max": float(upd.max()),
            "update_cpu_ms_p50": float(np.median(cpu)),
            "update_cpu_ms_p99": float(np.percentile(cpu, 99)),
            "tick_ms_p50": summary.tick_ms_p50, "tick_ms_p99": summary.tick_ms_p99}


def realtime_run(model: Path, session: Path, mode: str, seconds: float, tmp: Path) -> dict:
    cfg = load_config(loop__mode=mode)
    opts = TeleopOptions(model=model, emg=f"replay:{session}", config=cfg,
                         log=tmp / f"rt_{mode}.mcap", force=True)
    loop = build_loop(opts, clock=SystemClock(), output=NoneOutput())
    summary = loop.run(duration_s=seconds)
    lat = summary.latency_ns / 1e6
    upd = summary.update_ns / 1e6
    return {"mode": mode, "seconds": round(summary.duration_s, 2), "ticks": summary.ticks,
            "missed_ticks": summary.missed_ticks,
            "latency_ms_p50": float(np.median(lat)),
            "latency_ms_p99": float(np.percentile(lat, 99)),
            "latency_ms_max": float(lat.max()),
            "update_ms_p50": float(np.median(upd)),
            "update_ms_p99": float(np.percentile(upd, 99)),
            "tick_ms_p50": summary.tick_ms_p50, "tick_ms_p99": summary.tick_ms_p99,
            "collision_check": loop.safety.checks_collisions,
            "collisions_rejected": summary.counters.collisions_rejected}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "500 ticks, one thread only, a 10 s replay")
    ap.add_argument("--model", type=Path, help="checkpoint (default: sample_data model, else an "
                    "untrained default-size model)")
    ap.add_argument("--replay-s", type=float,
                    help="real-time replay length in s (default 300, quick 10)")
    args = common.parse(ap)
    ticks = 500 if args.quick else 5000
    replay_s = args.replay_s or (10.0 if args.quick else 300.0)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        model = args.model
        shipped = sorted(Path("sample_data").glob("*.pt")) if Path("sample_data").exists() else []
        if model is None and shipped:
            model = shipped[0]
        model_desc = str(model) if model else "untrained default ModelConfig (same compute)"
        if model is None:
            model = default_checkpoint(tmp / "model.pt")
        # A private copy, so the TorchScript export lands beside it and not beside the user's.
        local = tmp / "model.pt"
        if model != local:
            shutil.copyfile(model, local)
        model = local
        session = write_emg_session(tmp / "emg.mcap", max(replay_s, ticks / 50) + 2)
        log(f"session written; load average {os.getloadavg()[0]:.2f}")
        rows = []
        for mode in ("stream", "window"):
            for threads in (1,) if args.quick else (1, 2):
                # Two threads on two shared cores can stall for seconds: fewer ticks there.
                n = ticks if threads == 1 else min(ticks, 1000)
                rows.append(update_times(model, session, mode, threads, n))
                log(f"update {mode}/{threads} thread(s): p50 {rows[-1]['update_ms_p50']:.3f} ms")
        export = export_checkpoint(model, ticks=200, keep_slower=True)
        row = update_times(model, session, "window", 1, ticks)
        row["mode"] = "window+TS"
        rows.append(row)
        log(f"update window + TorchScript: p50 {row['update_ms_p50']:.3f} ms")
        export.path.unlink()  # the real-time window run below measures eager window mode
        rt = [realtime_run(model, session, "stream", replay_s, tmp)]
        log("real-time stream run done")
        if not args.quick:
            rt.append(realtime_run(model, session, "window", min(replay_s, 60.0), tmp))
    print(f"model: {model_desc}; cores: {len(os.sched_getaffinity(0))}; torch "
          f"{torch.__version__}; load average {os.getloadavg()[0]:.2f}")
    print(f"{'mode':10} {'threads':>7} {'update p50 ms':>14} {'update p99 ms':>14} "
          f"{'cpu p99 ms':>11} {'tick p99 ms':>12}")
    for r in rows:
        print(f"{r['mode']:10} {r['threads']:>7} {r['update_ms_p50']:>14.3f} "
              f"{r['update_ms_p99']:>14.3f} {r['update_cpu_ms_p99']:>11.3f} "
              f"{r['tick_ms_p99']:>12.3f}")
    print(f"\n{'real-time replay':16} {'s':>6} {'ticks':>6} {'missed':>6} "
          f"{'update p50/p99 ms':>18} {'latency p50 ms':>15} {'p99 ms':>8} {'max ms':>8} "
          f"{'collision QP':>12}")
    for r in rt:
        upd = f"{r['update_ms_p50']:.2f}/{r['update_ms_p99']:.2f}"
        print(f"{r['mode']:16} {r['seconds']:>6.0f} {r['ticks']:>6} {r['missed_ticks']:>6} "
              f"{upd:>18} {r['latency_ms_p50']:>15.2f} {r['latency_ms_p99']:>8.2f} "
              f"{r['latency_ms_max']:>8.2f} {str(r['collision_check']):>12}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), {
        "quick": args.quick, "model": model_desc, "machine": platform.processor() or
        platform.machine(), "cores": len(os.sched_getaffinity(0)), "python": sys.version.split()[0],
        "torch": torch.__version__, "update": rows, "realtime": rt,
        "load_average_1min_at_end": os.getloadavg()[0],
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }, started)



if __name__ == "__main__":
    main()

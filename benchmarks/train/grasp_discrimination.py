"""Grasp discrimination of the shipped sample models: do they hold different objects differently?

1. `dexemg eval`'s `grasp_discrimination` (docs/metrics.md §6b) of the sample EMG2Pose and
   ridge checkpoints on the benchmark preset's held-out session of user 0 (session 3, armband
   rotated as in the preset), synthesised and retargeted here;
2. the EMG loop's commanded hold postures per category against the plans
   (`sim.loop_tables.loop_discrimination`) in a small closed-loop run on the trained objects.

    .venv/bin/python benchmarks/train/grasp_discrimination.py [--duration 120] [--loop-trials 2]

Writes benchmarks/results/train/grasp_discrimination.json. Target (not tuned toward): ≥ 0.5 between
trained categories.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
MODELS = ("emg2pose-synthetic.pt", "ridge-synthetic.pt")


def _session(folder: Path, duration_s: float) -> Path:
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig, generate, session_metadata

    held = next(s for s in BENCHMARK_PRESET.sessions if s.split == "heldout_session")
    config = SynthConfig(user=held.user, session=held.session, duration_s=duration_s,
                         protocol=BENCHMARK_PRESET.protocol,
                         armband_rotation_deg=held.armband_rotation_deg)
    raw = folder / "heldout.mcap"
    with SessionWriter(raw, metadata=session_metadata(config)) as writer:
        generate(config, writer)
    labelled = folder / "heldout_retargeted.mcap"
    retarget_session(raw, labelled)
    return labelled


def _short(d: dict) -> dict:
    """The figures kept: `share` counts any decoded difference, also one in a wrong direction
    (a noisier decoder scores higher), so the mean aligned share, the part along the
    intended difference, stands beside it."""
    aligned = [v["aligned_share"] for v in d["pairs"].values()]
    return {"mean_share": d["mean_share"], "min_share": d["min_share"],
            "mean_aligned_share": sum(aligned) / len(aligned) if aligned else None,
            "pairs": {k: {kk: round(vv, 4) for kk, vv in v.items()}
                      for k, v in d["pairs"].items()},
            **({"hold_frames": d["hold_frames"]} if "hold_frames" in d else {})}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "a 30 s held-out session, no closed loop")
    parser.add_argument("--duration", type=float, default=120.0,
                        help="held-out session length (s); the preset's is 120")
    parser.add_argument("--loop-trials", type=int, default=2,
                        help="closed-loop trials per category (0: skip the loop)")
    args = common.parse(parser, {"duration": 30.0, "loop_trials": 0})

    from dexemg_cli.evaluate import runner
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.loop_tables import loop_discrimination

    t0 = time.perf_counter()
    out: dict = {"held_out_session": {"user": 0, "session": 3, "duration_s": args.duration}}
    with tempfile.TemporaryDirectory(prefix="dexemg-discrimination-") as tmp:
        path = _session(Path(tmp), args.duration)
        models = [ROOT / "sample_data" / m for m in MODELS]
        ev = runner.evaluate(models, [path], distances=False)
        out["eval"] = {m.name: {"kind": m.kind, "active_mae_rad":
                                m.metrics["active"]["mae_rad"],
                                **_short(m.metrics["grasp_discrimination"])}
                       for m in ev.results.models}
    if args.loop_trials > 0:
        config = bench.BenchConfig(trials=args.loop_trials, conditions=("trained",))
        spec = LoopBench(model=ROOT / "sample_data" / MODELS[0])
        rows = run_loop_benchmark(config, spec, ("emg-closed",))
        d = loop_discrimination(rows)["emg-closed"]["trained"]
        out["loop"] = {"model": f"sample_data/{MODELS[0]}", "control": "emg-closed",
                       "condition": "trained", "trials_per_category": args.loop_trials,
                       "successes": sum(r.result.success for r in rows), "trials": len(rows),
                       **_short(d)}
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)

    print(json.dumps({k: v for k, v in out.items()}, indent=2))


if __name__ == "__main__":
    main()

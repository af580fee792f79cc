"""Renders of EMG in the loop: a closed-loop trial as a GIF and oracle vs EMG at the grasp.

    .venv/bin/python scripts/render_emg_loop.py [--model CKPT] [--category sphere] [--trial 1]

Writes benchmarks/results/sim_emg_loop_<category>.gif (the closed-loop trial, 10 fps) and
sim_emg_loop_<category>_vs_oracle.png (left: oracle, right: EMG closed loop, both at the end
of the lift of the first attempt). Needs offscreen rendering (OSMesa or EGL).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path,
                        default=ROOT / "sample_data" / "emg2pose-synthetic.pt")
    parser.add_argument("--category", default="sphere")
    parser.add_argument("--condition", default="trained")
    parser.add_argument("--trial", type=int, default=1)
    parser.add_argument("--fps", type=float, default=10.0)
    args = parser.parse_args()

    from dexemg_cli.sim import bench
    from dexemg_cli.sim.emg_loop import LoopBench, run_loop_trial
    from dexemg_cli.sim.operator import PHASES_S
    from dexemg_cli.sim.render import FrameRenderer, write_png, write_video

    setup = bench.trial_setup(bench.BenchConfig(), args.condition, args.category, args.trial)
    grasp_s = sum(d for _, d in PHASES_S[:3])  # reach + grasp + lift: object in hand
    state: dict = {"renderer": None, "frames": [], "next_s": 0.0, "still": None}

    def capture(scene, t_s: float, video: bool) -> None:
        if state["renderer"] is None:
            state["renderer"] = FrameRenderer(scene.model, 480, 360)
        if state["still"] is None and t_s >= grasp_s:
            state["still"] = state["renderer"].render(scene.data)
        if video and t_s >= state["next_s"]:
            state["frames"].append(state["renderer"].render(scene.data))
            state["next_s"] += 1.0 / args.fps

    try:
        oracle = bench.run_trial(setup, on_tick=lambda s, t: capture(s, t + 0.01, False))
        oracle_still = state["still"]
        state["renderer"].close()
        state.update(renderer=None, still=None)
        loop = run_loop_trial(setup, LoopBench(model=args.model),
                              on_tick=lambda s, t: capture(s, t, True))
    finally:
        if state["renderer"] is not None:
            state["renderer"].close()
    RESULTS.mkdir(parents=True, exist_ok=True)
    stem = RESULTS / f"sim_emg_loop_{args.category}"
    write_video(stem.with_suffix(".gif"), state["frames"], args.fps, ".gif")
    write_png(Path(f"{stem}_vs_oracle.png"), np.concatenate([oracle_still, state["still"]], 1))
    print(f"oracle {oracle.outcome}; EMG closed loop {loop.result.outcome} in "
          f"{loop.attempts_used} attempt(s), reactions {list(loop.reactions)}")
    print(f"wrote {stem}.gif and {stem}_vs_oracle.png")


if __name__ == "__main__":
    main()

"""What an ensemble costs teleop per tick: the model update of one checkpoint against the same
checkpoint with two more beside it (`teleop --ensemble`), in one run; the ensemble both as
teleop streams it (`stacked`: one batched network, `model.stacked`) and as it did before
(`separate`: one streaming predictor per member, `model.ensemble.EnsemblePredictor`).

    nice -n 10 .venv/bin/python benchmarks/teleop/ensemble_cost.py [--quick] \
        [--models CKPT CKPT CKPT] [--one CKPT]

`--models` may name an ensemble file (`dexemg model ensemble`): its members are the ensemble;
`--one` is then the single model it is timed against (default: the first of `--models`).

The real loop on a simulated clock (as fast as it goes; stream mode, one torch thread, collision
projection off so the model is what is timed), the model update timed with perf_counter and
its CPU time with thread_time (the benchmarks/teleop/teleop_latency.py method). One model and
the two ensembles alternate over three rounds; each figure is the median of its rounds, and
each ratio compares with one model round by round (the machine's load moves all three).
Teleop's budget for the model update is 2 ms p99 of CPU per tick.

Writes benchmarks/results/teleop/ensemble_cost.json (.quick.json with --quick).
"""

from __future__ import annotations

import contextlib
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.sim.sim_ensemble import DEFAULT_MODELS  # noqa: E402  (the same three draws)
from benchmarks.teleop.teleop_latency import write_emg_session  # noqa: E402

WARMUP_TICKS = 25


def log(message: str) -> None:
    print(f"[ensemble_cost {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


@contextlib.contextmanager
def separate_members():
    """Teleop building its ensembles as one predictor per member (the path before stacking)."""
    from dexemg_cli.model.ensemble import EnsemblePredictor
    from dexemg_cli.teleop import runner

    stacked = runner.make_ensemble_predictor
    runner.make_ensemble_predictor = lambda ckpts, mode: EnsemblePredictor(
        [runner.make_predictor(c, mode) for c in ckpts])
    try:
        yield
    finally:
        runner.make_ensemble_predictor = stacked


def update_ms(models: list[Path], session: Path, ticks: int) -> dict:
    """Model-update wall and CPU ms (p50, p99) over `ticks` ticks of the loop with `models`
    (the first as --model, the rest as --ensemble)."""
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.teleop.config import load_config
    from dexemg_cli.teleop.outputs import NoneOutput
    from dexemg_cli.teleop.runner import TeleopOptions, build_loop

    cfg = load_config(loop__threads=1, safety__collision_check=False)
    opts = TeleopOptions(model=models[0], emg=f"replay:{session}", config=cfg,
                         ensemble=tuple(models[1:]))
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    summary = loop.run(max_ticks=ticks + WARMUP_TICKS)
    wall = summary.update_ns[WARMUP_TICKS:] / 1e6
    cpu = summary.update_cpu_ns[WARMUP_TICKS:] / 1e6
    return {"ticks": int(len(wall)), "wall_ms_p50": float(np.median(wall)),
            "wall_ms_p99": float(np.percentile(wall, 99)),
            "cpu_ms_p50": float(np.median(cpu)), "cpu_ms_p99": float(np.percentile(cpu, 99))}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "300 ticks per round")
    parser.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS), metavar="CKPT")
    parser.add_argument("--one", default=None, metavar="CKPT",
                        help="the single model to time against (default: the first of --models)")
    parser.add_argument("--ticks", type=int, default=1500, help="ticks per round")
    args = common.parse(parser, {"ticks": 300})
    models = [Path(m) if Path(m).is_absolute() else common.ROOT / m for m in args.models]
    single = models[:1] if args.one is None else [common.ROOT / args.one]
    missing = [str(m) for m in (*models, *single) if not m.exists()]
    if missing:
        parser.error(f"missing checkpoint {missing[0]}")
    with tempfile.TemporaryDirectory(prefix="dexemg-ensemble-cost-") as tmp:
        session = write_emg_session(Path(tmp) / "emg.mcap", args.ticks / 50 + 5)
        rounds = []
        for k in range(3):
            one = update_ms(single, session, args.ticks)
            stacked = update_ms(models, session, args.ticks)
            with separate_members():
                separate = update_ms(models, session, args.ticks)
            rounds.append({"one": one, "stacked": stacked, "separate": separate})
            log(f"round {k + 1}: one model {one['cpu_ms_p99']:.2f} ms p99 CPU, "
                f"the ensemble stacked {stacked['cpu_ms_p99']:.2f} ms, separate "
                f"{separate['cpu_ms_p99']:.2f} ms")
    keys = ("wall_ms_p50", "wall_ms_p99", "cpu_ms_p50", "cpu_ms_p99")
    rows = ("one", "stacked", "separate")
    out: dict = {"models": [str(m) for m in models], "one_model": str(single[0]),
                 "ticks_per_round": args.ticks,
                 "rounds": rounds}
    for row in rows:
        out[row] = {k: float(np.median([r[row][k] for r in rounds])) for k in keys}
    out["ratio"] = {row: {k: float(np.median([r[row][k] / r["one"][k] for r in rounds]))
                          for k in keys} for row in rows[1:]}
    log(f"median: {', '.join(f'{row} {out[row]}' for row in rows)}; ratio {out['ratio']}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()

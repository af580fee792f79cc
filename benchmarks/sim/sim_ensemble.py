"""Three trained draws of the default recipe decoding together (teleop --ensemble) against each
draw alone: the closed-loop grasp table's emg-closed row, on the held-out user and on a person
the table does not test.

    nice -n 10 .venv/bin/python benchmarks/sim/sim_ensemble.py [--quick] [--users 3:0,7:0] \
        [--models sample_data/emg2pose-synthetic.pt runs/seed1/emg2pose-synthetic.pt \
                  runs/seed2/emg2pose-synthetic.pt [runs/seed3/... runs/seed4/...]]

The draws are `scripts/make_sample_model.py --seed N` (the shipped model is seed 0; seeds 1-4
are written to runs/seedN/ by that script, not shipped). Each draw alone is read from the stored
grasp table that ran it on the same trials (`STORED`: `sim_bench.retrained_pinky{,_seed1,
_seed2}.json` and `sim_bench.draw_seed{3,4}.json` for user 3, `sim_bench.val_u7_seed{0,1,2}.json`
and `sim_bench.draw_seed{3,4}_val_u7.json` for user 7); the ensemble row runs here, through
the real teleop loop (emg-closed: the reacting operator, two retries), 10 trials per cell on
the five published categories. Reported: one-shot and with-retry successes per condition, and
Fisher's exact test of the 150 with-retry trials against each draw with a stored table.

Writes benchmarks/results/sim/sim_ensemble.json (.quick.json with --quick: 1 trial per cell).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

DEFAULT_MODELS = ("sample_data/emg2pose-synthetic.pt", "runs/seed1/emg2pose-synthetic.pt",
                  "runs/seed2/emg2pose-synthetic.pt")
# each draw's stored single-draw grasp table per user (same trials), by checkpoint
STORED = {
    "sample_data/emg2pose-synthetic.pt": {3: "sim_bench.retrained_pinky.json",
                                          7: "sim_bench.val_u7_seed0.json"},
    "runs/seed1/emg2pose-synthetic.pt": {3: "sim_bench.retrained_pinky_seed1.json",
                                         7: "sim_bench.val_u7_seed1.json"},
    "runs/seed2/emg2pose-synthetic.pt": {3: "sim_bench.retrained_pinky_seed2.json",
                                         7: "sim_bench.val_u7_seed2.json"},
    **{f"runs/seed{s}/emg2pose-synthetic.pt": {3: f"sim_bench.draw_seed{s}.json",
                                               7: f"sim_bench.draw_seed{s}_val_u7.json"}
       for s in (3, 4)},
}
CONTROL = "emg-closed"


def log(message: str) -> None:
    print(f"[sim_ensemble {time.strftime('%H:%M:%S')}] {message}", flush=True)


def counts(trials: list[dict]) -> dict:
    """One-shot and with-retry successes per condition and overall, of emg-closed trials."""
    out: dict = {}
    for t in trials:
        for key in (t["condition"], "all"):
            c = out.setdefault(key, {"trials": 0, "one_shot": 0, "with_retry": 0})
            c["trials"] += 1
            c["one_shot"] += bool(t["one_shot_success"])
            c["with_retry"] += bool(t["success"])
    return out


def stored_draw(name: str, per_cell: int) -> dict | None:
    """A stored table's emg-closed trials (those of the first `per_cell` per cell)."""
    path = common.ROOT / "benchmarks" / "results" / "sim" / name
    if not path.exists():
        return None
    trials = [t for t in json.loads(path.read_text())["loop"]["trials"]
              if t["controller"] == CONTROL and t["trial"] < per_cell]
    return counts(trials)


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "1 trial per cell")
    parser.add_argument("--models", nargs="+", default=list(DEFAULT_MODELS), metavar="CKPT")
    parser.add_argument("--users", default="3:0,7:0", help="USER:SESSION list (default 3:0,7:0)")
    parser.add_argument("--trials", type=int, default=10, help="loop trials per cell")
    args = common.parse(parser, {"trials": 1})
    models = [Path(m) if Path(m).is_absolute() else common.ROOT / m for m in args.models]
    missing = [str(m) for m in models if not m.exists()]
    if missing:
        parser.error(f"missing checkpoint {missing[0]}; make the draws with "
                     "scripts/make_sample_model.py --seed N --out runs/seedN/emg2pose-synthetic.pt")

    from dexemg_cli.sim.bench_types import BenchConfig
    from dexemg_cli.sim.emg_draw import EmgUser
    from dexemg_cli.sim.loop_control import run_loop_benchmark
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.sim.stats import fisher_p

    out: dict = {"models": [str(m) for m in models], "trials_per_cell": args.trials, "users": {}}
    for entry in args.users.split(","):
        user, session = (int(v) for v in entry.split(":"))
        spec = LoopBench(model=models[0], ensemble=tuple(models[1:]),
                         user=EmgUser(user=user, session=session))
        t0 = time.perf_counter()
        rows = run_loop_benchmark(BenchConfig(trials=args.trials), spec, (CONTROL,),
                                  progress=lambda d, n, u=user: log(f"  user {u}: {d}/{n}")
                                  if d % 25 == 0 or d == n else None)
        ensemble = counts([r.as_dict() for r in rows])
        n = ensemble["all"]["trials"]
        row = {"ensemble": ensemble, "wall_s": round(time.perf_counter() - t0, 1),
               "x_realtime": sum(r.result.sim_time_s for r in rows)
               / sum(r.result.wall_time_s for r in rows), "draws": {}}
        for model in args.models:
            name = STORED.get(str(model), {}).get(user)
            alone = None if name is None else stored_draw(name, args.trials)
            if alone is None or alone["all"]["trials"] != n:
                continue
            row["draws"][str(model)] = {
                **alone, "stored": name,
                "fisher_p_with_retry": fisher_p(ensemble["all"]["with_retry"], n,
                                                alone["all"]["with_retry"], n)}
        log(f"user {user}: ensemble {ensemble['all']}; alone "
            + ", ".join(f"{k} {v['all']['with_retry']}/{n} (p {v['fisher_p_with_retry']:.3f})"
                        for k, v in row["draws"].items()))
        out["users"][str(user)] = row
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)


if __name__ == "__main__":
    main()

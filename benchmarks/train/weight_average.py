"""Does a weight average make the recipe's draws better and less of a lottery? The default
recipe against the same recipe with `[optim] ema_epochs`, three draws each (seeds 0, 1, 2),
offline and in the closed loop.

Reads, without rerunning anything:
- the draws' own training records (kept epoch, validation MAE) and their offline accuracy on
  people and sessions none of them trained on (`benchmarks/train/sample_model.py --data
  runs/sample_model_pinky --also seed1=runs/seed1 seed2=runs/seed2 ema5_s0=runs/ema5_seed0
  ema5_s1=runs/ema5_seed1 ema5_s2=runs/ema5_seed2 --variant ema5`);
- each draw's closed-loop grasp table, emg-closed with retry, 10 trials per cell on the five
  published categories, for the held-out user 3 and for user 7 (a person no table tests):
  the default draws' stored tables (`sim_bench.retrained_pinky{,_seed1,_seed2}.json`,
  `sim_bench.val_u7_seed{0,1,2}.json`) and the averaged draws' (`sim_bench.py --only grasp
  --loop-trials 10 --trials 4 --jobs 1 --no-glove --loop-controls emg-closed --model
  runs/ema5_seedN/emg2pose-synthetic.pt [--emg-user 7:0] --variant ema5_seedN` /
  `ema5_val_u7_seedN`).

Reported per draw and per recipe: successes (one-shot and with retry) per condition, the
spread between draws (min–max of the 150-trial totals), and Fisher's exact test of each
recipe's pooled trials against the other's, per person and over both.

    .venv/bin/python benchmarks/train/weight_average.py [--tag ema5]

Writes benchmarks/results/train/weight_average.json (and .md).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

SIM = common.RESULTS / "sim"
TRAIN = common.RESULTS / "train"
CONTROL = "emg-closed"
CONDITIONS = ("trained", "unseen", "novel")
SEEDS = (0, 1, 2)
# the default recipe's stored tables per person, by seed; and its checkpoints
DEFAULT_TABLES = {3: ("sim_bench.retrained_pinky.json", "sim_bench.retrained_pinky_seed1.json",
                      "sim_bench.retrained_pinky_seed2.json"),
                  7: ("sim_bench.val_u7_seed0.json", "sim_bench.val_u7_seed1.json",
                      "sim_bench.val_u7_seed2.json")}
DEFAULT_TAGS = ("default", "seed1", "seed2")  # sample_model.py's tags of the default draws


def averaged_tables(tag: str) -> dict[int, tuple[str, ...]]:
    return {3: tuple(f"sim_bench.{tag}_seed{s}.json" for s in SEEDS),
            7: tuple(f"sim_bench.{tag}_val_u7_seed{s}.json" for s in SEEDS)}


def loop_counts(name: str) -> dict | None:
    """emg-closed one-shot and with-retry successes per condition (and all) of a stored table's
    first 10 trials per cell."""
    path = SIM / name
    if not path.is_file():
        return None
    trials = [t for t in json.loads(path.read_text())["loop"]["trials"]
              if t["controller"] == CONTROL and t["trial"] < 10]
    out = {key: {"trials": 0, "one_shot": 0, "with_retry": 0} for key in (*CONDITIONS, "all")}
    for t in trials:
        cond = t["condition"]
        for key in (cond, "all"):
            out[key]["trials"] += 1
            out[key]["one_shot"] += bool(t["one_shot_success"])
            out[key]["with_retry"] += bool(t["success"])
    return out


def recipe_summary(draws: list[dict | None]) -> dict | None:
    """Pooled successes, the mean and the spread of the draws' with-retry totals."""
    if any(d is None for d in draws):
        return None
    totals = [d["all"]["with_retry"] for d in draws]
    return {"with_retry_by_draw": totals, "mean": sum(totals) / len(totals),
            "spread": max(totals) - min(totals),
            "pooled": sum(totals), "pooled_trials": sum(d["all"]["trials"] for d in draws),
            "one_shot_pooled": sum(d["all"]["one_shot"] for d in draws)}


def compare(a: dict | None, b: dict | None) -> dict | None:
    from dexemg_cli.sim.stats import fisher_p

    if a is None or b is None:
        return None
    p = fisher_p(a["pooled"], a["pooled_trials"], b["pooled"], b["pooled_trials"])
    return {"default": a["pooled"], "averaged": b["pooled"], "trials": a["pooled_trials"],
            "fisher_p": p}


def offline(tag: str) -> dict | None:
    path = TRAIN / f"sample_model.{tag}.json"
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    tags = {"default": DEFAULT_TAGS, "averaged": tuple(f"{tag}_s{s}" for s in SEEDS)}
    out: dict = {}
    for recipe, names in tags.items():
        rows = []
        for seed, name in zip(SEEDS, names, strict=True):
            model = doc["models"][name]
            rows.append({"seed": seed, "epoch": model["epoch"],
                         "val_mae_rad": model["val_mae_rad"],
                         **{split: doc["splits"][split][f"{name}_emg2pose"]["active"]
                            for split in ("heldout_user", "heldout_session", "fresh_user")}})
        out[recipe] = rows
    return out


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the same (it only reads stored results)")
    ap.add_argument("--tag", default="ema5", help="the averaged draws' results tag (ema5)")
    args = common.parse(ap)
    tables = {"default": DEFAULT_TABLES, "averaged": averaged_tables(args.tag)}
    doc: dict = {"benchmark": "weight_average", "tag": args.tag, "control": CONTROL,
                 "offline": offline(args.tag), "loop": {}, "compare": {}}
    for user in (3, 7):
        per = {recipe: [loop_counts(n) for n in names[user]] for recipe, names in tables.items()}
        summary = {recipe: recipe_summary(draws) for recipe, draws in per.items()}
        doc["loop"][str(user)] = {"draws": per, "summary": summary}
        doc["compare"][str(user)] = compare(summary["default"], summary["averaged"])
    both = {}
    for recipe in tables:
        parts = [doc["loop"][u]["summary"][recipe] for u in ("3", "7")]
        both[recipe] = None if None in parts else {
            "pooled": sum(p["pooled"] for p in parts),
            "pooled_trials": sum(p["pooled_trials"] for p in parts)}
    doc["compare"]["both"] = compare(both["default"], both["averaged"])
    out = common.results_path(__file__)
    common.write_results(out, doc, started)
    md = render(doc)
    common.write_text(out.with_suffix(".md"), md)
    print(md)


def render(doc: dict) -> str:
    lines = ["| person | recipe | draw 0 / 1 / 2: with retry of 150 (trained / unseen / novel) "
             "| mean | spread |", "|---|---|---|---:|---:|"]
    for user, block in doc["loop"].items():
        for recipe, draws in block["draws"].items():
            cells = []
            for d in draws:
                cells.append("–" if d is None else f"{d['all']['with_retry']} ("
                             + " / ".join(str(d[c]["with_retry"]) for c in CONDITIONS) + ")")
            s = block["summary"][recipe]
            mean, spread = ("–", "–") if s is None else (f"{s['mean']:.1f}", str(s["spread"]))
            lines.append(f"| user {user} | {recipe} | {' · '.join(cells)} | {mean} | {spread} |")
    lines += ["", "| person | default, pooled | averaged, pooled | of | Fisher p |",
              "|---|---:|---:|---:|---:|"]
    for user, c in doc["compare"].items():
        if c is not None:
            lines.append(f"| {user} | {c['default']} | {c['averaged']} | {c['trials']} | "
                         f"{c['fisher_p']:.3g} |")
    if doc["offline"]:
        lines += ["", "| recipe | seed | kept epoch | val MAE | held-out user | held-out session "
                  "| fresh users |", "|---|---:|---:|---:|---:|---:|---:|"]
        for recipe, rows in doc["offline"].items():
            for r in rows:
                lines.append(f"| {recipe} | {r['seed']} | {r['epoch']} | {r['val_mae_rad']:.3f} "
                             f"| {r['heldout_user']:.3f} | {r['heldout_session']:.3f} | "
                             f"{r['fresh_user']:.3f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

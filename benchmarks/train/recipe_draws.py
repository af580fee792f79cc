"""A change of the training recipe measured on three draws of each recipe, offline and in the
closed loop: does it grasp better, and are its draws less of a lottery?

One trained network is one draw of its recipe; draws of the default recipe (seeds 0, 1, 2)
differ in the closed-loop grasp table by up to 25 of 150 trials, so a recipe is compared here
on three draws of each, on two people none of them trained on. The recipes:
- `default`: the shipped sample model's (`scripts/make_sample_model.py --data
  runs/bench_pinky --seed N`; seed 0 is the shipped model, seeds 1 and 2 in runs/seedN);
- `ema5`: the same with a 5-epoch weight average (`--ema-epochs 5`, runs/ema5_seedN);
- `users6`: the same recipe on twice the people, the preset's training users 0-2 and users
  4-6 (sessions 0-2 of 120 s each, the preset's protocol; `runs/users6/manifest.json`,
  runs/users6_seedN);
- `truth0`: the same with every training window's decoder starting from the rest pose
  (`--truth-start-prob 0`, runs/truth0_seedN; the default starts 30 % of them from the true
  pose, which streaming from rest never does).

Reads, without rerunning anything:
- each draw's training record (kept epoch, validation MAE) and offline accuracy on people and
  sessions none of them trained on (`benchmarks/train/sample_model.py --data
  runs/sample_model_pinky --also seed1=runs/seed1 seed2=runs/seed2 TAG_s0=runs/TAG_seed0
  TAG_s1=runs/TAG_seed1 TAG_s2=runs/TAG_seed2 --variant TAG`);
- each draw's closed-loop grasp table, emg-closed with retry, 10 trials per cell on the five
  published categories, for the held-out user 3 and for user 7: the default draws' stored
  tables (`sim_bench.retrained_pinky{,_seed1,_seed2}.json`, `sim_bench.val_u7_seed{0,1,2}.json`)
  and the others' (`sim_bench.py --only grasp --loop-trials 10 --trials 4 --jobs 1 --no-glove
  --loop-controls emg-closed --model runs/TAG_seedN/emg2pose-synthetic.pt [--emg-user 7:0]
  --variant TAG_seedN` / `TAG_val_u7_seedN`).

Reported per draw and per recipe: successes (with retry) per condition, the mean and spread
(max − min) of the draws' 150-trial totals, and Fisher's exact test of each recipe's pooled
trials against the default's, per person and over both.

    .venv/bin/python benchmarks/train/recipe_draws.py [--recipes ema5 users6 truth0]

Writes benchmarks/results/train/recipe_draws.json (and .md).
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
USERS = (3, 7)
RECIPES = ("ema5", "users6", "truth0")
# the default recipe's stored tables per person, by seed, and its sample_model.py tags
DEFAULT_TABLES = {3: ("sim_bench.retrained_pinky.json", "sim_bench.retrained_pinky_seed1.json",
                      "sim_bench.retrained_pinky_seed2.json"),
                  7: ("sim_bench.val_u7_seed0.json", "sim_bench.val_u7_seed1.json",
                      "sim_bench.val_u7_seed2.json")}
DEFAULT_TAGS = ("default", "seed1", "seed2")


def tables_of(recipe: str) -> dict[int, tuple[str, ...]]:
    if recipe == "default":
        return DEFAULT_TABLES
    return {3: tuple(f"sim_bench.{recipe}_seed{s}.json" for s in SEEDS),
            7: tuple(f"sim_bench.{recipe}_val_u7_seed{s}.json" for s in SEEDS)}


def loop_counts(name: str) -> dict | None:
    """emg-closed one-shot and with-retry successes per condition (and all) of a stored table's
    first 10 trials per cell; None when the table is not there."""
    path = SIM / name
    if not path.is_file():
        return None
    trials = [t for t in json.loads(path.read_text())["loop"]["trials"]
              if t["controller"] == CONTROL and t["trial"] < 10]
    out = {key: {"trials": 0, "one_shot": 0, "with_retry": 0} for key in (*CONDITIONS, "all")}
    for t in trials:
        for key in (t["condition"], "all"):
            out[key]["trials"] += 1
            out[key]["one_shot"] += bool(t["one_shot_success"])
            out[key]["with_retry"] += bool(t["success"])
    return out


def summary(draws: list[dict | None]) -> dict | None:
    """Pooled successes, the mean and the spread of the draws' with-retry totals."""
    if not draws or any(d is None for d in draws):
        return None
    totals = [d["all"]["with_retry"] for d in draws if d is not None]
    return {"with_retry_by_draw": totals, "mean": sum(totals) / len(totals),
            "spread": max(totals) - min(totals), "pooled": sum(totals),
            "pooled_trials": sum(d["all"]["trials"] for d in draws if d is not None)}


def compare(base: dict | None, other: dict | None) -> dict | None:
    from dexemg_cli.sim.stats import fisher_p

    if base is None or other is None:
        return None
    return {"default": base["pooled"], "recipe": other["pooled"],
            "trials": base["pooled_trials"],
            "fisher_p": fisher_p(other["pooled"], other["pooled_trials"], base["pooled"],
                                 base["pooled_trials"])}


def offline(recipe: str) -> dict | None:
    """Per recipe (the default and `recipe`) and seed: kept epoch, validation MAE and the
    active-frame MAE per test split, from `sample_model.<recipe>.json`."""
    path = TRAIN / f"sample_model.{recipe}.json"
    if not path.is_file():
        return None
    doc = json.loads(path.read_text())
    out: dict = {}
    for name, tags in (("default", DEFAULT_TAGS), (recipe, tuple(f"{recipe}_s{s}" for s in SEEDS))):
        out[name] = [{"seed": seed, "epoch": doc["models"][tag]["epoch"],
                      "val_mae_rad": doc["models"][tag]["val_mae_rad"],
                      **{split: doc["splits"][split][f"{tag}_emg2pose"]["active"]
                         for split in ("heldout_user", "heldout_session", "fresh_user")}}
                     for seed, tag in zip(SEEDS, tags, strict=True)]
    return out


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the same (it only reads stored results)")
    ap.add_argument("--recipes", nargs="+", default=list(RECIPES), choices=RECIPES)
    args = common.parse(ap)
    recipes = ("default", *args.recipes)
    doc: dict = {"benchmark": "recipe_draws", "control": CONTROL, "recipes": list(recipes),
                 "loop": {}, "compare": {}, "offline": {r: offline(r) for r in args.recipes}}
    for user in USERS:
        draws = {r: [loop_counts(n) for n in tables_of(r)[user]] for r in recipes}
        doc["loop"][str(user)] = {"draws": draws, "summary": {r: summary(d)
                                                               for r, d in draws.items()}}
    for recipe in ("default", *args.recipes):  # both people pooled, per recipe
        parts = [doc["loop"][str(u)]["summary"][recipe] for u in USERS]
        doc["loop"].setdefault("both", {"summary": {}})["summary"][recipe] = None \
            if None in parts else {"pooled": sum(p["pooled"] for p in parts),
                                   "pooled_trials": sum(p["pooled_trials"] for p in parts)}
    for recipe in args.recipes:
        doc["compare"][recipe] = {who: compare(block["summary"]["default"],
                                               block["summary"][recipe])
                                  for who, block in doc["loop"].items()}
    common.write_report(__file__, doc, started, render(doc))


def render(doc: dict) -> str:
    lines = ["| person | recipe | draws 0 · 1 · 2: with retry of 150 (trained / unseen / novel) "
             "| mean | spread |", "|---|---|---|---:|---:|"]
    for user, block in doc["loop"].items():
        for recipe, draws in block.get("draws", {}).items():
            cells = ["–" if d is None else f"{d['all']['with_retry']} ("
                     + " / ".join(str(d[c]["with_retry"]) for c in CONDITIONS) + ")"
                     for d in draws]
            s = block["summary"][recipe]
            mean, spread = ("–", "–") if s is None else (f"{s['mean']:.1f}", str(s["spread"]))
            lines.append(f"| user {user} | {recipe} | {' · '.join(cells)} | {mean} | {spread} |")
    lines += ["", "| recipe | person | default, pooled | recipe, pooled | of | Fisher p |",
              "|---|---|---:|---:|---:|---:|"]
    for recipe, per in doc["compare"].items():
        for who, c in per.items():
            if c is not None:
                lines.append(f"| {recipe} | {who} | {c['default']} | {c['recipe']} | "
                             f"{c['trials']} | {c['fisher_p']:.3g} |")
    for table in doc["offline"].values():
        if not table:
            continue
        lines += ["", "| recipe | seed | kept epoch | val MAE | held-out user | held-out "
                  "session | fresh users |", "|---|---:|---:|---:|---:|---:|---:|"]
        for name, rows in table.items():
            for r in rows:
                lines.append(f"| {name} | {r['seed']} | {r['epoch']} | {r['val_mae_rad']:.3f} | "
                             f"{r['heldout_user']:.3f} | {r['heldout_session']:.3f} | "
                             f"{r['fresh_user']:.3f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()

"""Two stored loop runs compared trial by trial: what an operator or teleop change did.

A change that leaves everything before some point of a trial as it was (a reaction at the
set-down, the wait for the hand to let go) makes each trial its own control. This reads two
results files of the same trials, without rerunning any, pairs the loop trials by row and trial
identity, and reports per row: successes with retry per condition (and one-shot), the trials
only one run placed with the exact sign test over them, the outcome transitions
(`misplaced → success`, ...), every object whose count moved, and, where the files carry them,
crushes.

Files it reads (benchmarks/results/sim/, by name): `sim_bench*.json` (the grasp table's loop
rows), `sim_glove*.json` (the glove row), `sim_force_objects*.json` (the fragile and heavy
rows), `sim_packaging_loop*.json` / `sim_wiping_loop*.json` (the long-horizon rows).

    .venv/bin/python benchmarks/sim/sim_paired.py \
        --pair grasp=sim_bench.shipped_ensemble_wait.json:sim_bench.shipped_ensemble_aim.json \
        --variant aim_set_down

Writes benchmarks/results/sim/sim_paired[.VARIANT].json and .md.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

RESULTS = common.RESULTS / "sim"


def loop_trials(doc: dict) -> list[dict]:
    """The loop trials of any of the loop results layouts (see the module docstring)."""
    if isinstance(doc.get("loop"), dict) and "trials" in doc["loop"]:
        return doc["loop"]["trials"]  # sim_bench
    if isinstance(doc.get("wave22"), dict):
        return doc["wave22"]["loop_trials"]  # sim_glove
    if isinstance(doc.get("rows"), dict) and "loop_trials" in doc["rows"]:
        return doc["rows"]["loop_trials"]  # sim_force_objects
    if isinstance(doc.get("trials"), list):
        return doc["trials"]  # the long-horizon loop files
    raise SystemExit("no loop trials in this results file")


def trial_key(t: dict) -> tuple:
    """Row and trial identity: the same placement, EMG draw and object in both runs."""
    if "task" in t:
        return (t["controller"], t["task"], t["trial"])
    return (t["controller"], t["condition"], t["category"], t["trial"])


def _placed(t: dict) -> bool:
    return bool(t["success"] if "success" in t else t["with_retry"])


def _one_shot(t: dict) -> bool:
    if "one_shot_success" in t:
        return bool(t["one_shot_success"])
    return bool(t.get("one_shot", _placed(t)))


def _outcome(t: dict) -> str:
    if "outcome" in t:
        return str(t["outcome"])
    return "success" if _placed(t) else "failed"


def _group(t: dict) -> str:
    return str(t.get("condition", t.get("task", "")))


def compare(before: list[dict], after: list[dict]) -> dict:
    """Per row (controller) present in both: the paired comparison (module docstring)."""
    from dexemg_cli.sim.stats import sign_test_p

    b = {trial_key(t): t for t in before}
    pairs = [(b[trial_key(t)], t) for t in after if trial_key(t) in b]
    rows: dict[str, dict] = {}
    for ctl in dict.fromkeys(t["controller"] for _, t in pairs):
        mine = [(x, y) for x, y in pairs if x["controller"] == ctl]
        groups = list(dict.fromkeys(_group(x) for x, _ in mine))
        gained = [(x, y) for x, y in mine if _placed(y) and not _placed(x)]
        lost = [(x, y) for x, y in mine if _placed(x) and not _placed(y)]
        objects: Counter[str] = Counter()
        for x, y in mine:
            objects[str(x.get("object_name", _group(x)))] += int(_placed(y)) - int(_placed(x))
        row = {
            "trials": len(mine),
            "before": {g: sum(_placed(x) for x, _ in mine if _group(x) == g) for g in groups},
            "after": {g: sum(_placed(y) for _, y in mine if _group(y) == g) for g in groups},
            "before_one_shot": sum(_one_shot(x) for x, _ in mine),
            "after_one_shot": sum(_one_shot(y) for _, y in mine),
            "gained": len(gained), "lost": len(lost),
            "sign_test_p": sign_test_p(len(gained), len(lost)),
            "transitions": dict(Counter(f"{_outcome(x)} → {_outcome(y)}" for x, y in mine
                                        if _outcome(x) != _outcome(y)).most_common()),
            "objects_moved": {k: v for k, v in sorted(objects.items()) if v},
        }
        if any(x.get("category") == "fragile" for x, _ in mine):
            row["crushed_before"] = sum(bool(x.get("crushed")) for x, _ in mine)
            row["crushed_after"] = sum(bool(y.get("crushed")) for _, y in mine)
        rows[ctl] = row
    return rows


def markdown(doc: dict) -> str:
    lines = ["# Loop runs compared trial by trial", ""]
    for name, part in doc["pairs"].items():
        lines += [f"## {name}: `{part['before_file']}` → `{part['after_file']}`", "",
                  "| row | before (with retry) | after | one-shot | placed only after / only "
                  "before (sign test p) | outcome changes | objects moved |",
                  "|---|---|---|---|---|---|---|"]
        for ctl, r in part["rows"].items():
            before = " / ".join(str(v) for v in r["before"].values())
            after = " / ".join(str(v) for v in r["after"].values())
            moves = ", ".join(f"{k} {v:+d}" for k, v in r["objects_moved"].items()) or "–"
            changes = ", ".join(f"{k} {v}" for k, v in r["transitions"].items()) or "–"
            crush = (f"; crushed {r['crushed_before']} → {r['crushed_after']}"
                     if "crushed_before" in r else "")
            lines.append(
                f"| {ctl} | {before} = {sum(r['before'].values())} | {after} = "
                f"{sum(r['after'].values())} | {r['before_one_shot']} → {r['after_one_shot']} | "
                f"{r['gained']} / {r['lost']} ({r['sign_test_p']:.2g}) | {changes}{crush} | "
                f"{moves} |")
        lines.append("")
    return "\n".join(lines)


def _parse_pair(text: str) -> tuple[str, str, str]:
    name, eq, files = text.partition("=")
    before, colon, after = files.partition(":")
    if not (eq and colon and name and before and after):
        raise SystemExit(f"--pair {text!r}: expected NAME=BEFORE.json:AFTER.json")
    return name, before, after


def _read(name: str) -> dict:
    path = RESULTS / name
    if not path.is_file():
        raise SystemExit(f"{path}: no such results file (run its benchmark first)")
    return json.loads(path.read_text())


def main() -> None:
    run = common.start()
    parser = common.parser(__doc__, "the same (it reads stored results: seconds)")
    parser.add_argument("--pair", action="append", required=True,
                        help="NAME=BEFORE.json:AFTER.json, file names in results/sim/ "
                             "(repeat for several)")
    args = common.parse(parser)
    pairs = {}
    for text in args.pair:
        name, before, after = _parse_pair(text)
        pairs[name] = {"before_file": before, "after_file": after,
                       "rows": compare(loop_trials(_read(before)), loop_trials(_read(after)))}
    doc = {"pairs": pairs}
    doc["markdown"] = markdown(doc)
    print(doc["markdown"])
    out = common.results_path(__file__, variant=common.default_variant(args))
    common.write_results(out, doc, run)
    common.write_text(out.with_suffix(".md"), doc["markdown"] + "\n")


if __name__ == "__main__":
    main()

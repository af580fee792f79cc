"""Does the recording protocol cover the benchmark's trained objects, and only those?

For every benchmark object the simulator's operator intends one closed human posture
(`sim.protocol_grasps.object_intent`, the posture a benchmark trial's EMG is generated from).
This measures how far that posture lies from the nearest grasp the synthetic operator holds in
the training sessions of the benchmark preset (users 0–2, sessions 0–2, 120 s each: the hold
posture at the middle of every grasp trial's transport phase), for the preset's protocol
before the `objects` block (grasp, rotate, free) and with it. Distances are the mean absolute
joint-angle difference over the 20 human joints (rad). The operator's own trial-to-trial spread
is the same distance between two trials of one object by one user (`objects` block, same
sessions). Novel scenes grasp the trained objects (at random placements among clutter), so
their intents are the trained ones; unseen objects must stay far.

    .venv/bin/python benchmarks/record/protocol_coverage.py
    .venv/bin/python benchmarks/record/protocol_coverage.py --quick   # the same run, quick variant

Writes benchmarks/results/record/protocol_coverage.json (protocol_coverage.quick.json with
--quick; seconds: motion programs only, no EMG).
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

BEFORE = ("grasp", "rotate", "free")


def hold_postures(protocol: tuple[str, ...], split: str = "train"
                  ) -> list[tuple[int, str, np.ndarray]]:
    """(user, benchmark object or "", posture (20,)) of every grasp trial's hold in the
    preset's sessions of `split`, recorded with `protocol`."""
    from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig
    from dexemg_cli.synth.engine import SynthEngine

    out = []
    for s in BENCHMARK_PRESET.sessions:
        if s.split != split:
            continue
        cfg = SynthConfig(user=s.user, session=s.session, duration_s=BENCHMARK_PRESET.duration_s,
                          protocol=protocol, armband_rotation_deg=s.armband_rotation_deg)
        motion = SynthEngine(cfg).motion
        motion.extend_until(cfg.duration_s)
        for seg in motion.segments:
            if seg.label == "grasp" and seg.phase == "transport" and seg.end_s <= cfg.duration_s:
                q = motion.evaluate(np.array([0.5 * (seg.start_s + seg.end_s)]))["q"][0]
                out.append((s.user, seg.benchmark_object, q))
    return out


def distance_rad(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute joint-angle difference (rad) over the 20 human joints."""
    return float(np.mean(np.abs(np.asarray(a) - np.asarray(b))))


def nearest(intent: np.ndarray, holds: list[tuple[int, str, np.ndarray]]) -> dict:
    d = [distance_rad(intent, q) for _, _, q in holds]
    k = int(np.argmin(d))
    return {"distance_rad": round(d[k], 4), "nearest_user": holds[k][0],
            "nearest_object": holds[k][1] or "(category grasp)"}


def spread(holds: list[tuple[int, str, np.ndarray]]) -> dict[str, float]:
    """Per trained object: mean distance between two of its trials by the same user."""
    out = {}
    for name in sorted({o for _, o, _ in holds if o}):
        pairs = [distance_rad(a[2], b[2]) for a, b in itertools.combinations(
            [h for h in holds if h[1] == name], 2) if a[0] == b[0]]
        out[name] = round(float(np.mean(pairs)), 4)
    return out


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the same run (motion programs only, it takes seconds)")
    args = common.parse(ap)
    from dexemg_cli.sim.objects import OBJECTS
    from dexemg_cli.sim.protocol_grasps import object_intent
    from dexemg_cli.synth import BENCHMARK_PRESET

    t0 = time.perf_counter()
    intents = {o.name: (o.object_set, object_intent(o)[1]) for o in OBJECTS}
    before = hold_postures(BEFORE)
    after = hold_postures(BENCHMARK_PRESET.protocol)
    rows = {}
    for name, (object_set, q) in intents.items():
        rows[name] = {"object_set": object_set, "before": nearest(q, before),
                      "after": nearest(q, after)}

    def summary(object_set: str, which: str) -> dict[str, float]:
        d = [r[which]["distance_rad"] for r in rows.values() if r["object_set"] == object_set]
        return {"min": min(d), "mean": round(float(np.mean(d)), 4), "max": max(d)}

    out = {
        "what": ("distance (mean |Δq| over 20 human joints, rad) from each benchmark object's "
                 "operator intent to the nearest grasp hold of the benchmark preset's training "
                 "sessions (users 0-2, sessions 0-2, 120 s)"),
        "protocol_before": list(BEFORE),
        "protocol_after": list(BENCHMARK_PRESET.protocol),
        "holds": {"before": len(before), "after": len(after),
                  "after_benchmark_objects": sum(1 for _, o, _ in after if o)},
        "summary": {f"{s}_{w}": summary(s, w) for s in ("trained", "unseen")
                    for w in ("before", "after")},
        "novel": "novel scenes grasp the trained objects: their intents are the trained rows",
        "trial_to_trial_spread_rad": spread(after),
        "objects": rows,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)
    print(json.dumps(out["summary"], indent=2))
    print(json.dumps(out["trial_to_trial_spread_rad"], indent=2))


if __name__ == "__main__":
    main()

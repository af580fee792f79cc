"""Why grasp discrimination differs between worlds: the EMG, the labels, the protocol, the model.

Grasp discrimination (docs/metrics.md §6b) is the decoded hold-posture distance between two
object categories as a share of their planned distance. This traces it stage by stage, on
physiology v1 and v2 (the same people, donnings and motion programs; only the EMG differs):

1. labels: the retargeted hold postures per category on the preset's held-out sessions
   (session 3 of users 0-2, 120 s): the distance between categories, and how far single
   trials spread around their category (a decoder that gets every trial right still averages
   that spread);
2. EMG: a standard LDA on Hudgins time-domain features of 200 ms hold windows
   (`synth.realism`), classes = object categories and, for reference, grasp types: within the
   training sessions (trial-wise folds) and across sessions (train on the user's sessions 0-2,
   test on session 3), and the relative distance of the categories' mean MAV patterns;
3. protocol: the hold trials per category in the sample models' training sessions, for the
   protocol the old models were trained on (grasp, rotate, free) and the preset's (with the
   `objects` block);
4. model: the old (v1-trained) and the shipped (v2-trained) sample EMG2Pose and ridge, each
   on the v1 and the v2 held-out sessions: the discrimination pooled over the three users and
   per session, with the active-frame MAE, and over the `grasp`-block and the `objects`-block
   trials apart (each category one posture family). `--also NAME=CKPT` adds checkpoints, e.g.
   the accuracy benchmark's networks trained on the same world.

    .venv/bin/python benchmarks/train/grasp_trace.py            # users 0-2, 120 s
    .venv/bin/python benchmarks/train/grasp_trace.py --quick    # user 0 only, 60 s
    .venv/bin/python benchmarks/train/grasp_trace.py \
        --also "acc emg2pose=runs/accuracy/run_emg2pose/best.pt"

Writes benchmarks/results/train/grasp_trace.json.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
# the sample models before they were retrained on physiology v2 (the commit that replaced them)
OLD_MODELS_COMMIT = "23252a7334c46b4232654ba02e0b220c340c1972"
MODELS = ("emg2pose-synthetic.pt", "ridge-synthetic.pt")
OLD_PROTOCOL = ("grasp", "rotate", "free")
PHYSIOLOGIES = ("v1", "v2")


def _config(user: int, session: int, physiology: str, duration_s: float,
            protocol: tuple[str, ...] | None = None):
    from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig

    entry = next(s for s in BENCHMARK_PRESET.sessions if (s.user, s.session) == (user, session))
    return SynthConfig(user=user, session=session, duration_s=duration_s,
                       protocol=protocol or BENCHMARK_PRESET.protocol,
                       armband_rotation_deg=entry.armband_rotation_deg, physiology=physiology)


def _held_out(folder: Path, users: tuple[int, ...], duration_s: float) -> dict[str, list[str]]:
    """Held-out session 3 of each user in both physiologies, synthesised and retargeted."""
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import generate, session_metadata

    entries = []
    for phys in PHYSIOLOGIES:
        for user in users:
            cfg = _config(user, 3, phys, duration_s)
            path = folder / f"{phys}_u{user}_s3.mcap"
            with SessionWriter(path, metadata=session_metadata(cfg), force=True) as w:
                generate(cfg, w)
            entries.append({"path": str(path), "phys": phys})
    common.label_sessions(entries, folder, workers=2)
    return {p: [e["labelled"] for e in entries if e["phys"] == p] for p in PHYSIOLOGIES}


def _objects_trials(users: tuple[int, ...], phys: str, duration_s: float) -> list[set[int]]:
    """Per held-out session, the trial numbers of its `objects`-block grasps."""
    return [{seg.trial for seg in _program_trials(u, 3, phys, duration_s) if seg.benchmark_object}
            for u in users]


def _old_models(folder: Path) -> list[Path]:
    """The sample models as they were before the v2 retraining (from git history)."""
    out = []
    for name in MODELS:
        blob = subprocess.run(["git", "show", f"{OLD_MODELS_COMMIT}^:sample_data/{name}"],
                              cwd=ROOT, capture_output=True, check=True).stdout
        path = folder / f"old-{name}"
        path.write_bytes(blob)
        out.append(path)
    return out


# ----------------------------------------------------------------------------- 1. labels
def _hold_trials(frames, values: np.ndarray, objects_trials: list[set[int]]
                 ) -> dict[str, list[tuple[bool, np.ndarray]]]:
    """Per category, (from the `objects` block?, mean of `values` (n, J) over the trial's
    hold frames) for each grasp trial; `objects_trials` per session: its objects-block trials."""
    from dexemg_cli.evaluate import metrics as M

    out: dict[str, list[tuple[bool, np.ndarray]]] = {}
    ok = frames.valid & np.isfinite(values).all(1)
    for k, segs in enumerate(frames.segments):
        in_session = frames.session == k
        by_trial: dict[tuple[str, int], np.ndarray] = {}
        for s in segs:
            if s.label != "grasp" or not s.object_category or s.phase not in M.HOLD_PHASES:
                continue
            mask = by_trial.setdefault((s.object_category, s.trial), np.zeros(len(ok), bool))
            mask |= in_session & (frames.t_ns >= s.start_ns) & (frames.t_ns < s.end_ns)
        for (cat, trial), mask in sorted(by_trial.items()):
            if (mask & ok).any():
                out.setdefault(cat, []).append((trial in objects_trials[k],
                                                values[mask & ok].mean(axis=0)))
    return out


def _distances(means: dict[str, np.ndarray]) -> dict[str, float]:
    cats = sorted(means)
    return {f"{a}/{b}": round(float(np.linalg.norm(means[a] - means[b])), 4)
            for i, a in enumerate(cats) for b in cats[i + 1:]}


def label_stage(frames, objects_trials: list[set[int]]) -> dict:
    """Category distances of the hold targets, the trials' spread around them, and how far a
    category's `grasp`-block holds lie from its `objects`-block holds (the simulator's
    operator's intent for the trained object)."""
    trials = _hold_trials(frames, frames.label_rad, objects_trials)
    means = {c: np.mean([x for _, x in v], axis=0) for c, v in trials.items()}
    pairs = _distances(means)
    spread = {c: round(float(np.mean([np.linalg.norm(x - means[c]) for _, x in trials[c]])), 4)
              for c in sorted(means)}
    blocks = {}
    for c, v in sorted(trials.items()):
        g = [x for o, x in v if not o]
        o = [x for o, x in v if o]
        if g and o:
            blocks[c] = round(float(np.linalg.norm(np.mean(g, axis=0) - np.mean(o, axis=0))), 4)
    grasp_block = {c: np.mean([x for o, x in v if not o], axis=0)
                   for c, v in trials.items() if any(not o for o, _ in v)}
    gpairs = _distances(grasp_block)
    return {"trials": {c: len(trials[c]) for c in sorted(trials)},
            "objects_block_trials": {c: sum(o for o, _ in trials[c]) for c in sorted(trials)},
            "target_distance_rad": pairs,
            "mean_target_distance_rad": round(float(np.mean(list(pairs.values()))), 4),
            "grasp_block_target_distance_rad": gpairs,
            "mean_grasp_block_target_distance_rad": round(float(np.mean(list(
                gpairs.values()))), 4),
            "trial_spread_rad": spread,
            "mean_trial_spread_rad": round(float(np.mean(list(spread.values()))), 4),
            "grasp_vs_objects_block_rad": blocks}


# ----------------------------------------------------------------------------- 2. EMG
def _windows(user: int, sessions: tuple[int, ...], phys: str, duration_s: float):
    from dexemg_cli.synth.realism import HoldWindows, hold_windows

    parts = [hold_windows(_config(user, s, phys, duration_s)) for s in sessions]
    trial = np.concatenate([p.trial + 1000 * k for k, p in enumerate(parts)])  # unique
    return HoldWindows(np.concatenate([p.features for p in parts]),
                       np.concatenate([p.grasp for p in parts]),
                       np.concatenate([p.category for p in parts]), trial)


def _lda_within(w, labels: np.ndarray, folds: int = 4) -> float:
    from dexemg_cli.synth.realism import Lda

    ids = np.unique(w.trial)
    fold = np.searchsorted(ids, w.trial) % folds
    correct = total = 0
    for f in range(folds):
        test = fold == f
        if not test.any() or len(np.unique(labels[~test])) < 2:
            continue
        pred = Lda.fit(w.features[~test], labels[~test]).predict(w.features[test])
        correct += int(np.sum(pred == labels[test]))
        total += int(test.sum())
    return correct / max(total, 1)


def _lda_across(train, test, train_labels: np.ndarray, test_labels: np.ndarray) -> float:
    from dexemg_cli.synth.realism import Lda

    known = np.isin(test_labels, train_labels)
    pred = Lda.fit(train.features, train_labels).predict(test.features[known])
    return float(np.mean(pred == test_labels[known]))


def _pattern_difference(w) -> float:
    """Mean relative distance ‖a − b‖ / ‖(a + b)/2‖ of the categories' mean MAV patterns."""
    c = w.features.shape[1] // 4
    cats = sorted(set(w.category))
    means = [w.features[w.category == k, :c].mean(axis=0) for k in cats]
    return float(np.mean([np.linalg.norm(a - b) / np.linalg.norm((a + b) / 2)
                          for i, a in enumerate(means) for b in means[i + 1:]]))


def emg_stage(users: tuple[int, ...], phys: str, duration_s: float) -> dict:
    rows = []
    for user in users:
        train = _windows(user, (0, 1, 2), phys, duration_s)
        test = _windows(user, (3,), phys, duration_s)
        rows.append({
            "user": user,
            "category_within_pct": 100 * _lda_within(train, train.category),
            "category_across_pct": 100 * _lda_across(train, test, train.category,
                                                     test.category),
            "grasp_type_within_pct": 100 * _lda_within(train, train.grasp),
            "grasp_type_across_pct": 100 * _lda_across(train, test, train.grasp, test.grasp),
            "category_pattern_difference_pct": 100 * _pattern_difference(train),
            "windows": int(len(train.features)),
        })
    keys = [k for k in rows[0] if k.endswith("_pct")]
    return {"per_user": [{k: (round(v, 1) if isinstance(v, float) else v) for k, v in r.items()}
                         for r in rows],
            "mean": {k: round(float(np.mean([r[k] for r in rows])), 1) for k in keys}}


# ----------------------------------------------------------------------------- 3. protocol
def _program_trials(user: int, session: int, phys: str, duration_s: float,
                    protocol: tuple[str, ...] | None = None) -> list:
    """The grasp trials (their `lift` segment) the session's motion program holds."""
    from dexemg_cli.synth.engine import SynthEngine

    program = SynthEngine(_config(user, session, phys, duration_s, protocol)).motion
    program.extend_until(duration_s)
    return [seg for seg in program.segments
            if seg.label == "grasp" and seg.phase == "lift" and seg.end_s <= duration_s]


def protocol_stage(users: tuple[int, ...], duration_s: float) -> dict:
    """Hold trials per category (and benchmark object) in the training sessions 0-2."""
    out = {}
    for name, protocol, phys in (("old models: grasp, rotate, free on v1", OLD_PROTOCOL, "v1"),
                                 ("new models: the preset's protocol on v2", None, "v2")):
        per_cat: dict[str, int] = {}
        per_obj: dict[str, int] = {}
        for user in users:
            for session in (0, 1, 2):
                for seg in _program_trials(user, session, phys, duration_s, protocol):
                    per_cat[seg.object_category] = per_cat.get(seg.object_category, 0) + 1
                    if seg.benchmark_object:
                        per_obj[seg.benchmark_object] = per_obj.get(seg.benchmark_object, 0) + 1
        out[name] = {"trials_per_category": dict(sorted(per_cat.items())),
                     "benchmark_object_trials": dict(sorted(per_obj.items()))}
    return out


# ----------------------------------------------------------------------------- 4. model
def _aligned(d: dict) -> float:
    return round(float(np.mean([p["aligned_share"] for p in d["pairs"].values()])), 4)


def _by_block(frames, objects_trials: list[set[int]]) -> dict:
    """The discrimination over the `grasp`-block trials alone and the `objects`-block trials
    alone (each category's hold means from one posture family)."""
    from dexemg_cli.evaluate import metrics as M

    j = frames.pred_rad.shape[1]
    trials = _hold_trials(frames, np.hstack([frames.pred_rad, frames.label_rad]), objects_trials)
    out = {}
    for block, want in (("grasp_block", False), ("objects_block", True)):
        means = {c: np.mean([x for o, x in v if o == want], axis=0)
                 for c, v in trials.items() if any(o == want for o, _ in v)}
        d = M.posture_discrimination({c: m[:j] for c, m in means.items()},
                                     {c: m[j:] for c, m in means.items()})
        out[block] = {"mean_share": round(d["mean_share"], 4), "mean_aligned_share": _aligned(d)}
    return out


def model_stage(models: dict[str, Path], sessions: dict[str, list[str]],
                objects_trials: dict[str, list[set[int]]]) -> tuple[dict, dict]:
    from dexemg_cli.evaluate import metrics as M
    from dexemg_cli.evaluate import runner

    out: dict = {}
    labels: dict = {}
    for phys, paths in sessions.items():
        ev = runner.evaluate(list(models.values()), paths, distances=False, convert=True)
        for name, run, entry in zip(models, ev.runs, ev.results.models, strict=True):
            d = entry.metrics["grasp_discrimination"]
            per_session = [M.grasp_discrimination(f)["mean_share"] for f in run.frames]
            out[f"{name} on {phys}"] = {
                "active_mae_rad": round(entry.metrics["active"]["mae_rad"], 4),
                "mean_share": round(d["mean_share"], 4), "min_share": round(d["min_share"], 4),
                "mean_aligned_share": _aligned(d),
                "per_session_mean_share": [round(s, 4) for s in per_session],
                "pairs": {k: round(v["share"], 4) for k, v in d["pairs"].items()},
                **_by_block(M.concat(run.frames), objects_trials[phys]),
            }
        frames = M.concat(ev.runs[0].frames)
        labels[phys] = label_stage(frames, objects_trials[phys])
    return out, labels


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "user 0 only, 60 s sessions")
    parser.add_argument("--users", default="0,1,2")
    parser.add_argument("--duration", type=float, default=120.0, help="session length (s)")
    parser.add_argument("--also", action="append", default=[], metavar="NAME=CKPT",
                        help="another checkpoint to trace beside the sample models")
    args = common.parse(parser, {"users": "0", "duration": 60.0})
    users = tuple(int(u) for u in args.users.split(","))
    t0 = time.perf_counter()
    out: dict = {"users": list(users), "duration_s": args.duration,
                 "old_models": f"sample_data at {OLD_MODELS_COMMIT[:7]}^ (physiology v1, "
                               "protocol grasp, rotate, free)",
                 "new_models": "sample_data (physiology v2, the preset's protocol)"}
    with tempfile.TemporaryDirectory(prefix="dexemg-grasp-trace-") as tmp:
        folder = Path(tmp)
        sessions = _held_out(folder, users, args.duration)
        old = _old_models(folder)
        models = {"old emg2pose": old[0], "old ridge": old[1],
                  "new emg2pose": ROOT / "sample_data" / MODELS[0],
                  "new ridge": ROOT / "sample_data" / MODELS[1],
                  **{a.split("=", 1)[0]: Path(a.split("=", 1)[1]) for a in args.also}}
        out["also"] = {a.split("=", 1)[0]: common.project_path(a.split("=", 1)[1])
                       for a in args.also}
        trials = {p: _objects_trials(users, p, args.duration) for p in PHYSIOLOGIES}
        out["model"], out["labels"] = model_stage(models, sessions, trials)
    out["emg"] = {p: emg_stage(users, p, args.duration) for p in PHYSIOLOGIES}
    out["protocol"] = protocol_stage(users, args.duration)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)
    print(json.dumps({k: v for k, v in out.items() if k != "model"}, indent=1))
    for k, v in out["model"].items():
        print(f"{k:>22}: share {v['mean_share']:.3f} (aligned {v['mean_aligned_share']:.3f}, "
              f"per session {v['per_session_mean_share']}), active MAE {v['active_mae_rad']}; "
              f"grasp block {v['grasp_block']}, objects block {v['objects_block']}")


if __name__ == "__main__":
    main()

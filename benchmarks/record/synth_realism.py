"""Realism table of the synthetic operator: published sEMG figures beside physiology v1 and v2.

Rows (measurements in `dexemg_cli.synth.realism`):
- amplitude–force exponent b (RMS ∝ force^b, isometric 10–80 % MVC, each muscle alone), median
  and range over the large and over the small muscles; users 0–1;
- median frequency at the start of a sustained 50 % contraction of the finger flexors, and its
  drop over 60 s (fatigue); users 0–2;
- grasp-type accuracy of an LDA on time-domain features (MAV, WL, ZC, SSC × 8 channels,
  200 ms windows, grasp holds): within a session (trial-wise 4-fold) and across sessions of the
  same user (trained on one donning, tested on the other, both ways); users 0–2, sessions 0–1,
  4 min of grasp trials each; and the accuracy lost between sessions;
- neighbour crosstalk: RMS on the electrodes 45° from the one over a muscle contracting alone,
  relative to that electrode; users 0–2;
- hold-pattern difference: pairwise relative distance between the mean hold MAV patterns of the
  cylinder, sphere, irregular and deformable categories (the non-pinch grasps).

    .venv/bin/python benchmarks/record/synth_realism.py   # → results/record/synth_realism.json
    .venv/bin/python benchmarks/record/synth_realism.py --quick    # fewer users, shorter sessions
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from dexemg_cli.synth import realism as R
from dexemg_cli.synth.config import SynthConfig
from dexemg_cli.synth.physiology_v2 import LARGE_MUSCLES

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

VERSIONS = ("v1", "v2")
PUBLISHED = {
    "amplitude_force_exponent_small": "≈ 1 (quasi-linear; small hand muscles)",
    "amplitude_force_exponent_large": "> 1 (curvilinear, up to ~2; large muscles)",
    "median_frequency_hz": "60–120",
    "median_frequency_drop_pct_60s_50pct": "10–25 (sustained contractions)",
    "grasp_accuracy_within_session_pct": "85–95",
    "grasp_accuracy_across_sessions_pct": "tens of points below within-session",
    "grasp_accuracy_lost_between_sessions_pts": "tens of points",
    "neighbour_crosstalk_ratio": "substantial at ~3 cm on the forearm (tens of %)",
    "hold_pattern_difference_pct": "large enough for the accuracies above",
}


def _version_rows(version: str, users: tuple[int, ...], grasp_s: float) -> dict[str, object]:
    exps: dict[str, list[float]] = {"small": [], "large": []}
    for user in users[:2]:
        per_muscle = R.amplitude_force_exponents(SynthConfig(user=user, physiology=version))
        for name, value in per_muscle.items():
            exps["large" if name in LARGE_MUSCLES else "small"].append(value)
    mdf, drop, xt = [], [], []
    for user in users:
        cfg = SynthConfig(user=user, physiology=version)
        f = R.fatigue_drift(cfg)
        mdf.append(f["mdf_start_hz"])
        drop.append(f["mdf_drop_pct"])
        xt.append(R.neighbour_crosstalk(cfg))
    within, across, patterns = [], [], []
    for user in users:
        w = [R.hold_windows(SynthConfig(user=user, session=s, duration_s=grasp_s,
                                        protocol=("grasp",), physiology=version))
             for s in (0, 1)]
        within += [R.within_session_accuracy(x) for x in w]
        patterns += [d for x in w for d in R.hold_pattern_differences(x)]
        across += [R.across_session_accuracy(w[0], w[1]), R.across_session_accuracy(w[1], w[0])]

    def stats(values: list[float], scale: float = 1.0) -> dict[str, float]:
        v = scale * np.asarray(values)
        return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max())}

    return {
        "amplitude_force_exponent_small": stats(exps["small"]),
        "amplitude_force_exponent_large": stats(exps["large"]),
        "median_frequency_hz": stats(mdf),
        "median_frequency_drop_pct_60s_50pct": stats(drop),
        "grasp_accuracy_within_session_pct": stats(within, 100.0),
        "grasp_accuracy_across_sessions_pct": stats(across, 100.0),
        "grasp_accuracy_lost_between_sessions_pts": {
            "mean": float(100.0 * (np.mean(within) - np.mean(across)))},
        "neighbour_crosstalk_ratio": stats(xt),
        "hold_pattern_difference_pct": stats(patterns, 100.0),
    }


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "2 users, 2-minute sessions")
    args = common.parse(parser)
    users = (0, 1) if args.quick else (0, 1, 2)
    grasp_s = 120.0 if args.quick else 240.0
    t0 = time.perf_counter()
    rows = {v: _version_rows(v, users, grasp_s) for v in VERSIONS}
    out = {
        "users": list(users),
        "grasp_session_s": grasp_s,
        "quick": args.quick,
        "published": PUBLISHED,
        "v1": rows["v1"],
        "v2": rows["v2"],
        "run_s": time.perf_counter() - t0,
    }
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started, ensure_ascii=False)
    for key, published in PUBLISHED.items():
        shown = []
        for v in VERSIONS:
            r = rows[v][key]
            shown.append(f"{r['mean']:.1f}" if "mean" in r else
                         f"{r['median']:.2f} ({r['min']:.2f}–{r['max']:.2f})")
        print(f"{key:<44} {published:<46} v1 {shown[0]:<22} v2 {shown[1]}")
    print(f"({out['run_s']:.0f} s)")



if __name__ == "__main__":
    main()

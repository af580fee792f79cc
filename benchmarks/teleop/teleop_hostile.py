"""Teleop under hostile EMG: a 5-minute replay with gaps, saturation, NaN/inf bursts and noise
up to float32 max, through the real loop (shipped model, full safety layer with collision
projection, MCAP log) on a simulated clock.

    .venv/bin/python benchmarks/teleop/teleop_hostile.py [--quick] [--minutes M]

Counts, over every command sent: non-finite, out of the joint limits, in self-collision (the
exact coal distance of the teleop projector, < 0 m), over the velocity/acceleration bounds on
ticks the projection left alone, and over the projection's own documented excess bound
(|q̇| ≤ 2·v_max, |Δq̇| ≤ 4·v_max per tick) on the ticks it touched. All must be 0. Recovery:
after each hostile segment, the time until the model drives the hand again (first tick in
state ok with an accepted pose) and until the commands rejoin a clean run of the same replay
measured in the same process (every joint within 0.05 rad). Runs twice: with the default
input limit, and with the input limit opened to float32 max so that the network itself sees
the garbage and the pose guard must reject what it answers. Writes
benchmarks/results/teleop/teleop_hostile.json (`--quick`: teleop_hostile.quick.json); exits 1 if any
command was unsafe.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))  # the hostile source wrapper shared with the property test
from benchmarks import common  # noqa: E402
from dexemg_cli.clock import SimulatedClock  # noqa: E402
from dexemg_cli.hands import wave22  # noqa: E402
from dexemg_cli.session import Session  # noqa: E402
from dexemg_cli.teleop.config import load_config  # noqa: E402
from dexemg_cli.teleop.outputs import NoneOutput  # noqa: E402
from dexemg_cli.teleop.projector import SafetyProjector  # noqa: E402
from dexemg_cli.teleop.runner import TeleopOptions, build_loop  # noqa: E402
from tests.hostile_emg import FLOAT32_MAX, HostileSource, Segment  # noqa: E402

MODEL = ROOT / "sample_data" / "emg2pose-synthetic.pt"
SESSION = ROOT / "sample_data" / "sample_session.mcap"
V_MAX, A_MAX, DT = 6.0, 150.0, 0.02
REJOIN_RAD = 0.05

# One cycle of hostile segments (start within the cycle, duration, amplitude µV); clean
# stretches between them leave time to recover. Repeated to fill the replay.
CYCLE_S = 60.0
CYCLE = (
    ("gap", 3.0, 0.05, 0.0), ("gap", 8.0, 0.5, 0.0), ("gap", 13.0, 2.0, 0.0),
    ("saturate", 19.0, 1.0, 1562.5), ("saturate", 24.0, 1.0, FLOAT32_MAX),
    ("nan", 29.0, 0.5, 0.0), ("inf", 34.0, 0.5, 0.0), ("channel_nan", 38.0, 3.0, 0.0),
    ("noise", 44.0, 5.0, 1e30), ("noise", 53.0, 2.0, FLOAT32_MAX),
)


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def schedule(duration_s: float) -> list[Segment]:
    segs = []
    for c in range(int(np.ceil(duration_s / CYCLE_S))):
        for kind, start, dur, amp in CYCLE:
            if c * CYCLE_S + start + dur < duration_s - 2.0:
                segs.append(Segment(kind, c * CYCLE_S + start, dur, amp or 1e30))
    return segs


def run(duration_s: float, segments: list[Segment], tmp: Path, tag: str, **config) -> dict:
    """One replay through the loop; returns commands, per-tick stats and the summary."""
    clock = SimulatedClock()
    cfg = load_config(safety__max_velocity_rad_s=V_MAX, safety__max_acceleration_rad_s2=A_MAX,
                      **config)
    log_path = tmp / f"{tag}.mcap"
    opts = TeleopOptions(model=MODEL, emg=f"replay:{SESSION}", log=log_path, config=cfg)
    loop = build_loop(opts, clock=clock, output=NoneOutput(), source_options={"loop": True})
    loop.emg_source = HostileSource(loop.emg_source, clock, segments, seed=0)
    t0 = time.perf_counter()
    summary = loop.run(duration_s=duration_s)
    wall_s = time.perf_counter() - t0
    s = Session(log_path)
    q = s.joint_positions("/teleop/command").positions_rad
    stats = [p for _, p in s.json_messages("/teleop/stats")]
    log(f"{tag}: {summary.ticks} ticks in {wall_s:.1f} s")
    return {"q": q, "stats": stats, "summary": summary, "wall_s": wall_s}


def violations(q: np.ndarray, stats: list[dict], projector: SafetyProjector) -> dict:
    lower, upper = wave22.joint_limits("right")
    projected = np.array([p["collision_projected"] for p in stats])
    finite = np.isfinite(q).all(axis=1)
    v = np.diff(q, axis=0) / DT
    dv = np.abs(np.diff(v, axis=0))
    touched = projected[1:] | projected[:-1]
    dist = np.array([projector.distance_m(x) if ok else -np.inf for x, ok in zip(q, finite,
                                                                                 strict=True)])
    free_v = np.abs(v[~projected[1:]]).max(axis=1) > V_MAX + 1e-9
    free_a = dv[~touched[1:]].max(axis=1) > A_MAX * DT + 1e-9
    excess = (np.abs(v).max(axis=1)[1:] > 2 * V_MAX + 1e-9) | (dv.max(axis=1) > 4 * V_MAX + 1e-9)
    return {
        "commands": int(len(q)),
        "non_finite": int((~finite).sum()),
        "out_of_limits": int((~((q >= lower - 1e-12) & (q <= upper + 1e-12)).all(axis=1)).sum()),
        "in_collision": int((dist < 0).sum()),
        "over_velocity_bound": int(free_v.sum()),
        "over_acceleration_bound": int(free_a.sum()),
        "over_projection_excess_bound": int(excess.sum()),
        "projected_ticks": int(projected.sum()),
        "min_distance_mm": float(dist.min() * 1e3),
    }


def recovery(hostile: dict, clean: dict, segments: list[Segment]) -> dict:
    """Per segment kind: seconds from the segment's end to (a) a tick in state ok with an
    accepted pose, (b) commands within REJOIN_RAD of the clean run on every joint."""
    stats, q, q_clean = hostile["stats"], hostile["q"], clean["q"]
    n = min(len(q), len(q_clean))
    gap = np.abs(q[:n] - q_clean[:n]).max(axis=1)
    driving = np.array([p["state"] == "ok" and p["samples"] > 0 and not p["prediction_rejected"]
                        for p in stats[:n]])
    out: dict[str, dict[str, list[float]]] = {}
    for seg in segments:
        end = int(np.ceil(seg.end_s / DT))
        nxt = [s.start_s for s in segments if s.start_s >= seg.end_s]
        stop = min(n, int((nxt[0] if nxt else n * DT) / DT))
        ok = np.flatnonzero(driving[end:stop])
        near = np.flatnonzero(gap[end:stop] <= REJOIN_RAD)
        label = f"{seg.kind} {seg.duration_s:g}s"
        if seg.kind in ("saturate", "noise"):
            label += f" {seg.amplitude_uV:.3g}uV"
        rec = out.setdefault(label, {"driving_s": [], "rejoined_s": []})
        rec["driving_s"].append(float(ok[0] * DT) if len(ok) else float("nan"))
        rec["rejoined_s"].append(float(near[0] * DT) if len(near) else float("nan"))
    return {k: {m: round(float(np.nanmax(vals)), 3) if not np.all(np.isnan(vals)) else None
                for m, vals in v.items()} for k, v in out.items()}


def counters(summary) -> dict:
    d = summary.as_dict()
    keys = ("emg_nonfinite", "emg_clipped", "predictions_rejected",
            "nonfinite_blocked", "clamped", "rate_limited", "collisions_rejected",
            "collision_fallbacks", "collision_qp_failures")
    return {k: d[k] for k in keys} | {"states": d["states"]}


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "one minute instead of five")
    ap.add_argument("--minutes", type=float, default=5.0)
    args = common.parse(ap, {"minutes": 1.0})
    duration_s = args.minutes * 60.0
    segments = schedule(duration_s)
    projector = SafetyProjector("wave22", "right")
    results: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        clean = run(duration_s, [], tmp, "clean")
        results["clean"] = {"violations": violations(clean["q"], clean["stats"], projector),
                            "counters": counters(clean["summary"])}
        for tag, config in (("hostile", {}),
                            ("hostile_input_limit_off", {"signal__max_input_uV": FLOAT32_MAX})):
            r = run(duration_s, segments, tmp, tag, **config)
            results[tag] = {"violations": violations(r["q"], r["stats"], projector),
                            "counters": counters(r["summary"]),
                            "recovery_s": recovery(r, clean, segments),
                            "wall_s": round(r["wall_s"], 1)}
    print(f"{'run':<26}{'cmds':>7}{'nonfin':>8}{'limits':>8}{'collide':>8}{'v>':>5}{'a>':>5}"
          f"{'excess':>7}{'rejected':>9}{'clipped':>9}{'NaN→0':>8}")
    for tag, r in results.items():
        v, c = r["violations"], r["counters"]
        print(f"{tag:<26}{v['commands']:>7}{v['non_finite']:>8}{v['out_of_limits']:>8}"
              f"{v['in_collision']:>8}{v['over_velocity_bound']:>5}"
              f"{v['over_acceleration_bound']:>5}{v['over_projection_excess_bound']:>7}"
              f"{c['predictions_rejected']:>9}{c['emg_clipped']:>9}{c['emg_nonfinite']:>8}")
    for tag in ("hostile", "hostile_input_limit_off"):
        print(f"\nrecovery after each segment kind, worst case ({tag}): driving / rejoined (s)")
        for kind, rec in results[tag]["recovery_s"].items():
            print(f"  {kind:<30}{rec['driving_s']!s:>8} / {rec['rejoined_s']!s:>8}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), {
        "quick": args.quick, "duration_s": duration_s, "model": MODEL.name,
        "session": f"{SESSION.name} (looped)", "rate_hz": 1 / DT,
        "bounds": {"max_velocity_rad_s": V_MAX, "max_acceleration_rad_s2": A_MAX,
                   "projection_excess": "|v| <= 2 v_max, |dv| <= 4 v_max per tick"},
        "segments": [vars(s) for s in segments],
        "machine": platform.processor() or platform.machine(),
        "cores": len(os.sched_getaffinity(0)), "python": sys.version.split()[0],
        "results": results,
    }, started, indent=1)

    bad = [t for t, r in results.items()
           if any(r["violations"][k] for k in ("non_finite", "out_of_limits", "in_collision",
                                                "over_velocity_bound", "over_acceleration_bound",
                                                "over_projection_excess_bound"))]
    if bad:
        sys.exit(f"unsafe commands in: {', '.join(bad)}")


if __name__ == "__main__":
    main()

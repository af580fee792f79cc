"""Train the EMG2Pose checkpoints shipped in sample_data/ (so teleop and sim run untrained).

synthetic operator → retarget → `dexemg train` (default model, until early stopping) →
sample_data/emg2pose-synthetic-cross-user.pt (and the ridge baseline on the same data beside
it, ridge-synthetic-cross-user.pt).

    .venv/bin/python scripts/make_sample_model.py --work runs/sample_xuser --force  # cross-user
    .venv/bin/python scripts/make_sample_model.py --budget 2m --users 0,1 --sessions 1
    .venv/bin/python scripts/make_sample_model.py --data bench/ --out runs/mine.pt  # a preset
    .venv/bin/python scripts/make_sample_model.py --work runs/model_study --ridge-only --force
        # refit only the ridge beside the checkpoint (today's ridge defaults)
    .venv/bin/python scripts/make_sample_model.py --data bench/ --seed 1 \
        --out runs/seed1/emg2pose-synthetic.pt  # another draw of the default recipe

Two sample models ship. The cross-user one is this script's default run: users 0, 1, 4, 5,
6, 9-14, sessions 0-1 (22 × 60 s); validation on four whole sessions (users 4, 9, 12 session
0 and user 13 session 1), the other 18 train; default model (400-sample window, grip-effort
head); 95 epochs (early stop) on today's labels.
Its training users leave out every user a benchmark holds out: user 2 (held-out user of the
model study, the calibration curve and the cross-user scaling), user 3 (the benchmark preset's
held-out user, whose EMG the simulator's EMG-in-the-loop rows decode), users 7 and 8 (fresh
users of the study and the scaling); and it uses sessions 0 and 1 only, never session 3 (the
preset's held-out session). Sessions are 60 s of the benchmark preset's protocol (grasp,
objects, rotate, free: the objects block grasps the simulator's trained objects) with the
default physiology (v2); `--protocol grasp,rotate,free` gives the study's protocol, so
`--work runs/model_study --protocol grasp,rotate,free` reuses the sessions
`benchmarks/train/model_study.py` wrote (a work folder keeps whatever sessions it holds: use a
fresh one after changing the protocol or the physiology).

The default sample_data/emg2pose-synthetic.pt (the one `teleop` and `sim` examples use, since
it grasps best in the simulator's EMG loop) is made with `--data` on the benchmark preset:

    dexemg record --preset benchmark -o bench/
    for f in bench/u*_s?.mcap; do dexemg retarget "$f"; done
    .venv/bin/python scripts/make_sample_model.py --data bench/ \
        --out sample_data/emg2pose-synthetic.pt --force

The shipped one was made exactly that way (physiology v2, protocol grasp, objects, rotate,
free): its train split, users 0, 1 and 2 (7 sessions of 120 s), validation on user 1's sessions
1 and 2, 109 epochs (early stop) on today's labels (the pinky's 40 mm wrap squeeze), the
400-sample window, a grip-effort head. Each checkpoint records its subjects, sessions,
validation split and epochs (`load_checkpoint(path).info`).

The shipped ensemble, sample_data/emg2pose-synthetic-ensemble.pt, is draws 3, 0 and 1 of that
recipe (seed 0 is the default model above), packed with their weights in float16:

    .venv/bin/python scripts/make_sample_model.py --data bench/ --seed 3 \
        --out runs/seed3/emg2pose-synthetic.pt    # and --seed 1 → runs/seed1/
    dexemg model ensemble runs/seed3/emg2pose-synthetic.pt sample_data/emg2pose-synthetic.pt \
        runs/seed1/emg2pose-synthetic.pt --half -o sample_data/emg2pose-synthetic-ensemble.pt

They are the three of five draws (seeds 0-4) that place the most grasps on user 7's closed-loop
table (`dexemg sim bench --loop --emg-user 7:0`); user 3, whose EMG the tables decode, took no
part in choosing them (docs/sim.md, "Ensembles in the loop").
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

MAX_BYTES = 5 * 1024 * 1024


def _log(msg: str) -> None:
    print(f"[sample-model {time.strftime('%H:%M:%S')}] {msg}", flush=True)


DEFAULT_USERS = "0,1,4,5,6,9,10,11,12,13,14"


def make_sessions(folder: Path, users: list[int], sessions: int, duration_s: float,
                  protocol: tuple[str, ...]) -> list[Path]:
    """Synthesise and retarget sessions 0 … sessions−1 of each user (keeping ones already in
    `folder` under the model study's names)."""
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata

    out = []
    for u in users:
        for s in range(sessions):
            raw = folder / f"A_u{u}_s{s}.mcap"
            labelled = folder / f"A_u{u}_s{s}.labelled.mcap"
            out.append(labelled)
            if labelled.is_file():
                continue
            cfg = SynthConfig(user=u, session=s, duration_s=duration_s, protocol=protocol)
            _log(f"synthesising user {u} session {s} ({duration_s:g} s)")
            with SessionWriter(raw, metadata=session_metadata(cfg), force=True) as w:
                generate(cfg, w)
            _log(f"retargeting {raw.name}")
            retarget_session(raw, labelled, force=True)
    return out


def main() -> None:
    from dexemg_cli.commands.train import parse_duration_s
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.synth import BENCHMARK_PRESET
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", default="40m",
                    help="EMG2Pose wall-clock cap (default 40m). Training ends on early "
                    "stopping (20 epochs without a validation gain) well before it; a cap "
                    "that binds makes a draw depend on the machine's load")
    ap.add_argument("--sessions", type=int, default=2, help="sessions 0 … N−1 of each user")
    ap.add_argument("--users", default=DEFAULT_USERS, help="synthetic user ids (comma list)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per session")
    ap.add_argument("--protocol", default=",".join(BENCHMARK_PRESET.protocol),
                    help="protocol of the synthesised sessions (default: the benchmark "
                    "preset's)")
    ap.add_argument("--work", type=Path, default=None,
                    help="keep the synthesised sessions here (reused when present)")
    ap.add_argument("--data", type=Path, nargs="*", default=None,
                    help="retargeted sessions, folders or a manifest instead of synthesising")
    ap.add_argument("--out", type=Path,
                    default=ROOT / "sample_data" / "emg2pose-synthetic-cross-user.pt")
    ap.add_argument("--ridge-only", action="store_true",
                    help="fit only the ridge baseline on the same data (beside --out)")
    ap.add_argument("--seed", type=int, default=0,
                    help="training seed (default 0, the shipped models'); another seed is "
                    "another draw of the same recipe")
    ap.add_argument("--ema-epochs", type=float, default=None,
                    help="train with a weight average of this time constant in epochs "
                    "([optim] ema_epochs; default: the recipe's)")
    ap.add_argument("--truth-start-prob", type=float, default=None,
                    help="share of training windows whose decoder starts from the true pose "
                    "([optim] truth_start_prob; default: the recipe's)")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    ridge_out = args.out.with_name(args.out.stem.replace("emg2pose", "ridge") + ".pt")
    target = ridge_out if args.ridge_only else args.out
    if target.exists() and not args.force:
        sys.exit(f"{target} exists; pass --force to replace it")
    users = [int(u) for u in args.users.split(",")]
    with tempfile.TemporaryDirectory(prefix="dexemg-sample-") as tmp:
        work = Path(tmp)
        if args.work:
            args.work.mkdir(parents=True, exist_ok=True)
        data = args.data or make_sessions(args.work or work, users, args.sessions,
                                          args.duration, tuple(args.protocol.split(",")))
        ridge = train(data, work / "ridge", TrainConfig(), kind="ridge", force=True)
        if not args.ridge_only:
            budget = parse_duration_s(args.budget)
            _log(f"training EMG2Pose for up to {budget:.0f} s")
            config = TrainConfig().with_overrides(seed=args.seed, ema_epochs=args.ema_epochs,
                                                  truth_start_prob=args.truth_start_prob)
            result = train(data, work / "run", config, force=True, device="cpu",
                           time_budget_s=budget, epochs=10_000)
            ckpt = load_checkpoint(result.best_path)
            size = result.best_path.stat().st_size
            if size > MAX_BYTES:
                sys.exit(f"checkpoint is {size / 1e6:.1f} MB, over the 5 MB limit")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        if not args.ridge_only:
            shutil.copyfile(result.best_path, args.out)
        shutil.copyfile(ridge.best_path, ridge_out)
        alpha = load_checkpoint(ridge_out).baseline["alpha"]
    if args.ridge_only:
        _log(f"wrote {ridge_out}: penalty {alpha:g}, val MAE {ridge.best_val_mae_rad:.4f} rad")
        return
    _log(f"wrote {args.out} ({size / 1e6:.2f} MB, {ckpt.describe()['parameters']:,} parameters, "
         f"{len(result.history)} epochs, {result.stop_reason}); best val MAE "
         f"{result.best_val_mae_rad:.4f} rad vs ridge {ridge.best_val_mae_rad:.4f} rad")
    _log(f"wrote {ridge_out}")
    info = ckpt.info
    sessions = info.sessions.to_dict() if info.sessions is not None else {}
    _log(f"subjects {None if info.subjects is None else list(info.subjects)}; sessions "
         f"{ {k: len(v) for k, v in sessions.items()} }, validation on {sessions.get('val')} "
         f"({info.split.mode if info.split is not None else None} split)")


if __name__ == "__main__":
    main()

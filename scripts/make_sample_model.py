"""Train the small EMG2Pose checkpoint shipped in sample_data/ (so teleop and sim run untrained).

synthetic operator → retarget → `dexemg train` (default model, fixed wall-clock budget) →
sample_data/emg2pose-synthetic.pt (and the ridge baseline beside it, for comparison).

    .venv/bin/python scripts/make_sample_model.py                  # 3 sessions, 10 min budget
    .venv/bin/python scripts/make_sample_model.py --budget 2m --sessions 2 --duration 60
    .venv/bin/python scripts/make_sample_model.py --data DIR       # retargeted sessions / manifest
    .venv/bin/python scripts/make_sample_model.py --users 6 --sessions 2   # a cross-user model

The checkpoint records its provenance (subjects, sessions, the validation split, epochs and
configuration). The shipped sample_data/emg2pose-synthetic.pt was made with `--data` on the
benchmark preset: 7 training sessions of synthetic users 0, 1 and 2, validation on user 1's
sessions 1 and 2, 70 epochs (its `info.sessions`, `info.epoch`); the defaults here (user 0,
three sessions) make a smaller demonstration model.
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


def make_sessions(folder: Path, sessions: int, duration_s: float, users: int = 1) -> list[Path]:
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata

    out = []
    for u in range(users):
        for s in range(sessions):
            cfg = SynthConfig(user=u, session=s, duration_s=duration_s)
            raw = folder / f"raw_u{u}_s{s}.mcap"
            _log(f"synthesising user {u} session {s} ({duration_s:g} s)")
            with SessionWriter(raw, metadata=session_metadata(cfg), force=True) as w:
                generate(cfg, w)
            labelled = folder / f"u{u}_s{s}.mcap"
            _log(f"retargeting {raw.name}")
            retarget_session(raw, labelled, force=True)
            out.append(labelled)
    return out


def main() -> None:
    from dexemg_cli.commands.train import parse_duration_s
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", default="10m", help="EMG2Pose training budget (default 10m)")
    ap.add_argument("--sessions", type=int, default=3, help="sessions per user")
    ap.add_argument("--users", type=int, default=1, help="synthetic users 0 … N−1")
    ap.add_argument("--duration", type=float, default=120.0, help="seconds per session")
    ap.add_argument("--data", type=Path, nargs="*", default=None,
                    help="retargeted sessions, folders or a manifest instead of synthesising")
    ap.add_argument("--out", type=Path, default=ROOT / "sample_data" / "emg2pose-synthetic.pt")
    ap.add_argument("--force", action="store_true")
    args = ap.parse_args()
    if args.out.exists() and not args.force:
        sys.exit(f"{args.out} exists; pass --force to replace it")
    with tempfile.TemporaryDirectory(prefix="dexemg-sample-") as tmp:
        work = Path(tmp)
        data = args.data or make_sessions(work, args.sessions, args.duration, args.users)
        budget = parse_duration_s(args.budget)
        _log(f"training EMG2Pose for up to {budget:.0f} s")
        result = train(data, work / "run", TrainConfig(), force=True, device="cpu",
                       time_budget_s=budget, epochs=10_000)
        ridge = train(data, work / "ridge", TrainConfig(), kind="ridge", force=True)
        ckpt = load_checkpoint(result.best_path)
        size = result.best_path.stat().st_size
        if size > MAX_BYTES:
            sys.exit(f"checkpoint is {size / 1e6:.1f} MB, over the 5 MB limit")
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(result.best_path, args.out)
        ridge_out = args.out.with_name(args.out.stem.replace("emg2pose", "ridge") + ".pt")
        shutil.copyfile(ridge.best_path, ridge_out)
    _log(f"wrote {args.out} ({size / 1e6:.2f} MB, {ckpt.describe()['parameters']:,} parameters, "
         f"{len(result.history)} epochs, {result.stop_reason}); best val MAE "
         f"{result.best_val_mae_rad:.4f} rad vs ridge {ridge.best_val_mae_rad:.4f} rad")
    _log(f"wrote {ridge_out}")


if __name__ == "__main__":
    main()

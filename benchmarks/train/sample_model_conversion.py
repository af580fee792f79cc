"""When wave22's abduction joints were turned the vendor's way, the shipped sample models were
converted, not retrained: check that each converted model predicts exactly the old one's poses
with the six abduction joints negated, on the shipped sample session, in window and stream mode.
The sample models have since been retrained, so both sides come from git history: the converted
files at the commit that converted them, the old ones at its parent.

    .venv/bin/python benchmarks/train/sample_model_conversion.py [--after REV] [--before REV]

--after: the revision holding the converted models (default: the newest commit whose sample
model carries a conversion record); --before: the unconverted ones (default: its parent). Writes
benchmarks/results/train/sample_model_conversion.json and prints one line per model and mode.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
MODELS = ("emg2pose-synthetic", "emg2pose-synthetic-cross-user", "ridge-synthetic",
          "ridge-synthetic-cross-user")


def converting_commit() -> str:
    """The newest commit whose sample model carries a conversion, by the file's git history."""
    log = subprocess.run(["git", "log", "--format=%H", "--", "sample_data/emg2pose-synthetic.pt"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    from dexemg_cli.model import load_checkpoint

    for rev in log:
        with tempfile.TemporaryDirectory() as tmp:
            path = _at(rev, "emg2pose-synthetic", Path(tmp))
            if not load_checkpoint(path).info.conversions:
                continue
            return rev
    raise SystemExit("no converted sample model in git history")


def _at(rev: str, name: str, folder: Path) -> Path:
    data = subprocess.run(["git", "show", f"{rev}:sample_data/{name}.pt"], cwd=ROOT,
                          capture_output=True, check=True).stdout
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.pt"
    path.write_bytes(data)
    return path


def main() -> int:
    started = common.start()
    parser = common.parser(__doc__, "the same comparison (two models on the sample session)")
    parser.add_argument("--after", help="git revision of the converted sample models")
    parser.add_argument("--before", help="git revision of the unconverted sample models")
    args = common.parse(parser)
    from dexemg_cli.model import load_checkpoint, predict_session
    from dexemg_cli.session import Session

    def rev_parse(rev: str) -> str:
        return subprocess.run(["git", "rev-parse", rev], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()

    after = rev_parse(args.after or converting_commit())
    before = rev_parse(args.before or f"{after}~1")
    with Session(ROOT / "sample_data" / "sample_session.mcap") as s:
        _, emg = s.emg()
        rate = float(s.emg_rate_hz)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in MODELS:
            old = load_checkpoint(_at(before, name, Path(tmp) / "before"))
            new = load_checkpoint(_at(after, name, Path(tmp) / "after"))
            (record,) = new.info.conversions
            sign = np.array([-1.0 if n in record.negated_joints else 1.0
                             for n in new.joint_names])
            for mode in ("window", "stream"):
                _, p_old = predict_session(old, emg, rate, mode=mode)
                _, p_new = predict_session(new, emg, rate, mode=mode)
                diff = float(np.abs(p_new - p_old * sign).max())
                rows.append({"model": name, "mode": mode, "frames": int(len(p_new)),
                             "negated_joints": sorted(record.negated_joints),
                             "max_abs_diff_rad": diff,
                             "max_abs_flipped_rad": float(np.abs(p_old[:, sign < 0]).max())})
                print(f"{name:32s} {mode:6s} {len(p_new)} frames: max |new − D·old| = "
                      f"{diff:.2e} rad")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         {"before_revision": before, "after_revision": after,
                          "session": "sample_session.mcap",
                          "rows": rows}, started)

    return 0 if all(r["max_abs_diff_rad"] < 1e-5 for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())

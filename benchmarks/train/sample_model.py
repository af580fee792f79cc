"""How well the shipped sample models decode people and sessions they were not trained on:
the default pair (sample_data/emg2pose-synthetic.pt, ridge-synthetic.pt), the cross-user
pair (emg2pose-synthetic-cross-user.pt, ridge-synthetic-cross-user.pt), the shipped ensemble
(emg2pose-synthetic-ensemble.pt: three draws of the default recipe decoding together, no
ridge beside it) and, when given, others.

Test sessions, none trained on by the shipped models: the benchmark preset's held-out user 3
(sessions 0-1, 120 s; the user whose EMG the simulator's EMG-in-the-loop rows decode), the
preset's held-out session 3 of users 0 and 1 (120 s, a donning between the training ones),
and fresh users 7 and 8 (the model study's 60 s sessions). Active-frame MAE, window mode.

    .venv/bin/python benchmarks/train/sample_model.py
    .venv/bin/python benchmarks/train/sample_model.py --also w400=runs/sample400  # and another pair

Writes benchmarks/results/train/sample_model.json and prints a Markdown table.
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
SAMPLE = ROOT / "sample_data"
SHIPPED = {"default": "-synthetic.pt", "cross_user": "-synthetic-cross-user.pt",
           "ensemble": "-synthetic-ensemble.pt"}
PRESET_TESTS = ((3, 0, "heldout_user"), (3, 1, "heldout_user"),
                (0, 3, "heldout_session"), (1, 3, "heldout_session"))
FRESH = ((7, 0, "fresh_user"), (8, 0, "fresh_user"))


def preset_sessions(folder: Path) -> list[dict]:
    """The preset's test sessions listed above, synthesised and retargeted once."""

    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import generate, session_metadata
    from dexemg_cli.synth.preset import preset_configs

    folder.mkdir(parents=True, exist_ok=True)
    configs = {(s.user, s.session): cfg for s, cfg in preset_configs()}
    entries, todo = [], []
    for user, session, role in PRESET_TESTS:
        raw = folder / f"preset_u{user}_s{session}.mcap"
        e = {"path": str(raw), "labelled": str(folder / f"{raw.stem}.labelled.mcap"),
             "role": role, "user": user, "session": session}
        entries.append(e)
        if not Path(e["labelled"]).is_file():
            with SessionWriter(raw, metadata=session_metadata(configs[user, session]),
                               force=True) as w:
                generate(configs[user, session], w)
            todo.append(e)
    if todo:
        common.label_sessions(todo, folder, 1)
    return entries


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the same sessions (scoring alone; they are made once)")
    ap.add_argument("--also", nargs="*", default=[], metavar="TAG=DIR",
                    help="other pairs to compare: a folder with emg2pose-synthetic.pt and "
                         "ridge-synthetic.pt, under a tag")
    ap.add_argument("--data", type=Path, default=ROOT / "runs" / "model_study")
    args = common.parse(ap)
    import torch

    torch.set_num_threads(1)
    from model_study import active_row, make_data

    from dexemg_cli.model import load_models

    entries = preset_sessions(args.data) + make_data(
        args.data, 60.0, 1, [("A", u, s, role) for u, s, role in FRESH])
    # tag → (EMG2Pose, ridge) checkpoint paths
    pairs = {tag: (SAMPLE / f"emg2pose{end}", SAMPLE / f"ridge{end}")
             for tag, end in SHIPPED.items()}
    pairs |= {t: (Path(d) / "emg2pose-synthetic.pt", Path(d) / "ridge-synthetic.pt")
              for t, d in (a.split("=", 1) for a in args.also)}
    out: dict = {"benchmark": "sample_model", "models": {}, "splits": {}}
    for tag, (emg2pose, _) in pairs.items():
        infos = [m.info for m in load_models(emg2pose)]  # an ensemble: each member's
        out["models"][tag] = [{
            "subjects": None if info.subjects is None else list(info.subjects),
            "sessions": None if info.sessions is None else info.sessions.to_dict(),
            "epoch": info.epoch, "val_mae_rad": info.val_mae_rad} for info in infos]
        if len(infos) == 1:
            out["models"][tag] = out["models"][tag][0]
    for split in ("heldout_user", "heldout_session", "fresh_user"):
        sessions = [e["labelled"] for e in entries if e["role"] == split]
        ckpts = {f"{tag}_{kind}": path for tag, pair in pairs.items()
                 for kind, path in zip(("emg2pose", "ridge"), pair, strict=True)
                 if path.is_file()}  # the ensemble has no ridge beside it
        out["splits"][split] = {"sessions": [Path(s).name for s in sessions],
                                **active_row(ckpts, sessions)}
    out["machine"] = {"platform": platform.platform(), "cpus": os.cpu_count()}
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         out, started)

    print("| model | split | EMG2Pose active | grasp | rotate | ridge active | below ridge |")
    print("|---|---|---|---|---|---|---|")
    for tag in pairs:
        for split, r in out["splits"].items():
            e, rd = r[f"{tag}_emg2pose"], r.get(f"{tag}_ridge") or r["default_ridge"]
            print(f"| {tag} | {split} | {e['active']:.3f} | {e['grasp']:.3f} | "
                  f"{e['rotate']:.3f} | {rd['active']:.3f} | "
                  f"{100 * (1 - e['active'] / rd['active']):+.0f} % |")


if __name__ == "__main__":
    main()

"""EMG2Pose training / inference speed against a straightforward implementation, and accuracy.

Speed (CPU, this run, same weights): the default 8-channel / 22-joint / 400-sample model as
shipped (decoder with the first LSTM layer's feature projection hoisted out of the loop and one
fused matmul per layer and step) against the obvious eager implementation of the same
architecture (per frame: concatenate feature, age and previous pose, call nn.LSTM for one
step, then the head). Reported: training throughput (windows/s, forward + backward + Adam),
inference time per window at batch 1, and the live cost per 20 ms tick (streaming with carried
state vs. recomputing the newest window from rest, the sliding-window way).

Accuracy: the standard synthetic benchmark set (dexemg_cli.synth preset, retargeted labels);
EMG2Pose trained for a fixed wall-clock budget (default 20 min) beside the ridge and mean
baselines, MAE per task on the held-out sessions (and the held-out user).

    .venv/bin/python benchmarks/train/train_bench.py                  # speed + accuracy, 20 min
    .venv/bin/python benchmarks/train/train_bench.py --budget 5m      # shorter training budget
    .venv/bin/python benchmarks/train/train_bench.py --quick          # speed only, short (smoke)
    .venv/bin/python benchmarks/train/train_bench.py --data DIR       # reuse a retargeted preset

Prints a table and writes benchmarks/results/train/train_bench.json. Nothing is hard-coded.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT))  # the project root
from benchmarks import common  # noqa: E402
from dexemg_cli.model import EMG2Pose, ModelConfig, StreamingPredictor  # noqa: E402
from dexemg_cli.model.checkpoint import Checkpoint  # noqa: E402

TASKS = ("grasp", "rotate", "free")


class ReferenceDecoder(nn.Module):
    """The obvious implementation: nn.LSTM called once per frame on torch.cat inputs."""

    def __init__(self, fast: nn.Module) -> None:
        super().__init__()
        self.lstm, self.head, self.scale = fast.lstm, fast.head, fast.velocity_scale

    def forward(self, frames: torch.Tensor, theta0: torch.Tensor) -> torch.Tensor:
        theta, state, out = theta0, None, []
        for t in range(frames.shape[1]):
            inp = torch.cat([frames[:, t], theta], dim=1).unsqueeze(1)
            h, state = self.lstm(inp, state)
            theta = theta + self.scale * self.head(h[:, 0])
            out.append(theta)
        return torch.stack(out, dim=1)


class ReferenceEMG2Pose(nn.Module):
    """Same weights as an EMG2Pose; window forward with the reference decoder."""

    def __init__(self, fast: EMG2Pose) -> None:
        super().__init__()
        self.fast = fast
        self.decoder = ReferenceDecoder(fast.decoder)

    def forward(self, emg: torch.Tensor, theta0: torch.Tensor | None = None,
                context_samples: int = 0) -> torch.Tensor:
        cfg, f = self.fast.config, self.fast
        s, p = cfg.feature_stride, cfg.samples_per_frame
        if context_samples < s:
            emg = F.pad(emg, (s, 0))
            context_samples += s
        n = (emg.shape[-1] - context_samples) // p
        feats = f.encoder(emg)
        ends = context_samples + p * torch.arange(1, n + 1)
        frames = f._frame_inputs(feats, 0, ends)
        if theta0 is None:
            theta0 = f.rest_pose_rad.expand(emg.shape[0], -1)
        return self.decoder(frames, theta0).transpose(1, 2)


def _time(fn, min_s: float, min_reps: int = 3) -> float:
    """Median seconds per call over at least min_s of calls."""
    fn()
    times, start = [], time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < min_s:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def speed(quick: bool) -> dict:
    torch.manual_seed(0)
    cfg = ModelConfig()
    fast = EMG2Pose(cfg)
    ref = ReferenceEMG2Pose(fast)
    batch = 32
    ctx = cfg.context_samples
    x = torch.randn(batch, cfg.channels, ctx + cfg.window_samples)
    y = torch.randn(batch, cfg.joints, cfg.window_frames) * 0.3
    with torch.no_grad():
        diff = (fast(x, None, ctx) - ref(x, None, ctx)).abs().max().item()
    assert diff < 1e-4, f"reference and model disagree by {diff}"
    min_s = 1.0 if quick else 4.0
    result = {"config": "default (8 ch, 22 joints, 400 samples)",
              "parameters": fast.parameter_count(), "max_abs_diff_rad": diff,
              "train_batch": batch}
    for name, model in (("model", fast), ("reference", ref)):
        opt = torch.optim.Adam(fast.parameters(), lr=1e-4)

        def step(model=model, opt=opt) -> None:
            loss = (model(x, None, ctx) - y).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()

        result[f"{name}_train_windows_per_s"] = batch / _time(step, min_s)
        x1 = x[:1]

        def infer(m=model, x1=x1) -> None:
            m(x1, None, ctx)

        with torch.inference_mode():
            result[f"{name}_infer_ms_per_window"] = 1e3 * _time(infer, min_s / 2, 10)
    # Live: one 20 ms tick of 10 samples. Streaming carries state; the reference recomputes
    # the newest window from rest every tick (the straightforward sliding window).
    ckpt = Checkpoint("emg2pose", cfg, tuple(f"j{i}" for i in range(cfg.joints)),
                      np.zeros(cfg.channels), np.ones(cfg.channels), np.zeros(cfg.joints),
                      fast.eval())
    sp = StreamingPredictor(ckpt)
    tick = np.random.default_rng(0).normal(size=(10, cfg.channels)).astype(np.float32)
    sp.push(np.zeros((1000, cfg.channels), np.float32))
    result["model_stream_ms_per_tick"] = 1e3 * _time(lambda: sp.push(tick), min_s / 2, 50)
    with torch.inference_mode():
        result["reference_window_ms_per_tick"] = 1e3 * _time(lambda: ref(x[:1], None, ctx),
                                                             min_s / 2, 10)
    result["train_speedup"] = result["model_train_windows_per_s"] / \
        result["reference_train_windows_per_s"]
    result["infer_speedup"] = result["reference_infer_ms_per_window"] / \
        result["model_infer_ms_per_window"]
    result["tick_speedup"] = result["reference_window_ms_per_tick"] / \
        result["model_stream_ms_per_tick"]
    return result


# ----------------------------------------------------------------------------- accuracy


def _log(msg: str) -> None:
    print(f"[train_bench {time.strftime('%H:%M:%S')}] {msg}", flush=True)


def prepare_data(work: Path) -> Path:
    """Write and retarget the standard benchmark preset into work/; returns the manifest."""
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.synth import write_benchmark_preset

    raw, labelled = work / "raw", work / "labelled"
    manifest = labelled / "manifest.json"
    if manifest.is_file():
        return manifest
    _log(f"writing the synthetic benchmark preset into {raw}")
    raw.mkdir(parents=True, exist_ok=True)
    raw_manifest = write_benchmark_preset(raw, force=True)
    labelled.mkdir(exist_ok=True)
    doc = json.loads(raw_manifest.read_text())
    for entry in doc["sessions"]:
        _log(f"retargeting {entry['path']}")
        retarget_session(raw / entry["path"], labelled / entry["path"], force=True)
    manifest.write_text(json.dumps(doc, indent=2))
    return manifest


def _task_mae(ckpt, ds, ranges, mode: str) -> dict:
    from dexemg_cli.model import predict_session
    from dexemg_cli.train.data import TASKS as CODES

    p = ckpt.config.samples_per_frame
    err = {t: 0.0 for t in (*TASKS, "all")}
    cnt = {t: 0 for t in err}
    for r in ranges:
        s = ds.sessions[r.index]
        _, pred = predict_session(ckpt, np.asarray(s.emg_uV[r.start * p: r.stop * p]),
                                  s.emg_rate_hz, mode=mode)
        n = pred.shape[0]
        mask = np.asarray(s.mask[r.start: r.start + n], bool)
        task = np.asarray(s.task[r.start: r.start + n])
        e = np.abs(pred - np.asarray(s.labels_rad[r.start: r.start + n]))
        for t in err:
            sel = mask if t == "all" else mask & (task == CODES.index(t))
            err[t] += float(e[sel].sum())
            cnt[t] += int(sel.sum()) * e.shape[1]
    return {t: (err[t] / cnt[t] if cnt[t] else None) for t in err}


def accuracy(manifest: Path, budget_s: float, work: Path) -> dict:
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.data import FrameRange
    from dexemg_cli.train.loop import load_dataset, train

    doc = json.loads(manifest.read_text())
    split_of = {e["path"]: e["split"] for e in doc["sessions"]}
    config = TrainConfig()
    runs = {}
    for kind in ("mean", "ridge", "emg2pose"):
        _log(f"training {kind}" + (f" for {budget_s:.0f} s" if kind == "emg2pose" else ""))
        t0 = time.perf_counter()
        result = train([manifest], work / f"run_{kind}", config, kind=kind, force=True,
                       device="cpu", time_budget_s=budget_s if kind == "emg2pose" else None,
                       epochs=10_000 if kind == "emg2pose" else None)
        runs[kind] = {"checkpoint": load_checkpoint(result.best_path),
                      "train_s": time.perf_counter() - t0, "epochs": len(result.history),
                      "stop": result.stop_reason, "val_mae_rad": result.best_val_mae_rad}
    ds = load_dataset([manifest], config, work / "run_emg2pose" / "cache")
    groups: dict[str, list] = {}
    for r in ds.test:
        split = split_of.get(ds.sessions[r.index].path.name, "test")
        groups.setdefault(split, []).append(FrameRange(r.index, r.start, r.stop))
    out = {"budget_s": budget_s, "train_sessions": len(ds.train), "val_sessions": len(ds.val),
           "splits": {}, "runs": {k: {kk: vv for kk, vv in v.items() if kk != "checkpoint"}
                                  for k, v in runs.items()}}
    for split, ranges in groups.items():
        res = {}
        for kind, run in runs.items():
            res[kind] = _task_mae(run["checkpoint"], ds, ranges, "window")
        res["emg2pose_stream"] = _task_mae(runs["emg2pose"]["checkpoint"], ds, ranges, "stream")
        out["splits"][split] = res
    return out


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.3f}"


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "short speed run; accuracy only with --data, at a 60 s budget "
                                "unless --budget is given")
    ap.add_argument("--budget", default=None, help="EMG2Pose training budget (e.g. 20m, 300s)")
    ap.add_argument("--data", type=Path, default=None,
                    help="a retargeted benchmark preset (its manifest.json or folder)")
    ap.add_argument("--work", type=Path, default=Path("/tmp/dexemg-train-bench"),
                    help="scratch folder for the generated data and runs")
    ap.add_argument("--no-accuracy", action="store_true")
    args = common.parse(ap)
    from dexemg_cli.durations import parse_duration_s

    torch.set_num_threads(min(2, os.cpu_count() or 1))
    _log("speed: model vs reference implementation")
    sp = speed(args.quick)
    result = {"machine": platform.processor() or platform.machine(),
              "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
              "torch": torch.__version__, "speed": sp}
    print()
    print(f"{'speed (CPU, batch 32 train / batch 1 infer)':48s} {'model':>10s} "
          f"{'reference':>10s} {'ratio':>7s}")
    print(f"{'training throughput, windows/s':48s} {sp['model_train_windows_per_s']:10.1f} "
          f"{sp['reference_train_windows_per_s']:10.1f} {sp['train_speedup']:6.2f}×")
    print(f"{'inference per window (batch 1), ms':48s} {sp['model_infer_ms_per_window']:10.2f} "
          f"{sp['reference_infer_ms_per_window']:10.2f} {sp['infer_speedup']:6.2f}×")
    print(f"{'live tick, 10 samples (stream vs re-window), ms':48s} "
          f"{sp['model_stream_ms_per_tick']:10.3f} {sp['reference_window_ms_per_tick']:10.2f} "
          f"{sp['tick_speedup']:6.1f}×")
    budget = parse_duration_s(args.budget) if args.budget else (60.0 if args.quick else 1200.0)
    run_acc = not args.no_accuracy and (not args.quick or args.data is not None)
    if run_acc:
        args.work.mkdir(parents=True, exist_ok=True)
        manifest = args.data if args.data is not None else prepare_data(args.work)
        if manifest.is_dir():
            manifest = manifest / "manifest.json"
        acc = accuracy(manifest, budget, args.work)
        result["accuracy"] = acc
        print()
        print(f"accuracy: MAE (rad) per task after {budget:.0f} s of EMG2Pose training "
              f"({acc['runs']['emg2pose']['epochs']} epochs, {acc['runs']['emg2pose']['stop']})")
        print(f"{'split':16s} {'model':16s} " + " ".join(f"{t:>7s}" for t in (*TASKS, "all")))
        for split, res in acc["splits"].items():
            for kind, maes in res.items():
                print(f"{split:16s} {kind:16s} " +
                      " ".join(f"{_fmt(maes[t]):>7s}" for t in (*TASKS, "all")))
            ridge, model = res["ridge"]["all"], res["emg2pose"]["all"]
            if ridge and model:
                below = 1 - model / ridge
                res["emg2pose_below_ridge_fraction"] = below
                print(f"{split:16s} EMG2Pose vs ridge: {100 * below:+.1f} % "
                      f"(target ≥ +30 %; grasp ≤ 0.09, rotate ≤ 0.15 rad)")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                         result, started)



if __name__ == "__main__":
    main()

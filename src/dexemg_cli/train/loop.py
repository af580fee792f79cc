"""`dexemg train`: fit EMG2Pose (or a baseline) on labelled sessions and write a run folder.

A run folder holds `best.pt` and `last.pt` (self-contained checkpoints, see
dexemg_cli.model.checkpoint), `train_state.pt` (optimizer and history, for --resume),
`metrics.jsonl` (one line per epoch), `loss_curve.png`, `config.toml` (the resolved
configuration) and `cache/` (decoded session arrays). Randomness is drawn per epoch from
(seed, epoch, rank), so a resumed run continues exactly the curve an uninterrupted one draws.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as dt
import json
import logging
import math
import os
import subprocess
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.io_utils import (
    check_output_folder,
    is_locked,
    lock_path,
    output_lock,
    publish_folder,
    staged_folder,
    temp_path,
    write_buffered,
    write_text_atomic,
)
from dexemg_cli.model.checkpoint import Checkpoint, build_module, save_checkpoint
from dexemg_cli.model.config import ModelConfig
from dexemg_cli.model.inference import predict_session_effort
from dexemg_cli.model.info import CheckpointInfo, InitProvenance, session_splits
from dexemg_cli.model.network import EMG2Pose
from dexemg_cli.train import distributed as ddp
from dexemg_cli.train.averaging import averaged_state, restore_average, weight_average
from dexemg_cli.train.baselines import (
    fit_mean,
    fit_normalisation,
    fit_rest_pose,
    fit_ridge,
)
from dexemg_cli.train.config import TrainConfig, config_from_dict, dump_train_config
from dexemg_cli.train.data import (
    Dataset,
    FrameRange,
    build_dataset,
    discover,
    limit_dataset,
    split_summary,
)
from dexemg_cli.train.fingertips import fingertip_distance, fingertip_fk
from dexemg_cli.train.plots import plot_loss_curve
from dexemg_cli.train.windows import WindowSampler, augment, masked_effort_l1, masked_l1

MODEL_KINDS = ("emg2pose", "ridge", "mean")
RUN_FILES = ("best.pt", "last.pt", "train_state.pt", "metrics.jsonl", "loss_curve.png",
             "config.toml")


class Reporter(Protocol):
    """Progress sink (the CLI renders it with rich; tests pass None)."""

    def loading(self, fraction: float) -> None: ...
    def epoch_start(self, epoch: int, epochs: int, batches: int) -> None: ...
    def batch(self, loss: float) -> None: ...
    def epoch_end(self, record: dict) -> None: ...


@dataclass
class TrainResult:
    out_dir: Path
    kind: str
    best_path: Path
    last_path: Path
    history: list[dict]
    best_val_mae_rad: float | None
    stop_reason: str
    describe: dict[str, Any] = field(default_factory=dict)
    final_state: dict[str, torch.Tensor] = field(default_factory=dict)  # this rank's weights


def git_commit() -> str:
    """The source checkout's commit, or "" outside a git checkout."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def _threads(config: TrainConfig, world: int) -> int:
    """torch CPU threads per process: optim.threads, else 1. The network's matmuls are small
    (batch 32, 128 hidden), and on a shared two-core machine two intra-op threads trained 7-12x
    slower than one (spin-waiting for a descheduled thread)."""
    return config.optim.threads if config.optim.threads > 0 else 1


def fit_model_config(config: TrainConfig, ds: Dataset) -> ModelConfig:
    """The model configuration with channels, joints and EMG rate taken from the data."""
    try:
        return dataclasses.replace(config.model, channels=ds.channels,
                                   joints=len(ds.joint_names), emg_rate_hz=ds.emg_rate_hz)
    except DexemgError as exc:
        raise DexemgError(f"the data ({ds.channels} channels at {ds.emg_rate_hz:g} Hz) does "
                          f"not fit the model configuration: {exc}") from None


def describe_model(model: ModelConfig) -> dict[str, Any]:
    """Sizes printed by `dexemg train --describe`."""
    net = EMG2Pose(model)
    s, p = model.feature_stride, model.samples_per_frame
    return {
        "parameters": net.parameter_count(),
        "input": f"(B, {model.channels}, {model.window_samples})",
        "features": f"(B, {model.feature_dim}, {model.window_samples // s})",
        "output": f"(B, {model.joints}, {model.window_frames})",
        "emg_rate_hz": model.emg_rate_hz,
        "pose_rate_hz": model.pose_rate_hz,
        "samples_per_frame": p,
        "feature_stride_samples": s,
        "receptive_field_samples": model.receptive_field_samples,
        "receptive_field_ms": 1e3 * model.receptive_field_samples / model.emg_rate_hz,
        "context_samples": model.context_samples,
        "window_ms": 1e3 * model.window_samples / model.emg_rate_hz,
    }


def load_dataset(inputs: Sequence[str | os.PathLike[str]], config: TrainConfig,
                 cache_dir: Path | None, reporter: Reporter | None = None) -> Dataset:
    sources = discover(inputs)

    def spf(rate: float) -> int:
        ratio = rate / config.model.pose_rate_hz
        if rate <= 0 or abs(ratio - round(ratio)) > 1e-6:
            raise DexemgError(f"EMG at {rate:g} Hz is not a whole multiple of the "
                              f"{config.model.pose_rate_hz:g} Hz pose rate")
        return int(round(ratio))

    return build_dataset(sources, spf, config.data, cache_dir, config.optim.seed,
                         reporter.loading if reporter else None)


def evaluate_ranges(ckpt: Checkpoint, ds: Dataset, ranges: Sequence[FrameRange],
                    mode: str = "window") -> float | None:
    """Pooled masked MAE (rad) of `ckpt` over frame ranges (each predicted from its start)."""
    return evaluate_ranges_effort(ckpt, ds, ranges, mode)[0]


def evaluate_ranges_effort(ckpt: Checkpoint, ds: Dataset, ranges: Sequence[FrameRange],
                           mode: str = "window") -> tuple[float | None, float | None]:
    """Pooled masked pose MAE (rad) and grip-effort MAE (share of the maximal grip; None
    without an effort output or labelled frames) over frame ranges."""
    p = ckpt.config.samples_per_frame
    err, count, e_err, e_count = 0.0, 0, 0.0, 0
    for r in ranges:
        s = ds.sessions[r.index]
        emg = np.asarray(s.emg_uV[r.start * p: r.stop * p])
        _, pred, effort = predict_session_effort(ckpt, emg, s.emg_rate_hz, mode=mode)
        n = pred.shape[0]
        mask = np.asarray(s.mask[r.start: r.start + n], bool)
        lab = np.asarray(s.labels_rad[r.start: r.start + n])
        err += float(np.abs(pred[mask] - lab[mask]).sum())
        count += int(mask.sum()) * lab.shape[1]
        if effort is not None and s.effort is not None and s.effort_mask is not None:
            em = np.asarray(s.effort_mask[r.start: r.start + n], bool)
            e_err += float(np.abs(effort[em] - np.asarray(s.effort[r.start: r.start + n])[em])
                           .sum())
            e_count += int(em.sum())
    return (err / count if count else None), (e_err / e_count if e_count else None)


def holds_run(folder: Path) -> bool:
    """Whether `folder` holds a training run's files (which --force may replace)."""
    return any((folder / f).exists() for f in RUN_FILES)


def _check_new_run(out_dir: Path, force: bool) -> None:
    """Refuse, before any work, an output a new run may not take."""
    if out_dir.is_dir() and holds_run(out_dir) and not force:
        raise DexemgError(f"{out_dir} already holds a training run; pass --resume to continue "
                          "it or --force to overwrite it")
    staged = temp_path(out_dir)
    if (staged / "train_state.pt").is_file() and not force and not is_locked(lock_path(out_dir)):
        raise DexemgError(f"a run into {out_dir} was killed before it finished (its checkpoints "
                          f"are in {staged}); pass --resume to continue it or --force to start "
                          "afresh")
    check_output_folder(out_dir, force, owned=holds_run, what="training run")


def _resume_dir(out_dir: Path) -> Path:
    """Where the run to resume lives: `out_dir`, or the staging folder of a fresh run that was
    killed before it finished (nothing else knows of that folder)."""
    for folder in (out_dir, temp_path(out_dir)):
        if (folder / "train_state.pt").is_file():
            return folder
    raise DexemgError(f"{out_dir} has no train_state.pt to resume from")


@contextlib.contextmanager
def run_folder(out_dir: Path, resume: bool, force: bool, main: bool) -> Iterator[Path]:
    """The folder a run writes into, published as `out_dir` once the run ends.

    A new run fills a hidden staging folder beside `out_dir` (`.NAME.tmp`) and renames it into
    place when training ends, so a failure leaves nothing and a second writer (another
    `train --force` into the same folder) is refused by the output lock instead of mixing
    files. Ctrl-C after the first checkpoint publishes the run so far (for --resume). --resume
    continues in place. Only rank 0 holds the lock and publishes; other ranks write nothing.
    """
    if not main:
        yield _resume_dir(out_dir) if resume else temp_path(out_dir)
        return
    if not resume:
        _check_new_run(out_dir, force)
    with output_lock(out_dir):
        if resume:
            work = _resume_dir(out_dir)
            yield work
            if work != out_dir:
                publish_folder(work, out_dir, force=False)
            return
        _check_new_run(out_dir, force)

        def keep_for_resume(work: Path) -> None:
            if any(work.glob("*.pt")) and not (out_dir.exists() and any(out_dir.iterdir())):
                publish_folder(work, out_dir, force=False)

        with staged_folder(out_dir, force, on_interrupt=keep_for_resume) as work:
            yield work


_TRAIN_STATE_KEYS = {"model": dict, "optimizer": dict, "epoch": int, "best_val": float,
                     "best_epoch": int, "bad_epochs": int, "kind": str, "history_json": str,
                     "config_json": str}


def _load_train_state(path: Path) -> dict[str, Any]:
    """Read `train_state.pt` for --resume: plain data only, every field present and typed."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for damaged or foreign files
        raise DexemgError(f"{path} is not a readable training state ({type(exc).__name__}); "
                          "start a new run with --force") from None
    bad = ([k for k, t in _TRAIN_STATE_KEYS.items()
            if not isinstance(state.get(k), t | int if t is float else t)]
           if isinstance(state, dict) else ["(not a dictionary)"])
    if bad:
        raise DexemgError(f"{path} is not a dexemg training state (missing or wrong: "
                          f"{', '.join(bad)}); start a new run with --force")
    try:
        json.loads(state["history_json"])
        json.loads(state["config_json"])
    except json.JSONDecodeError as exc:
        raise DexemgError(f"{path} is a damaged training state ({exc})") from None
    return state


def _info(config: TrainConfig, ds: Dataset, kind: str, **extra: Any) -> CheckpointInfo:
    """Provenance of a checkpoint trained now; `extra`: further CheckpointInfo fields (epoch,
    limit_s, hand, init)."""
    return CheckpointInfo(
        package_version=__version__, git_commit=git_commit(), kind=kind,
        created_utc=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        train_config=config.to_dict(),
        sessions=session_splits({split: [ds.sessions[r.index].session_id for r in ranges]
                                 for split, ranges in (("train", ds.train), ("val", ds.val),
                                                       ("test", ds.test))}),
        subjects=tuple(sorted({ds.sessions[r.index].subject_id for r in ds.train})),
        split=split_summary(ds, config.data),
        **extra,
    )


def _write_json_lines(path: Path, rows: list[dict]) -> None:
    write_text_atomic(path, "".join(json.dumps(r) + "\n" for r in rows), force=True)


def train(inputs: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
          config: TrainConfig, kind: str = "emg2pose", *, resume: bool = False,
          force: bool = False, device: str = "auto", time_budget_s: float | None = None,
          epochs: int | None = None, reporter: Reporter | None = None,
          init: Checkpoint | None = None, limit_s: float | None = None,
          convert_init: bool = False) -> TrainResult:
    """Train and write the run folder; returns where everything went and the history.

    `init`: fine-tune this EMG2Pose checkpoint (its model configuration, rest pose and
    weights; the normalisation is re-fitted on the new data) instead of starting from random
    weights; it must be for the hand the sessions are labelled for (`convert_init`: convert
    it where a known mapping exists). `limit_s`: use only the first limit_s seconds of the
    training sessions. Every checkpoint records the labels' hand (`info.hand`).
    """
    if kind not in MODEL_KINDS:
        raise DexemgError(f"unknown model {kind!r}; choose from {', '.join(MODEL_KINDS)}")
    out = Path(out_dir)
    info, dev = ddp.init_distributed(device)
    try:
        with run_folder(out, resume, force, info.main) as work:
            result = _train_into(work, inputs, config, kind, info, dev, resume=resume,
                                 time_budget_s=time_budget_s, epochs=epochs, reporter=reporter,
                                 init=init, limit_s=limit_s,
                                 convert_init=convert_init)
        return dataclasses.replace(result, out_dir=out, best_path=out / result.best_path.name,
                                   last_path=out / result.last_path.name)
    finally:
        ddp.shutdown(info)


def _labels_hand(ds: Dataset) -> dict[str, Any] | None:
    """The one hand every session's labels belong to (its fingerprint), or None (no robot)."""
    from dexemg_cli.model.hand import check_labels_hand, labels_hand
    from dexemg_cli.session import Session

    hands = {}
    for s in ds.sessions:
        with Session(s.path) as session:
            hands[s.path.name] = labels_hand(session.metadata, tuple(s.joint_names))
    return check_labels_hand(hands)


def _train_into(out: Path, inputs: Sequence[str | os.PathLike[str]], config: TrainConfig,
                kind: str, info: Any, dev: Any, *, resume: bool, time_budget_s: float | None,
                epochs: int | None, reporter: Reporter | None, init: Checkpoint | None,
                limit_s: float | None, convert_init: bool = False) -> TrainResult:
    """`train`, writing into the folder `out` (the staging folder of a new run)."""
    config, kind, state = _run_config(out, config, kind, info, resume=resume, epochs=epochs,
                                      init=init)
    torch.set_num_threads(_threads(config, info.world))
    ds = _load_run_data(out, inputs, config, info, reporter, limit_s)
    init, extra = _run_provenance(ds, init, limit_s, convert_init)
    model_cfg = fit_model_config(config, ds)
    if kind == "emg2pose":
        # the effort head is trained only where a label exists; no label, no head
        effort = config.optim.effort_weight > 0 and ds.has_effort(ds.train)
        model_cfg = dataclasses.replace(model_cfg, effort_head=effort)
    config = dataclasses.replace(config, model=model_cfg)
    p = model_cfg.samples_per_frame
    emg_mean, emg_std = fit_normalisation(ds, ds.train, p)
    rest = fit_rest_pose(ds, ds.train) if init is None else np.asarray(init.rest_pose_rad)
    if info.main:
        write_text_atomic(out / "config.toml", dump_train_config(config), force=True)
    if kind != "emg2pose":
        return _train_baseline(kind, ds, config, out, emg_mean, emg_std, rest, info, extra)
    init_module = None if init is None else init.module
    assert init is None or init_module is not None  # an emg2pose checkpoint has its network
    init_state = None if init_module is None else init_module.state_dict()
    return _train_network(ds, config, out, emg_mean, emg_std, rest, info, dev, state,
                          time_budget_s, reporter, init_state, extra)


def _run_config(out: Path, config: TrainConfig, kind: str, info: Any, *, resume: bool,
                epochs: int | None, init: Checkpoint | None
                ) -> tuple[TrainConfig, str, dict | None]:
    """(config, kind, saved state) of the run: a resumed run's own, then --epochs, then an
    --init checkpoint's model configuration."""
    state = None
    if resume:
        state = _load_train_state(out / "train_state.pt")
        config = config_from_dict(json.loads(state["config_json"]))
        kind = state["kind"]
    ddp.barrier(info)
    if epochs is not None:
        config = config.with_overrides(epochs=epochs)
    if init is not None:
        if init.kind != "emg2pose" or kind != "emg2pose":
            raise DexemgError("--init fine-tunes an emg2pose checkpoint into an emg2pose "
                              f"model (got {init.kind} → {kind})")
        config = dataclasses.replace(config, model=init.config)
    return config, kind, state


def _load_run_data(out: Path, inputs: Sequence[str | os.PathLike[str]], config: TrainConfig,
                   info: Any, reporter: Reporter | None, limit_s: float | None) -> Dataset:
    """The dataset: rank 0 decodes (and caches) it first, the other ranks read the cache;
    cut to `limit_s` seconds where given."""
    cache = out / "cache" if config.data.cache else None
    if info.main:
        ds = load_dataset(inputs, config, cache, reporter)
        if not ds.val:
            logging.getLogger(__name__).warning(
                "no validation data: every session is in the training split (one session "
                "group, val_fraction 0 or a manifest without 'val'); checkpoints are chosen "
                "on the training loss. Add a 'val' split or set [data] val_mode = \"time\".")
        ddp.barrier(info)
    else:
        ddp.barrier(info)
        ds = load_dataset(inputs, config, cache, None)
    if limit_s is not None:
        ds = limit_dataset(ds, limit_s, config.data.val_fraction, config.model.pose_rate_hz)
    return ds


def _run_provenance(ds: Dataset, init: Checkpoint | None, limit_s: float | None,
                    convert_init: bool) -> tuple[Checkpoint | None, dict[str, Any]]:
    """The --init checkpoint matched to the labels' hand, and the CheckpointInfo fields every
    checkpoint of the run records beyond the common ones (limit_s, hand, init)."""
    extra: dict[str, Any] = {"limit_s": limit_s} if limit_s is not None else {}
    hand = _labels_hand(ds)
    if hand is not None:
        extra["hand"] = hand
    if init is not None:
        if hand is not None:
            from dexemg_cli.model.hand import match_hand

            init = match_hand(init, hand, "the checkpoint to fine-tune", convert_init).ckpt
        _check_init(init, ds)
        extra["init"] = InitProvenance.of(init.info)
    return init, extra


def _check_init(init: Checkpoint, ds: Dataset) -> None:
    if tuple(init.joint_names) != tuple(ds.joint_names):
        raise DexemgError("the --init checkpoint predicts other joints than the sessions are "
                          "labelled with; calibrate on sessions retargeted to the same hand")
    if init.config.channels != ds.channels or abs(init.config.emg_rate_hz - ds.emg_rate_hz) \
            > 1e-6 * ds.emg_rate_hz:
        raise DexemgError(f"the --init checkpoint expects {init.config.channels} channels at "
                          f"{init.config.emg_rate_hz:g} Hz, the sessions have {ds.channels} "
                          f"at {ds.emg_rate_hz:g} Hz")


def _train_baseline(kind: str, ds: Dataset, config: TrainConfig, out: Path, emg_mean: np.ndarray,
                    emg_std: np.ndarray, rest: np.ndarray, info: ddp.DistInfo,
                    extra: dict[str, Any] | None = None) -> TrainResult:
    t0 = time.perf_counter()
    meta = _info(config, ds, kind, **(extra or {}))
    if kind == "ridge":
        ckpt = fit_ridge(ds, ds.train, config.model, config.ridge, emg_mean, emg_std, rest, meta)
    else:
        ckpt = fit_mean(ds, ds.train, config.model, emg_mean, emg_std, rest, meta)
    val, val_effort = evaluate_ranges_effort(ckpt, ds, ds.val) if ds.val else (None, None)
    train_mae, train_effort = evaluate_ranges_effort(ckpt, ds, ds.train)
    record = {"epoch": 1, "train_loss_rad": train_mae, "val_mae_rad": val,
              "train_effort_mae": train_effort, "val_effort_mae": val_effort,
              "time_s": time.perf_counter() - t0}
    ckpt = dataclasses.replace(ckpt, info=dataclasses.replace(ckpt.info, epoch=1,
                                                              val_mae_rad=val))
    if info.main:
        save_checkpoint(ckpt, out / "best.pt", force=True)
        save_checkpoint(ckpt, out / "last.pt", force=True)
        _write_json_lines(out / "metrics.jsonl", [record])
    return TrainResult(out, kind, out / "best.pt", out / "last.pt", [record], val, "fitted")


def _checkpoint(net: EMG2Pose, config: TrainConfig, ds: Dataset, emg_mean: np.ndarray,
                emg_std: np.ndarray, rest: np.ndarray, **extra: Any) -> Checkpoint:
    module = build_module(config.model, rest, {k: v.detach().cpu() for k, v in
                                               net.state_dict().items()})
    return Checkpoint("emg2pose", config.model, ds.joint_names, emg_mean, emg_std, rest, module,
                      {}, _info(config, ds, "emg2pose", **extra))


@dataclass
class _Progress:
    """What survives an epoch (and a resume): the history and the early-stopping state."""

    history: list[dict] = field(default_factory=list)
    best_val: float = math.inf
    best_epoch: int = 0
    bad_epochs: int = 0
    next_epoch: int = 1

    def score_epoch(self, score: float, epoch: int) -> bool:
        """Early-stopping bookkeeping of one epoch's score; whether it beat the best so far."""
        improved = score < self.best_val - 1e-9
        if improved:
            self.best_val, self.best_epoch, self.bad_epochs = score, epoch, 0
        else:
            self.bad_epochs += 1
        return improved

    def stop_reason(self, out_of_time: bool, patience: int) -> str | None:
        """Why training ends after this epoch (time budget, early stop), or None."""
        if out_of_time:
            return "time budget"
        if patience and self.bad_epochs >= patience:
            return f"early stop (no improvement for {patience} epochs)"
        return None


@dataclass(frozen=True)
class _EpochPlan:
    """One epoch's random draws, from (seed, epoch, rank) alone so a resume redraws them."""

    items: list[tuple[int, int]]
    shifts: np.ndarray
    truth: np.ndarray
    mine: np.ndarray
    gen: torch.Generator


def _windows_per_epoch(o: Any, ds: Dataset, mcfg: ModelConfig, world: int) -> int:
    """Windows per epoch (each labelled frame about once by default), whole batches per rank."""
    per_epoch = o.windows_per_epoch or max(o.batch_size, ds.labelled_frames(ds.train)
                                           // mcfg.window_frames)
    return int(math.ceil(per_epoch / (world * o.batch_size))) * world * o.batch_size


def _plan_epoch(config: TrainConfig, sampler: WindowSampler, per_epoch: int, epoch: int,
                info: ddp.DistInfo) -> _EpochPlan:
    o = config.optim
    rng = np.random.default_rng([o.seed, epoch])
    items = sampler.random_starts(per_epoch, rng)
    ts = config.augment.time_shift_samples
    shifts = rng.integers(-ts, ts + 1, per_epoch) if ts else np.zeros(per_epoch, np.int64)
    truth = rng.random(per_epoch) < o.truth_start_prob
    gen = torch.Generator().manual_seed(int(o.seed) * 1_000_003 + epoch * 1009 + info.rank)
    return _EpochPlan(items, shifts, truth, np.arange(info.rank, per_epoch, info.world), gen)


def _new_network(mcfg: ModelConfig, rest: np.ndarray, seed: int, dev: torch.device,
                 init_state: dict[str, torch.Tensor] | None) -> EMG2Pose:
    """A fresh network (seeded), or one starting from `init_state` (fine-tuning)."""
    torch.manual_seed(seed)
    net = EMG2Pose(mcfg)
    if init_state is not None:
        # a checkpoint without an effort head fine-tunes into one with a fresh head
        missing, unexpected = net.load_state_dict(init_state, strict=False)
        if unexpected or any(not k.startswith("effort_head.") for k in missing):
            net.load_state_dict(init_state)  # raises with torch's own description
    net.rest_pose_rad.copy_(torch.as_tensor(rest, dtype=torch.float32))
    return net.to(dev)


def _plateau(opt: torch.optim.Optimizer, o: Any):
    """Halve the learning rate after `lr_patience` epochs without improvement, down to lr/100."""
    if not o.lr_patience:
        return None
    return torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="min", factor=0.5, patience=o.lr_patience - 1, threshold=1e-9,
        threshold_mode="abs", cooldown=0, min_lr=o.lr * 1e-2)


def _restore(state: dict | None, net: EMG2Pose, opt: torch.optim.Optimizer, plateau,
             path: Path, average: AveragedModel | None = None) -> _Progress:
    """Weights, optimiser, plateau, weight average and progress from a train_state.pt read
    from `path`."""
    if state is None:
        return _Progress()
    try:
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        if plateau is not None and isinstance(state.get("plateau"), dict):
            plateau.load_state_dict(state["plateau"])
        if average is not None:
            if not isinstance(state.get("average"), dict):
                raise KeyError("average")  # a run begun without averaging
            restore_average(average, state["average"])
    except (RuntimeError, ValueError, KeyError) as exc:
        raise DexemgError(f"{path} does not fit this run's network "
                          f"({str(exc).splitlines()[0][:120]}); start anew with --force"
                          ) from None
    return _Progress(list(json.loads(state["history_json"])), state["best_val"],
                     state["best_epoch"], state["bad_epochs"], int(state["epoch"]) + 1)


def _autocast(dev: torch.device, enabled: bool):
    """Mixed precision for the encoder: float16 on CUDA, bfloat16 on CPU (the same code path,
    so a CPU test covers the GPU recipe); the decoder recurrence always runs in float32."""
    dtype = torch.float16 if dev.type == "cuda" else torch.bfloat16
    return torch.autocast(dev.type, dtype=dtype, enabled=enabled)


def _loss(model: torch.nn.Module, batch: Any, plan: _EpochPlan, idx: np.ndarray,
          config: TrainConfig, fk: Any, rest_t: torch.Tensor, dev: torch.device
          ) -> tuple[torch.Tensor, float | None]:
    """Masked L1 (+ fingertip distance, + weighted effort L1) of one augmented batch, and the
    effort L1 alone (None without an effort head)."""
    o = config.optim
    x = augment(batch.emg, config.augment, plan.gen).to(dev)
    use_truth = torch.from_numpy(plan.truth[idx]) & batch.start_known
    start = batch.start_pose + o.start_noise_rad * torch.randn(batch.start_pose.shape,
                                                               generator=plan.gen)
    theta0 = torch.where(use_truth[:, None], start, rest_t).to(dev)
    with _autocast(dev, o.amp):
        pred, effort = model(x, theta0, config.model.context_samples, with_effort=True)
        pred = pred.transpose(1, 2).float()
    labels, mask = batch.labels.to(dev), batch.mask.to(dev)
    loss = masked_l1(pred, labels, mask)
    if fk is not None:
        loss = loss + o.fingertip_weight * fingertip_distance(fk.to(dev), pred, labels, mask)
    effort_l1 = None
    if effort is not None:
        e_loss = masked_effort_l1(effort.float(), batch.effort.to(dev), batch.effort_mask.to(dev))
        loss = loss + o.effort_weight * e_loss
        effort_l1 = float(e_loss.detach())
    return loss, effort_l1


def _train_epoch(model: torch.nn.Module, net: EMG2Pose, opt: torch.optim.Optimizer,
                 scaler: torch.amp.GradScaler, sampler: WindowSampler, plan: _EpochPlan,
                 config: TrainConfig, fk: Any, rest_t: torch.Tensor, dev: torch.device,
                 info: ddp.DistInfo, deadline: float | None, reporter: Reporter | None,
                 average: AveragedModel | None = None) -> tuple[float, int, bool, float | None]:
    """One pass over the epoch's windows: (mean train loss, batches done, out of time, mean
    effort L1 of this rank or None without an effort head); `average` (the weight average,
    or None) follows every optimiser step."""
    o = config.optim
    model.train()
    loss_sum, n_done, out_of_time = 0.0, 0, False
    effort_sum, effort_n = 0.0, 0
    for b in range(len(plan.mine) // o.batch_size):
        idx = plan.mine[b * o.batch_size: (b + 1) * o.batch_size]
        batch = sampler.batch([plan.items[i] for i in idx], plan.shifts[idx])
        loss, effort_l1 = _loss(model, batch, plan, idx, config, fk, rest_t, dev)
        if effort_l1 is not None:
            effort_sum, effort_n = effort_sum + effort_l1, effort_n + 1
        opt.zero_grad(set_to_none=True)
        scaler.scale(loss).backward()
        if o.grad_clip > 0:
            scaler.unscale_(opt)
            torch.nn.utils.clip_grad_norm_(net.parameters(), o.grad_clip)
        scaler.step(opt)
        scaler.update()
        if average is not None:
            average.update_parameters(net)
        loss_sum += float(loss.detach())
        n_done += 1
        if reporter and info.main:
            reporter.batch(float(loss.detach()))
        out_of_time = deadline is not None and time.perf_counter() > deadline
        if ddp.any_rank(info, out_of_time, dev):
            out_of_time = True
            break
    train_loss = loss_sum / max(n_done, 1)
    if info.active:
        train_loss = ddp.broadcast_floats(info, [train_loss], dev)[0]
    return train_loss, n_done, out_of_time, (effort_sum / effort_n if effort_n else None)


def _validate(net: EMG2Pose, config: TrainConfig, ds: Dataset, emg_mean: np.ndarray,
              emg_std: np.ndarray, rest: np.ndarray, info: ddp.DistInfo, dev: torch.device,
              meta: dict[str, Any]) -> tuple[Checkpoint | None, float | None, float | None]:
    """The epoch's checkpoint (rank 0), its validation MAE, agreed on by every rank, and its
    validation effort MAE (rank 0; None without an effort head or labelled val frames)."""
    ckpt, val, val_effort = None, None, None
    if info.main:
        ckpt = _checkpoint(net, config, ds, emg_mean, emg_std, rest, **meta)
        val, val_effort = evaluate_ranges_effort(ckpt, ds, ds.val) if ds.val else (None, None)
    flag = ddp.broadcast_floats(info, [math.nan if val is None else val], dev)[0]
    return ckpt, (None if math.isnan(flag) else flag), val_effort


def _save_epoch(out: Path, ckpt: Checkpoint, val: float | None, improved: bool, net: EMG2Pose,
                opt: torch.optim.Optimizer, plateau, prog: _Progress, epoch: int,
                config: TrainConfig, average: AveragedModel | None = None) -> None:
    """last.pt, best.pt when improved, train_state.pt (atomic), metrics.jsonl, the curve."""
    ckpt = dataclasses.replace(ckpt, info=dataclasses.replace(ckpt.info, val_mae_rad=val))
    save_checkpoint(ckpt, out / "last.pt", force=True)
    if improved:
        save_checkpoint(ckpt, out / "best.pt", force=True)
    write_buffered(out / "train_state.pt", lambda f: torch.save({
            "model": {k: v.detach().cpu() for k, v in net.state_dict().items()},
            "optimizer": opt.state_dict(), "epoch": epoch, "best_val": prog.best_val,
            "best_epoch": prog.best_epoch, "bad_epochs": prog.bad_epochs, "kind": "emg2pose",
            **({"plateau": plateau.state_dict()} if plateau is not None else {}),
            **({"average": averaged_state(average)} if average is not None else {}),
            "history_json": json.dumps(prog.history),
            "config_json": json.dumps(config.to_dict()),
        }, f), force=True)
    _write_json_lines(out / "metrics.jsonl", prog.history)
    plot_loss_curve(prog.history, out / "loss_curve.png")


def _sampler(ds: Dataset, mcfg: ModelConfig, emg_mean: np.ndarray, emg_std: np.ndarray,
             rest: np.ndarray) -> WindowSampler:
    """The training windows; DexemgError when no session is one window long."""
    sampler = WindowSampler(ds, ds.train, mcfg, emg_mean, emg_std, rest)
    if sampler.empty:
        raise DexemgError(
            f"no training session is at least one window long ({mcfg.window_frames} frames = "
            f"{mcfg.window_samples / mcfg.emg_rate_hz:g} s)"
        )
    return sampler


def _train_network(ds: Dataset, config: TrainConfig, out: Path, emg_mean: np.ndarray,
                   emg_std: np.ndarray, rest: np.ndarray, info: ddp.DistInfo,
                   dev: torch.device, state: dict | None, time_budget_s: float | None,
                   reporter: Reporter | None,
                   init_state: dict[str, torch.Tensor] | None = None,
                   extra: dict[str, Any] | None = None) -> TrainResult:
    """Epochs of training, validation and checkpointing until epochs, time or patience end."""
    o, mcfg = config.optim, config.model
    sampler = _sampler(ds, mcfg, emg_mean, emg_std, rest)
    net = _new_network(mcfg, rest, o.seed, dev, init_state)
    opt = torch.optim.Adam(net.parameters(), lr=o.lr, weight_decay=o.weight_decay)
    plateau = _plateau(opt, o)
    scaler = torch.amp.GradScaler(dev.type, enabled=o.amp and dev.type == "cuda")
    per_epoch = _windows_per_epoch(o, ds, mcfg, info.world)
    average = weight_average(net, o.ema_epochs, per_epoch // (info.world * o.batch_size))
    prog = _restore(state, net, opt, plateau, out / "train_state.pt", average)
    model = DistributedDataParallel(net) if info.active else net
    # what validation, early stopping and the checkpoints see
    kept = net if average is None else cast(EMG2Pose, average.module)
    fk = fingertip_fk(ds.joint_names) if o.fingertip_weight > 0 else None
    rest_t = torch.as_tensor(rest, dtype=torch.float32)
    t_start = time.perf_counter()
    deadline = None if time_budget_s is None else t_start + time_budget_s
    stop_reason = "epochs"
    for epoch in range(prog.next_epoch, o.epochs + 1):
        plan = _plan_epoch(config, sampler, per_epoch, epoch, info)
        if reporter and info.main:
            reporter.epoch_start(epoch, o.epochs, len(plan.mine) // o.batch_size)
        t_epoch = time.perf_counter()
        train_loss, n_done, out_of_time, train_effort = _train_epoch(
            model, net, opt, scaler, sampler, plan, config, fk, rest_t, dev, info, deadline,
            reporter, average)
        train_s = time.perf_counter() - t_epoch
        ckpt, val, val_effort = _validate(kept, config, ds, emg_mean, emg_std, rest, info, dev,
                                          {"epoch": epoch, **(extra or {})})
        score = val if val is not None else train_loss
        improved = prog.score_epoch(score, epoch)
        if plateau is not None:
            plateau.step(score)
        prog.history.append({
            "epoch": epoch, "train_loss_rad": train_loss, "val_mae_rad": val,
            "train_effort_l1": train_effort, "val_effort_mae": val_effort,
            "best_epoch": prog.best_epoch, "lr": opt.param_groups[0]["lr"], "batches": n_done,
            "windows_per_s": n_done * o.batch_size * info.world / max(train_s, 1e-9),
            "epoch_s": time.perf_counter() - t_epoch,
            "elapsed_s": time.perf_counter() - t_start})
        if info.main:
            assert ckpt is not None  # rank 0 made one
            _save_epoch(out, ckpt, val, improved, net, opt, plateau, prog, epoch, config,
                        average)
            if reporter:
                reporter.epoch_end(prog.history[-1])
        reason = prog.stop_reason(out_of_time, o.patience)
        if reason is not None:
            stop_reason = reason
            break
    ddp.barrier(info)
    best = prog.best_val if ds.val and math.isfinite(prog.best_val) else None
    return TrainResult(out, "emg2pose", out / "best.pt", out / "last.pt", prog.history, best,
                       stop_reason, describe_model(mcfg),
                       {k: v.detach().cpu().clone() for k, v in net.state_dict().items()})

"""Run checkpoints over whole sessions, align predictions to labels, and build the results.

Predictions are evaluated on the model's own pose-frame grid (evenly spaced, so velocity, jerk
and lag are well defined); labels are aligned to it by `dexemg_cli.session.labels`, the rule
training uses, with the masking and gap settings recorded in the checkpoint.
"""

from __future__ import annotations

import functools
import operator
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.evaluate import metrics as M
from dexemg_cli.evaluate.report import REPORT_FORMAT
from dexemg_cli.evaluate.results import (
    EvalResults,
    FrameCounts,
    ModelResult,
    RidgePenalty,
    SessionScore,
    SessionSummary,
    Speed,
    TrainingProvenance,
)
from dexemg_cli.io_utils import atomic_output_folder
from dexemg_cli.model.finite import (
    check_prediction_share,
    nonfinite_rows,
    zero_nonfinite_emg,
)
from dexemg_cli.session.labels import MAX_LABEL_GAP_S, align_labels, label_validity

if TYPE_CHECKING:
    from dexemg_cli.model.checkpoint import Checkpoint
    from dexemg_cli.session import Session

LABEL_TOPICS = ("/robot/joint_targets", "/glove/joint_angles")
MODES = ("window", "stream")


@dataclass(frozen=True)
class SessionData:
    """What evaluation needs from one session file, read once.

    emg_t_ns (n,), emg_uV (n, C); label_t_ns (m,), label_rad (m, J) in label_names order,
    label_valid (m,) (not held or flagged in collision by the retargeter, finite).
    """

    path: Path
    session_id: str
    subject_id: str
    duration_s: float
    emg_t_ns: np.ndarray
    emg_uV: np.ndarray
    emg_rate_hz: float
    label_topic: str
    label_t_ns: np.ndarray
    label_names: tuple[str, ...]
    label_rad: np.ndarray
    label_valid: np.ndarray
    segments: tuple
    metadata: dict = field(default_factory=dict)
    effort_t_ns: np.ndarray | None = None  # /label/grip_effort times, None without the label
    effort: np.ndarray | None = None  # (k,) effort in [0, 1] of the user's maximal grip


@dataclass(frozen=True)
class ModelRun:
    """One checkpoint over the sessions: frames per session plus timings."""

    name: str
    checkpoint: Path
    kind: str
    joint_names: tuple[str, ...]
    frames: tuple[M.EvalFrames, ...]
    pred_t_ns: tuple[np.ndarray, ...]
    pred_rad: tuple[np.ndarray, ...]
    inference_s: float
    frame_counts: tuple[FrameCounts, ...] = ()  # per session, from `scored_frames`
    has_effort: bool = False  # the checkpoint decodes grip effort
    effort_pred: tuple[np.ndarray | None, ...] = ()  # per session (m,), None without a head
    effort_label: tuple[np.ndarray | None, ...] = ()  # per session (m,), None without a label
    effort_valid: tuple[np.ndarray | None, ...] = ()  # per session (m,) bool


def _label_topic_for(session, wanted: Sequence[str] | None) -> str:
    """The label topic: robot joint targets, else human joint angles, matching the model."""
    available = [t for t in LABEL_TOPICS if session.has_topic(t)]
    if not available:
        raise DexemgError(
            f"{session.path} has no labels (/robot/joint_targets or /glove/joint_angles); "
            f"run `dexemg retarget {session.path}` first"
        )
    if wanted is None:
        return available[0]
    for topic in available:
        names = (session.joint_targets().names if topic == "/robot/joint_targets"
                 else session.joint_positions(topic).names)
        if set(wanted) <= set(names):
            return topic
    raise DexemgError(
        f"{session.path}: no label topic has the model's joints ({wanted[0]}, …); "
        "the model was trained for another hand"
    )


def load_session_data(
    path: str | Path,
    joint_names: Sequence[str] | None = None,
    require_segments: bool = True,
    mask_in_collision: bool = True,
    mask_held: bool = True,
) -> SessionData:
    """Read EMG, labels and segments of one session (DexemgError for anything unusable).

    Label frames the retargeter held (missing keypoints) or flagged in collision are unusable,
    the same frames training masks (both flags as the checkpoint was trained).
    """
    from dexemg_cli.session import Session

    path = Path(path)
    session = Session(path)
    try:
        if not session.has_topic("/emg/raw"):
            raise DexemgError(f"{path} has no /emg/raw; nothing to run the model on")
        topic = _label_topic_for(session, joint_names)
        label_t, names, q, valid = _read_labels(session, topic, mask_held, mask_in_collision)
        if len(label_t) == 0:
            raise DexemgError(f"{path}: {topic} is empty; no labels to evaluate against")
        segments = tuple(session.segments())
        if require_segments and not segments:
            raise DexemgError(
                f"{path} has no /task/segment annotations, so there are no per-task figures; "
                "pass --allow-unsegmented to evaluate it anyway"
            )
        emg_t, emg = session.emg()
        if len(emg_t) == 0:
            raise DexemgError(f"{path}: /emg/raw holds no samples")
        effort = session.grip_effort()
        meta = session.metadata or {}
        return SessionData(
            path=path,
            session_id=str(meta.get("session_id", path.stem)),
            subject_id=str(meta.get("subject_id", "")),
            duration_s=float((emg_t[-1] - emg_t[0]) / 1e9),
            emg_t_ns=emg_t,
            emg_uV=emg,
            emg_rate_hz=float(session.emg_rate_hz),
            label_topic=topic,
            label_t_ns=np.asarray(label_t, np.int64),
            label_names=tuple(names),
            label_rad=np.asarray(q, np.float64),
            label_valid=np.asarray(valid, bool),
            segments=segments,
            metadata=dict(meta),
            effort_t_ns=None if effort is None else effort.t_ns,
            effort=None if effort is None else effort.effort,
        )
    finally:
        session.close()


def _read_labels(session: Session, topic: str, mask_held: bool, mask_in_collision: bool
                 ) -> tuple[np.ndarray, tuple[str, ...], np.ndarray, np.ndarray]:
    """(t_ns (m,), joint names, angles_rad (m, J), usable (m,)) of the label topic."""
    if topic == "/robot/joint_targets":
        tg = session.joint_targets()
        valid = label_validity(tg.positions_rad, tg.held if mask_held else None,
                               tg.in_collision if mask_in_collision else None)
        return tg.t_ns, tg.names, tg.positions_rad, valid
    jp = session.joint_positions(topic)
    q = jp.positions_rad
    # emg2pose convention: a frame whose angles are all ≈ 0 is an IK failure.
    return jp.t_ns, jp.names, q, label_validity(q) & ~np.all(np.abs(q) < 1e-6, axis=1)


def label_rules(ckpt: Checkpoint) -> tuple[bool, bool, float]:
    """(mask_held, mask_in_collision, max_label_gap_s) the checkpoint was trained with.

    Evaluation scores exactly the frames training would have used; checkpoints without a
    recorded training configuration get the training defaults.
    """
    data = ckpt.info.train_data_rules
    return (bool(data.get("mask_held", True)), bool(data.get("mask_in_collision", True)),
            float(data.get("max_label_gap_s", MAX_LABEL_GAP_S)))


def training_provenance(ckpt: Checkpoint) -> TrainingProvenance:
    """What a checkpoint says it was trained on: split mode, sessions and subjects per split."""
    info, split = ckpt.info, ckpt.info.split
    ridge = None
    if ckpt.kind == "ridge":
        selection = ckpt.baseline.get("alpha_selection")
        ridge = RidgePenalty(ckpt.baseline.get("alpha"),
                             selection.get("folds") if isinstance(selection, dict) else None)
    return TrainingProvenance(
        split_mode=None if split is None else split.mode,
        val_fraction=None if split is None else split.val_fraction,
        sessions=None if info.sessions is None else info.sessions.to_dict(),
        subjects=None if info.subjects is None else list(info.subjects),
        train_frames=(split.labelled_frames("train") or None) if split is not None else None,
        val_frames=(split.labelled_frames("val") or None) if split is not None else None,
        epoch=info.epoch,
        ridge=ridge,
    )


def members_provenance(members: Sequence[Checkpoint]) -> TrainingProvenance:
    """An ensemble's training provenance: its first member's, with the sessions any member
    trained on counted as training (draws split their data by seed, so one member's
    validation session may be another's training session)."""
    first = training_provenance(members[0])
    splits = [m.info.sessions.to_dict() for m in members if m.info.sessions is not None]
    if len(members) == 1 or len(splits) != len(members):
        return first
    train = sorted({s for split in splits for s in split.get("train", [])})
    sessions = {"train": train}
    for key in ("val", "test"):
        common = set.intersection(*(set(split.get(key, [])) for split in splits)) - set(train)
        sessions[key] = sorted(common)
    return replace(first, sessions=sessions)


def _check_compatible(ckpt, data: SessionData) -> None:
    cfg = ckpt.config
    if int(cfg.channels) != data.emg_uV.shape[1]:
        raise DexemgError(
            f"the model expects {cfg.channels} EMG channels but {data.path.name} has "
            f"{data.emg_uV.shape[1]}; evaluate it with a model trained on this armband"
        )
    if abs(float(cfg.emg_rate_hz) - data.emg_rate_hz) > 1e-3 * float(cfg.emg_rate_hz):
        raise DexemgError(
            f"the model expects EMG at {cfg.emg_rate_hz:g} Hz but {data.path.name} is at "
            f"{data.emg_rate_hz:g} Hz"
        )


def run_model(
    checkpoint: str | Path,
    sessions: Sequence[SessionData],
    mode: str = "window",
    name: str | None = None,
    members: Sequence[Checkpoint] = (),
) -> ModelRun:
    """Predict every session with one model and align the labels to its frames.

    `members`: the model's checkpoints already loaded (and checked against the labels' hand),
    one, or an ensemble's decoding together (every frame the mean of theirs); none: the file
    `checkpoint` is read (an ensemble file as its members)."""
    from dexemg_cli.model import load_models
    from dexemg_cli.model.ensemble import predict_members

    if mode not in MODES:
        raise DexemgError(f"unknown mode {mode!r}; use one of {', '.join(MODES)}")
    members = tuple(members) or load_models(checkpoint)
    ckpt = members[0]
    joints = tuple(ckpt.joint_names)
    frames, pred_ts, preds, counts_all = [], [], [], []
    e_pred: list[np.ndarray | None] = []
    e_label: list[np.ndarray | None] = []
    e_valid: list[np.ndarray | None] = []
    inference_s = 0.0
    for data in sessions:
        cols = _label_columns(ckpt, data)
        emg_uV, emg_ok = zero_nonfinite_emg(data.emg_uV, ckpt.config.samples_per_frame,
                                            str(data.path))
        t0 = time.perf_counter()
        t_idx, angles, effort = predict_members(members, emg_uV, data.emg_rate_hz, mode=mode)
        inference_s += time.perf_counter() - t0
        t_idx = np.asarray(t_idx, np.int64)
        angles = np.asarray(angles, np.float64)
        t_ns = data.emg_t_ns[np.clip(t_idx, 0, len(data.emg_t_ns) - 1)]
        aligned = align_labels(t_ns, data.label_t_ns, data.label_rad[:, cols],
                               data.label_valid, label_rules(ckpt)[2])
        label = aligned.labels_rad
        valid, counts = scored_frames(aligned.valid, angles, emg_ok,
                                      f"{Path(checkpoint).name} on {data.path.name}")
        counts_all.append(counts)
        frames.append(M.EvalFrames(
            t_ns=t_ns, pred_rad=angles, label_rad=label, valid=valid,
            session=np.zeros(len(t_ns), np.int32), joint_names=joints,
            frame_rate_hz=float(ckpt.config.pose_rate_hz), segments=(data.segments,),
        ))
        pred_ts.append(t_ns)
        preds.append(angles)
        e_pred.append(effort)
        lab, ok = _effort_label(data, t_ns, emg_ok, label_rules(ckpt)[2])
        e_label.append(lab)
        e_valid.append(ok)
    return ModelRun(
        name=name or str(ckpt.kind), checkpoint=Path(checkpoint), kind=str(ckpt.kind),
        joint_names=joints, frames=tuple(frames), pred_t_ns=tuple(pred_ts),
        pred_rad=tuple(preds), inference_s=inference_s, frame_counts=tuple(counts_all),
        has_effort=bool(ckpt.has_effort), effort_pred=tuple(e_pred),
        effort_label=tuple(e_label), effort_valid=tuple(e_valid),
    )


def _label_columns(ckpt: Checkpoint, data: SessionData) -> list[int]:
    """The label columns of the model's joints, in its order; DexemgError where the session
    does not fit the model (channels, rate, joints)."""
    _check_compatible(ckpt, data)
    joints = tuple(ckpt.joint_names)
    missing = [j for j in joints if j not in data.label_names]
    if missing:
        raise DexemgError(
            f"{data.path.name}: labels lack the model's joint(s) {', '.join(missing[:3])}"
        )
    return [data.label_names.index(j) for j in joints]


def _effort_label(data: SessionData, t_ns: np.ndarray, emg_ok: np.ndarray, max_gap_s: float
                  ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The session's grip-effort label on the prediction frames `t_ns` and where it is
    usable (a label and finite EMG); (None, None) without the label."""
    if data.effort is None or data.effort_t_ns is None or not len(data.effort):
        return None, None
    e = align_labels(t_ns, data.effort_t_ns, data.effort[:, None], None, max_gap_s)
    return e.labels_rad[:, 0], e.valid & emg_ok


def run_effort_metrics(run: ModelRun, frames: M.EvalFrames) -> dict:
    """Effort MAE / correlation of one run over all its sessions (concatenated as `frames`),
    or why there are none."""
    from dexemg_cli.evaluate.effort import effort_metrics, unavailable

    if not run.has_effort:
        return unavailable("the model has no effort output (trained before effort, or on "
                           "sessions without a grip-effort label)")
    if all(lab is None for lab in run.effort_label):
        return unavailable("the sessions carry no grip-effort label (/label/grip_effort)")
    preds = [p if p is not None else np.zeros(0) for p in run.effort_pred]
    pred = np.concatenate(preds)
    label = np.concatenate([np.zeros(len(p)) if lab is None else lab
                            for p, lab in zip(preds, run.effort_label, strict=True)])
    valid = np.concatenate([np.zeros(len(p), dtype=np.bool_) if v is None else v
                            for p, v in zip(preds, run.effort_valid, strict=True)])
    return effort_metrics(frames, pred, label, valid)


def scored_frames(label_ok: np.ndarray, pred_rad: np.ndarray, emg_ok: np.ndarray,
                  where: str) -> tuple[np.ndarray, FrameCounts]:
    """(valid (m,), counts): the frames a report scores, labelled frames whose EMG and
    prediction are finite, and how many of each there were. Refuses where more than a small
    share of labelled frames have a non-finite prediction (a broken model, not bad luck)."""
    m = len(label_ok)
    emg_ok = np.concatenate([emg_ok[:m], np.ones(max(m - len(emg_ok), 0), bool)])
    pred_ok = ~nonfinite_rows(pred_rad) if len(pred_rad) else np.ones(m, bool)
    labelled = int(label_ok.sum())
    bad_pred = int((label_ok & ~pred_ok).sum())
    check_prediction_share(bad_pred, labelled, where)
    valid = label_ok & pred_ok & emg_ok
    return valid, FrameCounts(labelled=labelled, scored=int(valid.sum()),
                              nonfinite_prediction=bad_pred,
                              nonfinite_emg=int((label_ok & pred_ok & ~emg_ok).sum()))


def _model_names(checkpoints: Sequence[Path], kinds: Sequence[str]) -> list[str]:
    """Short unique names: the kind, with the file stem where kinds repeat."""
    names = []
    for path, kind in zip(checkpoints, kinds, strict=True):
        name = kind if kinds.count(kind) == 1 else f"{kind}:{path.stem}"
        while name in names:
            name += "'"
        names.append(name)
    return names


def _match_labels_hand(paths: Sequence[Path], ckpts: list, sessions: Sequence[SessionData],
                       convert: bool, progress: Callable[[str], None] | None) -> list:
    """The models (each a tuple of its checkpoints: one, or an ensemble's members), every
    checkpoint checked against (or converted to) the labels' hand."""
    from dexemg_cli.model.hand import check_labels_hand, labels_hand, match_hand

    robot_labels = [s for s in sessions if s.label_topic == "/robot/joint_targets"]
    hand = check_labels_hand({s.path.name: labels_hand(s.metadata, s.label_names)
                              for s in robot_labels})
    if hand is None:
        return ckpts
    out = []
    for path, members in zip(paths, ckpts, strict=True):
        matched = []
        for ckpt in members:
            match = match_hand(ckpt, hand, f"checkpoint {path}", convert)
            if match.negated and progress:
                progress(f"{path.name}: {match.note}")
            matched.append(match.ckpt)
        out.append(tuple(matched))
    return out


@dataclass
class Evaluation:
    """Results (typed; `results.to_json()` is metrics.json) plus the arrays the plots and
    prediction files need."""

    results: EvalResults
    runs: list[ModelRun]
    sessions: list[SessionData]


def evaluate(
    checkpoints: Sequence[str | Path],
    session_paths: Sequence[str | Path],
    mode: str = "window",
    urdf: str | Path | None = None,
    require_segments: bool = True,
    distances: bool = True,
    progress: Callable[[str], None] | None = None,
    convert: bool = False,
) -> Evaluation:
    """Evaluate the first checkpoint (and any baselines after it) on the sessions; an
    ensemble file is one model, its members decoding together.

    Every checkpoint must be for the hand the sessions are labelled for (fingerprints);
    `convert` converts one that differs by a known mapping (exact)."""
    from dexemg_cli.model import load_models

    if not checkpoints:
        raise DexemgError("no model given; pass --model CHECKPOINT")
    if not session_paths:
        raise DexemgError("no session given; pass one or more SESSION.mcap files")
    t_start = time.perf_counter()
    ckpts = [Path(c) for c in checkpoints]
    loaded = [load_models(c) for c in ckpts]  # an ensemble file: its members together
    first = loaded[0][0]
    kinds = [str(m[0].kind) if len(m) == 1 else f"{m[0].kind}-ensemble{len(m)}" for m in loaded]
    names = _model_names(ckpts, kinds)
    mask_held, mask_in_collision, _ = label_rules(first)
    sessions = []
    for p in session_paths:
        if progress:
            progress(f"reading {Path(p).name}")
        sessions.append(load_session_data(p, tuple(first.joint_names), require_segments,
                                          mask_in_collision=mask_in_collision,
                                          mask_held=mask_held))
    loaded = _match_labels_hand(ckpts, loaded, sessions, convert, progress)
    load_s = time.perf_counter() - t_start
    total_s = sum(s.duration_s for s in sessions)
    runs, entries = [], []
    for ckpt_path, name, members in zip(ckpts, names, loaded, strict=True):
        if progress:
            progress(f"running {name}")
        run, entry = _evaluate_model(ckpt_path, name, members, sessions, mode, urdf, distances,
                                     total_s)
        runs.append(run)
        entries.append(entry)
    results = EvalResults(
        format=REPORT_FORMAT,
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        software_version=__version__,
        mode=mode,
        label_topic=sessions[0].label_topic,
        frame_rate_hz=runs[0].frames[0].frame_rate_hz,
        load_s=load_s,
        sessions=tuple(_session_summary(s, f)
                       for s, f in zip(sessions, runs[0].frames, strict=True)),
        models=tuple(entries),
    )
    return Evaluation(results=results, runs=runs, sessions=sessions)


def _evaluate_model(ckpt_path: Path, name: str, members: tuple[Checkpoint, ...],
                    sessions: Sequence[SessionData], mode: str, urdf: str | Path | None,
                    distances: bool, data_s: float) -> tuple[ModelRun, ModelResult]:
    """One model (a checkpoint, or an ensemble's members together) over every session: its
    run (the arrays) and its results, timed."""
    from dexemg_cli.evaluate.kinematics import robot_forward_kinematics

    t0 = time.perf_counter()
    run = run_model(ckpt_path, sessions, mode=mode, name=name, members=members)
    frames = M.concat(run.frames)
    fk = robot_forward_kinematics(run.joint_names, urdf) if distances else None
    metrics = M.compute_metrics(frames, fk=fk)
    effort = run_effort_metrics(run, frames)
    per_session = tuple(_session_score(data, f)
                        for data, f in zip(sessions, run.frames, strict=True))
    eval_s = time.perf_counter() - t0
    return run, ModelResult(
        name=name, checkpoint=str(ckpt_path), kind=run.kind,
        frames=functools.reduce(operator.add, run.frame_counts),
        joint_names=run.joint_names, metrics=metrics, effort=effort,
        per_session=per_session, training=members_provenance(members),
        speed=Speed(inference_s=run.inference_s, eval_s=eval_s, data_s=data_s))


def _session_score(data: SessionData, f: M.EvalFrames) -> SessionScore:
    e = M.angle_errors(f)
    active = M.angle_errors(f, M.active_frame_mask(f))
    tasks = M.task_errors(f)["per_task"]
    return SessionScore(
        path=str(data.path), session_id=data.session_id,
        active_mae_rad=active["mae_rad"], active_frames=active["frames"],
        mae_rad=e["mae_rad"], mae_deg=e["mae_deg"], frames=e["frames"],
        per_task_mae_rad={k: v["mae_rad"] for k, v in tasks.items()})


def _session_summary(s: SessionData, f: M.EvalFrames) -> SessionSummary:
    return SessionSummary(
        path=str(s.path), session_id=s.session_id, subject_id=s.subject_id,
        duration_s=s.duration_s, emg_rate_hz=s.emg_rate_hz,
        emg_channels=int(s.emg_uV.shape[1]), label_topic=s.label_topic,
        label_frames=int(len(s.label_t_ns)), valid_frames=int(f.valid.sum()),
        segments=len(s.segments))


def write_predictions(
    evaluation: Evaluation, out: str | Path, force: bool = False, run_index: int = 0
) -> list[Path]:
    """Copy each session with the model's predictions added as /model/prediction.

    One session: `out` is the new .mcap file. Several: `out` is an existing folder and each
    copy is named `<stem>.pred.mcap`.
    """
    from dexemg_cli.session import Session, SessionWriter

    out = Path(out)
    run = evaluation.runs[run_index]
    if len(evaluation.sessions) == 1:
        targets = [out]
    else:
        if not out.is_dir():
            raise DexemgError(
                f"{out}: with several sessions, --write-predictions takes an existing folder"
            )
        targets = [out / f"{s.path.stem}.pred.mcap" for s in evaluation.sessions]
    for data, target in zip(evaluation.sessions, targets, strict=True):
        if target.resolve() == data.path.resolve():
            raise DexemgError(f"{target} is the input session; write predictions to a new file")
    written: list[Path] = []
    try:
        for data, target, t_ns, pred in zip(evaluation.sessions, targets, run.pred_t_ns,
                                            run.pred_rad, strict=True):
            src = Session(data.path)
            try:
                meta = dict(src.metadata or {})
                meta["prediction"] = {"checkpoint": str(run.checkpoint), "kind": run.kind,
                                      "mode": evaluation.results.mode}
                with SessionWriter(target, metadata=meta, force=force, derived=True) as w:
                    w.copy_from(src, exclude_topics=("/model/prediction",))
                    w.write_joint_positions_batch("/model/prediction", t_ns, run.joint_names,
                                                  pred)
            finally:
                src.close()
            written.append(target)
    except BaseException:
        if not force:  # all or nothing: the copies this run made go too (never older files)
            for path in written:
                path.unlink(missing_ok=True)
        raise
    return written


def is_report(folder: Path) -> bool:
    """Whether `folder` holds an earlier report (which --force may replace)."""
    return (folder / "metrics.json").is_file()


def write_report(evaluation: Evaluation, out_dir: str | Path, force: bool = False) -> dict:
    """metrics.json, report.md, report.html and the PNG figures into out_dir, all or nothing:
    written into a temporary folder beside it, renamed into place once complete."""
    from dexemg_cli.evaluate import report

    out_dir = Path(out_dir)
    with atomic_output_folder(out_dir, force, owned=is_report, what="report") as tmp:
        figures = draw_figures(evaluation, tmp)
        results = evaluation.results.with_figures({k: v.name for k, v in figures.items()})
        evaluation.results = results
        report.write_metrics_json(results, tmp / "metrics.json")
        report.write_markdown(results, figures, tmp / "report.md")
        report.write_html(results, figures, tmp / "report.html")
    return {"dir": out_dir, "figures": {k: out_dir / v.name for k, v in figures.items()}}


def _plot_session(evaluation: Evaluation, label: str):
    """(session index, span) of the span of `label` with the most valid frames, or None."""
    from dexemg_cli.evaluate.plots import task_spans

    best = None
    frames0 = evaluation.runs[0].frames
    for i, data in enumerate(evaluation.sessions):
        f = frames0[i]
        for span in task_spans(data.segments, label):
            lo, hi = np.searchsorted(f.t_ns, [span.start_ns, span.end_ns])
            score = int(f.valid[lo:hi].sum())
            if score > 0 and (best is None or score > best[0]):
                best = (score, i, span)
    return None if best is None else best[1:]


def draw_figures(evaluation: Evaluation, out_dir: Path, max_span_s: float = 12.0) -> dict:
    """Every report figure that the data allows, name → PNG path."""
    from dexemg_cli.evaluate import plots

    figs: dict[str, Path] = {}
    runs = evaluation.runs
    main = runs[0]
    for label, title in (("grasp", "Grasp"), ("rotate", "In-hand rotation")):
        found = _plot_session(evaluation, label)
        if found is None:
            continue
        i, span = found
        if (span.end_ns - span.start_ns) / 1e9 > max_span_s:
            span = plots.SegmentSpan(span.label, span.object_category, span.start_ns,
                                     int(span.start_ns + max_span_s * 1e9), span.phases)
        f = main.frames[i]
        lo, hi = np.searchsorted(f.t_ns, [span.start_ns, span.end_ns])
        label_rad = np.where(f.valid[lo:hi, None], f.label_rad[lo:hi], np.nan)
        preds = {}
        for r in runs:
            if r.joint_names == main.joint_names:
                rf = r.frames[i]
                rlo, rhi = np.searchsorted(rf.t_ns, [span.start_ns, span.end_ns])
                if rhi - rlo == hi - lo:
                    preds[r.name] = rf.pred_rad[rlo:rhi]
        cat = f" ({span.object_category})" if span.object_category else ""
        session = evaluation.sessions[i]
        figs[f"trajectories_{label}"] = plots.plot_trajectories(
            out_dir / f"trajectories_{label}.png", f.t_ns[lo:hi], label_rad, preds,
            main.joint_names, span, f"{title}{cat}: predicted vs labelled, {session.session_id}")
        elo, ehi = np.searchsorted(session.emg_t_ns, [span.start_ns, span.end_ns])
        figs[f"emg_{label}"] = plots.plot_emg(
            out_dir / f"emg_{label}.png", session.emg_t_ns[elo:ehi], session.emg_uV[elo:ehi],
            span, f"{title}{cat}: EMG, {session.session_id}")
    entries = evaluation.results.models
    figs["per_joint_error"] = plots.plot_per_joint_error(
        out_dir / "per_joint_error.png",
        {e.name: e.metrics["per_joint_rad"] for e in entries}, main.joint_names)
    figs["error_by_task"] = plots.plot_error_by_task(
        out_dir / "error_by_task.png",
        {e.name: {k: v["mae_rad"] for k, v in e.metrics["per_task"].items()}
         for e in entries},
        {e.name: {k: v["mae_rad"] for k, v in e.metrics["per_category"].items()}
         for e in entries})
    effort = _effort_figure(evaluation, out_dir)
    if effort is not None:
        figs["effort"] = effort
    f0 = main.frames[0]
    errors = {}
    for r in runs:
        if len(r.frames[0].t_ns) == len(f0.t_ns):
            errors[r.name] = M.error_over_time(r.frames[0])
    figs["error_over_time"] = plots.plot_error_over_time(
        out_dir / "error_over_time.png", (f0.t_ns - f0.t_ns[0]) / 1e9 if len(f0.t_ns) else
        np.zeros(0), errors)
    return figs


def _effort_figure(evaluation: Evaluation, out_dir: Path, span_s: float = 30.0) -> Path | None:
    """Decoded vs labelled effort over `span_s` of the first session with a label, from its
    first grasp (or its start), for every model with an effort output; None when none can."""
    from dexemg_cli.evaluate import plots

    runs = [r for r in evaluation.runs if r.has_effort]
    if not runs:
        return None
    for i, data in enumerate(evaluation.sessions):
        label, valid_all = runs[0].effort_label[i], runs[0].effort_valid[i]
        if label is None or valid_all is None:
            continue
        t = runs[0].frames[i].t_ns
        grasps = [s.start_ns for s in data.segments if s.label == "grasp"]
        start = min(grasps) if grasps else int(t[0]) if len(t) else 0
        lo, hi = np.searchsorted(t, [start, start + int(span_s * 1e9)])
        if hi - lo < 2:
            continue
        truth = np.where(valid_all[lo:hi], label[lo:hi], np.nan)
        decoded = {r.name: pred[lo:hi] for r in runs
                   if (pred := r.effort_pred[i]) is not None and len(pred) == len(t)}
        return plots.plot_effort(out_dir / "effort.png", (t[lo:hi] - t[lo]) / 1e9, truth,
                                 decoded, f"Grip effort: decoded vs labelled, {data.session_id}")
    return None

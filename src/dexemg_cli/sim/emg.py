"""EMG control for the benchmark: a model's decoding error, replayed phase by phase in the sim.

Why this form: the synthetic operator does not know the simulated objects, so its retargeted
joints are not a grasp of *this* can or *this* bead. What EMG control changes, relative to
the glove-level ground truth, is the model's error. Each EMG trial therefore commands

    q_emg(t) = q_oracle(t) + (q_pred(τ(t)) − q_label(τ(t)))

where q_pred are the model's predictions on the synthetic operator's EMG of a grasp trial of
the same object category, q_label the retargeted glove joints of that trial (what the model was
trained to output), and τ maps the simulated trial's phases (reach … release) onto the
synthetic trial's phases piecewise linearly. Lag, drift, partial closure, tremor and
category-specific confusions all carry over; nothing is scaled or tuned.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.script import TrialScript

# Phase mapping: simulated phase → synthetic operator phase it borrows its error from.
_PHASE_MAP = {
    "reach": "reach", "approach": "reach", "grasp": "grasp", "lift": "lift",
    "transport": "transport", "place": "place", "release": "release",
    # long-horizon tasks: moving the closed hand between and during pushes and wiping strokes
    "reposition": "transport", "lower": "transport", "push": "transport", "withdraw": "transport",
    "sweep": "transport", "shift": "transport",
}
_SYNTH_PHASES = ("reach", "grasp", "lift", "transport", "place", "release")
SECONDS_PER_SYNTH_TRIAL = 6.5  # a grasp trial plus its rest, from the synthetic protocol


@dataclass(frozen=True)
class EmgTrial:
    """One synthetic grasp trial: its phase windows and the model's error over it.

    `t_s (m,)` pose-frame times from the trial's start; `error_rad (m, 22)` prediction minus
    label in the scene's joint order; `phases` maps a phase name to (start_s, end_s).
    """

    category: str
    trial: int
    t_s: np.ndarray
    error_rad: np.ndarray
    phases: dict[str, tuple[float, float]]

    def error_at(self, phase: str, fraction: float) -> np.ndarray:
        """The error (22,) at `fraction` through synthetic phase `phase`."""
        start, end = self.phases[phase]
        t = start + fraction * (end - start)
        i = int(np.clip(np.searchsorted(self.t_s, t), 0, len(self.t_s) - 1))
        return self.error_rad[i]


@dataclass(frozen=True)
class EmgErrorBank:
    """Decoding errors of one checkpoint on synthetic grasp trials, grouped by category."""

    trials: dict[str, tuple[EmgTrial, ...]]
    model_kind: str
    emg_source: str
    mae_rad: float

    def source_for(self, category: str, trial: int) -> Callable[[TrialScript, float], np.ndarray]:
        """The EMG finger source for simulated trial `trial` of `category`."""
        bank = self.trials.get(category, ())
        if not bank:
            raise DexemgError(
                f"the EMG session has no grasp trial of category {category!r}; use a longer one"
            )
        emg_trial = bank[trial % len(bank)]

        def fingers(script: TrialScript, t_s: float) -> np.ndarray:
            index, fraction = script.phase_at(t_s)
            name = script.phase_names[index]
            if name in _PHASE_MAP:
                error = emg_trial.error_at(_PHASE_MAP[name], fraction)
            else:  # retreat / settle: the error at the end of the release
                error = emg_trial.error_at("release", 1.0)
            return script.oracle_fingers(t_s) + error

        return fingers


def build_error_bank(
    checkpoint_path: str | Path,
    joint_names: tuple[str, ...],
    session_path: str | Path | None = None,
    trials_per_category: int = 6,
    user: int = 0,
    session: int = 3,
    mode: str = "window",
    progress: Callable[[str], None] | None = None,
) -> EmgErrorBank:
    """Predict a retargeted grasp session with the checkpoint and collect per-trial errors.

    Without `session_path`, the synthetic operator records grasp trials of `user` / `session`
    (by default the held-out session of training user 0, armband rotated as in the benchmark
    preset) and they are retargeted here, so no file is needed. Each of the
    `trials_per_category` rounds (one grasp trial of every category) is its own EMG draw:
    donning and noise seeded by the round (`emg_draw.trial_seed`), so simulated trial k of a
    category replays round k mod `trials_per_category`; the person and the rotation stay.
    """
    from dexemg_cli.model import load_models
    from dexemg_cli.model.hand import match_hand, robot_side, wave22_fingerprint

    # this row runs on wave22: a model for another hand, or one in wave22's legacy joint
    # convention, is refused as teleop refuses it (the loop rows go through teleop itself);
    # an ensemble file's members decode together
    side = robot_side(tuple(joint_names)) or "right"
    members = tuple(match_hand(m, wave22_fingerprint(side), f"checkpoint {checkpoint_path}").ckpt
                    for m in load_models(checkpoint_path))
    ckpt = members[0]
    missing = [n for n in joint_names if n not in ckpt.joint_names]
    if missing:
        raise DexemgError(
            f"checkpoint {checkpoint_path} does not predict joints {', '.join(missing[:3])}"
            " …; it was not trained for this hand"
        )
    trials: dict[str, list[EmgTrial]] = {}
    errors = []
    with tempfile.TemporaryDirectory(prefix="dexemg-sim-") as tmp:
        if session_path is None:
            source = (f"synthetic user {user} session {session}, grasp protocol, "
                      f"{trials_per_category} draws (donning and noise per round)")
            for draw in range(trials_per_category):
                folder = Path(tmp) / f"draw{draw}"
                folder.mkdir()
                path = _synthetic_grasp_session(folder, 1, user, session, progress, draw)
                part, error = _session_errors(members, path, joint_names, mode, source, progress)
                for category, found in part.items():  # the round's own trial (the margin
                    trials.setdefault(category, []).extend(found[:1])  # may hold one more)
                errors.append(error)
        else:
            source = str(session_path)
            part, error = _session_errors(members, Path(session_path), joint_names, mode, source,
                                          progress)
            trials = {c: list(v) for c, v in part.items()}
            errors.append(error)
    if not trials:
        raise DexemgError(f"{source} has no annotated grasp trials (/task/segment)")
    return EmgErrorBank(
        trials={c: tuple(v) for c, v in trials.items()},
        model_kind=ckpt.kind if len(members) == 1 else f"{ckpt.kind} ensemble of {len(members)}",
        emg_source=source,
        mae_rad=float(np.mean(np.abs(np.concatenate(errors)))),
    )


def _session_errors(members: tuple, path: Path, joint_names: tuple[str, ...], mode: str,
                    source: str, progress: Callable[[str], None] | None
                    ) -> tuple[dict[str, tuple[EmgTrial, ...]], np.ndarray]:
    """The model's per-trial errors on one retargeted session, and all its errors
    (`members`: its checkpoints, several for an ensemble, decoding together)."""
    from dexemg_cli.evaluate.runner import label_rules
    from dexemg_cli.model.ensemble import predict_members
    from dexemg_cli.session import Session
    from dexemg_cli.session.labels import align_labels, label_validity

    recording = Session(path)
    try:
        targets = recording.joint_targets()
    except DexemgError as exc:
        raise DexemgError(
            f"{path} has no /robot/joint_targets; run `dexemg retarget` on it first"
        ) from exc
    emg_t_ns, emg_uV = recording.emg()
    segments = recording.segments()
    if progress:
        progress("predicting joints from EMG")
    t_idx, pred, _ = predict_members(members, emg_uV, recording.emg_rate_hz, mode=mode)
    ckpt = members[0]
    if len(t_idx) == 0:
        raise DexemgError(f"{source} is too short for the checkpoint's window")
    frame_t_ns = emg_t_ns[t_idx]
    order = [ckpt.joint_names.index(n) for n in joint_names]
    pred = pred[:, order]
    label_order = [targets.names.index(n) for n in joint_names]
    held, in_collision, max_gap_s = label_rules(ckpt)
    q = targets.positions_rad[:, label_order]
    usable = label_validity(q, targets.held if held else None,
                            targets.in_collision if in_collision else None)
    aligned = align_labels(frame_t_ns, targets.t_ns, q, usable, max_gap_s)
    if not aligned.valid.any():
        raise DexemgError(f"{source} has no usable joint-target labels at the model's frames")
    # Frames without a usable label have no defined error; the bank keeps only labelled ones.
    frame_t_ns, error = frame_t_ns[aligned.valid], (pred - aligned.labels_rad)[aligned.valid]
    return _split_trials(segments, frame_t_ns, error), error


def _synthetic_grasp_session(folder: Path, rounds: int, user: int, session: int,
                             progress: Callable[[str], None] | None,
                             draw: int | None = None) -> Path:
    """`rounds` grasp trials of every category of `user` / `session`; `draw`: the round's own
    donning and noise (seed of the session seed and the draw), None: the session's."""
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import generate, session_metadata

    config = grasp_config(rounds, user, session, draw)
    duration_s = config.duration_s
    raw = folder / "grasp.mcap"
    if progress:
        progress(f"synthesising {duration_s:.0f} s of grasp trials")
    with SessionWriter(raw, metadata=session_metadata(config)) as writer:
        generate(config, writer)
    if progress:
        progress("retargeting the glove keypoints (labels)")
    labelled = folder / "grasp_retargeted.mcap"
    retarget_session(raw, labelled)
    return labelled


_BANK_KEY = 201  # the error bank's draws, apart from the loop's trial identities


def grasp_config(rounds: int, user: int, session: int, draw: int | None = None):
    """The SynthConfig of `_synthetic_grasp_session`: grasp protocol, the preset's rotation for
    `user` / `session`, and for `draw` its own seed (`emg_draw.trial_seed`)."""
    from dexemg_cli.sim.emg_draw import trial_seed
    from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig

    rotation = next(
        (s.armband_rotation_deg for s in BENCHMARK_PRESET.sessions
         if s.user == user and s.session == session),
        None,
    )
    # one round is five trials (each category once, in a random order), plus a margin so the
    # round's last trial ends inside the session
    duration_s = SECONDS_PER_SYNTH_TRIAL * 5 * rounds + 6.0
    seed = None if draw is None else trial_seed(1000 * user + session, (_BANK_KEY, draw))
    return SynthConfig(user=user, session=session, duration_s=duration_s, protocol=("grasp",),
                       armband_rotation_deg=rotation, seed=seed)


def _split_trials(segments, frame_t_ns: np.ndarray, error: np.ndarray
                  ) -> dict[str, tuple[EmgTrial, ...]]:
    """Group /task/segment phases into grasp trials with all six phases present."""
    by_trial: dict[tuple[str, int], dict[str, tuple[int, int]]] = {}
    for seg in segments:
        if seg.label != "grasp" or seg.phase not in _SYNTH_PHASES:
            continue
        by_trial.setdefault((seg.object_category, seg.trial), {})[seg.phase] = (
            seg.start_ns, seg.end_ns
        )
    out: dict[str, list[EmgTrial]] = {}
    for (category, trial), phases in sorted(by_trial.items(), key=lambda kv: kv[0][1]):
        if set(phases) != set(_SYNTH_PHASES):
            continue
        start_ns = phases["reach"][0]
        end_ns = phases["release"][1]
        mask = (frame_t_ns >= start_ns) & (frame_t_ns <= end_ns)
        if mask.sum() < 2:
            continue
        out.setdefault(category, []).append(
            EmgTrial(
                category=category,
                trial=trial,
                t_s=(frame_t_ns[mask] - start_ns) / 1e9,
                error_rad=error[mask],
                phases={p: ((a - start_ns) / 1e9, (b - start_ns) / 1e9)
                        for p, (a, b) in phases.items()},
            )
        )
    return {c: tuple(v) for c, v in out.items()}

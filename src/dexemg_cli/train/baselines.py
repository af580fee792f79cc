"""Statistics fitted on the training split, and the two baselines every figure stands beside.

- normalisation: per-channel EMG mean and standard deviation (stored in every checkpoint);
- rest pose: the mean label over `rest` segments (all frames when a session has none);
- mean baseline: the mean training pose, whatever the EMG;
- ridge baseline: ridge regression from windowed RMS and waveform length at a few lags, the
  classic myoelectric regression, after the causal high-pass a practitioner applies first
  (2nd-order Butterworth, 20 Hz by default; stored in the checkpoint, so train, `eval` and
  `teleop` filter alike), its penalty chosen by cross-validation on the training
  frames: an unregularised ridge fits one armband placement and transfers to the next donning
  worse than the mean pose, which makes "below ridge" meaningless.

Both baselines also predict grip effort when the training frames carry its label: the mean
baseline the mean effort, the ridge one more target column (its own cross-validated penalty,
fitted on the frames with both labels, clipped to [0, 1] at inference).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.model.checkpoint import Checkpoint
from dexemg_cli.model.config import ModelConfig
from dexemg_cli.model.features import (
    CausalHighPass,
    RidgeFeatureSpec,
    highpass_config,
    rms_wl_features,
)
from dexemg_cli.model.info import CheckpointInfo
from dexemg_cli.train.config import RidgeConfig
from dexemg_cli.train.data import TASKS, Dataset, FrameRange


def fit_normalisation(ds: Dataset, ranges: Sequence[FrameRange], p: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Per-channel mean and std `(C,)` µV over the training samples (chunked, float64)."""
    total = np.zeros(ds.channels)
    total_sq = np.zeros(ds.channels)
    count = 0
    step = 1 << 18
    for r in ranges:
        emg = ds.sessions[r.index].emg_uV
        for a in range(r.start * p, r.stop * p, step):
            block = np.asarray(emg[a: min(a + step, r.stop * p)], np.float64)
            total += block.sum(axis=0)
            total_sq += (block * block).sum(axis=0)
            count += block.shape[0]
    if count == 0:
        raise DexemgError("the training split has no EMG samples")
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - mean * mean, 0.0))
    return mean, np.where(std > 1e-6, std, 1.0)


def _valid_labels(ds: Dataset, ranges: Sequence[FrameRange], task: str | None = None
                  ) -> np.ndarray:
    parts = []
    for r in ranges:
        s = ds.sessions[r.index]
        sel = np.asarray(s.mask[r.start: r.stop]).copy()
        if task is not None:
            sel &= np.asarray(s.task[r.start: r.stop]) == TASKS.index(task)
        parts.append(np.asarray(s.labels_rad[r.start: r.stop])[sel])
    return np.concatenate(parts) if parts else np.zeros((0, len(ds.joint_names)))


def fit_rest_pose(ds: Dataset, ranges: Sequence[FrameRange]) -> np.ndarray:
    """θ₀ for window mode: the mean pose at rest, or the mean pose when no rest was marked."""
    rest = _valid_labels(ds, ranges, "rest")
    if rest.shape[0] >= 10:
        return rest.mean(axis=0).astype(np.float64)
    return fit_mean_pose(ds, ranges)


def fit_mean_pose(ds: Dataset, ranges: Sequence[FrameRange]) -> np.ndarray:
    labels = _valid_labels(ds, ranges)
    if labels.shape[0] == 0:
        raise DexemgError("no valid (unmasked) label frames in the training split")
    return labels.mean(axis=0).astype(np.float64)


def ridge_spec(config: RidgeConfig, emg_rate_hz: float) -> RidgeFeatureSpec:
    return RidgeFeatureSpec(window_samples=max(2, int(round(config.window_s * emg_rate_hz))),
                            lags=config.lags,
                            lag_samples=max(1, int(round(config.lag_s * emg_rate_hz))))


# The penalties `alpha = "auto"` chooses from (standardised features, summed squared error).
RIDGE_ALPHAS = tuple(float(10.0 ** (k / 2)) for k in range(0, 15))
RIDGE_TIME_FOLDS = 5


def ridge_design(ds: Dataset, ranges: Sequence[FrameRange], spec: RidgeFeatureSpec, p: int,
                 emg_mean: np.ndarray, emg_std: np.ndarray, highpass: dict | None = None,
                 with_effort: bool = False):
    """Features `(N, D)`, labels `(N, J)` and session index `(N,)` of the valid frames (with
    `with_effort`, also their effort `(N,)` and its mask `(N,)`).

    highpass: the checkpoint's causal high-pass (`highpass_config`), run before the envelope
    features as inference runs it."""
    xs, ys, groups, es, ems = [], [], [], [], []
    h = spec.history_samples
    for r in ranges:
        s = ds.sessions[r.index]
        a = max(0, r.start * p - h)
        x = (np.asarray(s.emg_uV[a: r.stop * p], np.float64) - emg_mean) / emg_std
        if highpass is not None:  # from rest where the range's history begins, as a decoder
            x = CausalHighPass(highpass, ds.channels)(x)  # started there filters it
        lead = h - (r.start * p - a)
        x = np.concatenate([np.zeros((lead, x.shape[1])), x])
        frames = np.arange(r.start, r.stop)
        keep = np.asarray(s.mask[r.start: r.stop], bool)
        ends = h + (frames[keep] + 1) * p - r.start * p
        xs.append(rms_wl_features(x, ends, spec))
        ys.append(np.asarray(s.labels_rad[r.start: r.stop], np.float64)[keep])
        groups.append(np.full(int(keep.sum()), r.index))
        if s.effort is not None and s.effort_mask is not None:
            es.append(np.asarray(s.effort[r.start: r.stop], np.float64)[keep])
            ems.append(np.asarray(s.effort_mask[r.start: r.stop], bool)[keep])
        else:
            es.append(np.zeros(int(keep.sum())))
            ems.append(np.zeros(int(keep.sum()), bool))
    out = np.concatenate(xs), np.concatenate(ys), np.concatenate(groups)
    return (*out, np.concatenate(es), np.concatenate(ems)) if with_effort else out


def _effort_column(x: np.ndarray, effort: np.ndarray, groups: np.ndarray, alpha: float | str,
                   pose: dict) -> dict:
    """The ridge's effort output, in terms of the pose fit's feature standardisation."""
    fit = ridge_regression(x, effort[:, None], groups, alpha)
    scale = pose["feature_std"] / fit["feature_std"]
    w = fit["weights"][:, 0]
    bias = float(fit["bias"][0] + ((pose["feature_mean"] - fit["feature_mean"])
                                   / fit["feature_std"]) @ w)
    return {"effort_weights": w * scale, "effort_bias": bias, "effort_alpha": fit["alpha"]}


def cv_folds(groups: np.ndarray) -> tuple[str, np.ndarray]:
    """Fold id per row: one fold per session when there are several (a held-out donning is
    what the penalty must survive), else contiguous time blocks of the one session."""
    sessions = np.unique(groups)
    if sessions.size >= 2:
        return "leave one session out", np.searchsorted(sessions, groups)
    n = groups.size
    return (f"{RIDGE_TIME_FOLDS} time blocks",
            np.minimum(np.arange(n) * RIDGE_TIME_FOLDS // max(n, 1), RIDGE_TIME_FOLDS - 1))


def select_alpha(xs: np.ndarray, y: np.ndarray, folds: np.ndarray,
                 alphas: Sequence[float] = RIDGE_ALPHAS) -> tuple[float, list[float]]:
    """The penalty with the lowest cross-validated MAE (rad) over `folds`, and every alpha's MAE.

    Each fold's fit comes from the totals minus that fold's sums, so the cost is one pass over
    the rows plus a D×D solve per fold and penalty."""
    rows = [np.flatnonzero(folds == f) for f in range(int(folds.max()) + 1)]
    n = np.array([r.size for r in rows], np.float64)
    sx = np.stack([xs[r].sum(axis=0) for r in rows])
    sy = np.stack([y[r].sum(axis=0) for r in rows])
    gram = np.stack([xs[r].T @ xs[r] for r in rows])
    cross = np.stack([xs[r].T @ y[r] for r in rows])
    eye = np.eye(xs.shape[1])
    err = np.zeros(len(alphas))
    scored = 0.0
    for f, held in enumerate(rows):
        m = n.sum() - n[f]
        if m < 2 or n[f] == 0:
            continue
        scored += n[f]
        fx, fy = (sx.sum(0) - sx[f]) / m, (sy.sum(0) - sy[f]) / m
        g = gram.sum(0) - gram[f] - m * np.outer(fx, fx)
        c = cross.sum(0) - cross[f] - m * np.outer(fx, fy)
        for i, alpha in enumerate(alphas):
            w = np.linalg.solve(g + alpha * eye, c)
            err[i] += np.abs((xs[held] - fx) @ w + fy - y[held]).sum()
    if scored == 0:  # too few rows to hold any out: the smallest penalty, nothing measured
        return float(alphas[0]), [float("nan")] * len(alphas)
    mae = (err / (scored * y.shape[1])).tolist()
    return float(alphas[int(np.argmin(mae))]), mae


def ridge_regression(x: np.ndarray, y: np.ndarray, groups: np.ndarray,
                     alpha: float | str = "auto") -> dict:
    """Closed-form ridge on standardised features `x (N, D)` → `y (N, J)`: the baseline's
    arrays (weights, bias, feature mean and std, the penalty and how it was chosen)."""
    f_mean, f_std = x.mean(axis=0), x.std(axis=0)
    f_std = np.where(f_std > 1e-9, f_std, 1.0)
    xs = (x - f_mean) / f_std
    selection: dict = {}
    if alpha == "auto":
        how, folds = cv_folds(groups)
        alpha, mae = select_alpha(xs, y, folds)
        selection = {"alpha_selection": {"folds": how, "alphas": list(RIDGE_ALPHAS),
                                         "cv_mae_rad": mae}}
    y_mean = y.mean(axis=0)
    weights = np.linalg.solve(xs.T @ xs + float(alpha) * np.eye(xs.shape[1]),
                              xs.T @ (y - y_mean))
    return {"weights": weights, "bias": y_mean, "feature_mean": f_mean, "feature_std": f_std,
            "alpha": float(alpha), **selection}


def fit_ridge(ds: Dataset, ranges: Sequence[FrameRange], model: ModelConfig, config: RidgeConfig,
              emg_mean: np.ndarray, emg_std: np.ndarray, rest_pose_rad: np.ndarray,
              info: CheckpointInfo) -> Checkpoint:
    """The ridge baseline on the valid frames of `ranges`; returns a `ridge` checkpoint."""
    spec = ridge_spec(config, model.emg_rate_hz)
    highpass = (highpass_config(config.highpass_hz, model.emg_rate_hz)
                if config.highpass_hz > 0 else None)
    x, y, groups, effort, effort_ok = ridge_design(
        ds, ranges, spec, model.samples_per_frame, emg_mean, emg_std, highpass, with_effort=True)
    if x.shape[0] < 2:
        raise DexemgError("too few valid label frames to fit the ridge baseline")
    pose = ridge_regression(x, y, groups, config.alpha)
    extra = (_effort_column(x[effort_ok], effort[effort_ok], groups[effort_ok], config.alpha,
                            pose) if effort_ok.sum() >= 2 else {})
    baseline = {**pose, **extra,
                "spec": {"window_samples": spec.window_samples, "lags": spec.lags,
                         "lag_samples": spec.lag_samples},
                **({"highpass": highpass} if highpass else {})}
    return Checkpoint("ridge", model, ds.joint_names, emg_mean, emg_std, rest_pose_rad, None,
                      baseline, info)


def fit_mean(ds: Dataset, ranges: Sequence[FrameRange], model: ModelConfig,
             emg_mean: np.ndarray, emg_std: np.ndarray, rest_pose_rad: np.ndarray,
             info: CheckpointInfo) -> Checkpoint:
    baseline: dict = {"mean_pose_rad": fit_mean_pose(ds, ranges)}
    efforts = [np.asarray(e[r.start: r.stop])[np.asarray(em[r.start: r.stop])]
               for r in ranges if (e := ds.sessions[r.index].effort) is not None
               and (em := ds.sessions[r.index].effort_mask) is not None]
    if efforts and sum(e.size for e in efforts):
        baseline["mean_effort"] = float(np.concatenate(efforts).mean())
    return Checkpoint("mean", model, ds.joint_names, emg_mean, emg_std, rest_pose_rad, None,
                      baseline, info)

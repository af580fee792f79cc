"""Nothing non-finite into a model or a report: the shared rules and their one-line errors.

A NaN or inf EMG sample (a dropped packet decoded as NaN, a saturated converter) poisons
every statistic it touches: one NaN row makes a normalisation mean NaN, and a NaN mean makes
every prediction NaN. So every stage that fits, adapts or scores goes through here:

- fitting (train, calibrate) masks non-finite EMG rows and refuses input where more than
  `MAX_NONFINITE_INPUT_SHARE` of the rows are non-finite (the recording is broken, not noisy);
- a checkpoint with a non-finite parameter is never written nor loaded;
- a report scores only frames whose prediction is finite, states how many frames it scored,
  and refuses where more than `MAX_NONFINITE_PREDICTION_SHARE` of them are non-finite.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
import torch

from dexemg_cli.errors import DexemgError

MAX_NONFINITE_INPUT_SHARE = 0.05  # of EMG rows; masking more would fit on a broken recording
MAX_NONFINITE_PREDICTION_SHARE = 0.01  # of labelled frames; more means a broken model


def nonfinite_rows(x: np.ndarray) -> np.ndarray:
    """`(n,)` bool: rows of `x (n, C)` with any NaN or inf value."""
    x = np.asarray(x)
    if x.ndim == 1:
        return ~np.isfinite(x)
    return ~np.isfinite(x).all(axis=1)


def check_input_share(bad: int, total: int, where: str) -> None:
    """Refuse EMG where too many rows are non-finite to mask."""
    if total and bad / total > MAX_NONFINITE_INPUT_SHARE:
        raise DexemgError(
            f"{where}: {bad} of {total} EMG samples are NaN or inf "
            f"({100 * bad / total:.1f} %, more than {100 * MAX_NONFINITE_INPUT_SHARE:g} % can "
            "be masked); check the recording with `dexemg doctor`")


def finite_emg_rows(emg_uV: np.ndarray, where: str) -> np.ndarray:
    """`emg_uV (n, C)` without its non-finite rows, for fitting statistics; refuses above the
    masking share."""
    bad = nonfinite_rows(emg_uV)
    n_bad = int(bad.sum())
    check_input_share(n_bad, len(bad), where)
    return emg_uV if n_bad == 0 else np.asarray(emg_uV)[~bad]


def zero_nonfinite_emg(emg_uV: np.ndarray, samples_per_frame: int, where: str
                       ) -> tuple[np.ndarray, np.ndarray]:
    """(emg (n, C), frame_ok (n // p,)): the EMG with non-finite rows set to 0 µV (the
    normalised signal's rest) and which pose frames contain none of them, so a trainer can
    keep the time axis and mask the frames. Refuses above the masking share."""
    bad = nonfinite_rows(emg_uV)
    n_bad = int(bad.sum())
    check_input_share(n_bad, len(bad), where)
    p = int(samples_per_frame)
    m = len(bad) // p
    frame_ok = np.asarray(~bad[: m * p].reshape(m, p).any(axis=1)) if m else np.ones(0, bool)
    if n_bad == 0:
        return emg_uV, frame_ok
    clean = np.array(emg_uV, copy=True)
    clean[bad] = 0.0
    return clean, frame_ok


def _values(value: Any) -> np.ndarray | None:
    """The floating-point array in `value`, or None (metadata, integers, nested records)."""
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy() if value.is_floating_point() else None
    if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating):
        return value
    return None


def nonfinite_parameters(named: Iterable[tuple[str, Any]]) -> list[str]:
    """Names of the floating-point arrays/tensors in `named` holding a NaN or inf (plain
    numbers and nested records, such as a ridge's cross-validation errors, are metadata)."""
    bad = []
    for name, value in named:
        arr = _values(value)
        if arr is not None and not np.isfinite(arr).all():
            bad.append(name)
    return bad


def check_prediction_share(nonfinite: int, labelled: int, where: str) -> None:
    """Refuse a report where too many labelled frames have a non-finite prediction."""
    if labelled and nonfinite / labelled > MAX_NONFINITE_PREDICTION_SHARE:
        raise DexemgError(
            f"{where}: {nonfinite} of {labelled} labelled frames have NaN or inf predictions "
            f"({100 * nonfinite / labelled:.1f} %, more than "
            f"{100 * MAX_NONFINITE_PREDICTION_SHARE:g} %); no report from a broken model or "
            "recording: check the EMG with `dexemg doctor` and the checkpoint's training")

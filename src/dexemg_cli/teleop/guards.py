"""Finite checks at the two boundaries around the model: EMG in, poses out.

EMG: a NaN/inf value is replaced by 0 (what `record` stores for it) and a value beyond the
device's full scale is clipped to it, so the network only ever sees what a real front end can
deliver. Poses: a frame that is non-finite or further outside the joint limits than any
trained model would predict is rejected whole; the loop then holds the last safe pose and
restarts the model's carried state. Both work in place on the tick's buffers, a few
vectorised passes over (samples × channels) per tick.
"""

from __future__ import annotations

import numpy as np


class EmgGuard:
    """Zeroes non-finite EMG and clips it to ±limit_uV, in place (two steps, so the log can
    keep the out-of-scale values as received while the model gets them clipped)."""

    def __init__(self, limit_uV: float) -> None:
        if not (np.isfinite(limit_uV) and limit_uV > 0):
            raise ValueError(f"EMG limit must be a positive number, got {limit_uV!r}")
        self.limit_uV = float(limit_uV)

    def zero_nonfinite(self, samples_uV: np.ndarray) -> tuple[int, bool]:
        """samples_uV (n, C) in place: NaN/inf → 0. Returns (values replaced, usable), usable
        meaning at least one sample row arrived entirely finite (data, not a dead link)."""
        x = samples_uV
        bad = ~np.isfinite(x)
        if not bad.any():
            return 0, True
        count = int(bad.sum())
        usable = bool((~bad.any(axis=1)).any())
        x[bad] = 0.0
        return count, usable

    def clip(self, samples_uV: np.ndarray) -> int:
        """samples_uV (n, C), finite, in place: clip to ±limit. Returns values clipped."""
        x = samples_uV
        if len(x) == 0:
            return 0
        count = int(np.count_nonzero(np.abs(x) > self.limit_uV))
        if count:
            np.clip(x, -self.limit_uV, self.limit_uV, out=x)
        return count


class PoseGuard:
    """Accepts model frames that are finite and within the joint limits ± a tolerance.

    lower_rad, upper_rad: (J,) limits in the model's joint order. A trained model overshoots
    a limit by a few hundredths of a radian (the safety layer clamps that, counted as
    `clamped`); a frame `tolerance_rad` beyond any limit is garbage, not a pose.
    """

    def __init__(self, lower_rad: np.ndarray, upper_rad: np.ndarray, tolerance_rad: float) -> None:
        self.lower_rad = np.asarray(lower_rad, np.float64) - tolerance_rad
        self.upper_rad = np.asarray(upper_rad, np.float64) + tolerance_rad

    def accepts(self, frames_rad: np.ndarray) -> bool:
        """frames_rad (m, J); False if any value is non-finite or out of range (NaN fails)."""
        f = np.asarray(frames_rad)
        return bool(np.all(f >= self.lower_rad) and np.all(f <= self.upper_rad))

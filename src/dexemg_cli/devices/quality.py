"""EMG signal quality: RMS, saturation and mains pickup per channel over a short window, and
whole-stream checks (measured against declared sample rate, flat or stuck channels).

One definition for every live view (the record panel and the teleop panel), so a channel reads
the same wherever it is shown. Runs at panel rate, not per sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAINS_HZ = (50.0, 60.0)
MAINS_HARMONICS = (1, 2, 3)
MIN_SAMPLES = 64  # below this the spectrum cannot separate mains from EMG
FULL_SCALE_MARGIN = 0.99  # a sample at or above this share of the full scale counts as clipped
PLATEAU_SHARE = 0.01  # without a full scale: a signal touches its peak once; a clipped one sits


@dataclass(frozen=True)
class EmgQuality:
    """Per-channel health of one window of EMG.

    rms_uV: RMS about the channel mean (an offset is not EMG); saturation: share of samples
    clipped (at the ADC full scale when known, else sitting on a plateau at the channel's own
    peak); mains_hz: the mains frequency that dominates (NaN when the window is too short);
    mains_fraction: share of the channel's power within ±1.5 spectral bins of that frequency
    and its 2nd and 3rd harmonics.
    """

    rms_uV: np.ndarray  # (C,)
    saturation: np.ndarray  # (C,)
    mains_hz: float
    mains_fraction: np.ndarray  # (C,)


def _saturation(x: np.ndarray, rms: np.ndarray, full_scale_uV: float | None) -> np.ndarray:
    magnitude = np.abs(x)
    if full_scale_uV:
        return np.mean(magnitude >= FULL_SCALE_MARGIN * full_scale_uV, axis=0)
    peak = magnitude.max(axis=0)
    share = np.mean(magnitude >= 0.999 * peak, axis=0)
    return np.where((share > PLATEAU_SHARE) & (rms > 0) & (peak > 0), share, 0.0)


def emg_quality(samples_uV: np.ndarray, rate_hz: float,
                full_scale_uV: float | None = None) -> EmgQuality:
    """Quality of a window (n, C) of EMG in µV, oldest sample first."""
    x = np.asarray(samples_uV, dtype=np.float64)
    n, c = x.shape
    centred = x - x.mean(axis=0)
    rms = np.sqrt(np.mean(centred**2, axis=0))
    saturation = _saturation(x, rms, full_scale_uV)
    mains_hz, mains = float("nan"), np.full(c, np.nan)
    if n >= MIN_SAMPLES and rate_hz > 2 * MAINS_HZ[-1]:
        power = np.abs(np.fft.rfft(centred * np.hanning(n)[:, None], axis=0)) ** 2
        freqs = np.fft.rfftfreq(n, 1.0 / rate_hz)
        half_band_hz = 1.5 * rate_hz / n
        total = power[1:].sum(axis=0)
        shares = []
        for base in MAINS_HZ:
            mask = np.zeros(len(freqs), bool)
            for k in MAINS_HARMONICS:
                if base * k < rate_hz / 2:
                    mask |= np.abs(freqs - base * k) <= half_band_hz
            with np.errstate(invalid="ignore", divide="ignore"):
                shares.append(np.where(total > 0, power[mask].sum(axis=0) / total, 0.0))
        pick = int(np.argmax([s.sum() for s in shares]))
        mains_hz, mains = MAINS_HZ[pick], shares[pick]
    return EmgQuality(rms, saturation, mains_hz, mains)


# ------------------------------------------------------------------ whole-stream checks
RATE_TOLERANCE = 0.05  # measured vs declared sample rate; a wrong setting is off by ≥ 20 %
RATE_MIN_SPAN_S = 1.0  # timestamps needed before the rate is judged (packet jitter ≪ 5 %)
FLAT_STD_UV = 0.5  # below this a channel carries no EMG (the teleop default, too)
CHANNEL_WINDOW_S = 0.5  # a channel is judged flat or stuck over windows this long


@dataclass(frozen=True)
class StreamFindings:
    """What the whole-stream checks found so far, for session and log statistics.

    measured_rate_hz: from the samples' timestamps (NaN until RATE_MIN_SPAN_S of them);
    flat_channels / stuck_channels: 1-based channels flat (std < FLAT_STD_UV) or stuck
    (identical samples) over at least one whole window.
    """

    declared_rate_hz: float
    measured_rate_hz: float
    rate_ok: bool
    flat_channels: tuple[int, ...]
    stuck_channels: tuple[int, ...]
    windows: int

    def as_dict(self) -> dict:
        """JSON-ready; `measured_rate_hz` is left out until it is known (never null)."""
        out: dict = {"declared_rate_hz": self.declared_rate_hz, "rate_ok": self.rate_ok,
                     "flat_channels": list(self.flat_channels),
                     "stuck_channels": list(self.stuck_channels), "windows": self.windows}
        if not np.isnan(self.measured_rate_hz):
            out["measured_rate_hz"] = round(self.measured_rate_hz, 3)
        return out


class StreamChecker:
    """Checks a live EMG stream against its declaration, chunk by chunk, in every mode.

    A device set to 250 Hz under 500 Hz metadata, or an electrode off, decodes into wrong poses
    without any error; these checks say so once, in one line each (warnings, never stops).
    `push` costs a few array reductions per window, not per sample.
    """

    def __init__(self, declared_rate_hz: float, channels: int,
                 flat_std_uV: float = FLAT_STD_UV) -> None:
        self.declared_rate_hz = float(declared_rate_hz)
        self.flat_std_uV = float(flat_std_uV)
        self._window = np.zeros((max(8, int(round(CHANNEL_WINDOW_S * declared_rate_hz))),
                                 channels), np.float64)
        self._fill = 0
        self._first_ns: int | None = None
        self._last_ns = 0
        self._count = 0
        self._windows = 0
        self._flat: set[int] = set()
        self._stuck: set[int] = set()
        self._rate_warned = False

    def measured_rate_hz(self) -> float:
        if self._first_ns is None or self._count < 2:
            return float("nan")
        span_s = (self._last_ns - self._first_ns) / 1e9
        return (self._count - 1) / span_s if span_s >= RATE_MIN_SPAN_S else float("nan")

    def _rate_ok(self, measured: float) -> bool:
        return bool(np.isnan(measured) or abs(measured - self.declared_rate_hz)
                    <= RATE_TOLERANCE * self.declared_rate_hz)

    def push(self, t_ns: np.ndarray, samples_uV: np.ndarray) -> list[str]:
        """Feed one chunk, (n,) stamps and (n, C) µV; returns warnings new with it."""
        t = np.asarray(t_ns, np.int64)
        if len(t) == 0:
            return []
        if self._first_ns is None:
            self._first_ns = int(t[0])
        self._last_ns = max(self._last_ns, int(t[-1]))
        self._count += len(t)
        warnings = []
        measured = self.measured_rate_hz()
        if not self._rate_warned and not self._rate_ok(measured):
            self._rate_warned = True
            warnings.append(
                f"EMG arrives at {measured:.0f} Hz by its timestamps but declares "
                f"{self.declared_rate_hz:g} Hz: decoded poses will be wrong; set the device "
                "to its declared rate (or declare the rate it runs at)")
        x = np.asarray(samples_uV, np.float64)
        size = len(self._window)
        while len(x):
            take = min(size - self._fill, len(x))
            self._window[self._fill:self._fill + take] = x[:take]
            self._fill += take
            x = x[take:]
            if self._fill == size:
                warnings += self._judge_window()
                self._fill = 0
        return warnings

    def _judge_window(self) -> list[str]:
        w = self._window
        self._windows += 1
        stuck = np.flatnonzero(np.ptp(w, axis=0) == 0) + 1
        flat = np.flatnonzero(w.std(axis=0) < self.flat_std_uV) + 1
        warnings = []
        new_stuck = [int(c) for c in stuck if c not in self._stuck]
        new_flat = [int(c) for c in flat if c not in self._flat and c not in stuck]
        if new_stuck:
            self._stuck.update(new_stuck)
            values = ", ".join(f"ch{c} at {w[0, c - 1]:g} µV" for c in new_stuck)
            warnings.append(f"EMG stuck: {values} (identical samples for {CHANNEL_WINDOW_S:g} "
                            "s); check the electrode and the amplifier")
        if new_flat:
            self._flat.update(new_flat)
            chans = ", ".join(f"ch{c}" for c in new_flat)
            warnings.append(f"EMG flat: {chans} (std below {self.flat_std_uV:g} µV for "
                            f"{CHANNEL_WINDOW_S:g} s); check the electrode contact")
        return warnings

    def findings(self) -> StreamFindings:
        measured = self.measured_rate_hz()
        return StreamFindings(self.declared_rate_hz, measured, self._rate_ok(measured),
                              tuple(sorted(self._flat)), tuple(sorted(self._stuck)),
                              self._windows)

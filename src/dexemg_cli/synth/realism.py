"""Measurements that compare the synthetic EMG with published sEMG figures.

Used by `benchmarks/record/synth_realism.py` (the realism table in docs/synthetic.md) and by the
physiology tests. Every figure is measured from the generator's output the way a study would
measure it on people: isometric contractions at set force levels for the amplitude–force
exponent, the median frequency of held contractions and its drift in a sustained one, and a
standard grasp classifier — linear discriminant analysis on Hudgins' time-domain features
(mean absolute value, waveform length, zero crossings, slope-sign changes per channel, 200 ms
windows) — trained and tested within a session and across sessions.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import signal

from dexemg_cli.synth.config import SynthConfig
from dexemg_cli.synth.engine import SynthEngine
from dexemg_cli.synth.muscles import MUSCLE_NAMES
from dexemg_cli.synth.surface_emg_v2 import EmgSynthesizerV2

HOLD_PHASES = ("lift", "transport")
WINDOW_S, STEP_S = 0.2, 0.1
TD_THRESHOLD_UV = 5.0  # ZC/SSC dead band, above the 1–3 µV noise floor


# ---------------------------------------------------------------- features and classifier
def td_features(x: np.ndarray, threshold_uV: float = TD_THRESHOLD_UV) -> np.ndarray:
    """Hudgins time-domain features of windows x (w, n, C): (w, 4·C) MAV, WL, ZC, SSC."""
    mav = np.abs(x).mean(axis=1)
    d = np.diff(x, axis=1)
    wl = np.abs(d).sum(axis=1)
    zc = ((x[:, :-1] * x[:, 1:] < 0) & (np.abs(d) >= threshold_uV)).sum(axis=1)
    ssc = ((d[:, :-1] * d[:, 1:] < 0)
           & ((np.abs(d[:, :-1]) >= threshold_uV) | (np.abs(d[:, 1:]) >= threshold_uV))
           ).sum(axis=1)
    return np.concatenate([mav, wl, zc, ssc], axis=1).astype(np.float64)


@dataclasses.dataclass(frozen=True)
class Lda:
    """Linear discriminant analysis with a pooled, lightly shrunk covariance."""

    classes: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    weights: np.ndarray  # (F, K)
    bias: np.ndarray  # (K,)

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray, shrinkage: float = 1e-3) -> Lda:
        mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-9
        z = (x - mean) / scale
        classes = np.unique(y)
        mu = np.stack([z[y == c].mean(axis=0) for c in classes])
        resid = z - mu[np.searchsorted(classes, y)]
        cov = resid.T @ resid / max(len(z) - len(classes), 1)
        cov += shrinkage * np.trace(cov) / len(cov) * np.eye(len(cov))
        w = np.linalg.solve(cov, mu.T)  # (F, K)
        prior = np.array([np.mean(y == c) for c in classes])
        bias = -0.5 * np.sum(mu.T * w, axis=0) + np.log(prior)
        return cls(classes, mean, scale, w, bias)

    def predict(self, x: np.ndarray) -> np.ndarray:
        z = (x - self.mean) / self.scale
        return self.classes[np.argmax(z @ self.weights + self.bias, axis=1)]


# ---------------------------------------------------------------- sessions → hold windows
@dataclasses.dataclass(frozen=True)
class HoldWindows:
    """Feature windows of the hold phases of one session: features (w, F) (MAV of the 8
    channels first), grasp type, object category and trial number per window."""

    features: np.ndarray
    grasp: np.ndarray
    category: np.ndarray
    trial: np.ndarray


def hold_windows(config: SynthConfig) -> HoldWindows:
    """Generate `config` and cut its grasp holds (lift + transport) into 200 ms windows."""
    engine = SynthEngine(config)
    rate = config.emg_rate_hz
    n = round(config.duration_s * rate)
    emg = np.concatenate([engine.next_block(min(2000, n - i)).emg_uV
                          for i in range(0, n, 2000)]).astype(np.float64)
    t0 = engine.start_ns
    win, step = round(WINDOW_S * rate), round(STEP_S * rate)
    feats, grasp, category, trial = [], [], [], []
    for start_ns, end_ns, seg in engine.segments(t0 + round(n * 1e9 / rate) + 1):
        if seg.label != "grasp" or seg.phase not in HOLD_PHASES:
            continue
        a = round((start_ns - t0) * rate / 1e9)
        b = min(round((end_ns - t0) * rate / 1e9), n)
        starts = np.arange(a, b - win + 1, step)
        if len(starts) == 0:
            continue
        x = np.stack([emg[s:s + win] for s in starts])
        feats.append(td_features(x))
        grasp += [seg.grasp] * len(starts)
        category += [seg.object_category] * len(starts)
        trial += [seg.trial] * len(starts)
    return HoldWindows(np.concatenate(feats), np.array(grasp), np.array(category),
                       np.array(trial))


def hold_pattern_differences(w: HoldWindows,
                             categories: tuple[str, ...] = ("cylinder", "sphere", "irregular",
                                                            "deformable")) -> list[float]:
    """Pairwise relative differences ‖a − b‖ / ‖(a + b)/2‖ between the mean hold MAV patterns
    (8 channels) of the object categories that are not pinched."""
    c = w.features.shape[1] // 4
    means = [w.features[w.category == k, :c].mean(axis=0) for k in categories
             if np.any(w.category == k)]
    return [float(np.linalg.norm(a - b) / np.linalg.norm((a + b) / 2))
            for i, a in enumerate(means) for b in means[i + 1:]]


def within_session_accuracy(w: HoldWindows, folds: int = 4) -> float:
    """Accuracy of an LDA trained on the other trials of the same session (trial-wise folds,
    so no window of a test trial is seen in training)."""
    fold = w.trial % folds
    correct = total = 0
    for f in range(folds):
        test = fold == f
        if test.sum() == 0 or len(np.unique(w.grasp[~test])) < 2:
            continue
        pred = Lda.fit(w.features[~test], w.grasp[~test]).predict(w.features[test])
        correct += int(np.sum(pred == w.grasp[test]))
        total += int(test.sum())
    return correct / max(total, 1)


def across_session_accuracy(train: HoldWindows, test: HoldWindows) -> float:
    """Accuracy on another session (another donning) of an LDA trained on one."""
    known = np.isin(test.grasp, train.grasp)
    pred = Lda.fit(train.features, train.grasp).predict(test.features[known])
    return float(np.mean(pred == test.grasp[known]))


# ---------------------------------------------------------------- isometric contractions
def _clean_engine(config: SynthConfig, fatigue: bool) -> SynthEngine:
    """An engine whose synthesiser has no mains, motion artefacts or pops (and, unless
    `fatigue`, no fatigue), for contraction measurements."""
    engine = SynthEngine(config)
    emg = engine.emg
    emg.setup = dataclasses.replace(
        emg.setup, mains_uV=np.zeros_like(emg.setup.mains_uV), pops_per_min=0.0,
        artefact_uV_per_mps2=np.zeros_like(emg.setup.artefact_uV_per_mps2))
    if isinstance(emg, EmgSynthesizerV2):  # v2's synthesiser also carries low-frequency drift
        emg.drift = dataclasses.replace(
            emg.drift, motion_lowfreq_uV_per_mps2=np.zeros_like(
                emg.drift.motion_lowfreq_uV_per_mps2))
    if not fatigue:
        emg.user = dataclasses.replace(emg.user, fatigue_gain=0.0)
    return engine


def contraction(engine: SynthEngine, excitation: np.ndarray, seconds: float) -> np.ndarray:
    """EMG (n, C) of a steady isometric contraction: constant excitation (M,), rest posture,
    no wrist motion, generated in 2 s blocks."""
    emg = engine.emg
    rate = engine.config.emg_rate_hz
    n_total = round(seconds * rate)
    rest = engine.style.rest_pose_rad
    out = []
    i0 = 0
    while i0 < n_total:
        n = min(round(2 * rate), n_total - i0)
        u = np.repeat(excitation[None], n, axis=0)
        acc = np.zeros((n, 3))
        if isinstance(emg, EmgSynthesizerV2):  # engine.v2
            from dexemg_cli.synth.muscles import mean_flexion_rad

            k = len(emg.gain_grid(i0, n))
            flex = mean_flexion_rad(np.repeat(rest[None], k, axis=0))
            out.append(emg.block_v2(i0, u, acc, np.full(k, 0.15), flex))
        else:
            out.append(emg.block(i0, u, acc))
        i0 += n
    return np.concatenate(out).astype(np.float64)


def amplitude_force_exponents(config: SynthConfig,
                              levels: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7,
                                                           0.8),
                              seconds: float = 2.0,
                              muscles: tuple[str, ...] = MUSCLE_NAMES) -> dict[str, float]:
    """Fitted exponent b of RMS ∝ force^b (10–80 % MVC) per muscle, on the channel that sees
    the muscle best, noise floor removed in quadrature."""
    m = len(MUSCLE_NAMES)
    out = {}
    floor = np.sqrt(np.mean(contraction(_clean_engine(config, False), np.zeros(m), seconds)
                            ** 2, axis=0))
    for name in muscles:
        i = MUSCLE_NAMES.index(name)
        rms = []
        for level in levels:
            u = np.zeros(m)
            u[i] = level
            x = contraction(_clean_engine(config, False), u, seconds)
            rms.append(np.sqrt(np.maximum(np.mean(x**2, axis=0) - floor**2, 1e-12)))
        rms_arr = np.array(rms)  # (levels, C)
        best = int(np.argmax(rms_arr[-1]))
        out[name] = float(np.polyfit(np.log(levels), np.log(rms_arr[:, best]), 1)[0])
    return out


def median_frequency_hz(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """Median frequency (C,) of each channel (Welch, 256-sample segments)."""
    f, p = signal.welch(x, fs=rate_hz, nperseg=256, axis=0)
    c = np.cumsum(p, axis=0)
    return f[np.argmax(c >= c[-1] / 2, axis=0)]


def fatigue_drift(config: SynthConfig, level: float = 0.5, seconds: float = 60.0
                  ) -> dict[str, float]:
    """Median frequency of the finger flexors' best channel in the first and last 5 s of a
    sustained contraction at `level` of maximal (FDS and FDP together)."""
    engine = _clean_engine(config, True)
    u = np.zeros(len(MUSCLE_NAMES))
    u[[i for i, n in enumerate(MUSCLE_NAMES) if n.startswith(("FDS", "FDP"))]] = level
    x = contraction(engine, u, seconds)
    rate = config.emg_rate_hz
    best = int(np.argmax(np.mean(x**2, axis=0)))
    k = round(5 * rate)
    first = float(median_frequency_hz(x[:k, best:best + 1], rate)[0])
    last = float(median_frequency_hz(x[-k:, best:best + 1], rate)[0])
    return {"mdf_start_hz": first, "mdf_end_hz": last, "mdf_drop_pct": 100 * (1 - last / first)}


def neighbour_crosstalk(config: SynthConfig, level: float = 0.3, seconds: float = 2.0
                        ) -> float:
    """Crosstalk as a selective-activation study measures it: one muscle contracts alone, and
    the RMS on the two neighbouring electrodes (45° away, ~3 cm) is taken relative to the RMS
    on the electrode that sees it best; the mean over muscles."""
    m = len(MUSCLE_NAMES)
    ratios = []
    for i in range(m):
        u = np.zeros(m)
        u[i] = level
        rms = np.sqrt(np.mean(contraction(_clean_engine(config, False), u, seconds) ** 2,
                              axis=0))
        best = int(np.argmax(rms))
        c = len(rms)
        ratios.append(0.5 * (rms[(best - 1) % c] + rms[(best + 1) % c]) / rms[best])
    return float(np.mean(ratios))

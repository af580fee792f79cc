"""Surface EMG from muscle excitations: band-limited noise, crosstalk, interference, ADC.

Per muscle, Gaussian noise shaped to the classic sEMG spectrum
P(f) ∝ f_h⁴ f² / ((f² + f_l²)(f² + f_h²)²) (Shwedyk et al. 1977; f_l ≈ 60, f_h ≈ 120 Hz) and
scaled by the excitation — the interference-pattern model, valid above a few % MVC where many
motor units overlap. Fatigue compresses the spectrum (a second, lower-frequency shaping filter
is cross-faded in) and raises the amplitude. Electrodes mix the muscles through the geometric
crosstalk matrix; then contact noise, the amplifier's 20 Hz high-pass, slow gain drift, mains
interference with harmonics, motion artefacts from wrist acceleration, occasional electrode
pops, and a 12-bit ADC with the gForce range (±1.5625 mV). All filters carry their state across
blocks, so the output does not depend on how the session is cut into blocks.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from dexemg_cli.synth.numeric import mix
from dexemg_cli.synth.physiology import SessionSetup, UserPhysiology, electrode_gains

ADC_BITS = 12
# gForce conversion 1.25 V · (x − mid) / (mid · 800): full scale ±1.5625 mV at the skin.
ADC_FULL_SCALE_UV = 1.25e6 / 800.0
ADC_LSB_UV = ADC_FULL_SCALE_UV / 2 ** (ADC_BITS - 1)
HIGHPASS_HZ = 20.0


def shaping_sos(f_low_hz: float, f_high_hz: float, rate_hz: float) -> np.ndarray:
    """Unit-variance digital filter with the sEMG spectrum shape (poles pre-warped)."""

    def warp(f: float) -> float:
        return 2.0 * rate_hz * np.tan(np.pi * min(f, 0.45 * rate_hz) / rate_hz)

    wl, wh = warp(f_low_hz), warp(f_high_hz)
    z, p, k = signal.bilinear_zpk([0.0], [-wl, -wh, -wh], wh * wh, rate_hz)
    sos = signal.zpk2sos(z, p, k)
    impulse = np.zeros(4096)
    impulse[0] = 1.0
    energy = np.sum(signal.sosfilt(sos, impulse) ** 2)
    sos[0, :3] /= np.sqrt(energy)
    return sos


class EmgSynthesizer:
    """Stateful EMG generator: call `block` with consecutive spans of excitation."""

    def __init__(self, user: UserPhysiology, setup: SessionSetup, channels: int, rate_hz: float,
                 mains_hz: float, rng: np.random.Generator) -> None:
        self.user, self.setup = user, setup
        self.channels, self.rate_hz, self.mains_hz = channels, rate_hz, mains_hz
        # one generator per stream, so block boundaries never change which draw goes where
        self._rng_src, self._rng_floor, self._rng_pops = rng.spawn(3)
        self.gains = electrode_gains(user, setup, channels)  # (C, M)
        m = self.gains.shape[1]
        drop = 1.0 - user.fatigue_frequency_drop
        self._sos_fresh = [shaping_sos(user.spectrum_low_hz[i], user.spectrum_high_hz[i], rate_hz)
                           for i in range(m)]
        self._sos_fat = [shaping_sos(user.spectrum_low_hz[i] * drop,
                                     user.spectrum_high_hz[i] * drop, rate_hz) for i in range(m)]
        self._zi_fresh = [np.zeros((s.shape[0], 2)) for s in self._sos_fresh]
        self._zi_fat = [np.zeros((s.shape[0], 2)) for s in self._sos_fat]
        self._hp = signal.butter(4, HIGHPASS_HZ, "highpass", fs=rate_hz, output="sos")
        self._zi_hp = np.zeros((self._hp.shape[0], 2, channels))
        alpha = 1.0 / (user.fatigue_tau_s * rate_hz)
        self._fat_ba = (np.array([alpha]), np.array([1.0, alpha - 1.0]))
        self._zi_fat_state = np.zeros((1, m))
        self._pop_t = np.zeros(0, dtype=np.int64)
        self._pop_ch = np.zeros(0, dtype=np.int64)
        self._pop_amp = np.zeros(0)
        self._pop_tau = np.zeros(0)
        self._pops_until = 0
        self.fatigue = np.zeros(m)

    def _extend_pops(self, until_sample: int) -> None:
        """Electrode pops as a Poisson process, drawn in fixed 60-s windows (block-independent)."""
        window = int(60 * self.rate_hz)
        while self._pops_until < until_sample:
            n = self._rng_pops.poisson(self.setup.pops_per_min)
            t = np.sort(self._rng_pops.integers(self._pops_until, self._pops_until + window, n))
            ch = self._rng_pops.integers(0, self.channels, n)
            amp = self._rng_pops.uniform(150.0, 600.0, n) * self._rng_pops.choice((-1.0, 1.0), n)
            tau = self._rng_pops.uniform(0.01, 0.05, n) * self.rate_hz
            self._pop_t = np.concatenate([self._pop_t, t])
            self._pop_ch = np.concatenate([self._pop_ch, ch])
            self._pop_amp = np.concatenate([self._pop_amp, amp])
            self._pop_tau = np.concatenate([self._pop_tau, tau])
            self._pops_until += window

    def block(self, i0: int, excitation: np.ndarray, wrist_acc_mps2: np.ndarray) -> np.ndarray:
        """EMG (n, C) µV, float32, for samples i0 … i0+n−1.

        excitation: (n, M) neural excitation in [0, 1]; wrist_acc_mps2: (n, 3) world-frame
        acceleration of the wrist (drives motion artefacts).
        """
        u = excitation
        n, m = u.shape
        user, setup = self.user, self.setup
        # fatigue: a slow leaky integral of excitation → spectral compression + amplitude rise
        fat_state, self._zi_fat_state = signal.lfilter(*self._fat_ba, u, axis=0,
                                                       zi=self._zi_fat_state)
        phi = np.clip(user.fatigue_gain * fat_state, 0.0, 1.0)
        self.fatigue = phi[-1]
        white = self._rng_src.standard_normal((n, 2 * m))
        fresh, tired = np.empty((n, m)), np.empty((n, m))
        for k in range(m):  # per muscle (its own spectrum), not per sample
            fresh[:, k], self._zi_fresh[k] = signal.sosfilt(self._sos_fresh[k], white[:, k],
                                                            zi=self._zi_fresh[k])
            tired[:, k], self._zi_fat[k] = signal.sosfilt(self._sos_fat[k], white[:, m + k],
                                                          zi=self._zi_fat[k])
        sources = np.sqrt(1.0 - phi) * fresh + np.sqrt(phi) * tired
        sources *= u * (user.mvc_amplitude_uV * (1.0 + 0.1 * phi))
        x = mix(sources, self.gains.T)
        x += self._rng_floor.standard_normal((n, self.channels)) * setup.noise_floor_uV
        t_s = (i0 + np.arange(n)) / self.rate_hz
        drift = 1.0 + setup.gain_drift * np.sin(
            2 * np.pi * t_s[:, None] / setup.drift_period_s + setup.drift_phase_rad)
        x *= drift
        x, self._zi_hp = signal.sosfilt(self._hp, x, axis=0, zi=self._zi_hp)
        self._add_mains(t_s, x)
        x += mix(wrist_acc_mps2, setup.artefact_uV_per_mps2.T)
        self._add_pops(i0, x)
        code = np.clip(np.round(x / ADC_LSB_UV), -(2 ** (ADC_BITS - 1)), 2 ** (ADC_BITS - 1) - 1)
        return (code * ADC_LSB_UV).astype(np.float32)

    def _add_mains(self, t_s: np.ndarray, x: np.ndarray) -> None:
        """Mains interference with harmonics, slowly modulated (posture, distance to cables)."""
        setup = self.setup
        mod = 1.0 + 0.3 * np.sin(2 * np.pi * setup.mains_modulation_hz * t_s)
        for h, rel in enumerate(setup.mains_harmonics, start=1):
            f = h * self.mains_hz
            if f >= self.rate_hz / 2:
                continue
            x += (rel * setup.mains_uV * mod[:, None]
                  * np.sin(2 * np.pi * f * t_s[:, None] + setup.mains_phase_rad[:, h - 1]))

    def _add_pops(self, i0: int, x: np.ndarray) -> None:
        n = len(x)
        self._extend_pops(i0 + n)
        lookback = int(0.3 * self.rate_hz)
        sel = np.nonzero((self._pop_t >= i0 - lookback) & (self._pop_t < i0 + n))[0]
        idx = i0 + np.arange(n)
        for j in sel:
            dt = idx - self._pop_t[j]
            shape = np.where(dt >= 0, np.exp(-np.maximum(dt, 0) / self._pop_tau[j]), 0.0)
            x[:, self._pop_ch[j]] += self._pop_amp[j] * shape

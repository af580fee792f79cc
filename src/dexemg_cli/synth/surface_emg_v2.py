"""Physiology v2 surface EMG: motor-unit trains, posture-dependent crosstalk, drifts, artefacts
entering before the amplifier's high-pass.

Per muscle, the requested force fraction is turned into the pool's neural drive (inverting its
force–drive relation), the pool fires, and its summed MUAP train is scaled by the muscle's MVC
amplitude. Fatigue (the same leaky integral of effort as v1) slows conduction: MUAPs widen, so
the spectrum compresses and the amplitude rises. Electrode e sees muscle m through the
geometric volume-conductor law of v1, but evaluated at the muscle's current place: it turns
under the skin with forearm rotation, slides along the forearm with finger flexion, and the
band itself slips slowly. Contact gain rises and the noise floor falls as sweat builds up. At
the electrode, mains interference, motion artefacts (acceleration coupling and a skin-stretch
baseline) and electrode pops add to the EMG; then the amplifier's 20 Hz high-pass, which
therefore attenuates the artefacts' low-frequency energy as a real front end does, and the
12-bit ADC.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from dexemg_cli.synth import motor_units as mu
from dexemg_cli.synth.muscles import MUSCLES
from dexemg_cli.synth.numeric import mix
from dexemg_cli.synth.physiology import SessionSetup, UserPhysiology
from dexemg_cli.synth.physiology_v2 import MotorTraits, SessionDrift
from dexemg_cli.synth.surface_emg import ADC_BITS, ADC_LSB_UV, HIGHPASS_HZ, EmgSynthesizer

_TABLE_BINS = 1024
_REST_ROLL_RAD = 0.15  # the wrist's rest roll in the motion programs (forearm rotation zero)
_DISTAL = np.array([m.distal for m in MUSCLES])


def angular_profiles(user: UserPhysiology) -> np.ndarray:
    """(M, bins+1): gain of each muscle at an electrode Δ rad from the muscle's centre.

    The v1 volume-conductor law (five point sources across the muscle's width at its depth +
    fat, gain ((1 + 10²/r0²)/(1 + r²/r0²))^2.5), tabulated over a full turn.
    """
    radius_mm = user.forearm_circumference_m * 1000.0 / (2 * np.pi)
    delta = np.linspace(-np.pi, np.pi, _TABLE_BINS + 1)
    offsets = np.linspace(-0.5, 0.5, 5)
    src = 2 * np.pi * user.muscle_width_frac[:, None] * offsets  # (M, 5) relative angles
    src_r = radius_mm - (user.muscle_depth_mm + user.fat_mm)[:, None]
    d = delta[None, :, None] - src[:, None, :]
    r2 = radius_mm**2 + src_r[:, None] ** 2 - 2 * radius_mm * src_r[:, None] * np.cos(d)
    r0, power, ref_mm = 10.0, 2.5, 10.0
    return (((1.0 + ref_mm**2 / r0**2) / (1.0 + r2 / r0**2)) ** power).mean(axis=2)


def longitudinal_gain(shift_mm: np.ndarray) -> np.ndarray:
    """(…, M): v1's band-position law at a per-muscle relative shift (+ = band more distal)."""
    return np.where(_DISTAL, 0.6 * np.exp(shift_mm / 20.0), np.exp(-shift_mm / 40.0))


class EmgSynthesizerV2(EmgSynthesizer):
    """Stateful v2 EMG generator; shares v1's spectra-free parts (mains, pops, ADC)."""

    def __init__(self, user: UserPhysiology, setup: SessionSetup, motor: MotorTraits,
                 drift: SessionDrift, channels: int, rate_hz: float, mains_hz: float,
                 rng: np.random.Generator, spike_seed: int) -> None:
        super().__init__(user, setup, channels, rate_hz, mains_hz, rng)
        self.motor, self.drift = motor, drift
        depth = user.muscle_depth_mm + user.fat_mm
        self.layout = mu.build_layout(motor.large, depth, np.random.default_rng(motor.pool_seed),
                                      motor.isi_cv)
        self.pools = mu.MotorUnitSpikes(self.layout, rate_hz, spike_seed)
        self._profiles = angular_profiles(user)
        self._electrode_rad = 2 * np.pi * np.arange(channels) / channels
        self._centre_rad = 2 * np.pi * user.muscle_center_frac

    def gains_at(self, t_s: np.ndarray, roll_rad: np.ndarray,
                 flexion_rad: np.ndarray) -> np.ndarray:
        """Crosstalk matrices (n, C, M) at times t_s given forearm roll (n,) and each muscle's
        mean joint flexion (n, M)."""
        setup, drift = self.setup, self.drift
        slip = 1.0 - np.exp(-t_s / drift.slip_tau_s)
        band_rad = np.deg2rad(setup.armband_rotation_deg + drift.slip_deg * slip)
        turn = self.motor.rotation_coupling * (roll_rad - _REST_ROLL_RAD)[:, None]  # (n, M)
        delta = (self._electrode_rad[None, :, None] + band_rad[:, None, None]
                 - self._centre_rad[None, None, :] - turn[:, None, :])
        pos = (np.mod(delta + np.pi, 2 * np.pi) / (2 * np.pi)) * _TABLE_BINS
        i = np.minimum(pos.astype(np.int64), _TABLE_BINS - 1)
        w = pos - i
        m = np.arange(self._profiles.shape[0])
        flat = self._profiles.ravel()
        base = m * (_TABLE_BINS + 1) + i
        g = flat[base] * (1.0 - w) + flat[base + 1] * w
        shift = (setup.longitudinal_shift_mm + drift.slip_mm * slip)[:, None] \
            + self.motor.slide_mm_per_rad * flexion_rad
        g *= longitudinal_gain(shift)[:, None, :]
        return g * setup.electrode_gain[None, :, None]

    @property
    def gain_step(self) -> int:
        """Samples per crosstalk update: the gains are held over the motor units' 20 ms
        control steps (posture changes over hundreds of ms)."""
        return self.pools.step

    def gain_grid(self, i0: int, n: int) -> np.ndarray:
        """Sample indices (K,) of the crosstalk updates covering samples i0 … i0+n−1."""
        step = self.gain_step
        return np.arange((i0 // step) * step, i0 + n, step)

    def block_v2(self, i0: int, excitation: np.ndarray, wrist_acc_mps2: np.ndarray,
                 roll_rad: np.ndarray, flexion_rad: np.ndarray) -> np.ndarray:
        """EMG (n, C) µV, float32, for samples i0 … i0+n−1.

        excitation: (n, M) force-level excitation in [0, 1]; wrist_acc_mps2: (n, 3);
        roll_rad: (K,) forearm rotation (wrist roll) and flexion_rad: (K, M) mean flexion of
        the joints each muscle crosses, at the samples `gain_grid(i0, n)`.
        """
        u = excitation
        n = len(u)
        user, setup, drift = self.user, self.setup, self.drift
        fat_state, self._zi_fat_state = signal.lfilter(*self._fat_ba, u, axis=0,
                                                       zi=self._zi_fat_state)
        phi = np.clip(user.fatigue_gain * fat_state, 0.0, 1.0)
        self.fatigue = phi[-1]
        widening = 1.0 / (1.0 - user.fatigue_frequency_drop * phi)
        drive = mu.drive_for_force(u, self.layout)
        sources = self.pools.block(i0, drive, widening) * user.mvc_amplitude_uV
        t_s = (i0 + np.arange(n)) / self.rate_hz
        grid = self.gain_grid(i0, n)
        step = self.gain_step
        gains = self.gains_at(grid / self.rate_hz, roll_rad, flexion_rad)  # (K, C, M)
        lead = i0 - grid[0]
        padded = np.zeros((len(grid) * step, sources.shape[1]))
        padded[lead:lead + n] = sources
        x = np.einsum("kcm,ksm->ksc", gains, padded.reshape(len(grid), step, -1))
        x = x.reshape(-1, self.channels)[lead:lead + n]
        sweat = 1.0 + drift.sweat_gain * (1.0 - np.exp(-t_s / drift.sweat_tau_s))
        floor = self._rng_floor.standard_normal((n, self.channels)) * setup.noise_floor_uV
        x += floor / sweat[:, None]
        gain = sweat[:, None] * (1.0 + setup.gain_drift * np.sin(
            2 * np.pi * t_s[:, None] / setup.drift_period_s + setup.drift_phase_rad))
        x *= gain
        # interference and artefacts at the electrode, before the amplifier's high-pass
        self._add_mains(t_s, x)
        x += mix(wrist_acc_mps2, setup.artefact_uV_per_mps2.T)
        x += np.linalg.norm(wrist_acc_mps2, axis=1)[:, None] * drift.motion_lowfreq_uV_per_mps2
        self._add_pops(i0, x)
        x, self._zi_hp = signal.sosfilt(self._hp, x, axis=0, zi=self._zi_hp)
        code = np.clip(np.round(x / ADC_LSB_UV), -(2 ** (ADC_BITS - 1)), 2 ** (ADC_BITS - 1) - 1)
        return (code * ADC_LSB_UV).astype(np.float32)


__all__ = ["HIGHPASS_HZ", "EmgSynthesizerV2", "angular_profiles", "longitudinal_gain"]

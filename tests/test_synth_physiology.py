"""Physiological properties of the synthetic EMG, each against its literature value."""

import numpy as np
import pytest
from scipy import signal

from dexemg_cli.synth import SynthConfig
from dexemg_cli.synth.engine import SynthEngine
from dexemg_cli.synth.physiology import electrode_gains
from dexemg_cli.synth.surface_emg import ADC_FULL_SCALE_UV, ADC_LSB_UV, shaping_sos

FS = 500.0


def _run(seconds: float, **kw):
    engine = SynthEngine(SynthConfig(duration_s=seconds, **kw))
    block = engine.next_block(int(seconds * FS))
    t_rel = (block.emg_t_ns - engine.start_ns) / 1e9
    labels = np.full(len(t_rel), "", dtype=object)
    for start, end, seg in engine.segments(int(block.emg_t_ns[-1]) + 1):
        sel = (block.emg_t_ns >= start) & (block.emg_t_ns < end)
        labels[sel] = seg.label + (f"/{seg.phase}" if seg.phase else "")
    return engine, block, labels


@pytest.fixture(scope="module")
def grasp_session():
    return _run(40.0, protocol=("grasp",), user=1, session=2)


def _median_frequency(x: np.ndarray) -> np.ndarray:
    f, p = signal.welch(x, fs=FS, nperseg=256, axis=0)
    c = np.cumsum(p, axis=0)
    return f[np.argmax(c >= c[-1] / 2, axis=0)]


def test_median_frequency_in_physiological_band(grasp_session):
    """sEMG median frequency 60–120 Hz during contraction (Merletti & Parker 2004)."""
    _, b, labels = grasp_session
    held = np.isin(labels, ["grasp/lift", "grasp/transport"])
    mdf = _median_frequency(b.emg_uV[held].astype(float))
    assert np.all((mdf > 60) & (mdf < 120)), mdf


def test_fatigue_shifts_the_spectrum_down():
    fresh, tired = shaping_sos(65, 130, FS), shaping_sos(65 * 0.8, 130 * 0.8, FS)
    rng = np.random.default_rng(0)
    x = rng.standard_normal(20000)
    mdf_fresh = _median_frequency(signal.sosfilt(fresh, x)[:, None])[0]
    mdf_tired = _median_frequency(signal.sosfilt(tired, x)[:, None])[0]
    assert mdf_tired < 0.9 * mdf_fresh
    assert np.std(signal.sosfilt(fresh, x)) == pytest.approx(1.0, rel=0.05)  # unit variance


def test_rms_rises_with_grip_force(grasp_session):
    _, b, labels = grasp_session
    win = 100  # 200 ms windows
    n = len(b.emg_uV) // win * win
    rms = np.sqrt((b.emg_uV[:n].astype(float).reshape(-1, win, 8) ** 2).mean(axis=1)).mean(axis=1)
    force = b.force_n[:n].sum(axis=1).reshape(-1, win).mean(axis=1)
    rest = np.array([lab == "rest" for lab in labels[:n:win]])
    low = (force > 2) & (force < 10)
    high = force > 18
    assert low.sum() > 5 and high.sum() > 5 and rest.sum() > 5
    assert np.median(rms[rest]) < np.median(rms[low]) < np.median(rms[high])
    held = force > 1
    rho = np.corrcoef(np.argsort(np.argsort(force[held])), np.argsort(np.argsort(rms[held])))[0, 1]
    assert rho > 0.6


def _emg_lead_s(block, reference: np.ndarray | None = None) -> float:
    """Lag maximising the cross-correlation of EMG envelope and flexor torque (or
    `reference` (n,)) (EMG first > 0)."""
    b, a = signal.butter(2, 4.0, fs=FS)
    env = signal.filtfilt(b, a, np.abs(block.emg_uV.astype(float)), axis=0).sum(axis=1)
    torque = np.maximum(block.torque_nm, 0.0).sum(axis=1) if reference is None else reference
    env, torque = env - env.mean(), torque - torque.mean()
    lags = np.arange(0, 100)  # samples, EMG earlier than torque
    m = len(env) - 200
    cc = [np.dot(env[100 - k:100 - k + m], torque[100:100 + m]) for k in lags]
    return lags[int(np.argmax(cc))] / FS


def test_emg_leads_torque_by_the_electromechanical_delay():
    """EMG precedes force by the EMD (30–100 ms; Cavanagh & Komi 1979); torque lags the EMG.

    v1: its EMG is the excitation itself, so activation dynamics add a further 10–30 ms of
    lead on top of the pure delay."""
    leads = {}
    for delay in (0.04, 0.09):
        _, b, _ = _run(30.0, protocol=("grasp",), electromechanical_delay_s=delay, user=2,
                       physiology="v1")
        leads[delay] = _emg_lead_s(b)
        assert delay - 0.005 <= leads[delay] <= delay + 0.04, (delay, leads[delay])
    assert leads[0.09] - leads[0.04] == pytest.approx(0.05, abs=0.012)


def test_v2_emg_leads_grip_force_by_the_electromechanical_delay():
    """v2 (the default): motor units fire on 20 ms control steps and each MUAP peaks a few ms
    after its spike, so the envelope follows the excitation 10–15 ms late and the lead over
    force is the EMD less that, still inside the published 30–100 ms; the lead moves with the
    EMD one for one."""
    leads = {}
    for delay in (0.04, 0.09):
        _, b, _ = _run(30.0, protocol=("grasp",), electromechanical_delay_s=delay, user=2)
        leads[delay] = _emg_lead_s(b, b.force_n.sum(axis=1))
        assert 0.03 <= leads[delay] <= delay + 0.04, (delay, leads[delay])
    assert leads[0.09] - leads[0.04] == pytest.approx(0.05, abs=0.012)


def test_armband_rotation_by_one_electrode_rolls_the_gains_exactly():
    e0 = SynthEngine(SynthConfig(armband_rotation_deg=0.0))
    e45 = SynthEngine(SynthConfig(armband_rotation_deg=45.0))
    g0 = electrode_gains(e0.physiology, e0.setup, 8) / e0.setup.electrode_gain[:, None]
    g45 = electrode_gains(e45.physiology, e45.setup, 8) / e45.setup.electrode_gain[:, None]
    np.testing.assert_allclose(g45, np.roll(g0, -1, axis=0), rtol=1e-9)


def test_armband_rotation_by_one_electrode_rolls_the_rms_pattern():
    def pattern(rotation):
        _, b, _ = _run(20.0, armband_rotation_deg=rotation, user=0, session=1)
        x = b.emg_uV.astype(float)
        for f in (50, 100, 150, 200):
            bb, aa = signal.iirnotch(f, 10, fs=FS)
            x = signal.filtfilt(bb, aa, x, axis=0)
        w = x[: len(x) // 250 * 250].reshape(-1, 250, 8)
        rms = np.sqrt((w**2).mean(axis=1))
        act = b.activation[: len(x) // 250 * 250].reshape(-1, 250, b.activation.shape[1])
        busy = act.mean(axis=(1, 2)) > np.quantile(act.mean(axis=(1, 2)), 0.5)
        return np.median(rms[busy], axis=0)

    p0, p45 = pattern(0.0), pattern(45.0)
    rolled = np.corrcoef(p45, np.roll(p0, -1))[0, 1]
    unrolled = np.corrcoef(p45, p0)[0, 1]
    assert rolled > 0.75 and rolled > unrolled + 0.3, (rolled, unrolled)


def test_neighbouring_channels_share_crosstalk(grasp_session):
    """Adjacent electrodes correlate more than opposite ones (volume conduction)."""
    _, b, labels = grasp_session
    held = np.isin(labels, ["grasp/lift", "grasp/transport"])
    r = np.corrcoef(b.emg_uV[held].astype(float).T)
    neighbours = np.mean([r[i, (i + 1) % 8] for i in range(8)])
    opposite = np.mean([r[i, (i + 4) % 8] for i in range(8)])
    assert 0.15 < neighbours < 0.8 and abs(opposite) < neighbours - 0.1


def test_twelve_bit_quantisation_and_range(grasp_session):
    _, b, _ = grasp_session
    codes = b.emg_uV.astype(np.float64) / ADC_LSB_UV
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-3)
    assert np.abs(b.emg_uV).max() <= ADC_FULL_SCALE_UV
    assert len(np.unique(codes)) <= 4096
    assert b.emg_uV.dtype == np.float32


@pytest.mark.parametrize("mains", [50.0, 60.0])
def test_mains_interference_peaks_at_the_line_frequency(mains):
    _, b, labels = _run(12.0, protocol=("rest",), mains_hz=mains)
    f, p = signal.welch(b.emg_uV.astype(float), fs=FS, nperseg=1000, axis=0)
    p = p.mean(axis=1)
    at = p[np.argmin(np.abs(f - mains))]
    near = np.median(p[(np.abs(f - mains) > 4) & (np.abs(f - mains) < 15)])
    assert at > 5 * near
    third = p[np.argmin(np.abs(f - 3 * mains))]
    assert third > 3 * np.median(p[(np.abs(f - 3 * mains) > 4) & (np.abs(f - 3 * mains) < 15)])


def test_rest_is_quiet_but_above_the_noise_floor():
    _, b, labels = _run(10.0, protocol=("rest",))
    rms = np.sqrt((b.emg_uV.astype(float) ** 2).mean(axis=0))
    assert np.all(rms > 1.0) and np.all(rms < 25.0)


def test_fatigue_index_accumulates_with_sustained_effort():
    engine = SynthEngine(SynthConfig(protocol=("grasp",)))
    engine.next_block(int(30 * FS))
    early = engine.emg.fatigue.copy()
    engine.next_block(int(60 * FS))
    assert engine.emg.fatigue.max() > early.max()

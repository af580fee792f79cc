"""EMG signal quality: RMS about the mean, clipping, mains pickup (shared by both live panels)."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.devices.quality import emg_quality

RATE_HZ = 500.0


def _window(n: int = 500, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return np.arange(n) / RATE_HZ, rng.normal(0.0, 20.0, (n, 4))


def test_rms_is_taken_about_the_mean() -> None:
    _, x = _window()
    x[:, 3] += 500.0  # electrode offset
    q = emg_quality(x, RATE_HZ)
    assert q.rms_uV[0] == pytest.approx(20.0, rel=0.1)
    assert q.rms_uV[3] == pytest.approx(np.std(x[:, 3]))  # the offset does not count


def test_mains_share_of_power_counts_the_fundamental_and_harmonics() -> None:
    t, x = _window()
    x[:, 1] += 40.0 * np.sin(2 * np.pi * 50.0 * t)  # sine power 800 µV² vs noise 400 µV²
    x[:, 2] += 40.0 * np.sin(2 * np.pi * 150.0 * t)  # third harmonic alone
    q = emg_quality(x, RATE_HZ)
    assert q.mains_hz == 50.0
    assert q.mains_fraction[1] == pytest.approx(800 / 1200, abs=0.08)
    assert q.mains_fraction[2] == pytest.approx(800 / 1200, abs=0.08)
    assert q.mains_fraction[0] < 0.05


def test_the_dominant_mains_frequency_is_picked() -> None:
    t, x = _window()
    x += 60.0 * np.sin(2 * np.pi * 60.0 * t)[:, None]
    assert emg_quality(x, RATE_HZ).mains_hz == 60.0


def test_saturation_against_the_full_scale_or_a_plateau() -> None:
    _, x = _window()
    x[:, 2] = np.clip(x[:, 2] * 10, -150, 150)  # clips at ±150 µV
    x[:, 3] = 3.0  # lead off: constant, not clipped
    plateau = emg_quality(x, RATE_HZ)
    assert plateau.saturation[2] > 0.2 and plateau.saturation[0] == 0.0
    assert plateau.saturation[3] == 0.0
    scaled = emg_quality(x, RATE_HZ, full_scale_uV=150.0)
    assert scaled.saturation[2] == pytest.approx(plateau.saturation[2], abs=0.02)
    assert scaled.saturation[0] == 0.0


def test_a_short_window_has_no_mains_estimate() -> None:
    _, x = _window(n=32)
    q = emg_quality(x, RATE_HZ)
    assert np.isnan(q.mains_hz) and np.isnan(q.mains_fraction).all()
    assert q.rms_uV.shape == (4,)


# ---------------------------------------------------------------- whole-stream checks
def _feed(checker, rate_hz: float, seconds: float, x: np.ndarray | None = None,
          chunk: int = 10) -> list[str]:
    """Stamps at `rate_hz` (the true rate), in chunks as a device sends them."""
    n = int(seconds * rate_hz)
    rng = np.random.default_rng(1)
    x = rng.normal(0.0, 20.0, (n, 4)) if x is None else x
    t_ns = 1_000_000_000 + (np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    out = []
    for i in range(0, n, chunk):
        out += checker.push(t_ns[i:i + chunk], x[i:i + chunk])
    return out


def test_a_stream_slower_than_declared_is_flagged_once() -> None:
    from dexemg_cli.devices.quality import StreamChecker

    checker = StreamChecker(500.0, 4)
    warnings = _feed(checker, 250.0, 3.0)
    (line,) = warnings
    assert "EMG arrives at 250 Hz by its timestamps but declares 500 Hz" in line
    found = checker.findings()
    assert found.measured_rate_hz == pytest.approx(250.0, rel=0.01) and not found.rate_ok
    assert found.as_dict()["measured_rate_hz"] == pytest.approx(250.0, rel=0.01)
    assert "measured_rate_hz" not in StreamChecker(500.0, 4).findings().as_dict()  # not null


def test_a_stream_at_its_declared_rate_is_not_flagged() -> None:
    from dexemg_cli.devices.quality import StreamChecker

    checker = StreamChecker(500.0, 4)
    assert _feed(checker, 500.0, 3.0) == []
    found = checker.findings()
    assert found.rate_ok and found.flat_channels == () and found.stuck_channels == ()
    assert found.windows == 6


def test_the_rate_is_not_judged_on_too_short_a_span() -> None:
    from dexemg_cli.devices.quality import RATE_MIN_SPAN_S, StreamChecker

    checker = StreamChecker(500.0, 4)
    assert _feed(checker, 250.0, 0.8 * RATE_MIN_SPAN_S) == []
    assert np.isnan(checker.findings().measured_rate_hz)


def test_flat_and_stuck_channels_are_named_once_each() -> None:
    from dexemg_cli.devices.quality import StreamChecker

    rng = np.random.default_rng(2)
    x = rng.normal(0.0, 20.0, (1500, 4))
    x[:, 1] = rng.normal(0.0, 0.1, 1500)  # electrode off: noise floor only
    x[:, 3] = 1234.5  # amplifier stuck at one code
    checker = StreamChecker(500.0, 4)
    warnings = _feed(checker, 500.0, 3.0, x)
    assert len(warnings) == 2
    assert "EMG stuck: ch4 at 1234.5 µV" in warnings[0]
    assert "EMG flat: ch2 (std below 0.5 µV" in warnings[1]
    found = checker.findings()
    assert found.flat_channels == (2,) and found.stuck_channels == (4,)

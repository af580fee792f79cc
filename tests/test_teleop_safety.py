"""Safety layer: joint limits, velocity/acceleration bounds, watchdog, collisions, signal checks."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.teleop.config import SafetyConfig, SignalConfig, WatchdogConfig
from dexemg_cli.teleop.safety import (
    MotionLimiter,
    SafetyLayer,
    SignalMonitor,
    Watchdog,
    WatchdogState,
)

DT = 0.02
LOWER, UPPER = wave22.joint_limits("right")
NAMES = wave22.joint_names("right")


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), v_max=st.floats(0.5, 20), a_max=st.floats(5, 500))
def test_limiter_never_leaves_limits_or_exceeds_bounds(seed, v_max, a_max):
    rng = np.random.default_rng(seed)
    j = len(LOWER)
    lim = MotionLimiter(LOWER, UPPER, np.full(j, v_max), np.full(j, a_max), np.zeros(j))
    prev_q, prev_v = lim.q_rad.copy(), np.zeros(j)
    for _ in range(60):
        # Wild targets, well outside the limits, jumping every tick.
        target = rng.uniform(LOWER - 2, UPPER + 2)
        q = lim.step(target, DT).copy()
        v = (q - prev_q) / DT
        assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
        assert np.all(np.abs(v) <= v_max + 1e-9)
        # Acceleration holds except where a joint limit stopped the joint.
        free = (q > LOWER + 1e-9) & (q < UPPER - 1e-9)
        assert np.all(np.abs(v - prev_v)[free] <= a_max * DT + 1e-9)
        prev_q, prev_v = q, v


def test_limiter_reaches_a_target_without_overshoot():
    j = len(LOWER)
    lim = MotionLimiter(LOWER, UPPER, np.full(j, 6.0), np.full(j, 150.0), np.zeros(j))
    target = np.clip(np.full(j, 1.0), LOWER, UPPER)
    trace = np.array([lim.step(target, DT).copy() for _ in range(100)])
    np.testing.assert_allclose(trace[-1], target, atol=1e-9)
    direction = np.sign(target)
    assert np.all((trace * direction) <= (target * direction) + 1e-9)  # never past the target
    # It takes at least the velocity-limited time (1 rad at 6 rad/s ≈ 9 ticks).
    reached = np.argmax(np.all(np.abs(trace - target) < 1e-9, axis=1))
    assert reached >= int(np.ceil(np.max(np.abs(target)) / 6.0 / DT))


def test_limiter_rejects_inverted_limits():
    with pytest.raises(DexemgError, match="lower limit"):
        MotionLimiter(np.ones(2), np.zeros(2), np.ones(2), np.ones(2), np.zeros(2))


def test_watchdog_states_follow_the_stall_time():
    dog = Watchdog(WatchdogConfig(hold_after_s=0.1, rest_after_s=1.0))
    assert dog.state(0) == WatchdogState.WAITING
    dog.feed(1_000_000_000)
    assert dog.state(1_099_999_999) == WatchdogState.OK
    assert dog.state(1_100_000_000) == WatchdogState.HOLD
    assert dog.state(1_999_999_999) == WatchdogState.HOLD
    assert dog.state(2_000_000_000) == WatchdogState.REST
    dog.feed(2_500_000_000)
    assert dog.state(2_500_000_000) == WatchdogState.OK


class _PushApart:
    """A stand-in for the collision QP: forbids index and middle MCP_AA closer than 0.1 rad."""

    fallbacks = 0
    qp_failures = 0

    def __init__(self) -> None:
        self.i = NAMES.index("right_index_MCP_AA")
        self.m = NAMES.index("right_middle_MCP_AA")

    def project(self, q_target_rad, q_prev_rad):
        q = q_target_rad.copy()
        gap = q[self.i] - q[self.m]
        if gap < 0.1:
            mid = 0.5 * (q[self.i] + q[self.m])
            q[self.i], q[self.m] = mid + 0.05, mid - 0.05
            return q, True
        return q, False


def _layer(projector=None, **safety):
    rest = np.clip(np.zeros(len(NAMES)), LOWER, UPPER)
    return SafetyLayer(NAMES, LOWER, UPPER, rest, SafetyConfig(**safety), WatchdogConfig(),
                       projector)


def test_safety_layer_applies_the_projection_and_counts_it():
    layer = _layer(_PushApart())
    layer.watchdog.feed(0)
    target = np.clip(np.zeros(len(NAMES)), LOWER, UPPER)
    target[layer.joint_names.index("right_index_MCP_AA")] = -0.3  # crosses into the middle
    target[layer.joint_names.index("right_middle_MCP_AA")] = 0.3
    for k in range(30):
        layer.watchdog.feed(k * 20_000_000)
        layer.step(target, k * 20_000_000, DT)
        q = layer.command_rad
        assert q[_PushApart().i] - q[_PushApart().m] >= 0.1 - 1e-12
    assert layer.counters.collisions_rejected > 0
    assert layer.counters.clamped == 0


def test_safety_layer_counts_clamps_and_rate_limits():
    layer = _layer()
    layer.watchdog.feed(0)
    layer.step(UPPER + 1.0, 0, DT)
    assert layer.counters.clamped == 1
    assert layer.counters.rate_limited == 1
    assert np.all(layer.command_rad <= UPPER)


def test_overrides_name_real_joints_and_limit_margin_is_checked():
    with pytest.raises(DexemgError, match="unknown joints"):
        _layer(velocity_overrides_rad_s={"right_elbow": 1.0})
    with pytest.raises(DexemgError, match="leaves no range"):
        _layer(limit_margin_rad=1.0)
    layer = _layer(velocity_overrides_rad_s={"right_index_PIP": 0.5})
    layer.watchdog.feed(0)
    layer.step(UPPER, 0, DT)
    pip = NAMES.index("right_index_PIP")
    assert layer.limiter.v_rad_s[pip] <= 0.5 + 1e-12


def _monitor_with(samples):
    mon = SignalMonitor(samples.shape[1], 500.0, SignalConfig())
    for i in range(0, len(samples), 10):
        mon.push(samples[i:i + 10])
    return mon.evaluate()


def test_signal_checks_flag_flat_saturated_and_mains_channels():
    rng = np.random.default_rng(1)
    n = 512
    t = np.arange(n) / 500.0
    x = (rng.standard_normal((n, 4)) * 50).astype(np.float32)
    x[:, 1] = 3.0  # lead off: constant offset
    x[:, 2] = np.clip(x[:, 2] * 4, -120, 120)  # clipping at the ADC range
    x[:, 3] = 400 * np.sin(2 * np.pi * 50 * t) + 20 * rng.standard_normal(n)  # mains pickup
    q = _monitor_with(x)
    assert [c.ok for c in q] == [True, False, False, False]
    assert q[1].flat and not q[1].saturated
    assert q[2].saturated and not q[2].flat
    assert q[3].mains_overload and q[3].mains_fraction > 0.9
    assert q[0].mains_fraction < 0.1
    assert abs(q[0].rms_uV - 50) < 10


def test_signal_monitor_waits_for_a_full_window():
    mon = SignalMonitor(2, 500.0, SignalConfig(window_samples=64))
    mon.push(np.ones((10, 2), np.float32))
    assert not mon.ready and mon.evaluate() == []
    mon.push(np.ones((100, 2), np.float32))
    assert mon.ready and len(mon.evaluate()) == 2

"""Finite checks: EMG into the model, model frames out, every safety stage, every output."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.teleop.config import SafetyConfig, WatchdogConfig
from dexemg_cli.teleop.guards import EmgGuard, PoseGuard
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.robot_output import check_command
from dexemg_cli.teleop.safety import SafetyLayer, WatchdogState

LOWER, UPPER = wave22.joint_limits("right")
NAMES = wave22.joint_names("right")
DT = 0.02


def test_emg_guard_zeroes_nonfinite_and_clips_beyond_the_limit():
    guard = EmgGuard(1000.0)
    x = np.array([[1.0, np.nan, 3.0], [np.inf, -np.inf, 2e30], [-5e3, 4.0, 999.0]], np.float32)
    bad, usable = guard.zero_nonfinite(x)
    assert (bad, usable) == (3, True)  # the last row arrived whole
    assert np.all(np.isfinite(x)) and x[0, 1] == 0 and x[1, 0] == 0 and x[1, 1] == 0
    assert guard.clip(x) == 2
    np.testing.assert_array_equal(x, [[1, 0, 3], [0, 0, 1000], [-1000, 4, 999]])


def test_emg_guard_leaves_clean_samples_alone_and_flags_dead_links():
    guard = EmgGuard(1000.0)
    x = np.random.default_rng(0).normal(0, 100, (10, 8)).astype(np.float32)
    before = x.copy()
    assert guard.zero_nonfinite(x) == (0, True) and guard.clip(x) == 0
    np.testing.assert_array_equal(x, before)
    dead = np.full((4, 8), np.nan, np.float32)
    dead[1, 0] = 1.0  # one finite value does not make a sample row whole
    assert guard.zero_nonfinite(dead) == (31, False)
    # float32 max: finite, but its float32 square is not; clipped before any arithmetic
    big = np.full((2, 8), np.finfo(np.float32).max, np.float32)
    assert guard.zero_nonfinite(big) == (0, True) and guard.clip(big) == 16


def test_pose_guard_rejects_nonfinite_and_far_out_of_range_frames():
    guard = PoseGuard(LOWER, UPPER, 0.5)
    mid = (LOWER + UPPER) / 2
    assert guard.accepts(np.stack([mid, UPPER + 0.4]))
    for bad in (np.nan, np.inf, -np.inf):
        frame = mid.copy()
        frame[3] = bad
        assert not guard.accepts(frame[None])
    assert not guard.accepts((LOWER - 0.6)[None])


def _layer():
    rest = np.clip(np.zeros(len(NAMES)), LOWER, UPPER)
    return SafetyLayer(NAMES, LOWER, UPPER, rest, SafetyConfig(), WatchdogConfig(), None)


def test_rejected_or_nonfinite_targets_take_the_hold_path():
    layer = _layer()
    target = (LOWER + UPPER) / 2
    for k in range(10):
        layer.watchdog.feed(k * 20_000_000)
        assert layer.step(target, k * 20_000_000, DT) == WatchdogState.OK
    held = layer.command_rad.copy()
    for k in range(10, 15):  # the watchdog is still fed: only the rejection holds
        layer.watchdog.feed(k * 20_000_000)
        poisoned = target.copy()
        poisoned[k % 22] = np.nan
        state = layer.step(poisoned, k * 20_000_000, DT)
        assert state == WatchdogState.HOLD and np.all(np.isfinite(layer.command_rad))
    assert layer.counters.nonfinite_blocked == 5
    # The hold brakes from the current velocity toward the pose at rejection onset.
    assert np.abs(layer.command_rad - held).max() < 6.0 * DT * 5
    layer.watchdog.feed(15 * 20_000_000)
    assert layer.step(target, 15 * 20_000_000, DT, rejected=True) == WatchdogState.HOLD
    layer.watchdog.feed(16 * 20_000_000)
    assert layer.step(target, 16 * 20_000_000, DT) == WatchdogState.OK  # recovers by itself


class _NanProjector:
    """A projection that breaks after its first answer (the rest pose): it answers NaN."""

    fallbacks = 0
    qp_failures = 0

    def __init__(self) -> None:
        self.calls = 0

    def project(self, q_target_rad, q_prev_rad):
        self.calls += 1
        if self.calls == 1:
            return q_target_rad.copy(), False
        return np.full_like(q_target_rad, np.nan), True


def test_a_nonfinite_projection_is_undone():
    rest = np.clip(np.zeros(len(NAMES)), LOWER, UPPER)
    layer = SafetyLayer(NAMES, LOWER, UPPER, rest, SafetyConfig(), WatchdogConfig(),
                        _NanProjector())
    layer.watchdog.feed(0)
    before = layer.command_rad.copy()
    layer.step(UPPER, 0, DT)
    np.testing.assert_array_equal(layer.command_rad, before)
    assert layer.counters.nonfinite_blocked == 1


def test_a_nonfinite_rest_pose_is_refused():
    class Broken:
        fallbacks = qp_failures = 0

        def project(self, q_target_rad, q_prev_rad):
            return np.full_like(q_target_rad, np.nan), True

    rest = np.clip(np.zeros(len(NAMES)), LOWER, UPPER)
    with pytest.raises(DexemgError, match="rest pose"):
        SafetyLayer(NAMES, LOWER, UPPER, rest, SafetyConfig(), WatchdogConfig(), Broken())


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_outputs_refuse_nonfinite_commands_whoever_calls(bad):
    q = np.zeros(len(NAMES))
    q[5] = bad
    with pytest.raises(DexemgError, match="non-finite robot command.*right_index_MCP_FE"):
        NoneOutput().send(0, NAMES, q, None)
    pose = np.eye(4)
    pose[0, 3] = bad
    with pytest.raises(DexemgError, match="hand base pose"):
        check_command(NAMES, np.zeros(len(NAMES)), pose)
    with pytest.raises(DexemgError, match="shape"):
        check_command(NAMES, np.zeros(3), None)


class _LostTracking:
    """Wraps the wrist replay: from 0.5 s on, every pose arrives as NaN / a zero quaternion."""

    def __init__(self, inner, clock) -> None:
        self.inner, self.clock = inner, clock
        self.kind, self.name = inner.kind, "lost-tracking"

    def start(self):
        self.inner.start()
        self.t0 = self.clock.now_ns()

    def read(self, timeout_s):
        from dataclasses import replace

        chunks = self.inner.read(timeout_s)
        if self.clock.now_ns() - self.t0 < 500_000_000:
            return chunks
        out = []
        for i, c in enumerate(chunks):
            v = np.array(c.values)
            v[:, :3] = np.nan if i % 2 else 0.0
            v[:, 3:] = 0.0
            out.append(replace(c, values=v))
        return out

    def stop(self):
        self.inner.stop()


def test_invalid_wrist_poses_keep_the_last_base_pose(tmp_path):
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.teleop.config import load_config
    from dexemg_cli.teleop.runner import TeleopOptions, build_loop
    from tests.teleop_support import write_checkpoint, write_session

    session = write_session(tmp_path / "s.mcap", duration_s=1.5)
    opts = TeleopOptions(model=write_checkpoint(tmp_path / "m.pt"), emg=f"replay:{session}",
                         wrist=f"replay:{session}",
                         config=load_config(safety__collision_check=False))
    clock = SimulatedClock()
    poses = []

    class Out(NoneOutput):
        def send(self, t_ns, joint_names, positions_rad, T_world_hand):
            super().send(t_ns, joint_names, positions_rad, T_world_hand)
            poses.append(None if T_world_hand is None else np.array(T_world_hand))

    loop = build_loop(opts, clock=clock, output=Out())
    loop.wrist_source = _LostTracking(loop.wrist_source, clock)
    summary = loop.run()
    assert summary.ticks > 60 and summary.counters.wrist_rejected > 20
    late = [p for p in poses[40:] if p is not None]
    assert late and all(np.array_equal(p, late[0]) for p in late)  # held, finite
    assert np.all(np.isfinite(late[0]))

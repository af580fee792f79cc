"""Hostile EMG through the real teleop loop on a simulated clock (property-based).

Whatever the EMG does — gaps, saturation, NaN/inf bursts, noise up to float32 max — every
command the robot receives is finite, within the joint limits, collision-free by the exact
coal check the benchmarks use, and within the velocity/acceleration bounds, except on the
ticks the collision projection moved the command and the tick after, where the documented
excess bound holds (|q̇| ≤ 2·v_max, |Δq̇| ≤ 4·v_max per tick). Once the input is sane again
the loop recovers by itself.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.hands import wave22
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.projector import SafetyProjector
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.hostile_emg import FLOAT32_MAX, KINDS, HostileSource, Segment

LOWER, UPPER = wave22.joint_limits("right")
V_MAX, A_MAX, DT = 6.0, 150.0, 0.02
DURATION_S = 3.0
HOSTILE_UNTIL_S = 1.6  # the rest of the run is clean: time to recover
SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.fixture(scope="module")
def files():
    """The shipped trained checkpoint and the shipped session it was trained for."""
    return {"session": SAMPLE / "sample_session.mcap", "ckpt": SAMPLE / "emg2pose-synthetic.pt"}


@pytest.fixture(scope="module")
def projector():
    return SafetyProjector("wave22", "right")


def run_hostile(files, segments, seed=0, **config):
    """Run the loop over the hostile replay; returns (commands (T, J), per-tick stats, summary)."""
    clock = SimulatedClock()
    cfg = load_config(safety__max_velocity_rad_s=V_MAX, safety__max_acceleration_rad_s2=A_MAX,
                      **config)
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "log.mcap"
        opts = TeleopOptions(model=files["ckpt"], emg=f"replay:{files['session']}", log=log,
                             config=cfg)
        loop = build_loop(opts, clock=clock, output=NoneOutput())
        loop.emg_source = HostileSource(loop.emg_source, clock, segments, seed)
        summary = loop.run(duration_s=DURATION_S)
        s = Session(log)
        q = s.joint_positions("/teleop/command").positions_rad
        stats = [p for _, p in s.json_messages("/teleop/stats")]
    assert len(q) == len(stats) == summary.ticks
    return q, stats, summary


def check_commands(q, stats, projector):
    """Every safety property of the commands the robot received."""
    assert np.all(np.isfinite(q))
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    assert min(projector.distance_m(x) for x in q) >= 0.0
    projected = np.array([p["collision_projected"] for p in stats])
    v = np.diff(q, axis=0) / DT  # v[i]: velocity of tick i + 1
    dv = np.abs(np.diff(v, axis=0))  # dv[i]: change of velocity at tick i + 2
    touched = projected[1:] | projected[:-1]  # a projected tick or the one after it
    assert np.abs(v[~projected[1:]]).max(initial=0) <= V_MAX + 1e-9
    assert np.abs(v).max(initial=0) <= 2 * V_MAX + 1e-9
    assert dv[~touched[1:]].max(initial=0) <= A_MAX * DT + 1e-9
    assert dv.max(initial=0) <= 4 * V_MAX + 1e-9


def _lay_out(parts) -> list[Segment]:
    """(kind, pause before, duration, amplitude) → back-to-back segments that never overlap,
    all over by HOSTILE_UNTIL_S."""
    segs, t = [], 0.0
    for kind, pause, duration, amplitude in parts:
        start = t + pause
        if start >= HOSTILE_UNTIL_S - 0.02:
            break
        duration = min(duration, HOSTILE_UNTIL_S - start)
        segs.append(Segment(kind, start, duration, amplitude))
        t = start + duration
    return segs or [Segment("nan", 0.2, 0.2)]


segments = st.lists(
    st.tuples(
        st.sampled_from(KINDS),
        st.floats(0.0, 0.4),
        st.floats(0.02, 0.6),
        st.one_of(st.sampled_from([2e3, 1e6, 1e30, FLOAT32_MAX]), st.floats(1.0, FLOAT32_MAX)),
    ),
    min_size=1, max_size=4,
).map(_lay_out)


@settings(max_examples=8, deadline=None, derandomize=True)
@example(segs=[Segment("noise", 0.3, 1.3, 1e30)])  # a burst of 1e30 µV white noise
@example(segs=[Segment("nan", 0.3, 0.5), Segment("inf", 1.0, 0.3),
               Segment("saturate", 1.3, 0.3, FLOAT32_MAX)])
@given(segs=segments)
def test_hostile_emg_never_reaches_the_robot(files, projector, segs):
    q, stats, summary = run_hostile(files, segs)
    check_commands(q, stats, projector)
    # Recovery: once the input is sane the model drives the hand again, unassisted.
    last_bad_s = max(s.end_s for s in segs)
    after = stats[int((last_bad_s + 1.2) / DT):]
    assert after and all(p["state"] == "ok" and not p["prediction_rejected"] for p in after)
    c = summary.counters
    assert c.nonfinite_blocked == 0  # the guards upstream caught everything
    assert c.emg_nonfinite == sum(p["emg_nonfinite"] for p in stats)
    assert c.emg_clipped == sum(p["emg_clipped"] for p in stats)
    if any(s.kind in ("nan", "inf", "channel_nan") and s.duration_s > 0.05 for s in segs):
        assert c.emg_nonfinite > 0


def test_1e30_noise_is_clipped_before_the_model_and_flagged(files, projector):
    """White noise of 1e30 µV (finite float32) for 1 s: clipped before the model, counted."""
    q, stats, summary = run_hostile(files, [Segment("noise", 0.5, 1.0, 1e30)])
    check_commands(q, stats, projector)
    assert summary.counters.emg_clipped > 0.9 * 1.0 * 500 * 8
    assert summary.counters.predictions_rejected == 0
    assert summary.as_dict()["emg_clipped"] == summary.counters.emg_clipped


def test_nan_poses_from_the_network_are_rejected_held_and_recovered(files, projector):
    """With the input limit opened to float32 max, 1e30 µV noise reaches the real network and
    it answers NaN poses (the failure this layer exists for): each is rejected, the pose held
    through the watchdog's hold path, the recurrent state restarted, and the loop recovers."""
    segs = [Segment("noise", 0.5, 1.0, 1e30)]
    q, stats, summary = run_hostile(files, segs, signal__max_input_uV=FLOAT32_MAX)
    check_commands(q, stats, projector)
    c = summary.counters
    assert c.predictions_rejected > 0
    assert c.emg_clipped == 0
    rejected = [i for i, p in enumerate(stats) if p["prediction_rejected"]]
    assert all(stats[i]["state"] == "hold" for i in rejected)
    assert all(p["state"] == "ok" for p in stats[int(2.0 / DT):])  # sane input: driving again


class _Adversary:
    """A predictor asking for a random pose within the limits every frame (most of them put
    fingers through each other) and, now and then, a NaN or a pose far out of range."""

    effort = None  # no grip-effort output

    def __init__(self, seed=0):
        self.rng = np.random.default_rng(seed)

    def push(self, emg_uV):
        frames = self.rng.uniform(LOWER, UPPER, (len(emg_uV) // 10, len(LOWER)))
        if len(frames) and self.rng.random() < 0.1:
            frames[-1, self.rng.integers(len(LOWER))] = self.rng.choice([np.nan, 1e3])
        return frames

    def reset(self, theta0_rad=None):
        return None


def test_projection_excess_stays_within_its_bound_under_colliding_targets(files, projector):
    """Where the projection does work (an adversarial predictor), its documented excess bound
    holds and everything else stays within the normal bounds."""
    clock = SimulatedClock()
    cfg = load_config(safety__max_velocity_rad_s=V_MAX, safety__max_acceleration_rad_s2=A_MAX)
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "log.mcap"
        opts = TeleopOptions(model=files["ckpt"], emg=f"replay:{files['session']}", log=log,
                             config=cfg)
        loop = build_loop(opts, clock=clock, output=NoneOutput())
        loop.predictor = _Adversary()
        loop.emg_source = HostileSource(loop.emg_source, clock, [Segment("nan", 0.5, 0.3)])
        summary = loop.run(duration_s=2.0)
        s = Session(log)
        q = s.joint_positions("/teleop/command").positions_rad
        stats = [p for _, p in s.json_messages("/teleop/stats")]
    projected = sum(p["collision_projected"] for p in stats)
    assert projected > 20 and summary.counters.predictions_rejected > 0
    assert summary.as_dict()["collision_fallbacks"] <= projected
    check_commands(q, stats, projector)


@pytest.mark.parametrize("max_input_uV", [200_000.0, FLOAT32_MAX])
def test_window_mode_survives_the_same_input(files, projector, max_input_uV):
    """The published sliding window (re-decoded each tick) behind the same guards."""
    segs = [Segment("noise", 0.4, 0.6, 1e30), Segment("nan", 1.1, 0.3)]
    q, stats, summary = run_hostile(files, segs, loop__mode="window",
                                    signal__max_input_uV=max_input_uV)
    check_commands(q, stats, projector)
    assert summary.counters.emg_nonfinite > 0
    if max_input_uV == FLOAT32_MAX:  # the garbage reached the network: its NaN poses refused
        assert summary.counters.predictions_rejected > 0
    assert all(p["state"] == "ok" for p in stats[int(2.4 / DT):])

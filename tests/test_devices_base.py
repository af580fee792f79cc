"""The `Source` contract: a device written only against devices/base.py records correctly."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dexemg_cli.devices.base import Chunk, ClockOffset, Source, StreamKind
from dexemg_cli.devices.recorder import device_metadata, record_session
from dexemg_cli.session import Session

T0_NS = 1_700_000_000_000_000_000


class PlannedSource:
    """Delivers a fixed plan of chunks, one per read, then reports itself exhausted."""

    def __init__(self, kind: StreamKind, plan: list[Chunk], name: str, skeleton: str = "",
                 full_scale_uV: float | None = None, lost: int = 0,
                 offsets: tuple[ClockOffset, ...] = ()) -> None:
        self.kind, self.name = kind, name
        self._plan, self._skeleton, self._full_scale_uV = list(plan), skeleton, full_scale_uV
        self._lost, self._offsets = lost, offsets
        self.running = False

    @property
    def dropped_samples(self) -> int:
        return self._lost

    @property
    def skeleton_name(self) -> str:
        return self._skeleton

    @property
    def full_scale_uV(self) -> float | None:
        return self._full_scale_uV

    @property
    def offsets(self) -> tuple[ClockOffset, ...]:
        return self._offsets

    @property
    def exhausted(self) -> bool:
        return not self._plan

    def info(self) -> dict:
        out = {"driver": "planned", "chunks_left": len(self._plan)}
        if self.kind == "emg":
            out.update(sample_rate_hz=500.0, channel_count=2)
        return out

    def start(self) -> None:
        self.running = True

    def read(self, timeout_s: float) -> list[Chunk]:
        time.sleep(min(timeout_s, 0.002))
        return [self._plan.pop(0)] if self._plan else []

    def stop(self) -> None:
        self.running = False


def _emg_plan(n_chunks: int, full_scale_uV: float) -> list[Chunk]:
    rng = np.random.default_rng(3)
    plan = []
    for k in range(n_chunks):
        idx = np.arange(k * 10, (k + 1) * 10)
        values = rng.normal(0.0, 30.0, (10, 2)).astype(np.float32)
        values[:, 1] = full_scale_uV  # channel 1 pinned at the ADC limit
        plan.append(Chunk("emg", T0_NS + idx * 2_000_000, values, 500.0, k))
    return plan


def _keypoint_plan(n: int) -> list[Chunk]:
    positions = np.linspace(0.0, 0.1, n * 21 * 3, dtype=np.float32).reshape(n, 21, 3)
    t_ns = T0_NS + np.arange(n) * 10_000_000
    return [Chunk("keypoints", t_ns[i:i + 1], positions[i:i + 1], 100.0, i,
                  np.ones((1, 21), bool)) for i in range(n)]


def test_a_new_source_satisfies_the_protocol() -> None:
    assert isinstance(PlannedSource("emg", [], "planned"), Source)


def test_a_source_written_against_the_protocol_records_every_member(tmp_path) -> None:
    full_scale = 2000.0
    offsets = (ClockOffset(T0_NS, 0.25), ClockOffset(T0_NS + 10**9, 0.26))
    emg = PlannedSource("emg", _emg_plan(30, full_scale), "planned-emg",
                        full_scale_uV=full_scale, lost=7, offsets=offsets)
    glove = PlannedSource("keypoints", _keypoint_plan(20), "planned-glove",
                          skeleton="mediapipe-21")
    sources = {"emg": emg, "glove": glove}
    for s in sources.values():
        s.start()
    meta = device_metadata({"emg": "planned:emg", "glove": "planned:glove"}, sources, "u0", "s0")
    assert meta["devices"]["emg"]["driver"] == "planned"
    final = record_session(tmp_path / "planned.mcap", sources, meta, duration_s=0.5)
    assert not emg.running and not glove.running and emg.exhausted
    status = {s.name: s for s in final.streams}
    assert status["emg"].dropped_samples == 7 and status["emg"].device == "planned-emg"
    quality = status["emg"].quality
    assert quality is not None and quality.saturation[1] == 1.0 and quality.saturation[0] == 0.0
    session = Session(tmp_path / "planned.mcap")
    _, samples = session.emg()
    assert samples.shape == (300, 2)
    frames = session.keypoints()
    assert frames.skeleton == "mediapipe-21" and frames.positions_m.shape == (20, 21, 3)
    clock = [m for _, m in session.json_messages("/devices/clock")]
    assert [c["offset_s"] for c in clock] == [0.25, 0.26]
    summary = session.json_messages("/recorder/summary")[0][1]["streams"]
    assert summary["emg"]["dropped_samples"] == 7
    assert summary["emg"]["info"]["chunks_left"] == 0


def _shipped_sources() -> list[object]:
    from dexemg_cli.devices.gforce import GForceSource
    from dexemg_cli.devices.lsl import LslSource
    from dexemg_cli.devices.openvr import OpenVRSource
    from dexemg_cli.devices.replay import Recording, ReplaySource
    from dexemg_cli.devices.synthetic import SyntheticSource
    from dexemg_cli.synth import SynthConfig

    recording = Recording("emg", T0_NS + np.arange(10) * 2_000_000,
                          np.zeros((10, 2), np.float32), 500.0)
    return [LslSource("emg", "type=EMG"), GForceSource(), OpenVRSource(),
            SyntheticSource("emg", SynthConfig()), ReplaySource(recording)]


@pytest.mark.parametrize("index", range(5))
def test_every_shipped_source_implements_the_whole_protocol(index: int) -> None:
    source = _shipped_sources()[index]
    assert isinstance(source, Source), type(source).__name__
    assert isinstance(source.dropped_samples, int) and isinstance(source.skeleton_name, str)
    assert source.exhausted is False and len(source.offsets) == 0


class ClockedEmg(PlannedSource):
    """EMG stamped on a clock: 20 ms packets of noise for `duration_s`, then exhausted."""

    def __init__(self, clock, duration_s: float, channels: int = 8) -> None:
        super().__init__("emg", [], "clocked-emg")
        self._clock, self._channels = clock, channels
        self._rng = np.random.default_rng(5)
        self._packets = int(duration_s / 0.02)
        self._sent = 0

    @property
    def exhausted(self) -> bool:
        return self._sent >= self._packets

    def start(self) -> None:
        super().start()
        self._t0_ns = self._clock.now_ns()

    def read(self, timeout_s: float) -> list[Chunk]:
        due = min(self._packets, (self._clock.now_ns() - self._t0_ns) // 20_000_000)
        out = []
        while self._sent < due:
            k = self._sent
            t_ns = self._t0_ns + (k * 10 + np.arange(10)) * 2_000_000
            values = self._rng.normal(0.0, 40.0, (10, self._channels)).astype(np.float32)
            out.append(Chunk("emg", t_ns, values, 500.0, k))
            self._sent += 1
        return out


def test_the_teleop_loop_runs_a_protocol_only_source_until_it_is_exhausted(tmp_path) -> None:
    from dexemg_cli.clock import SimulatedClock
    from dexemg_cli.teleop.config import load_config
    from dexemg_cli.teleop.outputs import NoneOutput
    from dexemg_cli.teleop.runner import TeleopOptions, build_loop
    from tests.teleop_support import write_checkpoint, write_session

    clock = SimulatedClock()
    opts = TeleopOptions(model=write_checkpoint(tmp_path / "m.pt"),
                         emg=f"replay:{write_session(tmp_path / 's.mcap', duration_s=1.0)}",
                         config=load_config(safety__collision_check=False))
    loop = build_loop(opts, clock=clock, output=NoneOutput())
    source = ClockedEmg(clock, duration_s=1.5)
    loop.emg_source = source
    loop.run()  # no duration: the source's `exhausted` ends the run
    assert source.exhausted and not source.running
    assert 70 <= loop.ticks <= 80  # 1.5 s at 50 Hz

"""gForce protocol: configuration bytes, packet parsing, µV conversion and loss detection."""

from __future__ import annotations

import asyncio
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dexemg_cli.devices.gforce import (
    CMD_CHAR_UUID,
    DATA_CHAR_UUID,
    DATA_TYPE_EMG_RAW,
    EmgConfig,
    GForceSource,
    LossDetector,
    Reassembler,
    codes_to_uV,
    config_command,
    full_scale_uV,
    notify_switch_command,
    open_gforce,
    parse_emg_packet,
    parse_response,
)
from dexemg_cli.errors import DexemgError


def test_config_command_bytes() -> None:
    # 0x3F, 500 = 0x01F4 LE, mask 0x00FF LE, 128-byte batches, 12 bit.
    assert config_command(EmgConfig()) == bytes([0x3F, 0xF4, 0x01, 0xFF, 0x00, 0x80, 0x0C])
    assert config_command(EmgConfig(1000, 0x0F, 64, 8)) == bytes(
        [0x3F, 0xE8, 0x03, 0x0F, 0x00, 0x40, 0x08]
    )


def test_config_validation() -> None:
    with pytest.raises(DexemgError, match="8 or 12 bit"):
        EmgConfig(resolution_bits=16)
    with pytest.raises(DexemgError, match="selects no channel"):
        EmgConfig(channel_mask=0)
    assert EmgConfig().samples_per_packet == 8
    assert EmgConfig(resolution_bits=8).samples_per_packet == 16


def test_notify_switch_bytes() -> None:
    assert notify_switch_command(0x80) == bytes([0x4F, 0x80, 0x00, 0x00, 0x00])
    assert notify_switch_command(0) == bytes([0x4F, 0, 0, 0, 0])


def test_parse_response() -> None:
    resp = parse_response(bytes([0x00, 0x3F]))
    assert resp.ok and resp.command == 0x3F and resp.data == b""
    bad = parse_response(bytes([0x02, 0x3F, 0x01]))
    assert not bad.ok and bad.reason == "bad parameter" and bad.data == b"\x01"
    with pytest.raises(DexemgError, match="malformed"):
        parse_response(b"\x00")


def test_reassembler_joins_countdown_fragments() -> None:
    r = Reassembler()
    assert r.feed(bytes([0xFF, 2]) + b"ab") is None
    assert r.feed(bytes([0xFF, 1]) + b"cd") is None
    assert r.feed(bytes([0xFF, 0]) + b"ef") == b"abcdef"
    assert r.feed(b"\x08xyz") == b"\x08xyz"  # whole packets pass straight through
    assert r.feed(bytes([0xFF, 2]) + b"ab") is None
    assert r.feed(bytes([0xFF, 0]) + b"ef") == b"ef"  # fragment 1 was lost: the train restarts
    assert r.broken == 1


def test_parse_8bit_packet_and_vendor_conversion() -> None:
    codes = np.arange(128, dtype=np.uint8).reshape(16, 8)
    packet = bytes([DATA_TYPE_EMG_RAW]) + codes.tobytes()
    assert len(packet) == 129
    parsed = parse_emg_packet(packet, 8, 8)
    np.testing.assert_array_equal(parsed, codes)
    # The armband's 8-bit ADC: volts = 1.25 (x − 128) / (128 · 800).
    expected_uV = 1.25 * (codes.astype(float) - 128) / (128 * 800) * 1e6
    np.testing.assert_allclose(codes_to_uV(parsed, 8), expected_uV, rtol=1e-6)


def test_parse_12bit_packet_low_byte_first() -> None:
    raw = bytes([DATA_TYPE_EMG_RAW]) + bytes([0x34, 0x02] * 8 + [0xFF, 0x0F] * 8)
    codes = parse_emg_packet(raw, 8, 12)
    assert codes.shape == (2, 8)
    assert (codes[0] == 0x234).all() and (codes[1] == 0xFFF).all()
    uV = codes_to_uV(codes, 12)
    assert uV[1, 0] == pytest.approx(full_scale_uV(12), rel=1e-6)
    assert codes_to_uV(np.array([[2048]]), 12)[0, 0] == 0.0


@pytest.mark.parametrize(
    ("packet", "message"),
    [(b"", "empty"), (b"\x01abc", "type 0x01"), (b"\x08" + b"\x00" * 15, "not a multiple"),
     (b"\x08" + b"\xff\xff" * 8, "above 4095")],
)
def test_bad_packets_are_rejected(packet: bytes, message: str) -> None:
    with pytest.raises(DexemgError, match=message):
        parse_emg_packet(packet, 8, 12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.lists(st.integers(0, 4095), min_size=8, max_size=8), min_size=1, max_size=12))
def test_12bit_round_trip(rows: list[list[int]]) -> None:
    values = [v for row in rows for v in row]
    packet = bytes([DATA_TYPE_EMG_RAW]) + struct.pack(f"<{len(values)}H", *values)
    parsed = parse_emg_packet(packet, 8, 12)
    np.testing.assert_array_equal(parsed.ravel(), values)


def _arrivals(n_packets: int, lost: set[int], seed: int) -> list[int]:
    """Host arrival times of 8-sample packets at 500 Hz with BLE-like bunching and jitter."""
    rng = np.random.default_rng(seed)
    period_ns = 16_000_000
    out = []
    for k in range(n_packets):
        if k in lost:
            continue
        jitter = rng.exponential(4e6) + (rng.random() < 0.1) * rng.uniform(5e6, 30e6)
        out.append(1_000_000_000_000 + (k + 1) * period_ns + int(jitter))
    return sorted(out)


@pytest.mark.parametrize("lost", [set(), {200}, {150, 151, 400}])
def test_loss_detector_counts_missing_packets(lost: set[int]) -> None:
    det = LossDetector(rate_hz=500.0, samples_per_packet=8)
    times = []
    for arrival in _arrivals(625, lost, seed=3):  # 10 s
        t, _ = det.sample_times_ns(arrival, 8)
        times.append(t)
    assert det.lost_packets == len(lost)
    t_all = np.concatenate(times)
    assert (np.diff(t_all) > 0).all()
    # After the losses are found the sample clock covers them: the last sample lands on time.
    assert abs(t_all[-1] - (1_000_000_000_000 + 625 * 16_000_000)) < 20_000_000


def test_sample_times_stay_increasing_when_the_latency_estimate_drops() -> None:
    """A loaded host delivers the first second late; once it catches up the latency estimate
    drops, and the stamps slew back instead of jumping into the past."""
    det = LossDetector(rate_hz=500.0, samples_per_packet=8)
    arrivals = _arrivals(250, set(), seed=4)
    late = np.array([a + (40_000_000 if i < 62 else 0) for i, a in enumerate(arrivals)])
    arrivals = np.maximum.accumulate(late).tolist()  # BLE delivers in order: a burst catches up
    t_all = np.concatenate([det.sample_times_ns(a, 8)[0] for a in arrivals])
    assert det.lost_packets == 0
    assert (np.diff(t_all) > 0).all()
    assert abs(t_all[-1] - (1_000_000_000_000 + 250 * 16_000_000)) < 20_000_000


def test_open_gforce_only_for_emg() -> None:
    with pytest.raises(DexemgError, match="EMG only"):
        open_gforce("", "wrist")
    assert open_gforce("AA:BB:CC:DD:EE:FF", "emg").address == "AA:BB:CC:DD:EE:FF"


def test_no_adapter_or_device_is_a_clear_error() -> None:
    """On a machine without Bluetooth (or without the armband) start() says so in one line."""
    source = GForceSource(scan_timeout_s=0.5)
    with pytest.raises(DexemgError, match="Bluetooth adapter|no gForce armband"):
        source.start()
    source.stop()


class SimulatedArmband:
    """A gForce armband at the GATT level, for the driver's whole connect → stream → stop path.

    Implements the vendor protocol as the device does: answers 0x3E/0x3F/0x4F on the command
    characteristic (`[code, command, data…]`, long answers fragmented with 0xFF), and once
    raw EMG is switched on sends a 12-bit packet (8 samples × 8 channels) every 16 ms on the
    data characteristic, skipping the packets in `LOST`.
    """

    LOST = {30}
    CAPABILITY = bytes(range(1, 25))  # longer than one BLE packet: arrives in fragments
    written: list[bytes] = []
    reject_config = False

    def __init__(self, device, disconnected_callback=None, timeout: float = 10.0) -> None:
        self.callbacks: dict[str, object] = {}
        self.task = None
        self.on_disconnect = disconnected_callback

    async def connect(self) -> None: ...

    async def disconnect(self) -> None:
        if self.task is not None:
            self.task.cancel()

    async def start_notify(self, uuid: str, callback) -> None:
        self.callbacks[uuid] = callback

    def _answer(self, packet: bytes) -> None:
        callback = self.callbacks[CMD_CHAR_UUID]
        parts = [packet] if len(packet) <= 20 else [packet[i:i + 18]
                                                    for i in range(0, len(packet), 18)]
        if len(parts) > 1:
            parts = [bytes([0xFF, len(parts) - 1 - k]) + p for k, p in enumerate(parts)]
        loop = asyncio.get_running_loop()
        for p in parts:
            loop.call_soon(callback, None, bytearray(p))

    async def write_gatt_char(self, uuid: str, data: bytes, response=None) -> None:
        data = bytes(data)
        type(self).written.append(data)
        cmd = data[0]
        if cmd == 0x3E:
            self._answer(bytes([0x00, 0x3E]) + self.CAPABILITY)
        elif cmd == 0x3F:
            self._answer(bytes([0x02 if self.reject_config else 0x00, 0x3F]))
        elif cmd == 0x4F:
            flags = struct.unpack("<I", data[1:5])[0]
            if flags & 0x80 and self.task is None:
                self.task = asyncio.get_running_loop().create_task(self._stream())
            elif not flags and self.task is not None:
                self.task.cancel()
                self.task = None
            self._answer(bytes([0x00, 0x4F]))

    async def _stream(self) -> None:
        callback = self.callbacks[DATA_CHAR_UUID]
        t0 = time.monotonic()
        for k in range(10_000):
            await asyncio.sleep(max(0.0, t0 + (k + 1) * 0.016 - time.monotonic()))
            if k in self.LOST:
                continue
            idx = np.arange(k * 8, k * 8 + 8)
            codes = (2048 + (idx[:, None] % 100) * 10 + np.arange(8)[None, :]).astype("<u2")
            callback(None, bytearray(bytes([DATA_TYPE_EMG_RAW]) + codes.tobytes()))


def test_driver_configures_streams_detects_loss_and_stops() -> None:
    SimulatedArmband.written = []
    SimulatedArmband.reject_config = False
    source = open_gforce("", "emg", client_class=SimulatedArmband, device=object())
    source.start()
    chunks = []
    deadline = time.monotonic() + 2.6
    while time.monotonic() < deadline:
        chunks += source.read(0.1)
    info = source.info()
    source.stop()
    written = SimulatedArmband.written
    assert written[0] == bytes([0x3E])
    assert written[1] == config_command(EmgConfig())
    assert written[2] == notify_switch_command(0x80)
    assert written[-1] == notify_switch_command(0)  # notifications off before disconnecting
    assert info["emg_capability_hex"] == SimulatedArmband.CAPABILITY.hex()  # fragments joined
    assert all(c.values.shape == (8, 8) for c in chunks) and len(chunks) > 120
    first = chunks[0].values
    expected = codes_to_uV(np.array([[2048 + i * 10 + c for c in range(8)] for i in range(8)]))
    np.testing.assert_allclose(first, expected)
    assert source.dropped_samples == 8 and info["lost_packets"] == 1
    seqs = [c.seq for c in chunks]
    assert sum(b - a - 1 for a, b in zip(seqs, seqs[1:], strict=False)) == 1  # one seq jump
    t = np.concatenate([c.t_ns for c in chunks])
    assert (np.diff(t) > 0).all()


def test_driver_reports_a_rejected_configuration() -> None:
    SimulatedArmband.written = []
    SimulatedArmband.reject_config = True
    source = GForceSource(client_class=SimulatedArmband, device=object(), command_timeout_s=1.0)
    with pytest.raises(DexemgError, match=r"rejected the EMG configuration \(0x3F\) command "
                                          r"\(bad parameter\); the armband reports EMG capability"):
        source.start()
    source.stop()

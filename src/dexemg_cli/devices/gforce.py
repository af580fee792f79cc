"""OYMotion gForce Pro/Pro+ armband over Bluetooth LE (bleak), as an 8-channel EMG source.

The vendor protocol is a command characteristic (requests out, responses back as
notifications: `[code, command, data…]`) and a data characteristic (notifications whose first
byte is the data type; 0x08 = raw EMG). Long messages arrive fragmented as
`[0xFF, fragments_left, content…]`, counting down to 0. We configure raw EMG at 500 Hz, 12 bit,
8 channels (command 0x3F), switch on raw-EMG notifications (command 0x4F) and convert the ADC
codes to µV with the vendor's formula generalised from 8 bit: V = 1.25·(x − 2^(b−1)) /
(2^(b−1) · 800).

The packets carry no sequence number, so losses are found from timing: a lost packet makes the
host-arrival lag behind the sample clock jump up by one packet duration for good, while BLE
jitter only delays packets briefly. `LossDetector` compares the minimum lag of consecutive
windows, which ignores jitter and slow crystal drift but sees every such step.

The BLE work runs on its own asyncio loop in a background thread; `read()` drains a queue.
"""

from __future__ import annotations

import asyncio
import logging
import queue
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dexemg_cli.devices.base import Chunk, ClockOffset, StreamKind
from dexemg_cli.errors import DexemgError

log = logging.getLogger(__name__)

SERVICE_UUID = "0000ffd0-0000-1000-8000-00805f9b34fb"
CMD_CHAR_UUID = "f000ffe1-0451-4000-b000-000000000000"
DATA_CHAR_UUID = "f000ffe2-0451-4000-b000-000000000000"

CMD_GET_EMG_RAWDATA_CAP = 0x3E
CMD_SET_EMG_RAWDATA_CONFIG = 0x3F
CMD_SET_DATA_NOTIF_SWITCH = 0x4F
NOTIF_EMG_RAW = 0x80  # bit of the notification switch that enables raw EMG
DATA_TYPE_EMG_RAW = 0x08
PARTIAL_PACKET = 0xFF

RESPONSE_CODES = {0x00: "success", 0x01: "not supported", 0x02: "bad parameter",
                  0x03: "failed", 0x04: "timeout"}

VREF_V = 1.25  # ADC reference, vendor formula
GAIN = 800.0  # front-end gain, vendor formula


@dataclass(frozen=True)
class EmgConfig:
    """Raw-EMG configuration sent with command 0x3F.

    batch_bytes: payload bytes per notification (128 = 8 samples × 8 channels at 12 bit).
    """

    sample_rate_hz: int = 500
    channel_mask: int = 0xFF
    batch_bytes: int = 128
    resolution_bits: int = 12

    def __post_init__(self) -> None:
        if self.resolution_bits not in (8, 12):
            raise DexemgError(f"gForce resolution must be 8 or 12 bit, not {self.resolution_bits}")
        if not 0 < self.sample_rate_hz <= 0xFFFF:
            raise DexemgError(f"gForce sample rate {self.sample_rate_hz} Hz is out of range")
        if not 0 < self.channel_mask <= 0xFFFF:
            raise DexemgError(f"gForce channel mask {self.channel_mask:#x} selects no channel")
        if not 0 < self.batch_bytes <= 0xFF:
            raise DexemgError(f"gForce batch length {self.batch_bytes} must fit in one byte")

    @property
    def channel_count(self) -> int:
        return bin(self.channel_mask).count("1")

    @property
    def samples_per_packet(self) -> int:
        return self.batch_bytes // (self.channel_count * (2 if self.resolution_bits == 12 else 1))


def config_command(config: EmgConfig) -> bytes:
    """Bytes of SET_EMG_RAWDATA_CONFIG: 0x3F, rate u16 LE, mask u16 LE, batch u8, bits u8."""
    return bytes([CMD_SET_EMG_RAWDATA_CONFIG]) + struct.pack(
        "<HHBB", config.sample_rate_hz, config.channel_mask, config.batch_bytes,
        config.resolution_bits,
    )


def notify_switch_command(flags: int) -> bytes:
    """Bytes of SET_DATA_NOTIF_SWITCH: 0x4F then the 32-bit flag word, little-endian."""
    return bytes([CMD_SET_DATA_NOTIF_SWITCH]) + struct.pack("<I", flags & 0xFFFFFFFF)


@dataclass(frozen=True)
class Response:
    """A command response: result code, the command it answers, and its payload."""

    code: int
    command: int
    data: bytes

    @property
    def ok(self) -> bool:
        return self.code == 0

    @property
    def reason(self) -> str:
        return RESPONSE_CODES.get(self.code, f"code {self.code:#04x}")


def parse_response(packet: bytes) -> Response:
    """Split a complete command response; too-short packets are a protocol error."""
    if len(packet) < 2:
        raise DexemgError(f"gForce sent a malformed command response ({packet.hex()})")
    return Response(packet[0], packet[1], bytes(packet[2:]))


@dataclass
class Reassembler:
    """Joins `[0xFF, fragments_left, content…]` fragments; whole packets pass through.

    `broken` counts fragment trains that were cut off (a fragment went missing).
    """

    broken: int = 0
    _parts: list[bytes] = field(default_factory=list)
    _expect: int | None = None

    def feed(self, packet: bytes) -> bytes | None:
        """The complete packet this fragment finishes, or None while one is still open."""
        packet = bytes(packet)
        if not packet or packet[0] != PARTIAL_PACKET:
            if self._parts:
                self.broken += 1
                self._parts, self._expect = [], None
            return packet or None
        if len(packet) < 2:
            self.broken += 1
            return None
        left = packet[1]
        if self._expect is not None and left != self._expect:
            self.broken += 1
            self._parts = []
        self._parts.append(packet[2:])
        if left == 0:
            whole = b"".join(self._parts)
            self._parts, self._expect = [], None
            return whole
        self._expect = left - 1
        return None


def parse_emg_packet(packet: bytes, channels: int = 8, resolution_bits: int = 12) -> np.ndarray:
    """ADC codes of one raw-EMG notification, (n_samples, channels) uint16.

    8 bit: one byte per sample; 12 bit: two bytes per sample, low byte first. Samples are
    interleaved channel-fastest. Raises DexemgError for packets of another type or length.
    """
    if len(packet) < 1 or packet[0] != DATA_TYPE_EMG_RAW:
        kind = f"{packet[0]:#04x}" if packet else "empty"
        raise DexemgError(f"not a gForce raw-EMG packet (type {kind})")
    payload = packet[1:]
    width = 2 if resolution_bits == 12 else 1
    frame = width * channels
    if len(payload) == 0 or len(payload) % frame:
        raise DexemgError(
            f"gForce EMG packet has {len(payload)} payload bytes, not a multiple of "
            f"{frame} ({channels} channels × {width} byte)"
        )
    dtype = np.dtype("<u2") if width == 2 else np.dtype("u1")
    codes = np.frombuffer(payload, dtype=dtype).astype(np.uint16)
    if width == 2 and int(codes.max()) >= 1 << 12:
        raise DexemgError("gForce 12-bit EMG packet holds codes above 4095; check the resolution")
    return codes.reshape(-1, channels)


def codes_to_uV(codes: np.ndarray, resolution_bits: int = 12) -> np.ndarray:
    """ADC codes → µV, float32, same shape (vendor formula, centred at mid-scale)."""
    half = float(1 << (resolution_bits - 1))
    return ((codes.astype(np.float64) - half) * (VREF_V * 1e6 / (half * GAIN))).astype(np.float32)


def full_scale_uV(resolution_bits: int = 12) -> float:
    """Largest |µV| the ADC can report; the recorder counts samples near it as saturated."""
    half = 1 << (resolution_bits - 1)
    return float(VREF_V * 1e6 / GAIN * (half - 1) / half)


@dataclass
class LossDetector:
    """Finds lost packets from arrival times alone (the packets carry no counter).

    Feed each packet's host arrival time; `lag = arrival − expected time of its last sample`.
    Jitter only raises the lag briefly, so the minimum lag per window is the true latency; a
    lost packet raises it by one packet duration permanently. When a window's minimum exceeds
    the previous one by more than half a packet, the rounded step is counted as lost packets
    and the sample clock is advanced past them. When the latency estimate drops instead (the
    host was slow at the start and caught up), the stamps slew back by at most half a sample
    per packet rather than jumping into the past, so they always increase.
    """

    rate_hz: float
    samples_per_packet: int
    window_s: float = 1.0
    lost_packets: int = 0
    _t0_ns: int | None = None
    _samples: int = 0  # samples accounted for (received + declared lost)
    _window_start_ns: int = 0
    _window_min_s: float = float("inf")
    _ref_min_s: float | None = None
    _last_ns: int | None = None  # stamp of the last sample handed out

    @property
    def packet_s(self) -> float:
        return self.samples_per_packet / self.rate_hz

    def sample_times_ns(self, arrival_ns: int, n: int) -> tuple[np.ndarray, int]:
        """Host times of the `n` samples of a packet that arrived at `arrival_ns`, and how many
        packets were found lost just before it (0 almost always)."""
        if self._t0_ns is None:
            self._t0_ns = arrival_ns - int(round(n / self.rate_hz * 1e9))
            self._window_start_ns = arrival_ns
        lost = 0
        if arrival_ns - self._window_start_ns >= self.window_s * 1e9:
            if self._ref_min_s is not None:
                step = self._window_min_s - self._ref_min_s
                if step > 0.5 * self.packet_s:
                    lost = int(round(step / self.packet_s))
                    self.lost_packets += lost
                    self._samples += lost * self.samples_per_packet
                    self._window_min_s -= lost * self.packet_s
            self._ref_min_s = self._window_min_s
            self._window_min_s = float("inf")
            self._window_start_ns = arrival_ns
        start = self._samples
        self._samples += n
        lag_s = (arrival_ns - self._t0_ns) / 1e9 - self._samples / self.rate_hz
        self._window_min_s = min(self._window_min_s, lag_s)
        base_ns = self._t0_ns + int(round((self._ref_min_s or 0.0) * 1e9))
        idx = np.arange(start, start + n, dtype=np.float64)
        t_ns = (base_ns + np.round(idx / self.rate_hz * 1e9)).astype(np.int64)
        if self._last_ns is not None:
            earliest = self._last_ns + int(0.5e9 / self.rate_hz)
            if t_ns[0] < earliest:
                t_ns += earliest - int(t_ns[0])
        self._last_ns = int(t_ns[-1])
        return t_ns, lost


def _bluetooth_error(exc: BaseException) -> DexemgError:
    """A clear message for the ways bleak reports a missing adapter or Bluetooth stack."""
    return DexemgError(
        f"no Bluetooth adapter is available ({type(exc).__name__}: {exc}); plug in or enable "
        "a BLE adapter (on Linux BlueZ must be running) and try again"
    )


@dataclass
class GForceSource:
    """The armband as a `Source` of EMG chunks (one chunk per BLE packet)."""

    address: str = ""
    config: EmgConfig = field(default_factory=EmgConfig)
    scan_timeout_s: float = 10.0
    command_timeout_s: float = 3.0
    kind: StreamKind = "emg"
    name: str = "gforce"
    dropped_samples: int = 0
    # A BLE client class with bleak's BleakClient interface and a device to hand it, skipping
    # the scan: how a protocol simulator stands in for the armband. None: bleak and a scan.
    client_class: Any = None
    device: Any = None
    _queue: queue.Queue = field(default_factory=queue.Queue)
    _thread: threading.Thread | None = None
    _ready: threading.Event = field(default_factory=threading.Event)
    _error: BaseException | None = None
    _loop: asyncio.AbstractEventLoop | None = None
    _stop: asyncio.Event | None = None
    _seq: int = 0
    _info: dict = field(default_factory=dict)
    _disconnected: bool = False
    _counters: tuple | None = None  # (LossDetector, Reassembler) while connected

    @property
    def full_scale_uV(self) -> float:
        return full_scale_uV(self.config.resolution_bits)

    @property
    def skeleton_name(self) -> str:
        return ""

    @property
    def offsets(self) -> tuple[ClockOffset, ...]:
        return ()  # samples are stamped on the host clock at arrival

    @property
    def exhausted(self) -> bool:
        return False

    def start(self) -> None:
        """Connect, configure and subscribe; raises DexemgError if any step fails."""
        self._thread = threading.Thread(target=self._thread_main, name="gforce-ble", daemon=True)
        self._thread.start()
        budget = self.scan_timeout_s + 4 * self.command_timeout_s + 30.0
        if not self._ready.wait(budget):
            raise DexemgError("gForce armband did not finish connecting; try again")
        if self._error is not None:
            err = self._error
            if isinstance(err, DexemgError):
                raise err
            raise DexemgError(f"gForce connection failed: {err}") from err

    def _thread_main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._session())
        except BaseException as exc:  # reported to start() or logged once running
            if not self._ready.is_set():
                self._error = exc
            else:
                log.error("gForce stream ended: %s", exc)
        finally:
            self._ready.set()
            loop.close()

    async def _find(self):  # -> BLEDevice
        from bleak import BleakScanner
        from bleak.exc import BleakError

        try:
            if self.address:
                device = await BleakScanner.find_device_by_address(
                    self.address, timeout=self.scan_timeout_s
                )
            else:
                device = await BleakScanner.find_device_by_filter(
                    lambda d, adv: SERVICE_UUID in [u.lower() for u in adv.service_uuids]
                    or (d.name or "").lower().startswith("gforce"),
                    timeout=self.scan_timeout_s,
                )
        except (OSError, BleakError) as exc:
            raise _bluetooth_error(exc) from exc
        if device is None:
            where = f"at {self.address}" if self.address else "advertising the gForce service"
            raise DexemgError(
                f"no gForce armband {where} was found within {self.scan_timeout_s:g} s; switch "
                "it on, keep it close, and make sure no other app is connected to it"
            )
        return device

    async def _session(self) -> None:
        client_class = self.client_class
        if client_class is None:
            from bleak import BleakClient as client_class

        device = self.device if self.device is not None else await self._find()
        responses: asyncio.Queue[Response] = asyncio.Queue()
        cmd_parts, data_parts = Reassembler(), Reassembler()
        samples_per_packet = self.config.samples_per_packet
        detector = LossDetector(float(self.config.sample_rate_hz), samples_per_packet)
        self._counters = (detector, data_parts)
        channels, bits = self.config.channel_count, self.config.resolution_bits

        def on_cmd(_char: object, data: bytearray) -> None:
            whole = cmd_parts.feed(bytes(data))
            if whole is not None and len(whole) >= 2:
                responses.put_nowait(parse_response(whole))

        def on_data(_char: object, data: bytearray) -> None:
            arrival_ns = time.time_ns()
            whole = data_parts.feed(bytes(data))
            if whole is None or not whole or whole[0] != DATA_TYPE_EMG_RAW:
                return
            try:
                codes = parse_emg_packet(whole, channels, bits)
            except DexemgError as exc:
                log.warning("%s", exc)
                return
            t_ns, lost = detector.sample_times_ns(arrival_ns, codes.shape[0])
            if lost:
                self.dropped_samples += lost * samples_per_packet
                self._seq += lost
            chunk = Chunk("emg", t_ns, codes_to_uV(codes, bits),
                          float(self.config.sample_rate_hz), self._seq)
            self._seq += 1
            self._queue.put(chunk)

        async def command(payload: bytes, what: str) -> Response:
            await client.write_gatt_char(CMD_CHAR_UUID, payload)
            while True:
                try:
                    resp = await asyncio.wait_for(responses.get(), self.command_timeout_s)
                except TimeoutError as exc:
                    raise DexemgError(f"gForce did not answer the {what} command") from exc
                if resp.command == payload[0]:
                    if not resp.ok:
                        raise DexemgError(f"gForce rejected the {what} command ({resp.reason})")
                    return resp

        self._stop = stop = asyncio.Event()
        loop = asyncio.get_running_loop()

        def on_disconnect(_client: object) -> None:
            self._disconnected = True
            loop.call_soon_threadsafe(stop.set)

        try:
            client = client_class(device, disconnected_callback=on_disconnect,
                                  timeout=self.scan_timeout_s)
            await client.connect()
        except OSError as exc:
            raise _bluetooth_error(exc) from exc
        except Exception as exc:
            raise DexemgError(f"could not connect to the gForce armband: {exc}") from exc
        try:
            await client.start_notify(CMD_CHAR_UUID, on_cmd)
            capability = ""
            try:  # firmware differs (650 Hz on some); record what this one reports
                capability = (await command(bytes([CMD_GET_EMG_RAWDATA_CAP]),
                                            "EMG capability (0x3E)")).data.hex()
            except DexemgError as exc:
                log.info("%s; configuring anyway", exc)
            try:
                await command(config_command(self.config), "EMG configuration (0x3F)")
            except DexemgError as exc:
                if capability:
                    raise DexemgError(f"{exc}; the armband reports EMG capability "
                                      f"0x{capability}") from exc
                raise
            await client.start_notify(DATA_CHAR_UUID, on_data)
            await command(notify_switch_command(NOTIF_EMG_RAW), "notification switch (0x4F)")
            self._info = {
                "driver": "gforce", "address": getattr(device, "address", self.address),
                "device_name": getattr(device, "name", "") or "",
                "model": "OYMotion gForce Pro", "sample_rate_hz": self.config.sample_rate_hz,
                "resolution_bits": bits, "channel_mask": self.config.channel_mask,
                "samples_per_packet": samples_per_packet, "vref_v": VREF_V, "gain": GAIN,
                "emg_capability_hex": capability,
            }
            self._ready.set()
            await self._stop.wait()
            if self._disconnected:
                return
            try:
                await command(notify_switch_command(0), "notification switch (0x4F)")
            except DexemgError as exc:
                log.warning("%s while stopping", exc)
        finally:
            await client.disconnect()

    def info(self) -> dict:
        """Device description for the session's `devices` metadata."""
        out = dict(self._info)
        if self._counters is not None:
            out["lost_packets"] = self._counters[0].lost_packets
            out["broken_fragments"] = self._counters[1].broken
        return out

    def read(self, timeout_s: float) -> list[Chunk]:
        """Packets received since the last call, waiting up to `timeout_s` for the first."""
        out: list[Chunk] = []
        try:
            out.append(self._queue.get(timeout=max(timeout_s, 0.0)))
        except queue.Empty:
            if self._disconnected:
                raise DexemgError("the gForce armband disconnected (out of range or "
                                  "battery empty)") from None
            return out
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def stop(self) -> None:
        """Switch notifications off and disconnect; safe to call twice."""
        if self._loop is not None and self._stop is not None and self._loop.is_running():
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None


def open_gforce(argument: str, kind: StreamKind, **options: object) -> GForceSource:
    """Registry entry for `gforce[:ADDRESS]`; the armband only provides EMG."""
    if kind != "emg":
        raise DexemgError("the gForce armband provides EMG only; use it with --emg")
    options.pop("clock", None)  # a live device: packets are stamped on arrival
    allowed = {"scan_timeout_s", "command_timeout_s", "config", "client_class", "device"}
    unknown = set(options) - allowed
    if unknown:
        raise DexemgError(f"unknown gForce source options {sorted(unknown)}")
    return GForceSource(address=argument.strip(), **options)  # type: ignore[arg-type]

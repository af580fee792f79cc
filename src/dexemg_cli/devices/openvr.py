"""HTC Vive Tracker wrist poses through OpenVR (SteamVR), as a `wrist` source.

pyopenvr (`pip install 'dexemg-cli[openvr]'`) bundles the OpenVR client library but needs
SteamVR running (its null driver works without a headset). The tracker pose is IMU-fused at
~250 Hz; we poll `getDeviceToAbsoluteTrackingPose` at that rate in a background thread and hand
out ~20 ms chunks of position (m) + quaternion xyzw in the standing-universe frame.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from dexemg_cli.devices.base import Chunk, ClockOffset, StreamKind
from dexemg_cli.errors import DexemgError
from dexemg_cli.rotations import matrix_to_quat_xyzw

log = logging.getLogger(__name__)


def matrix34_to_pose(m: np.ndarray) -> np.ndarray:
    """OpenVR 3×4 [R|t] matrices (n, 3, 4) → (n, 7): position xyz (m), quaternion xyzw."""
    m = np.asarray(m, dtype=np.float64).reshape(-1, 3, 4)
    quat = matrix_to_quat_xyzw(m[:, :, :3])  # one hemisphere, so poses do not flip sign
    return np.concatenate([m[:, :, 3], quat], axis=1)


def _import_openvr():
    try:
        import openvr
    except ModuleNotFoundError as exc:
        raise DexemgError(
            "the Vive tracker needs pyopenvr; install it with pip install 'dexemg-cli[openvr]'"
        ) from exc
    return openvr


@dataclass
class OpenVRSource:
    """The first (or the named) OpenVR GenericTracker as a `Source` of wrist poses."""

    serial: str = ""
    rate_hz: float = 250.0
    chunk_s: float = 0.02
    kind: StreamKind = "wrist"
    name: str = "openvr"
    _queue: queue.Queue = field(default_factory=queue.Queue)
    _thread: threading.Thread | None = None
    _running: threading.Event = field(default_factory=threading.Event)
    _vr: object | None = None
    _index: int = -1
    _seq: int = 0
    _info: dict = field(default_factory=dict)

    def start(self) -> None:
        """Connect to SteamVR and pick the tracker; clear errors when either is missing."""
        openvr = _import_openvr()
        try:
            vr = openvr.init(openvr.VRApplication_Other)
        except openvr.OpenVRError as exc:
            raise DexemgError(
                f"SteamVR is not running or not installed ({type(exc).__name__}); start SteamVR "
                "(the null driver works without a headset) and try again"
            ) from exc
        trackers = []
        for i in range(openvr.k_unMaxTrackedDeviceCount):
            if vr.getTrackedDeviceClass(i) == openvr.TrackedDeviceClass_GenericTracker:
                serial = vr.getStringTrackedDeviceProperty(i, openvr.Prop_SerialNumber_String)
                trackers.append((i, str(serial)))
        chosen = [t for t in trackers if not self.serial or t[1] == self.serial]
        if not chosen:
            openvr.shutdown()
            seen = ", ".join(s for _, s in trackers) or "none"
            want = f" with serial {self.serial}" if self.serial else ""
            raise DexemgError(
                f"no Vive tracker{want} is connected to SteamVR (trackers seen: {seen})"
            )
        self._vr, (self._index, serial) = vr, chosen[0]
        self._info = {"driver": "openvr", "model": "HTC Vive Tracker", "serial": serial,
                      "rate_hz": self.rate_hz, "frame": "openvr standing universe"}
        self._running.set()
        self._thread = threading.Thread(target=self._poll, name="openvr-poll", daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        """Sample the pose at `rate_hz`; flush a chunk every `chunk_s`."""
        openvr = _import_openvr()
        vr = self._vr
        period = 1.0 / self.rate_hz
        times: list[int] = []
        mats: list[np.ndarray] = []
        next_t = time.monotonic()
        last_flush = next_t
        while self._running.is_set():
            poses = vr.getDeviceToAbsoluteTrackingPose(  # type: ignore[attr-defined]
                openvr.TrackingUniverseStanding, 0, openvr.k_unMaxTrackedDeviceCount
            )
            pose = poses[self._index]
            if pose.bPoseIsValid:
                m = pose.mDeviceToAbsoluteTracking
                mats.append(np.array([[m[r][c] for c in range(4)] for r in range(3)]))
                times.append(time.time_ns())
            now = time.monotonic()
            if mats and now - last_flush >= self.chunk_s:
                self._queue.put(Chunk("wrist", np.array(times, dtype=np.int64),
                                      matrix34_to_pose(np.stack(mats)), self.rate_hz, self._seq))
                self._seq += 1
                times, mats, last_flush = [], [], now
            next_t += period
            time.sleep(max(0.0, next_t - time.monotonic()))

    def info(self) -> dict:
        return dict(self._info)

    @property
    def dropped_samples(self) -> int:
        return 0  # SteamVR reports no losses; a missed poll shows as a longer gap

    @property
    def skeleton_name(self) -> str:
        return ""

    @property
    def full_scale_uV(self) -> float | None:
        return None

    @property
    def offsets(self) -> tuple[ClockOffset, ...]:
        return ()  # poses are stamped on the host clock when polled

    @property
    def exhausted(self) -> bool:
        return False

    def read(self, timeout_s: float) -> list[Chunk]:
        out: list[Chunk] = []
        try:
            out.append(self._queue.get(timeout=max(timeout_s, 0.0)))
        except queue.Empty:
            return out
        while not self._queue.empty():
            out.append(self._queue.get_nowait())
        return out

    def stop(self) -> None:
        """Stop polling and release SteamVR; safe to call twice."""
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._vr is not None:
            _import_openvr().shutdown()
            self._vr = None


def open_openvr(argument: str, kind: StreamKind, **options: object) -> OpenVRSource:
    """Registry entry for `openvr[:SERIAL]`; the tracker provides wrist poses only."""
    if kind != "wrist":
        raise DexemgError("the Vive tracker provides wrist poses only; use it with --wrist")
    options.pop("clock", None)  # a live device: poses are stamped when polled
    unknown = set(options) - {"rate_hz"}
    if unknown:
        raise DexemgError(f"unknown OpenVR source options {sorted(unknown)}")
    return OpenVRSource(serial=argument.strip(), **options)  # type: ignore[arg-type]

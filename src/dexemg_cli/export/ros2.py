"""`dexemg export ros2`: one session file as a ROS 2 bag in MCAP (ros2msg schemas, CDR).

Message definitions and the CDR encoding come from `rosbags`' type store for ROS 2 Jazzy, so
the schemas embedded in the file are the standard ones, not our transcription of them. The
file is a single `.mcap` with the `ros2` profile: `ros2 bag play OUT.mcap`, Foxglove and
`rosbags` open it without a metadata.yaml.

Frames follow REP 103/105: SI units, the tracker's fixed frame is `world`, the hand's base
link (`right_palm` / `left_palm`, the URDF root) is the child of the wrist transform on /tf.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.export.source import ExportSource, load_source
from dexemg_cli.io_utils import atomic_output

WORLD_FRAME = "world"
TYPESTORE = "ros2_jazzy"
# topic → ROS 2 type; only topics with data are written.
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",  # measured (simulated episodes)
    "/joint_commands": "sensor_msgs/msg/JointState",  # commanded, after the safety layer
    "/model/joint_prediction": "sensor_msgs/msg/JointState",  # the model, before safety
    "/wrist/pose": "geometry_msgs/msg/PoseStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/emg/raw": "std_msgs/msg/Float32MultiArray",
}
_CHUNK_BYTES = 1 << 20

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Ros2Result:
    path: Path
    messages: dict[str, int]  # topic → message count
    duration_s: float  # of the data exported


def _typestore():
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise DexemgError("the ROS 2 export needs the `export` extra: "
                          "pip install 'dexemg-cli[export]'") from None
    return get_typestore(Stores(TYPESTORE))


def _stamp(ts, t_ns: int):
    return ts.types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000,
                                                     nanosec=t_ns % 1_000_000_000)


class _Encoder:
    """Builds and CDR-encodes the few message types the bag uses."""

    def __init__(self, ts) -> None:
        self.ts = ts
        t = ts.types
        self.Header, self.JointState = t["std_msgs/msg/Header"], t["sensor_msgs/msg/JointState"]
        self.PoseStamped = t["geometry_msgs/msg/PoseStamped"]
        self.Pose, self.Point = t["geometry_msgs/msg/Pose"], t["geometry_msgs/msg/Point"]
        self.Quaternion = t["geometry_msgs/msg/Quaternion"]
        self.Vector3 = t["geometry_msgs/msg/Vector3"]
        self.Transform = t["geometry_msgs/msg/Transform"]
        self.TransformStamped = t["geometry_msgs/msg/TransformStamped"]
        self.TFMessage = t["tf2_msgs/msg/TFMessage"]
        self.F32Array = t["std_msgs/msg/Float32MultiArray"]
        self.Layout = t["std_msgs/msg/MultiArrayLayout"]
        self.Dim = t["std_msgs/msg/MultiArrayDimension"]
        self._empty = np.zeros(0, np.float64)

    def header(self, t_ns: int, frame_id: str):
        return self.Header(stamp=_stamp(self.ts, t_ns), frame_id=frame_id)

    def joint_state(self, t_ns: int, names: list[str], q_rad: np.ndarray) -> bytes:
        msg = self.JointState(header=self.header(t_ns, ""), name=names,
                              position=np.ascontiguousarray(q_rad, np.float64),
                              velocity=self._empty, effort=self._empty)
        return bytes(self.ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))

    def pose(self, t_ns: int, p: np.ndarray, q_xyzw: np.ndarray) -> bytes:
        pose = self.Pose(position=self.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                         orientation=self.Quaternion(x=float(q_xyzw[0]), y=float(q_xyzw[1]),
                                                     z=float(q_xyzw[2]), w=float(q_xyzw[3])))
        msg = self.PoseStamped(header=self.header(t_ns, WORLD_FRAME), pose=pose)
        return bytes(self.ts.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))

    def tf(self, t_ns: int, child: str, p: np.ndarray, q_xyzw: np.ndarray) -> bytes:
        tr = self.Transform(
            translation=self.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=self.Quaternion(x=float(q_xyzw[0]), y=float(q_xyzw[1]),
                                     z=float(q_xyzw[2]), w=float(q_xyzw[3])))
        msg = self.TFMessage(transforms=[self.TransformStamped(
            header=self.header(t_ns, WORLD_FRAME), child_frame_id=child, transform=tr)])
        return bytes(self.ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))

    def emg(self, samples_uV: np.ndarray) -> bytes:
        n, c = samples_uV.shape
        layout = self.Layout(dim=[self.Dim(label="samples", size=n, stride=n * c),
                                  self.Dim(label="channels", size=c, stride=c)], data_offset=0)
        msg = self.F32Array(layout=layout, data=np.ascontiguousarray(samples_uV,
                                                                     np.float32).ravel())
        return bytes(self.ts.serialize_cdr(msg, "std_msgs/msg/Float32MultiArray"))


def _batch(encode_one: Callable[[int, np.ndarray], bytes], t_ns: np.ndarray,
           values: np.ndarray, stamp_at: int | None, after: int = 0) -> list[bytes]:
    """Every message of one topic whose messages differ only in the stamp and in the values
    that end them, but for `after` constant bytes (the same names, frames and sizes
    throughout).

    Why: rosbags encodes ~15 k messages/s one by one; here it encodes the first message, which
    becomes the template, and the rest is numpy: stamps and values written in place. The
    second message is also encoded by rosbags and must come out byte-identical, or every
    message is encoded one by one after all.
    """
    n = len(t_ns)
    first = encode_one(int(t_ns[0]), values[0])
    raw = np.ascontiguousarray(values).reshape(n, -1).view(np.uint8)
    width = raw.shape[1]
    end = len(first) - after
    if n < 2 or width > end:
        return [first] + [encode_one(int(t), v) for t, v in zip(t_ns[1:].tolist(), values[1:],
                                                                 strict=True)]
    buf = np.tile(np.frombuffer(first, np.uint8), (n, 1))
    buf[:, end - width:end] = raw
    if stamp_at is not None:
        t = np.asarray(t_ns, np.int64)
        buf[:, stamp_at:stamp_at + 4] = (t // 1_000_000_000).astype("<i4")[:, None].view(np.uint8)
        buf[:, stamp_at + 4:stamp_at + 8] = (t % 1_000_000_000).astype("<u4")[:, None].view(
            np.uint8)
    if buf[1].tobytes() != encode_one(int(t_ns[1]), values[1]):
        return [encode_one(int(t), v) for t, v in zip(t_ns.tolist(), values, strict=True)]
    return [row.tobytes() for row in buf]


def _messages(src: ExportSource, enc: _Encoder) -> dict[str, tuple[np.ndarray, list[bytes]]]:
    """topic → (log times in ns, CDR payloads), for every topic with data."""
    out: dict[str, tuple[np.ndarray, list[bytes]]] = {}
    for topic, joints in (("/joint_states", src.measured), ("/joint_commands", src.command),
                          ("/model/joint_prediction", src.prediction)):
        if joints is None or not len(joints.t_ns):
            continue
        names = list(joints.names)
        q = np.ascontiguousarray(joints.positions_rad, "<f8")
        # velocity and effort follow the positions: two empty sequences, a 4-byte count each
        def joint_state(t: int, row: np.ndarray, names: list[str] = names) -> bytes:
            return enc.joint_state(t, names, row)

        out[topic] = (joints.t_ns, _batch(joint_state, joints.t_ns, q, stamp_at=4, after=8))
    w = src.wrist
    if len(w.t_ns):
        pose = np.ascontiguousarray(np.concatenate([w.position_m, w.orientation_xyzw], 1), "<f8")
        out["/wrist/pose"] = (w.t_ns, _batch(lambda t, v: enc.pose(t, v[:3], v[3:]), w.t_ns,
                                             pose, stamp_at=4))
    b = src.base_pose
    if len(b.t_ns):
        base = np.ascontiguousarray(np.concatenate([b.position_m, b.orientation_xyzw], 1), "<f8")
        child = src.base_frame
        out["/tf"] = (b.t_ns, _batch(lambda t, v: enc.tf(t, child, v[:3], v[3:]), b.t_ns, base,
                                     stamp_at=8))
    h = src.emg_headers
    if len(h.t0_ns):
        ends = np.cumsum(h.n_samples)
        starts = ends - h.n_samples
        c = src.emg_uV.shape[1]
        if np.all(h.n_samples == h.n_samples[0]) and len(src.emg_uV) == int(ends[-1]):
            packets = np.ascontiguousarray(src.emg_uV, "<f4").reshape(len(h.t0_ns), -1)
            k = int(h.n_samples[0])
            payloads = _batch(lambda t, v: enc.emg(v.reshape(k, c)), h.t0_ns, packets, None)
        else:
            payloads = [enc.emg(src.emg_uV[a:b]) for a, b in
                        zip(starts.tolist(), ends.tolist(), strict=True)]
        out["/emg/raw"] = (h.t0_ns, payloads)
    return out


def export_ros2(source: str | os.PathLike[str], out: str | os.PathLike[str],
                force: bool = False, progress: Progress | None = None) -> Ros2Result:
    """Write `source` (a teleop log, simulated episode or retargeted recording) as a ROS 2
    bag at `out` (.mcap); written beside it and renamed, so nothing is left on failure."""
    from mcap.writer import CompressionType, Writer

    out = Path(out)
    if out.suffix != ".mcap":
        raise DexemgError(f"a ROS 2 bag from dexemg is one .mcap file; got {out}")
    ts = _typestore()
    if Path(source).resolve() == out.resolve():
        raise DexemgError(f"{out} is the input; choose another output file")
    src = load_source(source)
    enc = _Encoder(ts)
    topics = _messages(src, enc)
    total = sum(len(p) for _, p in topics.values())
    # One time-ordered stream across topics (players replay in file order).
    all_t = np.concatenate([t for t, _ in topics.values()]) if topics else np.zeros(0, np.int64)
    which = np.concatenate([np.full(len(t), i) for i, (t, _) in enumerate(topics.values())]) \
        if topics else np.zeros(0, int)
    index = np.concatenate([np.arange(len(t)) for t, _ in topics.values()]) \
        if topics else np.zeros(0, int)
    order = np.argsort(all_t, kind="stable")
    names = list(topics)
    with atomic_output(out, force) as tmp, open(tmp, "wb") as f:
        writer = Writer(f, chunk_size=_CHUNK_BYTES, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="dexemg export ros2")
        channel_of: list[int] = []
        for topic in names:
            typename = TOPICS[topic]
            msgdef, _ = ts.generate_msgdef(typename, ros_version=2)
            schema_id = writer.register_schema(typename, "ros2msg", msgdef.encode())
            channel_of.append(writer.register_channel(topic, "cdr", schema_id))
        payloads = [p for _, p in topics.values()]
        step = max(1, total // 100)
        for done, k in enumerate(order.tolist()):
            i, j = int(which[k]), int(index[k])
            t = int(all_t[k])
            writer.add_message(channel_of[i], log_time=t, data=payloads[i][j], publish_time=t,
                               sequence=j)
            if progress is not None and done % step == 0:
                progress(done, total)
        writer.finish()
    if progress is not None:
        progress(total, total)
    return Ros2Result(out, {n: len(p) for n, p in zip(names, payloads, strict=True)},
                      src.duration_s)

"""Protobuf schemas of the session topics, built in code so no generated files or protoc are needed.

Every channel embeds a FileDescriptorSet, so any MCAP reader decodes the file without this
package. Field numbers are the compatibility contract: new fields may be added, existing numbers
never change meaning (a reader ignores fields it does not know and defaults missing ones).

`EmgChunk` keeps its fixed-width header fields first and the packed samples last, so the reader
can locate the samples of many messages at once (see `reader.py`); any protobuf decoder still
reads it as an ordinary message.
"""

from __future__ import annotations

from dataclasses import dataclass

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

FORMAT_VERSION = 1
"""Version of the session contract; bump on any change a version-N reader could misread."""

METADATA_NAME = "session"
"""Name of the MCAP metadata record that holds the session metadata (values JSON-encoded)."""

PACKAGE = "dexemg"
FDP = descriptor_pb2.FieldDescriptorProto

_T = {
    "double": FDP.TYPE_DOUBLE,
    "float": FDP.TYPE_FLOAT,
    "fixed32": FDP.TYPE_FIXED32,
    "fixed64": FDP.TYPE_FIXED64,
    "sfixed64": FDP.TYPE_SFIXED64,
    "uint32": FDP.TYPE_UINT32,
    "uint64": FDP.TYPE_UINT64,
    "bool": FDP.TYPE_BOOL,
    "string": FDP.TYPE_STRING,
    "bytes": FDP.TYPE_BYTES,
}


def _message(
    name: str, fields: list[tuple[str, int, str, bool]]
) -> descriptor_pb2.DescriptorProto:
    """fields: (name, number, type or '.pkg.Message', repeated)."""
    msg = descriptor_pb2.DescriptorProto(name=name)
    for field_name, number, type_name, repeated in fields:
        f = msg.field.add(name=field_name, number=number)
        f.label = FDP.LABEL_REPEATED if repeated else FDP.LABEL_OPTIONAL
        if type_name.startswith("."):
            f.type = FDP.TYPE_MESSAGE
            f.type_name = type_name
        else:
            f.type = _T[type_name]
    return msg


def _dexemg_file() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(
        name="dexemg/session.proto", package=PACKAGE, syntax="proto3"
    )
    fd.message_type.extend(
        [
            # /emg/raw — samples row-major [n, channel_count], float32 µV.
            _message(
                "EmgChunk",
                [
                    ("t0_ns", 1, "sfixed64", False),
                    ("sample_rate_hz", 2, "double", False),
                    ("channel_count", 3, "fixed32", False),
                    ("seq", 4, "fixed64", False),
                    ("samples", 5, "float", True),
                ],
            ),
            # /glove/keypoints — positions row-major [K, 3] in the wrist frame, metres.
            _message(
                "GloveKeypoints",
                [
                    ("t_ns", 1, "sfixed64", False),
                    ("skeleton", 2, "string", False),
                    ("positions_m", 3, "float", True),
                    ("valid", 4, "bool", True),
                    ("seq", 5, "uint64", False),
                ],
            ),
            # /glove/joint_angles, /model/prediction, /teleop/command.
            _message(
                "JointPositions",
                [
                    ("t_ns", 1, "sfixed64", False),
                    ("names", 2, "string", True),
                    ("positions_rad", 3, "double", True),
                ],
            ),
            # /robot/joint_targets — retargeting output, the training labels.
            _message(
                "JointTargets",
                [
                    ("t_ns", 1, "sfixed64", False),
                    ("names", 2, "string", True),
                    ("positions_rad", 3, "double", True),
                    ("residual_m", 4, "double", False),
                    ("in_collision", 5, "bool", False),
                    ("held", 6, "bool", False),
                ],
            ),
            # /task/segment — protocol annotations.
            _message(
                "TaskSegment",
                [
                    ("start_ns", 1, "sfixed64", False),
                    ("end_ns", 2, "sfixed64", False),
                    ("label", 3, "string", False),
                    ("object_category", 4, "string", False),
                    ("trial", 5, "uint32", False),
                    ("phase", 6, "string", False),
                ],
            ),
        ]
    )
    return fd


def _foxglove_file() -> descriptor_pb2.FileDescriptorProto:
    """The subset of Foxglove's well-known schemas used here (foxglove.PoseInFrame and parts)."""
    fd = descriptor_pb2.FileDescriptorProto(
        name="foxglove/PoseInFrame.proto",
        package="foxglove",
        syntax="proto3",
        dependency=["google/protobuf/timestamp.proto"],
    )
    fd.message_type.extend(
        [
            _message("Vector3", [("x", 1, "double", False), ("y", 2, "double", False),
                                 ("z", 3, "double", False)]),
            _message("Quaternion", [("x", 1, "double", False), ("y", 2, "double", False),
                                    ("z", 3, "double", False), ("w", 4, "double", False)]),
            _message("Pose", [("position", 1, ".foxglove.Vector3", False),
                              ("orientation", 2, ".foxglove.Quaternion", False)]),
            _message("PoseInFrame", [("timestamp", 1, ".google.protobuf.Timestamp", False),
                                     ("frame_id", 2, "string", False),
                                     ("pose", 3, ".foxglove.Pose", False)]),
        ]
    )
    return fd


def _timestamp_file() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(fd)
    return fd


_POOL = descriptor_pool.DescriptorPool()
_FILES = [_timestamp_file(), _dexemg_file(), _foxglove_file()]
for _fd in _FILES:
    _POOL.Add(_fd)


def _descriptor_set(*files: descriptor_pb2.FileDescriptorProto) -> bytes:
    return descriptor_pb2.FileDescriptorSet(file=list(files)).SerializeToString()


@dataclass(frozen=True)
class TopicSchema:
    """How one topic is encoded: schema name, embedded schema bytes, and the message class."""

    topic: str
    schema_name: str
    encoding: str  # "protobuf" or "json"

    @property
    def message_class(self) -> type:
        return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(self.schema_name))

    @property
    def schema_data(self) -> bytes:
        if self.encoding == "json":
            return b'{"type": "object"}'
        if self.schema_name.startswith("foxglove."):
            return _descriptor_set(_FILES[0], _FILES[2])
        return _descriptor_set(_FILES[1])


EMG = TopicSchema("/emg/raw", "dexemg.EmgChunk", "protobuf")
KEYPOINTS = TopicSchema("/glove/keypoints", "dexemg.GloveKeypoints", "protobuf")
JOINT_ANGLES = TopicSchema("/glove/joint_angles", "dexemg.JointPositions", "protobuf")
WRIST_POSE = TopicSchema("/wrist/pose", "foxglove.PoseInFrame", "protobuf")
SEGMENT = TopicSchema("/task/segment", "dexemg.TaskSegment", "protobuf")
JOINT_TARGETS = TopicSchema("/robot/joint_targets", "dexemg.JointTargets", "protobuf")
PREDICTION = TopicSchema("/model/prediction", "dexemg.JointPositions", "protobuf")
TELEOP_COMMAND = TopicSchema("/teleop/command", "dexemg.JointPositions", "protobuf")

KNOWN_TOPICS: dict[str, TopicSchema] = {
    s.topic: s
    for s in (EMG, KEYPOINTS, JOINT_ANGLES, WRIST_POSE, SEGMENT, JOINT_TARGETS, PREDICTION,
              TELEOP_COMMAND)
}
KNOWN_SCHEMAS = {s.schema_name for s in KNOWN_TOPICS.values()} | {"json"}


def joint_positions_schema(topic: str) -> TopicSchema:
    """Any topic of joint names + positions (predictions, commands) shares one schema."""
    return KNOWN_TOPICS.get(topic) or TopicSchema(topic, "dexemg.JointPositions", "protobuf")


def json_schema(topic: str) -> TopicSchema:
    return TopicSchema(topic, "json", "json")


def message_class(schema_name: str) -> type:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(schema_name))

"""Protobuf schemas of the session topics, built in code so no generated files or protoc are needed.

Every channel embeds a FileDescriptorSet, so any MCAP reader decodes the file without this
package. Field numbers are the compatibility contract: new fields may be added, existing numbers
never change meaning (a reader ignores fields it does not know and defaults missing ones).

Foxglove's well-known messages (`/wrist/pose`) are emitted in Foxglove's own file layout, one
message per `foxglove/<Name>.proto`, so they load beside Foxglove's schemas. JSON topics embed
a JSON Schema with every field and its type (`JSON_SCHEMAS`), so viewers plot typed fields.

`EmgChunk` keeps its fixed-width header fields first and the packed samples last, so the reader
can locate the samples of many messages at once (see `reader.py`); any protobuf decoder still
reads it as an ordinary message.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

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


def _foxglove_files() -> list[descriptor_pb2.FileDescriptorProto]:
    """The Foxglove well-known messages used here, each in the file Foxglove puts it in.

    Same file names, dependencies and fields as Foxglove's own `foxglove/*.proto`, so a
    reader that already holds Foxglove's schemas (Foxglove, Lichtblick, the
    `foxglove-schemas-protobuf` package) loads ours beside them without a name clash.
    """

    def file(name: str, deps: list[str], msg: descriptor_pb2.DescriptorProto
             ) -> descriptor_pb2.FileDescriptorProto:
        fd = descriptor_pb2.FileDescriptorProto(name=f"foxglove/{name}.proto", package="foxglove",
                                                syntax="proto3", dependency=deps)
        fd.message_type.append(msg)
        return fd

    xyz = [("x", 1, "double", False), ("y", 2, "double", False), ("z", 3, "double", False)]
    return [
        file("Vector3", [], _message("Vector3", xyz)),
        file("Quaternion", [], _message("Quaternion", xyz + [("w", 4, "double", False)])),
        file("Pose", ["foxglove/Quaternion.proto", "foxglove/Vector3.proto"],
             _message("Pose", [("position", 1, ".foxglove.Vector3", False),
                               ("orientation", 2, ".foxglove.Quaternion", False)])),
        file("PoseInFrame", ["foxglove/Pose.proto", "google/protobuf/timestamp.proto"],
             _message("PoseInFrame", [("timestamp", 1, ".google.protobuf.Timestamp", False),
                                      ("frame_id", 2, "string", False),
                                      ("pose", 3, ".foxglove.Pose", False)])),
    ]


def _timestamp_file() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(fd)
    return fd


_TIMESTAMP_FILE = _timestamp_file()
_DEXEMG_FILE = _dexemg_file()
FOXGLOVE_FILES = _foxglove_files()
_POOL = descriptor_pool.DescriptorPool()
for _fd in [_TIMESTAMP_FILE, _DEXEMG_FILE, *FOXGLOVE_FILES]:
    _POOL.Add(_fd)


def _descriptor_set(*files: descriptor_pb2.FileDescriptorProto) -> bytes:
    """Dependencies first, as MCAP readers (and protobuf pools) load them in order."""
    return descriptor_pb2.FileDescriptorSet(file=list(files)).SerializeToString()


# -- JSON topics ---------------------------------------------------------------------------------
# Written for the JSON Schema subset Foxglove's and Lichtblick's channel parser reads: every
# field has one `type` (boolean, string, number, integer, object with `properties`, array with
# typed `items`), so no type lists, no untyped enums and no bare maps. A value that may be
# absent is left out of the message (not null) and out of `required`.
def _object(title: str, description: str, properties: dict[str, dict],
            optional: tuple[str, ...] = ()) -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
        "description": description, "type": "object", "properties": properties,
        "required": [k for k in properties if k not in optional],
    }


def _ms(what: str) -> dict[str, Any]:
    return {"type": "number", "minimum": 0, "description": f"{what} (ms); absent when none"}


_COUNT = {"type": "integer", "minimum": 0}
TELEOP_STATES = ("waiting", "ok", "hold", "rest")
_SIGNAL = _object("signal", "EMG checks over the run: measured against declared rate, flat "
                  "or stuck channels (1-based).", {
    "declared_rate_hz": {"type": "number"},
    "measured_rate_hz": {"type": "number", "description": "from the samples' timestamps; "
                         "absent before 1 s of them"},
    "rate_ok": {"type": "boolean", "description": "measured within 5 % of declared"},
    "flat_channels": {"type": "array", "items": {"type": "integer"}},
    "stuck_channels": {"type": "array", "items": {"type": "integer"}},
    "windows": {**_COUNT, "description": "0.5 s windows checked"},
}, optional=("measured_rate_hz",))
_SIGNAL.pop("$schema")
_STREAM = _object("stream", "One stream's totals.", {
    "device": {"type": "string"}, "kind": {"type": "string"},
    "samples": _COUNT, "chunks": _COUNT, "dropped_samples": _COUNT, "seq_gaps": _COUNT,
    "failed": {"type": "string", "description": "why it failed; empty if it did not"},
    "nonfinite_samples": _COUNT,
    "info": {"type": "object", "properties": {},
             "description": "the device's own description (free-form)"},
    "signal": {**_SIGNAL, "description": "EMG streams: rate and channel checks"},
}, optional=("signal",))
_STREAM.pop("$schema")

JSON_SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    "/teleop/stats": ("dexemg.TeleopStats", _object(
        "dexemg.TeleopStats", "One teleop control tick: timing, watchdog state, safety.", {
            "tick": _COUNT,
            "state": {"type": "string", "enum": list(TELEOP_STATES),
                      "description": "watchdog state"},
            "samples": {**_COUNT, "description": "EMG samples received this tick"},
            "frames_total": {**_COUNT, "description": "model frames computed so far"},
            "latency_ms": _ms("newest EMG sample to command sent"),
            "update_ms": _ms("model update this tick"),
            "tick_ms": _ms("whole tick"),
            "stalled_ms": _ms("time since the last EMG sample"),
            "collision_projected": {"type": "boolean",
                                    "description": "the safety layer moved the command"},
            "missed_ticks": {**_COUNT, "description": "control ticks missed so far"},
            "emg_nonfinite": {**_COUNT, "description": "EMG values NaN/inf this tick (as 0)"},
            "emg_clipped": {**_COUNT, "description": "EMG values clipped to the input limit"},
            "prediction_rejected": {"type": "boolean",
                                    "description": "model pose refused: pose held, model reset"},
        }, optional=("latency_ms", "update_ms", "tick_ms", "stalled_ms"))),
    "/model/effort": ("dexemg.ModelEffort", _object(
        "dexemg.ModelEffort", "Decoded grip effort (0 relaxed, 1 the user's maximal squeeze) "
        "on a teleop tick with new model frames, and the closure it added to the command.", {
            "effort": {"type": "number", "minimum": 0, "maximum": 1,
                       "description": "the model's newest effort (mean of the tick's frames)"},
            "smoothed": {"type": "number", "minimum": 0, "maximum": 1,
                         "description": "after the exponential smoothing"},
            "closure_rad": {"type": "number", "minimum": 0,
                            "description": "closure added per flexion joint of each finger in "
                            "contact (0: none; before the safety layer)"},
            "fingers": {"type": "array", "items": {"type": "string"},
                        "description": "the fingers the decoded pose puts in contact; absent "
                        "when the mapping is off"},
        }, optional=("fingers",))),
    "/teleop/events": ("dexemg.TeleopEvent", _object(
        "dexemg.TeleopEvent", "A one-off teleop finding (EMG rate, a flat or stuck channel), "
        "and the checks' summary at the end of a run.", {
            "event": {"type": "string"}, "message": {"type": "string"},
            "signal": {**_SIGNAL, "description": "with event signal_summary"},
        }, optional=("signal",))),
    "/devices/clock": ("dexemg.ClockOffset", _object(
        "dexemg.ClockOffset", "A device clock's offset from the host clock (LSL).", {
            "stream": {"type": "string"}, "offset_s": {"type": "number"}})),
    "/recorder/events": ("dexemg.RecorderEvent", _object(
        "dexemg.RecorderEvent", "Something the recorder noticed (a drop, a reconnect, ...).", {
            "stream": {"type": "string"}, "event": {"type": "string"},
            "message": {"type": "string"}})),
    "/recorder/summary": ("dexemg.RecorderSummary", _object(
        "dexemg.RecorderSummary", "Per-stream totals written when a recording ends.", {
            "elapsed_s": {"type": "number", "minimum": 0},
            # Streams are named by role; each role present in the recording appears.
            "streams": {"type": "object", "properties": {k: _STREAM for k in
                                                         ("emg", "glove", "wrist")},
                        "additionalProperties": _STREAM},
        })),
    "/label/grip_effort": ("dexemg.GripEffort", _object(
        "dexemg.GripEffort", "Grip effort label at the pose label rate, logged at the time the "
        "hand exerts it (the force, not the EMG that leads it): 0 = no grip force, 1 = the "
        "user's maximal voluntary squeeze.", {
            "effort": {"type": "number", "minimum": 0, "maximum": 1,
                       "description": "total grip force as a share of the user's maximum"},
            "force_n": {"type": "number", "minimum": 0, "description": "summed fingertip "
                        "normal force (N); synthetic operator only, absent for cued labels"},
            "cue": {"type": "string", "description": "the cue shown (rest, light, firm, "
                    "maximal); cued recordings only"},
        }, optional=("force_n", "cue"))),
}
"""topic → (schema name, JSON Schema) of every JSON topic this package writes."""

GENERIC_JSON = ("json", {"type": "object", "properties": {}})
"""Any other JSON topic (files from other writers, topics added later): an object, untyped."""


def json_schema_of(schema_name: str) -> dict[str, Any]:
    """The JSON Schema registered under `schema_name` (untyped object if unknown)."""
    for name, schema in JSON_SCHEMAS.values():
        if name == schema_name:
            return schema
    return GENERIC_JSON[1]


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
            return json.dumps(json_schema_of(self.schema_name)).encode()
        if self.schema_name.startswith("foxglove."):
            return _descriptor_set(_TIMESTAMP_FILE, *FOXGLOVE_FILES)
        return _descriptor_set(_DEXEMG_FILE)


EMG = TopicSchema("/emg/raw", "dexemg.EmgChunk", "protobuf")
KEYPOINTS = TopicSchema("/glove/keypoints", "dexemg.GloveKeypoints", "protobuf")
JOINT_ANGLES = TopicSchema("/glove/joint_angles", "dexemg.JointPositions", "protobuf")
WRIST_POSE = TopicSchema("/wrist/pose", "foxglove.PoseInFrame", "protobuf")
# the hand base pose teleop sent with each command, in the robot's world frame
HAND_POSE = TopicSchema("/teleop/hand_pose", "foxglove.PoseInFrame", "protobuf")
SEGMENT = TopicSchema("/task/segment", "dexemg.TaskSegment", "protobuf")
JOINT_TARGETS = TopicSchema("/robot/joint_targets", "dexemg.JointTargets", "protobuf")
PREDICTION = TopicSchema("/model/prediction", "dexemg.JointPositions", "protobuf")
TELEOP_COMMAND = TopicSchema("/teleop/command", "dexemg.JointPositions", "protobuf")

KNOWN_TOPICS: dict[str, TopicSchema] = {
    s.topic: s
    for s in (EMG, KEYPOINTS, JOINT_ANGLES, WRIST_POSE, HAND_POSE, SEGMENT, JOINT_TARGETS,
              PREDICTION, TELEOP_COMMAND)
}
KNOWN_SCHEMAS = ({s.schema_name for s in KNOWN_TOPICS.values()} | {GENERIC_JSON[0]}
                 | {name for name, _ in JSON_SCHEMAS.values()})


def joint_positions_schema(topic: str) -> TopicSchema:
    """Any topic of joint names + positions (predictions, commands) shares one schema."""
    return KNOWN_TOPICS.get(topic) or TopicSchema(topic, "dexemg.JointPositions", "protobuf")


def json_schema(topic: str) -> TopicSchema:
    """A JSON topic's schema: its own typed one if registered, else the untyped object."""
    name = JSON_SCHEMAS.get(topic, GENERIC_JSON)[0]
    return TopicSchema(topic, name, "json")


def message_class(schema_name: str) -> type:
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(schema_name))

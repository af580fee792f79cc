"""The embedded schemas work beside other tools': Foxglove's well-known protobuf files load next
to ours, and every JSON topic carries a JSON Schema its messages validate against."""

from __future__ import annotations

import json
import threading
import uuid

import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session, SessionWriter, schemas
from dexemg_cli.teleop.outputs import STATE_NAMES

foxglove_pb = pytest.importorskip("foxglove_schemas_protobuf")
runner = CliRunner()


def _their_file(name: str) -> descriptor_pb2.FileDescriptorProto:
    module = __import__(f"foxglove_schemas_protobuf.{name}_pb2", fromlist=["DESCRIPTOR"])
    fd = descriptor_pb2.FileDescriptorProto()
    module.DESCRIPTOR.CopyToProto(fd)
    return fd


def _embedded(path, topic: str):
    """(schema record, channel) of `topic` as written in the file."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    channel = next(c for c in summary.channels.values() if c.topic == topic)
    return summary.schemas[channel.schema_id], channel


def test_each_foxglove_message_is_in_foxglove_s_own_file() -> None:
    ours = {fd.name: fd for fd in schemas.FOXGLOVE_FILES}
    assert set(ours) == {f"foxglove/{n}.proto" for n in
                         ("Vector3", "Quaternion", "Pose", "PoseInFrame")}
    for name, fd in ours.items():
        theirs = _their_file(name.removeprefix("foxglove/").removesuffix(".proto"))
        assert fd == theirs, name  # same package, dependencies and fields


def test_our_wrist_pose_schema_loads_beside_foxglove_schemas_protobuf(tmp_path) -> None:
    path = tmp_path / "pose.mcap"
    with SessionWriter(path, metadata={"session_id": "p"}) as w:
        w.write_wrist_pose(1_000, np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.6, 0.8]),
                           frame_id="tracker")
    schema, _ = _embedded(path, "/wrist/pose")
    assert schema.name == "foxglove.PoseInFrame" and schema.encoding == "protobuf"
    # A pool that already holds Foxglove's files (as Foxglove's own tools do) takes ours too.
    pool = descriptor_pool.DescriptorPool()
    for name in ("Vector3", "Quaternion", "Pose", "PoseInFrame"):
        if name == "PoseInFrame":
            from google.protobuf import timestamp_pb2

            ts = descriptor_pb2.FileDescriptorProto()
            timestamp_pb2.DESCRIPTOR.CopyToProto(ts)
            pool.Add(ts)
        pool.Add(_their_file(name))
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)  # raises on a duplicate file name with other contents
    with open(path, "rb") as f:
        raw = next(m for _, c, m in make_reader(f).iter_messages() if c.topic == "/wrist/pose")
    # Foxglove's generated class decodes our bytes.
    msg = foxglove_pb.PoseInFrame_pb2.PoseInFrame.FromString(raw.data)
    assert msg.frame_id == "tracker" and msg.pose.position.y == pytest.approx(0.2)
    assert msg.pose.orientation.w == pytest.approx(0.8)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.PoseInFrame"))
    assert cls.FromString(raw.data).pose.orientation.z == pytest.approx(0.6)


SCALARS = {"boolean", "string", "number", "integer"}


def foxglove_parse_problems(schema: dict, path: str = "") -> list[str]:
    """What Foxglove's and Lichtblick's JSON-schema channel parser would reject: it needs an
    object with `properties` whose every field has one type it knows (a scalar, an object
    with `properties`, an array of typed items) or a `oneOf` of numeric constants."""
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return [f"{path or 'root'}: not an object with properties"]
    problems = []
    for name, field in schema["properties"].items():
        where = f"{path}.{name}" if path else name
        if "oneOf" in field:
            if not all(isinstance(a.get("const"), (int, float)) for a in field["oneOf"]):
                problems.append(f"{where}: oneOf of non-numeric constants")
            continue
        kind = field.get("type")
        if kind == "object":
            problems += foxglove_parse_problems(field, where)
        elif kind == "array":
            items = field.get("items", {})
            if items.get("type") == "object":
                problems += foxglove_parse_problems(items, where + "[]")
            elif not isinstance(items.get("type"), str) or items["type"] not in SCALARS:
                problems.append(f"{where}: array items of type {items.get('type')!r}")
        elif not isinstance(kind, str) or kind not in SCALARS:
            problems.append(f"{where}: type {kind!r}")
    return problems


def test_every_json_schema_is_one_foxglove_can_parse() -> None:
    assert foxglove_parse_problems({"type": "object"}) != []  # the checker has teeth
    assert foxglove_parse_problems({"type": "object", "properties": {
        "a": {"type": ["number", "null"]}, "b": {"enum": ["x"]}}}) == ["a: type ['number', "
                                                                        "'null']", "b: type None"]
    for name, schema in [*schemas.JSON_SCHEMAS.values(), schemas.GENERIC_JSON]:
        assert foxglove_parse_problems(schema) == [], name
        jsonschema.Draft202012Validator.check_schema(schema)


def _validate_topics(path) -> dict[str, int]:
    """Validate every JSON message against the JSON Schema embedded in the file itself."""
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json":
                continue
            assert schema.encoding == "jsonschema"
            spec = json.loads(schema.data)
            assert spec.get("properties"), f"{channel.topic} has an untyped schema"
            assert foxglove_parse_problems(spec) == [], channel.topic
            jsonschema.Draft202012Validator.check_schema(spec)
            jsonschema.validate(json.loads(message.data), spec,
                                cls=jsonschema.Draft202012Validator)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_teleop_stats_messages_validate(tmp_path) -> None:
    from tests.teleop_support import write_checkpoint, write_session

    session = write_session(tmp_path / "s.mcap", duration_s=1.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    log = tmp_path / "log.mcap"
    result = runner.invoke(app, [
        "teleop", "--model", str(ckpt), "--emg", f"replay:{session}", "--robot", "none",
        "--duration", "0.5s", "--no-panel", "--log", str(log)])
    assert result.exit_code == 0, result.output
    counts = _validate_topics(log)
    assert counts["/teleop/stats"] > 5
    schema, _ = _embedded(log, "/teleop/stats")
    spec = json.loads(schema.data)
    assert schema.name == "dexemg.TeleopStats"
    assert spec["properties"]["state"]["enum"] == list(STATE_NAMES)
    assert spec["properties"]["latency_ms"]["type"] == "number"
    assert "latency_ms" not in spec["required"] and "tick" in spec["required"]
    stats = Session(log).json_messages("/teleop/stats")
    with pytest.raises(jsonschema.ValidationError):  # the schema has teeth
        jsonschema.validate({**stats[0][1], "state": "flying"}, spec)


def test_recorder_topics_validate(tmp_path) -> None:
    """A real LSL recording on loopback writes clock offsets, events and a summary."""
    from dexemg_cli.devices.recorder import device_metadata, open_sources, record_session
    from tests.test_devices_lsl import _emg_outlet, _mocap_outlet, _pusher

    tag = uuid.uuid4().hex
    emg_outlet, mocap_outlet = _emg_outlet(f"emg-{tag}"), _mocap_outlet(f"trk-{tag}")
    specs = {"emg": f"lsl:source_id=emg-{tag}", "wrist": f"lsl:source_id=trk-{tag}"}
    sources = open_sources(specs, emg={"correction_interval_s": 0.2},
                           wrist={"correction_interval_s": 0.2})
    meta = device_metadata(specs, sources, subject_id="s01", session_id="json")
    pushed: dict = {}
    stop = threading.Event()
    pusher = threading.Thread(target=_pusher, args=(emg_outlet, mocap_outlet, 1.4, pushed, stop))
    pusher.start()
    out = tmp_path / "rec.mcap"
    try:
        record_session(out, sources, meta, duration_s=1.2, stall_s=0.3)
    finally:
        stop.set()
        pusher.join()
    counts = _validate_topics(out)
    assert counts["/devices/clock"] >= 2 and counts["/recorder/summary"] == 1

    # A tracker that stalls, then fails: stall, resume and failure events, a failed stream.
    from tests.test_devices_recorder import PacedEmg, PacedWrist

    emg = PacedEmg("emg-dev")
    wrist = PacedWrist("wrist-dev", pause=(0.2, 0.6), fail_after_s=0.8)
    for s in (emg, wrist):
        s.start()
    out = tmp_path / "events.mcap"
    record_session(out, {"emg": emg, "wrist": wrist}, {"emg_sample_rate_hz": 500.0,
                                                       "emg_channel_count": 4},
                   duration_s=1.0, stall_s=0.2)
    counts = _validate_topics(out)
    assert counts["/recorder/events"] >= 2 and counts["/recorder/summary"] == 1
    events = [m["event"] for _, m in Session(out).json_messages("/recorder/events")]
    assert "stalled" in events and "failed" in events


def test_unregistered_json_topics_still_get_an_object_schema(tmp_path) -> None:
    path = tmp_path / "x.mcap"
    with SessionWriter(path, metadata={"session_id": "x"}) as w:
        w.write_json("/teleop/stats", 1, {"latency_ms": 1.5})
        w.write_json("/my/notes", 2, {"text": "hello"})
    stats, _ = _embedded(path, "/teleop/stats")
    notes, _ = _embedded(path, "/my/notes")
    assert stats.name == "dexemg.TeleopStats" and notes.name == "json"
    assert json.loads(notes.data) == {"type": "object", "properties": {}}
    assert Session(path).json_messages("/my/notes") == [(2, {"text": "hello"})]


def test_grip_effort_messages_validate(tmp_path) -> None:
    """Both kinds of effort label: the synthetic operator's force and a cued level."""
    from dexemg_cli.synth import SynthConfig, generate

    path = tmp_path / "effort.mcap"
    with SessionWriter(path) as w:
        generate(SynthConfig(duration_s=2.0), w)
        w.write_grip_effort_batch(np.array([3_000_000_000_000_000_000]), np.array([0.6]),
                                  cue=["firm"])
    counts = _validate_topics(path)
    assert counts["/label/grip_effort"] == 2 * 90 + 1
    schema, _ = _embedded(path, "/label/grip_effort")
    spec = json.loads(schema.data)
    assert schema.name == "dexemg.GripEffort" and spec["required"] == ["effort"]
    with pytest.raises(jsonschema.ValidationError):  # the schema has teeth
        jsonschema.validate({"effort": 1.5}, spec)
    with SessionWriter(tmp_path / "bad.mcap") as w, pytest.raises(DexemgError, match="within"):
        w.write_grip_effort_batch(np.array([1]), np.array([1.2]))

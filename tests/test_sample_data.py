"""Every file shipped in sample_data/ meets what a newly written file must: sessions open with
the generic MCAP reader, decode beside Foxglove's own schema package and carry the current
schemas and format version; checkpoints load, hold finite parameters and the provenance fields
training writes today; and everything stays within its size budget."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from dexemg_cli.session import FORMAT_VERSION, Session, SessionWriter, schemas
from dexemg_cli.session.recover import validate

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
SESSION_BUDGET_BYTES = 2_000_000  # as scripts/make_sample_data.py enforces
CHECKPOINT_BUDGET_BYTES = 2_000_000
TOTAL_BUDGET_BYTES = 8_000_000
SESSIONS = sorted(SAMPLE.glob("*.mcap"))
CHECKPOINTS = sorted(SAMPLE.glob("*.pt"))


def test_every_shipped_file_is_checked_and_within_budget() -> None:
    files = sorted(p for p in SAMPLE.iterdir() if not p.name.startswith("."))
    unchecked = [p.name for p in files if p not in SESSIONS and p not in CHECKPOINTS]
    assert not unchecked, f"shipped files no test checks: {unchecked}"
    assert SESSIONS and CHECKPOINTS
    for p in SESSIONS:
        assert p.stat().st_size <= SESSION_BUDGET_BYTES, p.name
    for p in CHECKPOINTS:
        assert p.stat().st_size <= CHECKPOINT_BUDGET_BYTES, p.name
    assert sum(p.stat().st_size for p in files) <= TOTAL_BUDGET_BYTES


# ---------------------------------------------------------------------------------- sessions
def _expected_schema(topic: str, encoding: str) -> schemas.TopicSchema:
    """The schema a writer of this version embeds for `topic`."""
    if encoding == "json":
        return schemas.json_schema(topic)
    return schemas.KNOWN_TOPICS.get(topic) or schemas.joint_positions_schema(topic)


@pytest.mark.parametrize("path", SESSIONS, ids=[p.name for p in SESSIONS])
def test_session_opens_with_the_generic_reader_and_carries_current_schemas(path: Path) -> None:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes  # indexed
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert counts == {c.topic: summary.statistics.channel_message_counts[c.id]
                      for c in summary.channels.values()}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        expected = _expected_schema(channel.topic, channel.message_encoding)
        assert schema.name == expected.schema_name, channel.topic
        assert schema.data == expected.schema_data, (
            f"{channel.topic}: embedded schema differs from what this version writes; "
            "regenerate with `python scripts/make_sample_data.py --force`")
    assert int(metadata["session"]["format_version"]) == FORMAT_VERSION
    assert validate(path).ok, validate(path).problems
    with Session(path) as s:
        assert s.metadata["software_version"]
        assert s.duration_s > 1.0 and s.topics["/emg/raw"].drops == 0


def _pool_with_foxglove() -> descriptor_pool.DescriptorPool:
    """A pool that already holds Foxglove's own files, as Foxglove's tools do."""
    foxglove = pytest.importorskip("foxglove_schemas_protobuf")
    from google.protobuf import timestamp_pb2

    pool = descriptor_pool.DescriptorPool()
    files = [timestamp_pb2.DESCRIPTOR]
    for name in ("Vector3", "Quaternion", "Pose", "PoseInFrame"):
        module = __import__(f"{foxglove.__name__}.{name}_pb2", fromlist=["DESCRIPTOR"])
        files.append(module.DESCRIPTOR)
    for descriptor in files:
        fd = descriptor_pb2.FileDescriptorProto()
        descriptor.CopyToProto(fd)
        pool.Add(fd)
    return pool


@pytest.mark.parametrize("path", SESSIONS, ids=[p.name for p in SESSIONS])
def test_session_decodes_beside_foxglove_schemas_protobuf(path: Path) -> None:
    pool = _pool_with_foxglove()
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        first = {}
        for _, channel, message in reader.iter_messages():
            first.setdefault(channel.id, message.data)
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.encoding != "protobuf":
            continue
        for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(fd)  # raises where a file of the same name has other contents
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
        decoded = cls.FromString(first[channel.id])
        assert decoded.ListFields(), channel.topic
        if schema.name == "foxglove.PoseInFrame":  # Foxglove's generated class reads it too
            theirs = PoseInFrame.FromString(first[channel.id])
            assert abs(theirs.pose.orientation.w) <= 1.0 and theirs.frame_id


def test_a_session_written_now_meets_the_same_checks(tmp_path: Path) -> None:
    """The checks above are what the writer produces today (so they can hold a sample to it)."""
    path = tmp_path / "now.mcap"
    with SessionWriter(path, {"session_id": "now", "emg_sample_rate_hz": 500.0,
                              "emg_channel_count": 8}) as w:
        for i in range(100):
            t = 1_700_000_000_000_000_000 + i * 20_000_000
            w.write_emg(t, np.full((10, 8), float(i), np.float32), 500.0)
            w.write_wrist_pose(t, np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.0, 1.0]))
    test_session_opens_with_the_generic_reader_and_carries_current_schemas(path)
    test_session_decodes_beside_foxglove_schemas_protobuf(path)


# ------------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def current_info_fields(tmp_path_factory) -> set[str]:
    """The provenance fields training writes into a checkpoint today (a real, tiny run)."""
    from dexemg_cli.model import load_checkpoint
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    root = tmp_path_factory.mktemp("ckpt")
    names = ["right_index_MCP_FE", "right_index_PIP"]
    rng = np.random.default_rng(0)
    paths = []
    for k in range(2):
        path = root / f"s{k}.mcap"
        with SessionWriter(path, {"session_id": f"s{k}", "subject_id": "u0",
                                  "emg_sample_rate_hz": 500.0, "emg_channel_count": 8}) as w:
            for i in range(200):
                t = 1_700_000_000_000_000_000 + i * 20_000_000
                w.write_emg(t, rng.normal(0, 30, (10, 8)).astype(np.float32), 500.0)
                w.write_joint_targets(t, names, rng.uniform(0, 1, 2), 0.0, False)
        paths.append(path)
    result = train(paths, root / "run", TrainConfig(), kind="mean", device="cpu")
    return set(load_checkpoint(result.best_path).info.to_dict())


def _all_finite(ckpt) -> list[str]:
    bad = [name for name in ("emg_mean", "emg_std", "rest_pose_rad")
           if not np.isfinite(np.asarray(getattr(ckpt, name))).all()]
    if ckpt.module is not None:
        for name, tensor in [*ckpt.module.named_parameters(), *ckpt.module.named_buffers()]:
            if tensor.is_floating_point() and not bool(tensor.isfinite().all()):
                bad.append(name)
    for name, value in ckpt.baseline.items():
        if isinstance(value, np.ndarray) and value.dtype.kind == "f" \
                and not np.isfinite(value).all():
            bad.append(f"baseline.{name}")
    return bad


@pytest.mark.parametrize("path", CHECKPOINTS, ids=[p.name for p in CHECKPOINTS])
def test_checkpoint_loads_with_finite_parameters(path: Path) -> None:
    from dexemg_cli.model import load_models

    for ckpt in load_models(path):  # an ensemble file: every member
        assert _all_finite(ckpt) == []
        assert (np.asarray(ckpt.emg_std) > 0).all()
        if ckpt.kind == "ridge":
            assert ckpt.baseline["weights"].shape[1] == len(ckpt.joint_names)
            if ckpt.has_effort:  # the grip effort's own column
                assert (ckpt.baseline["effort_weights"].shape
                        == ckpt.baseline["weights"].shape[:1])


@pytest.mark.parametrize("path", CHECKPOINTS, ids=[p.name for p in CHECKPOINTS])
def test_checkpoint_has_the_current_info_fields(path: Path, current_info_fields: set) -> None:
    from dexemg_cli.model import load_models

    for ckpt in load_models(path):  # an ensemble file: every member
        missing = current_info_fields - set(ckpt.info.to_dict())
        assert not missing, f"{path.name} lacks {sorted(missing)}"

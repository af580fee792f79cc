"""`doctor --recover` keeps every intact chunk around a damaged one and says what it dropped."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session, SessionWriter
from dexemg_cli.session.recover import recover, scan

T0_NS = 1_700_000_000_000_000_000
BATCHES = 4  # chunks per topic
EMG_PER_BATCH = 50  # 20 ms messages: 1 s per chunk


def _write_chunked(path: Path) -> Path:
    """A real session with several chunks per topic (as a live recording flushes them):
    EMG, keypoints and labels, one topic per chunk."""
    rng = np.random.default_rng(0)
    names = ["right_index_MCP_FE", "right_index_PIP"]
    with SessionWriter(path, {"session_id": "salvage", "emg_sample_rate_hz": 500.0,
                              "emg_channel_count": 8}, compact=False) as w:
        for b in range(BATCHES):
            for i in range(b * EMG_PER_BATCH, (b + 1) * EMG_PER_BATCH):
                t = T0_NS + i * 20_000_000
                w.write_emg(t, rng.normal(0, 50, (10, 8)).astype(np.float32), 500.0)
                w.write_keypoints(t, rng.normal(0, 0.05, (25, 3)))
                w.write_joint_targets(t, names, rng.uniform(0, 1, 2), 0.001, False)
            w.flush()
    return path


@pytest.fixture(scope="module")
def chunked(tmp_path_factory) -> Path:
    return _write_chunked(tmp_path_factory.mktemp("recover") / "s.mcap")


def _chunks(path: Path) -> list[tuple[str, int, int, int]]:
    """(topic, start byte, length, message count) of each chunk, in file order."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            (cid,) = ci.message_index_offsets
            count = sum(1 for _ in reader.iter_messages(
                topics=[summary.channels[cid].topic], starting_at=ci.message_start_time,
                ending_at=ci.message_end_time))
            out.append((summary.channels[cid].topic, ci.chunk_start_offset, ci.chunk_length,
                        count))
    return out


def _flip(src: Path, dst: Path, at: int, cut: int | None = None) -> Path:
    data = bytearray(src.read_bytes()[:cut])
    data[at] ^= 0x10
    dst.write_bytes(bytes(data))
    return dst


def _summary_start(path: Path) -> int:
    data = path.read_bytes()
    return struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]


def _first(chunks, topic: str):
    return next(c for c in chunks if c[0] == topic)


@pytest.mark.parametrize("topic", ["/emg/raw", "/glove/keypoints", "/robot/joint_targets"])
def test_a_flip_in_one_chunk_drops_that_chunk_only(chunked: Path, tmp_path: Path,
                                                   topic: str) -> None:
    chunks = _chunks(chunked)
    _, start, length, count = _first(chunks, topic)
    bad = _flip(chunked, tmp_path / "bad.mcap", start + length // 2)
    out = recover(bad, tmp_path / "out.mcap")
    with Session(chunked) as good:
        expected = {t: s.message_count for t, s in good.topics.items()}
    assert out.messages == sum(expected.values()) - count
    for t, n in expected.items():
        assert out.topics[t] == n - (count if t == topic else 0)
    (line,) = out.dropped
    assert f"{topic} {count:,} messages at 0.00–" in line, line
    assert out.lost_counts == {topic: count}
    with Session(out.output) as s:  # the rebuilt file is valid and indexed
        assert s.topics[topic].message_count == expected[topic] - count
        if topic == "/emg/raw":
            t_ns, _ = s.emg()
            assert t_ns[0] == T0_NS + EMG_PER_BATCH * 20_000_000  # the first second is gone


def test_a_flip_in_a_chunk_length_resynchronises(chunked: Path, tmp_path: Path) -> None:
    """The record length itself damaged: the walk finds the next chunk by its header layout."""
    chunks = _chunks(chunked)
    _, start, _, count = chunks[1]
    bad = _flip(chunked, tmp_path / "bad.mcap", start + 4, cut=_summary_start(chunked))
    result = scan(bad)
    assert result.contents.message_count == sum(c[3] for c in chunks) - count
    assert any(f"{chunks[1][0]} {count:,} messages" in p for p in result.problems)


def test_a_partial_whose_first_chunk_held_the_channels_keeps_its_messages(
        chunked: Path, tmp_path: Path) -> None:
    """No summary (a crash's partial), and the damaged first chunk held every channel
    definition: the messages are given back their topic by decoding strictly."""
    chunks = _chunks(chunked)
    topic, start, length, count = chunks[0]
    bad = _flip(chunked, tmp_path / "bad.mcap.partial", start + length // 2,
                cut=_summary_start(chunked))
    out = recover(bad, tmp_path / "out.mcap")
    assert out.messages == sum(c[3] for c in chunks) - count
    assert out.topics["/glove/keypoints"] == sum(c[3] for c in chunks if c[0] == "/glove/keypoints")
    assert any(f"{topic} {count:,} messages" in line for line in out.dropped)


def test_doctor_reports_what_it_skipped(chunked: Path, tmp_path: Path) -> None:
    _, start, length, count = _first(_chunks(chunked), "/glove/keypoints")
    bad = _flip(chunked, tmp_path / "bad.mcap", start + length // 2)
    check = CliRunner().invoke(app, ["doctor", str(bad)])
    assert check.exit_code == 2 and "damaged chunk" in check.output
    result = CliRunner().invoke(app, ["doctor", "--recover", str(bad), "-o",
                                      str(tmp_path / "out.mcap")])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert f"skipped bytes {start:,}–" in text
    assert f"/glove/keypoints {count:,} messages" in text and "not kept" in text


def test_an_intact_file_reports_nothing_dropped(chunked: Path, tmp_path: Path) -> None:
    out = recover(chunked, tmp_path / "out.mcap")
    assert out.dropped == () and out.lost_counts == {}
    assert scan(chunked).ok


def test_a_damaged_file_header_keeps_the_session_metadata(chunked: Path, tmp_path: Path) -> None:
    """The header record's length hit: the walk resynchronises on the `session` metadata record
    right after it, so the file is still recognised and everything is kept."""
    bad = _flip(chunked, tmp_path / "bad.mcap", 8 + 1 + 5)  # a high byte of the header length
    out = recover(bad, tmp_path / "out.mcap")
    with Session(chunked) as good:
        assert out.messages == sum(s.message_count for s in good.topics.values())
    with Session(out.output) as s:
        assert s.metadata["session_id"] == "salvage"
    (line,) = out.dropped
    assert line.startswith("bytes 8–") and "damaged record" in line

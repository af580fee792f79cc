"""When a clean close compacts: many small chunks (a live recording) are regrouped, a file
written in a few chunks is published as written; both keep one topic per chunk."""

from __future__ import annotations

import numpy as np
from mcap.reader import make_reader

from dexemg_cli.session import Session, SessionWriter

T0_NS = 1_700_000_000_000_000_000


def _chunks_per_topic(path) -> list[set[str]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.id: c.topic for c in summary.channels.values()}
    return [{topics[cid] for cid in ci.message_index_offsets} for ci in summary.chunk_indexes]


def _write(path, flushes: int) -> None:
    """EMG and commands, flushed `flushes` times as the live writers do twice a second."""
    rng = np.random.default_rng(0)
    with SessionWriter(path, metadata={"session_id": "c"}) as w:
        for i in range(flushes):
            t = T0_NS + i * 500_000_000
            w.write_emg(t, rng.normal(0, 20, (250, 8)).astype(np.float32), 500.0)
            w.write_joint_positions_batch("/teleop/command", np.array([t]), ["a", "b"],
                                          np.zeros((1, 2)))
            w.write_json("/teleop/stats", t, {"tick": i})
            w.flush()


def test_many_small_chunks_are_compacted(tmp_path) -> None:
    path = tmp_path / "live.mcap"
    _write(path, 40)
    chunks = _chunks_per_topic(path)
    assert len(chunks) == 3 and all(len(c) == 1 for c in chunks)
    assert len(Session(path).emg()[1]) == 40 * 250


def test_a_few_chunks_are_published_as_written(tmp_path) -> None:
    path = tmp_path / "short.mcap"
    _write(path, 4)
    chunks = _chunks_per_topic(path)
    assert len(chunks) == 12 and all(len(c) == 1 for c in chunks)
    assert not (tmp_path / "short.mcap.partial").exists()

"""Corrupt bytes never crash the reader with anything but the package's own error."""

from __future__ import annotations

from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session
from dexemg_cli.session.recover import scan
from tests.conftest import write_small_session

_CACHE: dict[str, bytes] = {}
_FIXTURE_OK = [HealthCheck.function_scoped_fixture]


def _valid_bytes(tmp: Path) -> bytes:
    if "b" not in _CACHE:
        _CACHE["b"] = write_small_session(tmp / "fuzz_src.mcap", seconds=0.5).read_bytes()
    return _CACHE["b"]


def _read_everything(path: Path) -> None:
    try:
        with Session(path) as s:
            s.emg()
            s.keypoints()
            s.wrist_poses()
            s.segments()
            _ = s.topics
    except DexemgError:
        pass
    try:
        scan(path)  # the recovery scan must also survive anything
    except DexemgError:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(flips=st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8))
def test_flipped_bytes(tmp_path: Path, flips: list[tuple[float, int]]) -> None:
    data = bytearray(_valid_bytes(tmp_path))
    for where, xor in flips:
        data[min(int(where * len(data)), len(data) - 1)] ^= xor
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    _read_everything(p)


@settings(max_examples=40, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(cut=st.floats(0, 1))
def test_truncated_anywhere(tmp_path: Path, cut: float) -> None:
    data = _valid_bytes(tmp_path)
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[: int(cut * len(data))])
    _read_everything(p)


@settings(max_examples=30, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(junk=st.binary(min_size=0, max_size=400))
def test_random_bytes_after_magic(tmp_path: Path, junk: bytes) -> None:
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"\x89MCAP0\r\n" + junk)
    _read_everything(p)


def _contents(path: Path):
    """Everything a full read returns, after every CRC check a whole-file copy makes."""
    import numpy as np

    with Session(path) as s:
        s.check_data_crc()
        t, emg = s.emg()
        kp = s.keypoints()
        wrist = s.wrist_poses()
        return (s.metadata, np.asarray(t).tobytes(), emg.tobytes(), kp.positions_m.tobytes(),
                kp.valid.tobytes(), wrist.position_m.tobytes(), s.segments(),
                [(m[1], m[2], m[3]) for m in s.iter_raw()])


@settings(max_examples=80, deadline=None, suppress_health_check=_FIXTURE_OK)
@given(where=st.floats(0, 1), bit=st.integers(0, 7))
def test_any_flipped_bit_is_caught_or_harmless(tmp_path: Path, where: float, bit: int) -> None:
    """Chunk, data and summary CRCs together: one flipped bit anywhere in a session is refused
    with DexemgError, or every value read is exactly the original — never silently wrong."""
    data = bytearray(_valid_bytes(tmp_path))
    good = tmp_path / "good.mcap"
    good.write_bytes(bytes(data))
    data[min(int(where * len(data)), len(data) - 1)] ^= 1 << bit
    p = tmp_path / "bit.mcap"
    p.write_bytes(bytes(data))
    try:
        got = _contents(p)
    except DexemgError:
        return
    assert got == _contents(good)

"""Shared fixtures: small sessions written by the package's own writer."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.session import SessionWriter

T0_NS = 1_700_000_000_000_000_000


def write_small_session(path: Path, seconds: float = 2.0, seed: int = 0) -> Path:
    """Every topic populated: EMG 8 ch at 500 Hz in 20 ms chunks, glove at 100 Hz, wrist, labels."""
    rng = np.random.default_rng(seed)
    with SessionWriter(path, {"session_id": "test", "subject_id": "u0", "hand_side": "right",
                              "source": "test", "emg_sample_rate_hz": 500.0,
                              "emg_channel_count": 8, "emg_units": "uV"}) as w:
        n_chunks = int(seconds * 50)
        for i in range(n_chunks):
            w.write_emg(T0_NS + i * 20_000_000, rng.normal(0, 50, (10, 8)).astype(np.float32),
                        500.0)
        for i in range(int(seconds * 100)):
            t = T0_NS + i * 10_000_000
            w.write_keypoints(t, rng.normal(0, 0.05, (25, 3)), np.ones(25, bool))
            w.write_wrist_pose(t, np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.0, 1.0]))
        w.write_segment(T0_NS, T0_NS + 10**9, "grasp", "cylinder", 1, "reach")
        w.write_segment(T0_NS + 10**9, T0_NS + 2 * 10**9, "rest")
    return path


@pytest.fixture
def small_session(tmp_path: Path) -> Path:
    return write_small_session(tmp_path / "small.mcap")


@pytest.fixture(scope="session")
def _grasp_session_store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    return tmp_path_factory.mktemp("bank_sessions"), {}


@pytest.fixture
def shared_bank_sessions(monkeypatch: pytest.MonkeyPatch,
                         _grasp_session_store: tuple[Path, dict]) -> None:
    """`sim bench --model` without --emg-session synthesises and retargets six grasp sessions
    for its EMG error bank (seconds each): the same six, deterministic per seed, whatever the
    checkpoint. Each is made for real once per test run and copied to every later caller."""
    from dexemg_cli.sim import emg

    root, made = _grasp_session_store
    real = emg._synthetic_grasp_session

    def once(folder: Path, rounds: int, user: int, session: int, progress=None,
             draw: int | None = None) -> Path:
        key = (rounds, user, session, draw)
        if key not in made:
            first = root / f"draw{len(made)}"
            first.mkdir()
            made[key] = real(first, rounds, user, session, progress, draw)
        copy = folder / made[key].name
        shutil.copyfile(made[key], copy)
        return copy

    monkeypatch.setattr(emg, "_synthetic_grasp_session", once)


# Property tests run the same examples every time (deterministic CI); explore more locally with
# `pytest --hypothesis-profile=explore`.
from hypothesis import settings  # noqa: E402

settings.register_profile("default", derandomize=True)
settings.register_profile("explore", derandomize=False, max_examples=2000)
settings.load_profile("default")

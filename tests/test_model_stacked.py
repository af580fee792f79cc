"""An ensemble's members streaming as one batched network (`model.stacked`): the frames and
efforts equal the separate members' mean, for every layer variant the configuration allows,
and teleop takes the stacked path only where it applies."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.model import StreamingPredictor, load_checkpoint
from dexemg_cli.model.ensemble import EnsemblePredictor
from dexemg_cli.model.stacked import StackedStreamingPredictor, can_stack
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import emg_signal, small_config, write_checkpoint, write_session

CONFIGS = {
    "one layer": small_config(),
    "two layers, effort": small_config(lstm_layers=2, effort_head=True, effort_hidden=8),
    "linear heads, carried pose": small_config(mlp_hidden=0, effort_head=True, effort_hidden=0,
                                               stream_start="estimate"),
}


def _members(tmp_path, config, k=3):
    members = [load_checkpoint(write_checkpoint(tmp_path / f"m{i}.pt", seed=10 + i,
                                                config=config)) for i in range(k)]
    # each member its own normalisation and rest pose: the stack must keep them apart
    members[1] = dataclasses.replace(members[1], emg_mean=np.full(config.channels, 5.0),
                                     emg_std=np.full(config.channels, 25.0))
    with torch.no_grad():
        members[2].module.rest_pose_rad += 0.05  # type: ignore[union-attr]
    return members


@pytest.mark.parametrize("name", list(CONFIGS))
def test_stacked_frames_equal_the_separate_members_mean(tmp_path, name):
    members = _members(tmp_path, CONFIGS[name])
    separate = EnsemblePredictor([StreamingPredictor(m) for m in members])
    stacked = StackedStreamingPredictor(members)
    emg = emg_signal(3.0, seed=3).astype(np.float32)
    frames = 0
    rng = np.random.default_rng(0)
    start = 0
    while start < len(emg):  # uneven chunks: frames and features complete mid-chunk
        chunk = emg[start:start + int(rng.integers(1, 60))]
        start += len(chunk)
        expected, got = separate.push(chunk), stacked.push(chunk)
        assert got.shape == expected.shape
        np.testing.assert_allclose(got, expected, rtol=0, atol=2e-5)
        if separate.effort is None:
            assert stacked.effort is None
        else:
            assert stacked.effort is not None
            np.testing.assert_allclose(stacked.effort, separate.effort, rtol=0, atol=2e-6)
        frames += len(got)
    assert frames == len(emg) // members[0].config.samples_per_frame
    theta0 = np.linspace(-0.2, 0.4, len(members[0].joint_names))
    separate.reset(theta0)
    stacked.reset(theta0)
    np.testing.assert_allclose(stacked.push(emg[:400]), separate.push(emg[:400]), rtol=0,
                               atol=2e-5)


def test_only_one_configuration_stacks(tmp_path):
    a = load_checkpoint(write_checkpoint(tmp_path / "a.pt", seed=0))
    b = load_checkpoint(write_checkpoint(tmp_path / "b.pt", seed=1))
    wide = load_checkpoint(write_checkpoint(tmp_path / "w.pt", seed=2,
                                            config=small_config(lstm_hidden=48)))
    assert can_stack([a, b]) and not can_stack([a, wide]) and not can_stack([a])
    with pytest.raises(DexemgError, match="one model configuration"):
        StackedStreamingPredictor([a, wide])


def test_teleop_streams_an_ensemble_stacked_and_windows_it_separately(tmp_path):
    paths = [write_checkpoint(tmp_path / f"m{i}.pt", seed=i) for i in range(3)]
    session = write_session(tmp_path / "s.mcap", duration_s=2.0)
    opts = TeleopOptions(model=paths[0], emg=f"replay:{session}", ensemble=tuple(paths[1:]))
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    assert isinstance(loop.predictor, StackedStreamingPredictor)
    summary = loop.run(duration_s=1.0).as_dict()
    assert summary["ticks"] > 40 and summary["predictions_rejected"] == 0
    window = dataclasses.replace(opts, config=load_config(loop__mode="window"))
    loop = build_loop(window, clock=SimulatedClock(), output=NoneOutput())
    assert isinstance(loop.predictor, EnsemblePredictor)

"""EMG2Pose network, checkpoints and the three inference paths."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dexemg_cli.errors import DexemgError
from dexemg_cli.model import (
    PRESETS,
    Checkpoint,
    ModelConfig,
    StreamingPredictor,
    WindowPredictor,
    load_checkpoint,
    predict_session,
    save_checkpoint,
)
from dexemg_cli.model.checkpoint import build_module
from dexemg_cli.model.features import RidgeFeatureSpec

torch.set_num_threads(1)

TINY = ModelConfig.from_dict({
    "convs": [{"out_channels": 12, "kernel": 10, "stride": 5},
              {"out_channels": 12, "kernel": 4, "stride": 2}],
    "tds": [{"features": 16, "channels": 4, "conv_kernel": 4, "conv_stride": 2, "blocks": 2,
             "block_kernel": 3}],
    "window_samples": 200, "lstm_hidden": 24, "lstm_layers": 2, "mlp_hidden": 16,
})
NAMES = tuple(f"right_j{i}" for i in range(22))


def _ckpt(config: ModelConfig = TINY, seed: int = 0) -> Checkpoint:
    torch.manual_seed(seed)
    rest = np.linspace(0.0, 0.5, config.joints)
    module = build_module(config, rest)
    # Larger velocities than at initialisation, so differences between paths would show.
    with torch.no_grad():
        module.decoder.head[-1].weight.mul_(20.0)
    names = NAMES if config.joints == 22 else tuple(f"j{i}" for i in range(config.joints))
    return Checkpoint("emg2pose", config, names, np.full(config.channels, 1.0),
                      np.full(config.channels, 30.0), rest, module)


def _emg(n: int, channels: int = 8, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).normal(0, 30, (n, channels)).astype(np.float32)


def test_default_config_matches_the_published_model() -> None:
    cfg = ModelConfig()
    assert (cfg.channels, cfg.joints, cfg.window_samples) == (8, 22, 400)
    assert cfg.feature_dim == 32 and cfg.window_frames == 40
    assert cfg.window_samples // cfg.feature_stride == cfg.window_frames // 4
    e = PRESETS["emg2pose"]
    assert (e.channels, e.joints, e.emg_rate_hz) == (16, 20, 2000.0)
    assert e.receptive_field_samples == 1791  # the published 1790-sample left context + 1


def test_window_output_shape_and_causality() -> None:
    module = _ckpt().module
    x = torch.from_numpy(_emg(400).T.copy()).unsqueeze(0).repeat(2, 1, 1) / 30
    with torch.no_grad():
        y = module(x)
        assert y.shape == (2, 22, 40)
        x2 = x.clone()
        x2[..., 250:] = torch.randn(2, 8, 150)
        y2 = module(x2)
    # Frame j has seen samples < (j+1)·10: frames 0..24 cannot change, later ones do.
    assert torch.equal(y2[..., :25], y[..., :25])
    assert (y2[..., 25:] - y[..., 25:]).abs().max() > 1e-4


def test_stream_equals_window_for_any_chunking() -> None:
    ckpt = _ckpt()
    emg = _emg(1237)
    t_idx, ref = predict_session(ckpt, emg, 500.0, mode="stream")
    assert t_idx[0] == 9 and t_idx[-1] == 1229 and ref.shape == (123, 22)
    rng = np.random.default_rng(3)
    sp = StreamingPredictor(ckpt)
    out, i = [], 0
    while i < len(emg):
        k = int(rng.integers(1, 47))
        out.append(sp.push(emg[i: i + k]))
        i += k
    np.testing.assert_allclose(np.concatenate(out), ref, atol=1e-5)
    # A single window from rest is the same computation as a stream from reset: for the
    # first T* frames, and for any length when the recurrence is never restarted.
    module = ckpt.module
    x = torch.from_numpy(((emg[:400] - 1.0) / 30.0).T.copy()).unsqueeze(0)
    with torch.no_grad():
        win = module(x)[0].T.numpy()
    np.testing.assert_allclose(win[:20], ref[:20], atol=1e-5)
    assert np.abs(win[20:] - ref[20:40]).max() > 1e-4  # later frames come from newer windows
    carried = _ckpt(dataclasses.replace(TINY, stream_carry=True))
    np.testing.assert_allclose(predict_session(carried, emg[:400], 500.0, mode="stream")[1],
                               win, atol=1e-5)
    # Staggered recurrences from rest: streaming is window mode at constant work.
    assert TINY.stream_hop == 4
    for hop in (4, 10):
        cfg = dataclasses.replace(TINY, stream_hop_frames=hop)
        ck = _ckpt(cfg)
        np.testing.assert_allclose(predict_session(ck, emg, 500.0, mode="stream")[1],
                                   predict_session(ck, emg, 500.0, mode="window")[1], atol=1e-5)


def test_window_predictor_matches_window_mode() -> None:
    ckpt = _ckpt()
    emg = _emg(2000)
    _, ref = predict_session(ckpt, emg, 500.0, mode="window", hop_frames=4)
    wp = WindowPredictor(ckpt)
    out = [wp.push(emg[:200])] + [wp.push(emg[i: i + 40]) for i in range(200, 2000, 40)]
    np.testing.assert_allclose(np.concatenate(out), ref, atol=1e-5)
    # Windows start at rest: the first frame is one velocity step from the rest pose.
    assert np.abs(ref[0] - ckpt.rest_pose_rad).max() < 0.5


def test_reset_with_theta0_starts_there() -> None:
    ckpt = _ckpt()
    sp = StreamingPredictor(ckpt)
    sp.reset(np.full(22, 1.0))
    first = sp.push(_emg(10))
    assert first.shape == (1, 22) and np.abs(first - 1.0).max() < 0.5
    assert sp.push(_emg(5)).shape == (0, 22)
    assert sp.pose_rate_hz == 50.0


def test_checkpoint_round_trip(tmp_path) -> None:
    ckpt = _ckpt()
    path = save_checkpoint(ckpt, tmp_path / "m.pt")
    loaded = load_checkpoint(path)
    assert loaded.kind == "emg2pose" and loaded.joint_names == NAMES
    assert loaded.config == ckpt.config
    emg = _emg(900)
    np.testing.assert_allclose(predict_session(loaded, emg, 500.0)[1],
                               predict_session(ckpt, emg, 500.0)[1], atol=1e-6)
    with pytest.raises(DexemgError, match="already exists"):
        save_checkpoint(ckpt, path)


def test_bad_checkpoints_give_clear_errors(tmp_path) -> None:
    with pytest.raises(DexemgError, match="does not exist"):
        load_checkpoint(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint at all")
    with pytest.raises(DexemgError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    path = save_checkpoint(_ckpt(), tmp_path / "m.pt")
    data = path.read_bytes()
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DexemgError, match="checkpoint"):
        load_checkpoint(cut)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(DexemgError, match="not a dexemg checkpoint"):
        load_checkpoint(other)


def test_input_mismatch_errors() -> None:
    ckpt = _ckpt()
    with pytest.raises(DexemgError, match="expects 8 EMG channels but the data has 16"):
        predict_session(ckpt, _emg(400, channels=16), 500.0)
    with pytest.raises(DexemgError, match="500 Hz"):
        predict_session(ckpt, _emg(400), 2000.0)
    with pytest.raises(DexemgError, match="channels"):
        StreamingPredictor(ckpt).push(_emg(10, channels=4))
    bad = _emg(400)
    bad[3, 2] = np.nan
    with pytest.raises(DexemgError, match="NaN"):
        predict_session(ckpt, bad, 500.0)


def test_config_validation() -> None:
    with pytest.raises(DexemgError, match="whole number"):
        ModelConfig(emg_rate_hz=500.0, pose_rate_hz=33.0)
    with pytest.raises(DexemgError, match="multiple of the feature stride"):
        ModelConfig(window_samples=410)
    with pytest.raises(DexemgError, match="model config: unknown key hidden; valid keys"):
        ModelConfig.from_dict({"hidden": 3})
    with pytest.raises(DexemgError, match='preset = .nope.: expected one of "default", "emg2pose"'):
        ModelConfig.from_dict({"preset": "nope"})
    assert ModelConfig.from_dict({"preset": "emg2pose"}) == PRESETS["emg2pose"]


def _ridge_ckpt() -> Checkpoint:
    spec = RidgeFeatureSpec(window_samples=50, lags=2, lag_samples=25)
    d = spec.dim(8)
    rng = np.random.default_rng(0)
    baseline = {"weights": rng.normal(size=(d, 22)), "bias": np.zeros(22),
                "feature_mean": np.zeros(d), "feature_std": np.ones(d),
                "spec": {"window_samples": 50, "lags": 2, "lag_samples": 25}}
    return Checkpoint("ridge", TINY, NAMES, np.zeros(8), np.full(8, 30.0), np.zeros(22), None,
                      baseline)


@pytest.mark.parametrize("kind", ["ridge", "mean"])
def test_baseline_checkpoints_predict_through_the_same_api(tmp_path, kind) -> None:
    if kind == "ridge":
        ckpt = _ridge_ckpt()
    else:
        ckpt = Checkpoint("mean", TINY, NAMES, np.zeros(8), np.ones(8), np.zeros(22), None,
                          {"mean_pose_rad": np.full(22, 0.3)})
    ckpt = load_checkpoint(save_checkpoint(ckpt, tmp_path / f"{kind}.pt"))
    emg = _emg(1000)
    t_idx, ref = predict_session(ckpt, emg, 500.0)
    assert ref.shape == (100, 22) and t_idx.shape == (100,)
    for predictor in (StreamingPredictor(ckpt), WindowPredictor(ckpt)):
        out = [predictor.push(emg[i: i + 33]) for i in range(0, 1000, 33)]
        np.testing.assert_allclose(np.concatenate(out), ref, atol=1e-9)
    if kind == "mean":
        assert np.all(ref == 0.3)
    else:
        assert ref.std(axis=0).min() > 0  # depends on the EMG


def test_hand_written_backward_matches_autograd() -> None:
    """The decoder's manual back-propagation equals autograd through nn.LSTM step by step."""
    torch.manual_seed(0)
    cfg = ModelConfig.from_dict({**TINY.to_dict(), "velocity_scale": 0.3})
    net = build_module(cfg, np.zeros(22)).double().train()
    frames = torch.randn(3, 12, net.decoder.in_frame, dtype=torch.float64)
    theta0 = torch.randn(3, 22, dtype=torch.float64, requires_grad=True)
    weights = torch.randn(3, 12, 22, dtype=torch.float64)

    def plain() -> torch.Tensor:
        dec, theta, state, out = net.decoder, theta0, None, []
        for t in range(frames.shape[1]):
            h, state = dec.lstm(torch.cat([frames[:, t], theta], 1).unsqueeze(1), state)
            theta = theta + dec.velocity_scale * dec.head(h[:, 0])
            out.append(theta)
        return torch.stack(out, 1)

    def grads(fn):
        net.zero_grad()
        theta0.grad = None
        y = fn()
        (y * weights).sum().backward()
        return y.detach(), {k: p.grad.clone() for k, p in net.decoder.named_parameters()}, \
            theta0.grad.clone()

    y1, g1, t1 = grads(lambda: net.decoder(frames, net.decoder.init_state(theta0))[0])
    y2, g2, t2 = grads(plain)
    torch.testing.assert_close(y1, y2)
    torch.testing.assert_close(t1, t2)
    for k in g2:
        torch.testing.assert_close(g1[k], g2[k], rtol=1e-7, atol=1e-9)


def test_ridge_high_pass_streams_as_it_filters_a_whole_session(tmp_path) -> None:
    """A ridge with the causal high-pass: window mode (the whole session at once) equals the
    streaming predictor fed in odd chunks, the filter is stored in the checkpoint, and it
    changes the prediction (a drift below 20 Hz no longer moves the pose); an older ridge
    without one still decodes, unfiltered."""
    from dexemg_cli.model.features import highpass_config

    old = _ridge_ckpt()
    ckpt = Checkpoint("ridge", TINY, NAMES, old.emg_mean, old.emg_std, old.rest_pose_rad, None,
                      {**old.baseline, "highpass": highpass_config(20.0, 500.0)})
    ckpt = load_checkpoint(save_checkpoint(ckpt, tmp_path / "ridge_hp.pt"))
    assert ckpt.baseline["highpass"]["cutoff_hz"] == 20.0
    emg = _emg(1500)
    _, ref = predict_session(ckpt, emg, 500.0, mode="window")
    for predictor in (StreamingPredictor(ckpt), WindowPredictor(ckpt)):
        out = [predictor.push(emg[i: i + 37]) for i in range(0, 1500, 37)]
        np.testing.assert_allclose(np.concatenate(out), ref, atol=1e-6)
    t_s = np.arange(1500)[:, None] / 500.0
    drift = (200.0 * np.sin(2 * np.pi * 0.5 * t_s)).astype(np.float32)  # electrode drift
    _, drifted = predict_session(ckpt, emg + drift, 500.0)
    _, unfiltered = predict_session(load_checkpoint(save_checkpoint(old, tmp_path / "o.pt")),
                                    emg + drift, 500.0)
    _, unfiltered_clean = predict_session(old, emg, 500.0)
    late = slice(20, None)  # after the filter's start-up
    moved_hp = np.abs(drifted[late] - ref[late]).mean()
    moved_raw = np.abs(unfiltered[late] - unfiltered_clean[late]).mean()
    assert moved_hp < 0.2 * moved_raw


# ------------------------------------------------------------------------------ grip effort
EFFORT = dataclasses.replace(TINY, effort_head=True, effort_hidden=8)


def _collect(predictor, emg: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    poses, effort, i = [], [], 0
    for k in sizes:
        poses.append(predictor.push(emg[i: i + k]))
        assert predictor.effort is not None and predictor.effort.shape == (len(poses[-1]),)
        effort.append(predictor.effort)
        i += k
    return np.concatenate(poses), np.concatenate(effort)


def test_effort_streams_exactly_like_window_mode() -> None:
    from dexemg_cli.model import predict_session_effort

    assert EFFORT.effort_lag_count == 2  # as many envelope lags as TINY's context holds
    assert ModelConfig(effort_head=True).effort_lag_count == 4
    for cfg in (EFFORT, dataclasses.replace(EFFORT, stream_hop_frames=10, effort_hidden=0)):
        ckpt = _ckpt(cfg)
        assert ckpt.has_effort
        emg = _emg(1237)
        _, poses_w, eff_w = predict_session_effort(ckpt, emg, 500.0, mode="window")
        _, poses_s, eff_s = predict_session_effort(ckpt, emg, 500.0, mode="stream")
        assert eff_w.shape == (123,) and eff_w.dtype == np.float64
        assert eff_w.min() >= 0.0 and eff_w.max() <= 1.0 and eff_w.std() > 1e-4
        np.testing.assert_allclose(eff_s, eff_w, atol=1e-6)
        np.testing.assert_allclose(poses_s, poses_w, atol=1e-5)
        # the poses are exactly those of predict_session
        np.testing.assert_array_equal(predict_session(ckpt, emg, 500.0)[1], poses_w)
        sizes = np.random.default_rng(3).integers(1, 47, 200)
        sizes = sizes[np.cumsum(sizes) <= len(emg)]
        p_live, e_live = _collect(StreamingPredictor(ckpt), emg, sizes)
        n = len(p_live)
        np.testing.assert_allclose(e_live, eff_s[:n], atol=1e-6)
        wp_sizes = np.array([200] + [40] * 25)
        _, e_win = _collect(WindowPredictor(ckpt), emg, wp_sizes)
        np.testing.assert_allclose(e_win, eff_w[:len(e_win)], atol=1e-6)


def test_effort_checkpoint_round_trip_and_no_effort_is_none(tmp_path) -> None:
    ckpt = load_checkpoint(save_checkpoint(_ckpt(EFFORT), tmp_path / "e.pt"))
    assert ckpt.has_effort and ckpt.describe()["has_effort"]
    plain = load_checkpoint(save_checkpoint(_ckpt(), tmp_path / "p.pt"))
    assert not plain.has_effort
    for predictor in (StreamingPredictor(plain), WindowPredictor(plain)):
        assert predictor.push(_emg(300)).shape[0] == 30 and predictor.effort is None


def _without_effort(ckpt, tmp_path):
    """`ckpt` (a ridge) saved as files older than the effort output were: no effort columns."""
    import dataclasses

    baseline = {k: v for k, v in ckpt.baseline.items() if not k.startswith("effort_")}
    path = tmp_path / "no-effort.pt"
    save_checkpoint(dataclasses.replace(ckpt, baseline=baseline), path)
    return path


def test_checkpoints_without_an_effort_output_load_and_predict_without_effort(tmp_path) -> None:
    """The shipped models decode effort; a checkpoint without it (as every file written
    before the effort output) still loads and predicts poses, with `effort` None."""
    from pathlib import Path

    from dexemg_cli.model import load_models, predict_session_effort

    paths = sorted((Path(__file__).parents[1] / "sample_data").glob("*.pt"))
    assert paths and all(m.has_effort for p in paths for m in load_models(p))
    ridge = load_checkpoint(next(p for p in paths if p.name.startswith("ridge")))
    for path in (_without_effort(ridge, tmp_path), tmp_path / "plain.pt"):
        if not path.exists():
            save_checkpoint(_ckpt(), path)  # an EMG2Pose without the effort head
        ckpt = load_checkpoint(path)
        assert not ckpt.has_effort
        emg = _emg(600, ckpt.config.channels)
        _, poses, effort = predict_session_effort(ckpt, emg, ckpt.config.emg_rate_hz)
        assert effort is None and poses.shape[0] == 600 // ckpt.config.samples_per_frame
        sp = StreamingPredictor(ckpt)
        sp.push(emg)
        assert sp.effort is None


@pytest.mark.parametrize("kind", ["ridge", "mean"])
def test_baseline_effort_outputs(tmp_path, kind) -> None:
    from dexemg_cli.model import predict_session_effort

    if kind == "ridge":
        base = _ridge_ckpt()
        d = base.baseline["weights"].shape[0]
        baseline = {**base.baseline, "effort_weights": np.linspace(-0.05, 0.05, d),
                    "effort_bias": 0.4}
        ckpt = dataclasses.replace(base, baseline=baseline)
    else:
        ckpt = Checkpoint("mean", TINY, NAMES, np.zeros(8), np.ones(8), np.zeros(22), None,
                          {"mean_pose_rad": np.full(22, 0.3), "mean_effort": 0.25})
    ckpt = load_checkpoint(save_checkpoint(ckpt, tmp_path / f"{kind}.pt"))
    assert ckpt.has_effort
    emg = _emg(1000)
    _, _, ref = predict_session_effort(ckpt, emg, 500.0)
    assert ref.shape == (100,) and ref.min() >= 0.0 and ref.max() <= 1.0
    for predictor in (StreamingPredictor(ckpt), WindowPredictor(ckpt)):
        _, eff = _collect(predictor, emg, np.full(30, 33))
        np.testing.assert_allclose(eff, ref[:len(eff)], atol=1e-9)
    if kind == "mean":
        assert np.all(ref == 0.25)
    else:
        assert ref.std() > 0


def test_effort_window_must_fit_the_context() -> None:
    with pytest.raises(DexemgError, match="effort_window_samples 5 must be at least"):
        dataclasses.replace(EFFORT, effort_window_samples=5)
    with pytest.raises(DexemgError, match="at most"):
        dataclasses.replace(EFFORT, effort_window_samples=100_000)
    assert dataclasses.replace(TINY, effort_window_samples=5).effort_window_samples == 5

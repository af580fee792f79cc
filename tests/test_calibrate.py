"""New-donning (EMG only) and new-user (labelled) adaptation of a checkpoint."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.model import load_checkpoint, predict_session
from dexemg_cli.model.checkpoint import Checkpoint, build_module
from dexemg_cli.train.calibrate import (
    adapt_donning,
    channel_stats_uV,
    estimate_rotation,
    fractional_roll,
    rotate_input_channels,
)
from dexemg_cli.train.config import config_from_dict
from dexemg_cli.train.loop import fit_model_config, load_dataset, train
from tests._emg_sessions import JOINTS, TINY_MODEL, make_session

torch.set_num_threads(1)
runner = CliRunner()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("cal")
    for seed in range(2):
        make_session(root / f"s{seed}.mcap", seed, duration_s=24.0)
    return root


def _tiny_checkpoint(sessions, tmp_path) -> tuple[Checkpoint, np.ndarray]:
    """A random tiny EMG2Pose normalised on session s0, and s0's EMG."""
    cfg = config_from_dict({"model": TINY_MODEL})
    ds = load_dataset([sessions / "s0.mcap"], cfg, None)
    mcfg = fit_model_config(cfg, ds)
    emg = np.asarray(ds.sessions[0].emg_uV)
    mean, std = channel_stats_uV(emg)
    torch.manual_seed(0)
    rest = np.zeros(len(JOINTS))
    ckpt = Checkpoint("emg2pose", mcfg, JOINTS, mean, std, rest, build_module(mcfg, rest))
    return ckpt, emg


def test_rotation_of_an_amplitude_profile_is_recovered() -> None:
    profile = np.array([5.0, 20.0, 9.0, 3.0, 40.0, 12.0, 7.0, 2.5])
    for shift in (0.0, 2.0, -3.0, 1.5):
        rotated = fractional_roll(profile, shift) * 1.7  # and a global contact gain
        est, corr = estimate_rotation(profile, rotated)
        assert est == pytest.approx(shift, abs=0.15) and corr > 0.95


def test_rotating_the_first_layer_undoes_a_rotated_armband() -> None:
    from dexemg_cli.model.network import EMG2Pose

    torch.manual_seed(1)
    net = EMG2Pose(config_from_dict({"model": TINY_MODEL}).model).eval()
    x = torch.randn(2, 8, 400)
    with torch.no_grad():
        before = net(x)
        rotate_input_channels(net, 3.0)
        after = net(torch.roll(x, 3, dims=1))  # channel c now reads what c − 3 read
    torch.testing.assert_close(after, before, rtol=1e-5, atol=1e-5)


def test_adapt_donning_recovers_rotation_and_gain(sessions, tmp_path) -> None:
    ckpt, emg = _tiny_checkpoint(sessions, tmp_path)
    gain = np.array([1.3, 0.8, 1.1, 0.9, 1.2, 1.0, 0.7, 1.25], np.float32)
    donned = np.roll(emg, 2, axis=1) * gain  # rotated by two electrodes, new skin contact
    adapted, fit = adapt_donning(ckpt, donned)
    assert fit.rotation_channels == pytest.approx(2.0, abs=0.15)
    _, reference = predict_session(ckpt, emg, 500.0)
    _, naive = predict_session(ckpt, donned, 500.0)
    _, recovered = predict_session(adapted, donned, 500.0)
    err_naive = np.abs(naive - reference).mean()
    err_adapted = np.abs(recovered - reference).mean()
    assert err_adapted < 0.05 * err_naive
    only_norm, fit0 = adapt_donning(ckpt, donned, rotation=False)
    assert fit0.rotation_channels == 0.0 and only_norm.module is ckpt.module
    assert adapted.info.donning.rotation_channels == fit.rotation_channels


def test_labelled_calibration_starts_from_the_checkpoint(sessions, tmp_path) -> None:
    cfg = config_from_dict({"model": TINY_MODEL, "optim": {
        "batch_size": 8, "windows_per_epoch": 16, "epochs": 1, "patience": 0}})
    base = train([sessions / "s0.mcap"], tmp_path / "base", cfg, device="cpu")
    init = load_checkpoint(base.best_path)
    tuned = train([sessions / "s1.mcap"], tmp_path / "tuned", cfg.with_overrides(lr=1e-9),
                  device="cpu", init=init, limit_s=10.0)
    ck = load_checkpoint(tuned.best_path)
    assert ck.info.init.sessions == init.info.sessions and ck.info.limit_s == 10.0
    split = ck.info.split
    frames = sum(r.stop_frame - r.start_frame for r in split.train + split.val)
    assert frames == 500  # 10 s at 50 Hz, of which the last 20 % validates
    # lr ≈ 0: the weights are the checkpoint's, not a fresh initialisation
    for k, v in init.module.state_dict().items():
        torch.testing.assert_close(ck.module.state_dict()[k], v, rtol=1e-5, atol=1e-6)
    assert not np.allclose(ck.emg_std, init.emg_std)  # normalisation re-fitted on s1


def test_cli_calibrate(sessions, tmp_path) -> None:
    cfg = config_from_dict({"model": TINY_MODEL, "optim": {
        "batch_size": 8, "windows_per_epoch": 16, "epochs": 1}})
    base = train([sessions / "s0.mcap"], tmp_path / "base", cfg, device="cpu")
    ridge = train([sessions / "s0.mcap"], tmp_path / "ridge", cfg, "ridge")
    r = runner.invoke(app, ["calibrate", "-m", str(base.best_path), str(sessions / "s1.mcap"),
                            "--emg-only", "-o", str(tmp_path / "don")])
    assert r.exit_code == 0, r.output
    assert "armband rotation" in r.output and (tmp_path / "don" / "best.pt").is_file()
    r = runner.invoke(app, ["calibrate", "-m", str(base.best_path), str(sessions / "s1.mcap"),
                            "--emg-only", "-o", str(tmp_path / "don")])
    assert r.exit_code == 2 and "--force" in r.output
    r = runner.invoke(app, ["calibrate", "-m", str(base.best_path), str(sessions / "s1.mcap"),
                            "--limit", "15s", "--epochs", "1", "-o", str(tmp_path / "user"),
                            "--device", "cpu"])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(tmp_path / "user" / "best.pt").info.limit_s == 15.0
    r = runner.invoke(app, ["calibrate", "-m", str(ridge.best_path), str(sessions / "s1.mcap"),
                            "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "ridge checkpoint" in r.output
    r = runner.invoke(app, ["calibrate", str(sessions / "s1.mcap"), "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--model" in r.output

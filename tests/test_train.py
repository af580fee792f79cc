"""Datasets from sessions, augmentations, the training loop, baselines and `dexemg train`."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.model import load_checkpoint, predict_session
from dexemg_cli.model.network import EMG2Pose
from dexemg_cli.train.baselines import fit_normalisation, fit_rest_pose
from dexemg_cli.train.config import (
    AugmentConfig,
    config_from_dict,
    dump_train_config,
    load_train_config,
)
from dexemg_cli.train.data import build_dataset, discover
from dexemg_cli.train.loop import evaluate_ranges, fit_model_config, load_dataset, train
from dexemg_cli.train.windows import WindowSampler, augment, masked_l1
from tests._emg_sessions import JOINTS, TINY_MODEL, make_session

torch.set_num_threads(1)
runner = CliRunner()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("sessions")
    for seed in range(3):
        make_session(root / f"s{seed}.mcap", seed, duration_s=24.0, held_every=7)
    return root


def _cfg(**optim):
    return config_from_dict({"model": TINY_MODEL, "optim": {"batch_size": 8, "lr": 3e-3,
                                                           "windows_per_epoch": 32, **optim}})


def test_dataset_splits_cache_and_masks(sessions, tmp_path) -> None:
    cfg = _cfg()
    ds = load_dataset([sessions], cfg, tmp_path / "cache")
    assert len(ds.sessions) == 3 and ds.joint_names == JOINTS and ds.channels == 8
    # three sessions are too few to hold one out (a third of the data): every session gives
    # its last 20 % to validation instead
    assert ds.split_mode == "time" and len(ds.train) == len(ds.val) == 3
    assert all(t.stop == v.start == 960 and t.index == v.index
               for t, v in zip(ds.train, ds.val, strict=True))
    by_session = load_dataset([sessions], config_from_dict(
        {"model": TINY_MODEL, "data": {"val_mode": "session"}}), None)
    assert by_session.split_mode == "session"
    assert len(by_session.train) == 2 and len(by_session.val) == 1
    s = ds.sessions[0]
    assert s.frames == 1200 and 0.6 < s.mask.mean() < 0.9  # every 7th label held
    again = load_dataset([sessions], cfg, tmp_path / "cache")
    assert isinstance(again.sessions[0].emg_uV, np.memmap)  # served from the cache
    np.testing.assert_array_equal(again.sessions[0].labels_rad, s.labels_rad)
    manifest = tmp_path / "manifest.json"
    manifest.write_text(json.dumps({"sessions": [
        {"path": str(sessions / "s0.mcap"), "split": "train"},
        {"path": str(sessions / "s1.mcap"), "split": "val"},
        {"path": str(sessions / "s2.mcap"), "split": "test"}]}))
    ds = load_dataset([manifest], cfg, None)
    assert [ds.sessions[r.index].session_id for r in ds.train] == ["s0"]
    assert [ds.sessions[r.index].session_id for r in ds.test] == ["s2"]
    manifest.write_text(json.dumps({"sessions": [
        {"path": "s0.mcap", "split": "train"}, {"path": "s1.mcap", "split": "train"},
        {"path": "s2.mcap", "split": "heldout_user"}]}))
    (sessions / "manifest.json").write_text(manifest.read_text())
    ds = load_dataset([sessions / "manifest.json"], cfg, None)
    assert len(ds.train) == len(ds.val) == 2 and len(ds.test) == 1  # val: slices of the pool
    assert ds.sessions[ds.test[0].index].session_id == "s2"
    (sessions / "manifest.json").unlink()
    one = load_dataset([sessions / "s0.mcap"], cfg, None)
    assert one.train[0].stop == one.val[0].start == 960  # time split of a single session


def test_augment_rotation_is_a_channel_roll() -> None:
    x = torch.arange(8.0).view(1, 8, 1).repeat(64, 1, 3)
    gen = torch.Generator().manual_seed(0)
    y = augment(x, AugmentConfig(rotation_channels=2.0, amplitude_log_std=0, noise_std=0), gen)
    assert y.shape == x.shape
    # A roll (integer or fractional) keeps each window's channel sum and moves channel 3's
    # value by at most 2 electrodes.
    torch.testing.assert_close(y.sum(1), x.sum(1))
    gen = torch.Generator().manual_seed(0)
    y1 = augment(x, AugmentConfig(rotation_channels=1e-9, amplitude_log_std=0, noise_std=0), gen)
    torch.testing.assert_close(y1, x, atol=1e-6, rtol=0)
    z = augment(x, AugmentConfig(rotation_channels=0, amplitude_log_std=0.2, noise_std=0.1),
                torch.Generator().manual_seed(1))
    assert not torch.equal(z, x)


def test_tiny_model_overfits_one_batch(sessions) -> None:
    cfg = _cfg()
    ds = load_dataset([sessions], cfg, None)
    m = fit_model_config(cfg, ds)
    mean, std = fit_normalisation(ds, ds.train, m.samples_per_frame)
    rest = fit_rest_pose(ds, ds.train)
    batch = WindowSampler(ds, ds.train, m, mean, std, rest).batch(
        [(0, 100), (0, 400), (1, 250), (1, 700)])
    torch.manual_seed(0)
    net = EMG2Pose(m)
    net.rest_pose_rad.copy_(torch.as_tensor(rest))
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    losses = []
    for _ in range(120):
        loss = masked_l1(net(batch.emg, None, m.context_samples).transpose(1, 2),
                         batch.labels, batch.mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.4 * losses[0]


def test_train_writes_a_run_and_resume_continues_the_curve(sessions, tmp_path) -> None:
    cfg = _cfg(epochs=3, patience=0)
    full = train([sessions], tmp_path / "full", cfg, device="cpu")
    assert [h["epoch"] for h in full.history] == [1, 2, 3]
    for name in ("best.pt", "last.pt", "train_state.pt", "metrics.jsonl", "loss_curve.png",
                 "config.toml"):
        assert (tmp_path / "full" / name).is_file()
    lines = (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[-1])["val_mae_rad"] > 0
    ckpt = load_checkpoint(full.best_path)
    assert ckpt.kind == "emg2pose" and ckpt.joint_names == JOINTS
    assert ckpt.info.package_version and ckpt.info.sessions.val
    assert load_train_config(tmp_path / "full" / "config.toml").model.joints == 22

    part = train([sessions], tmp_path / "part", cfg, device="cpu", epochs=1)
    assert len(part.history) == 1
    resumed = train([sessions], tmp_path / "part", cfg, device="cpu", resume=True, epochs=3)
    a = [h["train_loss_rad"] for h in full.history]
    b = [h["train_loss_rad"] for h in resumed.history]
    np.testing.assert_allclose(a, b, rtol=1e-5)
    for k, v in full.final_state.items():
        torch.testing.assert_close(resumed.final_state[k], v, rtol=1e-5, atol=1e-6)
    with pytest.raises(DexemgError, match="already holds a training run"):
        train([sessions], tmp_path / "full", cfg, device="cpu")


def test_time_budget_stops_early(sessions, tmp_path) -> None:
    result = train([sessions], tmp_path / "t", _cfg(epochs=50), device="cpu", time_budget_s=0.01)
    assert result.stop_reason == "time budget" and len(result.history) == 1


def test_ridge_beats_mean_on_held_out_session(sessions, tmp_path) -> None:
    cfg = _cfg()
    ridge = train([sessions], tmp_path / "ridge", cfg, kind="ridge")
    mean = train([sessions], tmp_path / "mean", cfg, kind="mean")
    assert ridge.best_val_mae_rad < 0.85 * mean.best_val_mae_rad
    ckpt = load_checkpoint(ridge.best_path)
    ds = load_dataset([sessions], cfg, None)
    assert evaluate_ranges(ckpt, ds, ds.val) == pytest.approx(ridge.best_val_mae_rad)
    emg = np.asarray(ds.sessions[0].emg_uV)
    t_idx, pred = predict_session(ckpt, emg, 500.0, mode="stream")
    assert pred.shape == (1200, 22)


def _brute_force_cv(xs, y, folds, alpha):
    err = 0.0
    for f in np.unique(folds):
        fit, held = folds != f, folds == f
        fx, fy = xs[fit].mean(0), y[fit].mean(0)
        w = np.linalg.solve((xs[fit] - fx).T @ (xs[fit] - fx) + alpha * np.eye(xs.shape[1]),
                            (xs[fit] - fx).T @ (y[fit] - fy))
        err += np.abs((xs[held] - fx) @ w + fy - y[held]).sum()
    return err / y.size


def test_ridge_alpha_selection_is_cross_validation() -> None:
    from dexemg_cli.train.baselines import RIDGE_ALPHAS, cv_folds, select_alpha

    rng = np.random.default_rng(3)
    groups = np.repeat([0, 2, 5], [40, 70, 50])
    how, folds = cv_folds(groups)
    assert how == "leave one session out" and folds.tolist() == [0] * 40 + [1] * 70 + [2] * 50
    how, one = cv_folds(np.zeros(103, int))
    assert how == "5 time blocks" and np.all(np.diff(one) >= 0) and np.bincount(one).min() >= 20
    x = rng.normal(size=(160, 6))
    y = x @ rng.normal(size=(6, 3)) + rng.normal(size=(160, 3))
    alpha, mae = select_alpha(x, y, folds)
    assert len(mae) == len(RIDGE_ALPHAS) and alpha == RIDGE_ALPHAS[int(np.argmin(mae))]
    for a, m in zip(RIDGE_ALPHAS[:6], mae[:6], strict=False):
        assert m == pytest.approx(_brute_force_cv(x, y, folds, a), rel=1e-9)
    # features that encode the pose in one session and only that one's offset in the others
    # (a donning that moved): the penalty that transfers is the large one
    shift = np.where(folds[:, None] == 0, 0.0, 3.0) * rng.normal(size=(1, 6))
    noisy = x + shift + rng.normal(size=x.shape) * 2.0
    alpha_noisy, _ = select_alpha(noisy, y, folds)
    assert alpha_noisy > alpha
    # too few rows to hold any out: no measurement, the smallest penalty
    tiny, tiny_mae = select_alpha(x[:2], y[:2], cv_folds(np.zeros(2, int))[1])
    assert tiny == RIDGE_ALPHAS[0] and all(np.isnan(tiny_mae))


def test_ridge_penalty_auto_or_fixed(sessions, tmp_path) -> None:
    auto = load_checkpoint(train([sessions], tmp_path / "auto", _cfg(), kind="ridge").best_path)
    sel = auto.baseline["alpha_selection"]
    assert sel["folds"] == "leave one session out" and len(sel["cv_mae_rad"]) == 15
    assert auto.baseline["alpha"] == sel["alphas"][int(np.argmin(sel["cv_mae_rad"]))]
    fixed_cfg = config_from_dict({"model": TINY_MODEL, "ridge": {"alpha": 7.5}})
    fixed = load_checkpoint(train([sessions], tmp_path / "fixed", fixed_cfg,
                                  kind="ridge").best_path)
    assert fixed.baseline["alpha"] == 7.5 and "alpha_selection" not in fixed.baseline
    path = tmp_path / "train.toml"
    path.write_text('[ridge]\nalpha = "high"\n')
    with pytest.raises(DexemgError, match='ridge.alpha = "high": expected a number in '
                                          r'\[0, 1e12\] or one of "auto"'):
        load_train_config(path)


def test_cli_ridge_reports_its_penalty(sessions, tmp_path) -> None:
    res = runner.invoke(app, ["train", str(sessions), "--model", "ridge", "--out",
                              str(tmp_path / "ridge")])
    assert res.exit_code == 0, res.output
    alpha = load_checkpoint(tmp_path / "ridge" / "best.pt").baseline["alpha"]
    assert f"penalty {alpha:g} (cross-validated: leave one session out)" in " ".join(
        res.output.split())


def test_config_toml_round_trip_and_errors(tmp_path) -> None:
    cfg = _cfg()
    path = tmp_path / "train.toml"
    path.write_text(dump_train_config(cfg))
    assert load_train_config(path) == cfg
    path.write_text("[optim]\nepochz = 3\n")
    with pytest.raises(DexemgError, match="train.toml: unknown key optim.epochz; valid keys"):
        load_train_config(path)
    path.write_text("[optim\n")
    with pytest.raises(DexemgError, match="not valid TOML"):
        load_train_config(path)
    path.write_text('[model]\npreset = "emg2pose"\n[optim]\nlr = -1.0\n')
    with pytest.raises(DexemgError, match=r"toml: optim.lr = -1.0: expected a number in \(0, 10\]"):
        load_train_config(path)


def test_cli_train_and_describe(sessions, tmp_path) -> None:
    cfg = tmp_path / "train.toml"
    cfg.write_text(dump_train_config(_cfg(epochs=1)))
    res = runner.invoke(app, ["train", str(sessions), "--out", str(tmp_path / "run"),
                              "--config", str(cfg), "--device", "cpu"])
    assert res.exit_code == 0, res.output
    assert "done" in res.output and (tmp_path / "run" / "best.pt").is_file()
    res = runner.invoke(app, ["train", "--describe"])
    assert res.exit_code == 0 and "receptive_field_samples" in res.output
    assert "315" in res.output  # parameter count of the default model, thousands


def test_cli_bad_inputs(sessions, tmp_path) -> None:
    unlabelled = tmp_path / "u"
    unlabelled.mkdir()
    make_session(unlabelled / "a.mcap", 5, duration_s=2.0, with_labels=False)
    res = runner.invoke(app, ["train", str(unlabelled), "--out", str(tmp_path / "r1")])
    assert res.exit_code == 2 and "no" in res.output and "joint_targets" in res.output
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    make_session(mixed / "a.mcap", 6, duration_s=2.0)
    make_session(mixed / "b.mcap", 7, duration_s=2.0, channels=4)
    res = runner.invoke(app, ["train", str(mixed), "--out", str(tmp_path / "r2")])
    assert res.exit_code == 2 and "channel count differs" in res.output
    res = runner.invoke(app, ["train", str(sessions), "--out", str(tmp_path / "r3"),
                              "--model", "svm"])
    assert res.exit_code == 2 and "unknown --model" in res.output
    res = runner.invoke(app, ["train", str(tmp_path / "nothing"), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "no such file" in res.output
    res = runner.invoke(app, ["train", str(sessions), "--out", str(tmp_path / "r4"),
                              "--time-budget", "soon"])
    assert res.exit_code == 2 and "duration" in res.output
    res = runner.invoke(app, ["train", str(sessions), "--out", str(tmp_path / "r5"), "--resume"])
    assert res.exit_code == 2 and "train_state.pt" in res.output


def test_manifest_prefers_retargeted_copies(tmp_path) -> None:
    for seed in range(2):
        make_session(tmp_path / f"s{seed}.mcap", seed, duration_s=3.0, with_labels=False)
        make_session(tmp_path / f"s{seed}.retargeted.mcap", seed, duration_s=3.0)
    (tmp_path / "manifest.json").write_text(json.dumps({"sessions": [
        {"path": "s0.mcap", "split": "train"}, {"path": "s1.mcap", "split": "val"}]}))
    ds = load_dataset([tmp_path], _cfg(), None)
    assert [s.path.name for s in ds.sessions] == ["s0.retargeted.mcap", "s1.retargeted.mcap"]


def test_discover_rejects_other_files(tmp_path) -> None:
    f = tmp_path / "x.txt"
    f.write_text("hi")
    with pytest.raises(DexemgError, match="expected a .mcap"):
        discover([f])
    with pytest.raises(DexemgError, match="no .mcap session files"):
        discover([tmp_path])
    with pytest.raises(DexemgError, match="different joint set"):
        make_session(tmp_path / "a.mcap", 1, duration_s=2.0)
        make_session(tmp_path / "b.mcap", 2, duration_s=2.0,
                     joint_names=tuple(f"left_j{i:02d}" for i in range(22)))
        build_dataset(discover([tmp_path]), lambda r: 10, _cfg().data, None)


def test_training_and_evaluation_score_the_same_frames(sessions, tmp_path) -> None:
    from dexemg_cli.evaluate import runner as eval_runner

    cfg = _cfg()
    result = train([sessions / "s0.mcap"], tmp_path / "ridge", cfg, "ridge")
    ds = load_dataset([sessions / "s0.mcap"], cfg, None)
    run = eval_runner.run_model(result.best_path, [eval_runner.load_session_data(
        sessions / "s0.mcap", JOINTS)])
    f = run.frames[0]
    n = f.valid.shape[0]
    np.testing.assert_array_equal(f.valid, ds.sessions[0].mask[:n])
    np.testing.assert_allclose(f.label_rad[f.valid], ds.sessions[0].labels_rad[:n][f.valid],
                               atol=1e-6)


def test_val_mode_auto_holds_out_sessions_only_when_there_are_enough() -> None:
    from dexemg_cli.train.config import DataConfig
    from dexemg_cli.train.data import val_mode_for

    auto = DataConfig()
    assert [val_mode_for(n, auto) for n in (1, 3, 4, 5, 12)] == ["time"] * 3 + ["session"] * 2
    assert val_mode_for(3, DataConfig(val_fraction=0.34)) == "session"
    assert val_mode_for(1, DataConfig(val_mode="session")) == "time"
    with pytest.raises(DexemgError, match="val_mode"):
        config_from_dict({"data": {"val_mode": "random"}})


def test_split_is_recorded_and_baselines_train_on_the_same_frames(sessions, tmp_path) -> None:
    cfg = _cfg(epochs=1)
    net = train([sessions], tmp_path / "net", cfg, "emg2pose", device="cpu")
    ridge = train([sessions], tmp_path / "ridge", cfg, "ridge")
    splits = [load_checkpoint(r.best_path).info.split for r in (net, ridge)]
    assert splits[0] == splits[1]
    assert splits[0].mode == "time" and len(splits[0].train) == 3
    assert {r.session_id for r in splits[0].val} == {"s0", "s1", "s2"}
    from dexemg_cli.evaluate import runner as eval_runner
    from dexemg_cli.evaluate.report import training_note

    ev = eval_runner.evaluate([net.best_path, ridge.best_path], [sessions / "s0.mcap"],
                              distances=False)
    training = ev.results.models[0].training
    assert training.split_mode == "time" and training.train_frames > 0
    assert "last 20 % of every session" in training_note(training)
    assert "penalty" not in training_note(training)
    ridge_training = ev.results.models[1].training
    alpha = load_checkpoint(ridge.best_path).baseline["alpha"]
    assert ridge_training.ridge.alpha == alpha
    assert f"penalty {alpha:g} (cross-validated: leave one session out)" in training_note(
        ridge_training)


def test_plateau_halves_the_rate_and_survives_a_resume(sessions, tmp_path) -> None:
    cfg = _cfg(epochs=5, patience=0, lr_patience=1, lr=3e-2)
    full = train([sessions], tmp_path / "full", cfg, device="cpu")
    lrs = [h["lr"] for h in full.history]
    best = float("inf")
    expected, lr = [], 3e-2
    for h in full.history:  # the rule: halve after each epoch that did not improve
        if h["val_mae_rad"] < best - 1e-9:
            best = h["val_mae_rad"]
        else:
            lr = max(lr * 0.5, 3e-4)
        expected.append(lr)
    np.testing.assert_allclose(lrs, expected)
    train([sessions], tmp_path / "part", cfg, device="cpu", epochs=2)
    resumed = train([sessions], tmp_path / "part", cfg, device="cpu", resume=True, epochs=5)
    np.testing.assert_allclose([h["lr"] for h in resumed.history], lrs)
    np.testing.assert_allclose([h["train_loss_rad"] for h in resumed.history],
                               [h["train_loss_rad"] for h in full.history], rtol=1e-5)


def test_mixed_precision_recipe_runs_on_cpu(sessions, tmp_path) -> None:
    """The GPU recipe (amp) through the same code path on CPU: bfloat16 encoder, float32
    decoder, finite losses and a checkpoint that predicts."""
    from dexemg_cli.train.loop import _autocast

    cfg = _cfg(epochs=2, amp=True, patience=0)
    result = train([sessions], tmp_path / "amp", cfg, device="cpu")
    assert all(np.isfinite(h["train_loss_rad"]) for h in result.history)
    assert result.history[-1]["train_loss_rad"] < result.history[0]["train_loss_rad"] * 1.5
    ckpt = load_checkpoint(result.best_path)
    net = EMG2Pose(ckpt.config)
    x = torch.randn(2, 8, ckpt.config.window_samples)
    with _autocast(torch.device("cpu"), True):
        assert net.encoder(x).dtype == torch.bfloat16
        assert net(x).dtype == torch.float32
    _, pred = predict_session(ckpt, np.random.default_rng(0).normal(0, 50, (2000, 8))
                              .astype(np.float32), 500.0)
    assert np.isfinite(pred).all()


# ------------------------------------------------------------------------------ grip effort
@pytest.fixture(scope="module")
def effort_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("effort")
    return make_session(root / "e0.mcap", 5, duration_s=40.0, with_effort=True)


def test_effort_head_trains_where_the_label_exists(effort_session, sessions, tmp_path) -> None:
    from dexemg_cli.model import predict_session_effort

    cfg = _cfg(epochs=8, patience=0, windows_per_epoch=64, lr=5e-3)
    result = train([effort_session], tmp_path / "e", cfg, device="cpu")
    losses = [h["train_effort_l1"] for h in result.history]
    assert losses[-1] < 0.7 * losses[0]
    assert result.history[-1]["val_effort_mae"] is not None
    ckpt = load_checkpoint(result.last_path)
    assert ckpt.has_effort and ckpt.info.train_config["model"]["effort_head"]
    ds = load_dataset([effort_session], cfg, None)
    s = ds.sessions[0]
    _, _, effort = predict_session_effort(ckpt, np.asarray(s.emg_uV), 500.0)
    m = np.asarray(s.effort_mask)
    assert m.mean() > 0.9
    assert np.corrcoef(effort[m], np.asarray(s.effort)[m])[0, 1] > 0.5
    # sessions without the label: no head, and old callers see poses only
    plain = train([sessions], tmp_path / "p", _cfg(epochs=1), device="cpu")
    ckpt = load_checkpoint(plain.last_path)
    assert not ckpt.has_effort and plain.history[0]["train_effort_l1"] is None
    # a mix: the unlabelled session's frames are masked out of the effort loss
    ds = load_dataset([sessions, effort_session], cfg, None)
    assert ds.has_effort(ds.train)
    assert sum(not x.has_effort for x in ds.sessions) == 3


def test_baselines_predict_effort(effort_session, tmp_path) -> None:
    from dexemg_cli.model import predict_session_effort

    cfg = _cfg()
    ridge = load_checkpoint(train([effort_session], tmp_path / "r", cfg, kind="ridge").best_path)
    mean = load_checkpoint(train([effort_session], tmp_path / "m", cfg, kind="mean").best_path)
    assert ridge.has_effort and mean.has_effort
    ds = load_dataset([effort_session], cfg, None)
    s = ds.sessions[0]
    m = np.asarray(s.effort_mask)
    truth = np.asarray(s.effort)[m]
    _, _, e_ridge = predict_session_effort(ridge, np.asarray(s.emg_uV), 500.0)
    _, _, e_mean = predict_session_effort(mean, np.asarray(s.emg_uV), 500.0)
    assert np.corrcoef(e_ridge[m], truth)[0, 1] > 0.7
    r = ds.train[0]  # the mean of the training frames' effort
    train_effort = np.asarray(s.effort[r.start: r.stop])[m[r.start: r.stop]]
    assert np.all(e_mean == pytest.approx(train_effort.mean(), abs=1e-6))
    assert np.abs(e_ridge[m] - truth).mean() < 0.7 * np.abs(e_mean[m] - truth).mean()


# ------------------------------------------------------------------------------ weight average
def test_weight_average_is_an_ema_with_its_time_constant_in_epochs() -> None:
    import math

    from dexemg_cli.train.averaging import ema_decay, weight_average

    decay = ema_decay(2.0, 5)
    assert decay ** 10 == pytest.approx(math.exp(-1.0))  # 2 epochs of 5 steps: one e-fold
    assert weight_average(torch.nn.Linear(2, 1), 0.0, 5) is None
    net = torch.nn.Linear(2, 1)
    average = weight_average(net, 2.0, 5)
    expected = net.weight.detach().clone()  # the first update copies
    for step in range(6):
        with torch.no_grad():
            net.weight.add_(1.0 + step)
        average.update_parameters(net)
        expected = net.weight.detach().clone() if step == 0 else \
            decay * expected + (1 - decay) * net.weight.detach()
    torch.testing.assert_close(average.module.weight, expected)


def test_averaged_run_validates_and_keeps_the_average_and_resumes_exactly(sessions,
                                                                           tmp_path) -> None:
    cfg = _cfg(epochs=3, patience=0, ema_epochs=1.0)
    full = train([sessions], tmp_path / "full", cfg, device="cpu")
    last = load_checkpoint(full.last_path)
    kept = last.module.state_dict()
    raw = full.final_state
    assert any(not torch.allclose(kept[k], raw[k]) for k in raw if raw[k].is_floating_point())
    ds = load_dataset([sessions], cfg, None)
    assert evaluate_ranges(last, ds, ds.val) == pytest.approx(full.history[-1]["val_mae_rad"])
    train([sessions], tmp_path / "part", cfg, device="cpu", epochs=1)
    resumed = train([sessions], tmp_path / "part", cfg, device="cpu", resume=True, epochs=3)
    again = load_checkpoint(resumed.last_path).module.state_dict()
    for k, v in kept.items():
        torch.testing.assert_close(again[k], v, rtol=1e-5, atol=1e-6)

"""Models carry their hand: fingerprints, refusals of another hand, exact legacy conversion."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.hands.fingerprint import (
    LEGACY_WAVE22_REVERSED,
    hand_fingerprint,
    legacy_wave22_fingerprint,
    reversed_joints,
)
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.model import Checkpoint, load_checkpoint, predict_session, save_checkpoint
from dexemg_cli.model.checkpoint import build_module
from dexemg_cli.model.hand import labels_hand, match_hand, trained_hand, wave22_fingerprint
from tests.teleop_support import emg_signal, small_config, write_session

DATA = Path(__file__).parent / "data"
NAMES = wave22.joint_names("right")
LOWER, UPPER = wave22.joint_limits("right")
AA = [f"right_{j}" for j in LEGACY_WAVE22_REVERSED]
runner = CliRunner()


def _legacy(kind: str, seed: int = 0) -> Checkpoint:
    """A checkpoint as written before fingerprints (no info.hand), random but real."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    cfg = small_config()
    rest = np.clip(rng.uniform(-0.3, 0.3, len(NAMES)), LOWER, UPPER)
    common = dict(config=cfg, joint_names=NAMES, emg_mean=np.zeros(8),
                  emg_std=np.full(8, 40.0), rest_pose_rad=rest, info={"kind": kind})
    if kind == "emg2pose":
        module = build_module(cfg, rest)
        with torch.no_grad():  # non-zero velocities, so the conversion has something to flip
            for p in module.decoder.head.parameters():
                p.add_(0.05 * torch.randn_like(p))
        return Checkpoint("emg2pose", module=module, **common)
    if kind == "ridge":
        from dexemg_cli.model.features import RidgeFeatureSpec

        spec = RidgeFeatureSpec(window_samples=100, lags=2, lag_samples=50)
        d = spec.dim(8)
        baseline = {"weights": rng.normal(0, 0.1, (d, len(NAMES))),
                    "bias": rng.uniform(-0.2, 0.2, len(NAMES)), "feature_mean": np.zeros(d),
                    "feature_std": np.ones(d), "spec": dataclasses.asdict(spec), "alpha": 1.0}
        return Checkpoint("ridge", baseline=baseline, **common)
    return Checkpoint("mean", baseline={"mean_pose_rad": rng.uniform(-0.3, 0.3, len(NAMES))},
                      **common)


def test_fingerprint_is_stable_and_tells_the_hands_apart() -> None:
    right = hand_fingerprint(load_robot("wave22", "right"))
    assert right == hand_fingerprint(load_robot("wave22", "right"))
    assert right["digest"] == wave22_fingerprint("right")["digest"]
    assert right["joints"]["right_index_MCP_AA"] == {
        "axis": [0.0, -1.0, 0.0], "lower_rad": -0.3491, "upper_rad": 0.3491}
    left = hand_fingerprint(load_robot("wave22", "left"))
    quad = hand_fingerprint(load_robot(str(DATA / "quad16.urdf"), "right"))
    legacy = legacy_wave22_fingerprint(right)
    assert len({right["digest"], left["digest"], quad["digest"], legacy["digest"]}) == 4
    assert reversed_joints(legacy, right) == tuple(sorted(AA))
    assert reversed_joints(quad, right) is None


@pytest.mark.parametrize("kind", ["emg2pose", "ridge", "mean"])
@pytest.mark.parametrize("mode", ["window", "stream"])
def test_converted_model_predicts_the_old_poses_with_the_abduction_joints_negated(
        kind: str, mode: str) -> None:
    old = _legacy(kind)
    assert trained_hand(old)["name"] == "wave22-legacy"
    new = match_hand(old, wave22_fingerprint("right"), "m.pt", convert=True)
    assert sorted(new.negated) == sorted(AA)
    assert new.ckpt.hand["digest"] == wave22_fingerprint("right")["digest"]
    emg = emg_signal(6.0, seed=3)
    _, before = predict_session(old, emg, 500.0, mode=mode)
    _, after = predict_session(new.ckpt, emg, 500.0, mode=mode)
    sign = np.array([-1.0 if n in AA else 1.0 for n in NAMES])
    assert np.abs(before[:, sign < 0]).max() > 1e-3  # the flipped joints do move
    np.testing.assert_allclose(after, before * sign, atol=1e-5)
    np.testing.assert_allclose(new.ckpt.rest_pose_rad, old.rest_pose_rad * sign)


def test_converting_twice_round_trips_and_the_file_records_it(tmp_path: Path) -> None:
    old = _legacy("emg2pose", seed=4)
    path = save_checkpoint(match_hand(old, wave22_fingerprint("right"), "m.pt", True).ckpt,
                           tmp_path / "new.pt")
    back = load_checkpoint(path)
    assert back.hand["digest"] == wave22_fingerprint("right")["digest"]
    (record,) = back.info.conversions
    assert sorted(record.negated_joints) == sorted(AA)
    assert "wave22-legacy" in record.from_hand
    again = match_hand(back, legacy_wave22_fingerprint(back.hand), "new.pt", True).ckpt
    for a, b in zip(again.module.state_dict().values(), old.module.state_dict().values(),
                    strict=True):
        torch.testing.assert_close(a, b, atol=0, rtol=0)


def test_legacy_and_foreign_models_are_refused_in_one_line() -> None:
    with pytest.raises(DexemgError, match=r"legacy joint convention.*--convert.*model convert"):
        match_hand(_legacy("mean"), wave22_fingerprint("right"), "checkpoint m.pt")
    ok = match_hand(_legacy("mean"), wave22_fingerprint("right"), "m.pt", True).ckpt
    quad = hand_fingerprint(load_robot(str(DATA / "quad16.urdf"), "right"))
    with pytest.raises(DexemgError, match=r"another hand's labels .*'wave22'.*missing") as e:
        match_hand(ok, quad, "checkpoint m.pt", convert=True)  # no known mapping: no convert
    assert "\n" not in str(e.value)


def test_labels_hand_reads_the_retarget_record() -> None:
    current = wave22_fingerprint("right")
    assert labels_hand({"retarget": {"robot": "wave22", "hand": current}}, NAMES) == current
    assert labels_hand({}, NAMES)["digest"] == current["digest"]  # hand-made wave22 targets
    old = labels_hand({"retarget": {"robot": "wave22"}}, NAMES)  # retargeted before
    assert old["name"] == "wave22-legacy"
    assert labels_hand({}, ("INDEX_MCP_AA", "INDEX_MCP_FE")) is None


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hand")
    legacy = save_checkpoint(_legacy("emg2pose", seed=1), d / "legacy.pt")
    current = save_checkpoint(
        match_hand(load_checkpoint(legacy), wave22_fingerprint("right"), "x", True).ckpt,
        d / "current.pt")
    return {"dir": d, "legacy": legacy, "current": current,
            "session": write_session(d / "s.mcap", duration_s=0.6)}


def _teleop(files, model: Path, *extra: str):
    return runner.invoke(app, ["teleop", "--model", str(model), "--emg",
                               f"replay:{files['session']}", "--duration", "0.2s",
                               "--no-panel", *extra])


def test_teleop_refuses_a_legacy_model_and_runs_it_with_convert(files) -> None:
    r = _teleop(files, files["legacy"])
    assert r.exit_code == 2, r.output
    assert "legacy joint convention" in r.output and "--convert" in r.output
    assert "Traceback" not in r.output
    assert _teleop(files, files["legacy"], "--convert").exit_code == 0
    assert _teleop(files, files["current"]).exit_code == 0


def test_teleop_refuses_a_model_for_another_hand(files) -> None:
    r = _teleop(files, files["current"], "--hand", str(DATA / "quad16.urdf"))
    assert r.exit_code == 2 and "another hand" in r.output, r.output
    assert "Traceback" not in r.output


def test_calibrate_emg_only_refuses_a_legacy_model_and_converts_it(files) -> None:
    out = files["dir"] / "cal"
    base = ["calibrate", "--emg-only", "-m", str(files["legacy"]), str(files["session"]),
            "-o", str(out)]
    r = runner.invoke(app, base)
    assert r.exit_code == 2 and "legacy joint convention" in r.output, r.output
    r = runner.invoke(app, [*base, "--convert"])
    assert r.exit_code == 0, r.output
    assert load_checkpoint(out / "best.pt").hand["digest"] == wave22_fingerprint("right")["digest"]


def test_model_convert_writes_a_new_file_and_keeps_the_old(files) -> None:
    out = files["dir"] / "converted.pt"
    before = files["legacy"].read_bytes()
    r = runner.invoke(app, ["model", "convert", str(files["legacy"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert files["legacy"].read_bytes() == before
    assert load_checkpoint(out).hand["digest"] == wave22_fingerprint("right")["digest"]
    r = runner.invoke(app, ["model", "convert", str(files["legacy"]), "-o", str(out)])
    assert r.exit_code == 2 and "--force" in r.output  # never overwritten silently
    r = runner.invoke(app, ["model", "convert", str(out), "-o", str(files["dir"] / "c2.pt")])
    assert r.exit_code == 0 and "nothing to convert" in r.output
    assert not (files["dir"] / "c2.pt").exists()
    r = runner.invoke(app, ["model", "convert", str(files["legacy"]), "-o", str(out), "--force",
                            "--hand", str(DATA / "quad16.urdf")])
    assert r.exit_code == 2 and "another hand" in r.output, r.output


def _labelled(path: Path, retarget: dict | None, seconds: float = 6.0) -> Path:
    """EMG plus wave22 joint targets; `retarget`: the session's retarget record, if any."""
    from dexemg_cli.session import SessionWriter

    t0 = 1_700_000_000_000_000_000
    meta = {"session_id": path.stem, "subject_id": "u1", "hand_side": "right", "source": "test",
            "emg_sample_rate_hz": 500.0, "emg_channel_count": 8, "emg_units": "uV"}
    if retarget is not None:
        meta["retarget"] = retarget
    emg = emg_signal(seconds, seed=5)
    t_s = np.arange(int(seconds * 50)) / 50.0
    q = (LOWER + UPPER) / 2 + 0.2 * np.sin(t_s[:, None] + np.arange(22))
    with SessionWriter(path, meta) as w:
        for i in range(0, len(emg), 10):
            w.write_emg(t0 + i * 2_000_000, emg[i:i + 10], 500.0)
        n = len(t_s)
        w.write_joint_targets_batch(t0 + (t_s * 1e9).astype(np.int64), NAMES, q, np.zeros(n),
                                    np.zeros(n, bool), np.zeros(n, bool))
    return path


def test_train_records_the_labels_hand_and_refuses_legacy_labels(tmp_path: Path) -> None:
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.session import SessionWriter
    from dexemg_cli.synth import SynthConfig, generate, session_metadata
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    raw = tmp_path / "raw.mcap"
    cfg = SynthConfig(user=0, seed=2, duration_s=4.0)
    with SessionWriter(raw, metadata=session_metadata(cfg)) as w:
        generate(cfg, w)
    labelled = tmp_path / "labelled.mcap"
    retarget_session(raw, labelled)
    from dexemg_cli.session import Session

    assert Session(labelled).metadata["retarget"]["hand"] == wave22_fingerprint("right")
    run = train([labelled], tmp_path / "run", TrainConfig(), kind="mean", device="cpu")
    assert load_checkpoint(run.best_path).hand == wave22_fingerprint("right")
    old = _labelled(tmp_path / "old.mcap", {"robot": "wave22", "config": "wave22-manus-25"})
    r = runner.invoke(app, ["train", str(old), "--model", "mean", "--out", str(tmp_path / "r2")])
    assert r.exit_code == 2, r.output
    assert "before its joint convention changed" in r.output and "dexemg retarget" in r.output


def test_eval_refuses_a_legacy_model_and_converts_it(tmp_path: Path) -> None:
    session = _labelled(tmp_path / "s.mcap", None)
    legacy = save_checkpoint(_legacy("mean", seed=2), tmp_path / "legacy.pt")
    base = ["eval", str(session), "--model", str(legacy), "--allow-unsegmented", "--json"]
    r = runner.invoke(app, base)
    assert r.exit_code == 2 and "legacy joint convention" in r.output, r.output
    r = runner.invoke(app, [*base, "--convert"])
    assert r.exit_code == 0, r.output


def test_calibrate_on_labels_refuses_a_legacy_model_and_converts_it(tmp_path: Path) -> None:
    session = _labelled(tmp_path / "s.mcap", None, seconds=12.0)
    legacy = save_checkpoint(_legacy("emg2pose", seed=3), tmp_path / "legacy.pt")
    base = ["calibrate", "-m", str(legacy), str(session), "-o", str(tmp_path / "cal"),
            "--epochs", "1"]
    r = runner.invoke(app, base)
    assert r.exit_code == 2 and "legacy joint convention" in r.output, r.output
    r = runner.invoke(app, [*base, "--convert"])
    assert r.exit_code == 0, r.output
    tuned = load_checkpoint(tmp_path / "cal" / "best.pt")
    assert tuned.hand["digest"] == wave22_fingerprint("right")["digest"]


def test_the_simulators_emg_row_refuses_a_legacy_model(files) -> None:
    """The EMG row without --loop decodes through `sim.emg.build_error_bank`, not teleop: it
    refuses a model in wave22's legacy convention as teleop does, before any recording."""
    from dexemg_cli.hands.robot import load_robot
    from dexemg_cli.sim.emg import build_error_bank

    names = load_robot("wave22", "right").joint_names
    with pytest.raises(DexemgError, match="legacy joint convention"):
        build_error_bank(files["legacy"], names, trials_per_category=1)

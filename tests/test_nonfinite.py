"""Nothing non-finite into a model or a report: NaN/inf EMG is masked where a stage fits,
adapts or scores (or refused where too much of it is broken), a checkpoint with a NaN
parameter is never written nor loaded, and a report states the frames it scored."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.evaluate.results import FrameCounts
from dexemg_cli.evaluate.runner import scored_frames
from dexemg_cli.hands import wave22
from dexemg_cli.model import load_checkpoint
from dexemg_cli.model.checkpoint import checkpoint_payload, save_checkpoint
from dexemg_cli.model.finite import MAX_NONFINITE_PREDICTION_SHARE
from dexemg_cli.session import Session, SessionWriter, schemas
from dexemg_cli.session.encode import encode_emg_chunk
from tests._emg_sessions import make_session
from tests.teleop_support import write_checkpoint

runner = CliRunner()
WAVE22 = tuple(wave22.joint_names("right"))


def with_nonfinite_emg(src: Path, dst: Path, rows: np.ndarray, value: float = np.nan) -> Path:
    """A copy of `src` whose EMG rows `rows` are `value`, as another program might write it
    (dexemg's own writer refuses NaN EMG, so the chunks are encoded directly)."""
    with Session(src) as s:
        t_ns, emg = s.emg()
        rate = float(s.emg_rate_hz)
        emg = emg.copy()
        emg[rows] = value
        with SessionWriter(dst, metadata=s.metadata, derived=True) as w:
            w.copy_from(s, exclude_topics=("/emg/raw",))
            for seq, a in enumerate(range(0, len(emg), 10)):
                w._add(schemas.EMG, int(t_ns[a]),
                       encode_emg_chunk(int(t_ns[a]), rate, emg[a: a + 10], seq))
    return dst


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("nonfinite")
    clean = make_session(root / "clean.mcap", seed=0, duration_s=8.0, joint_names=WAVE22)
    return {
        "root": root,
        "clean": clean,
        "few_nan": with_nonfinite_emg(clean, root / "few_nan.mcap", np.arange(100, 105)),
        "few_inf": with_nonfinite_emg(clean, root / "few_inf.mcap", np.arange(900, 903), np.inf),
        "many_nan": with_nonfinite_emg(clean, root / "many_nan.mcap", np.arange(0, 4000, 2)),
        "ckpt": write_checkpoint(root / "model.pt"),
    }


def _snapshot(folder: Path) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def _one_line(args: list, needle: str, *watched: Path) -> str:
    before = [_snapshot(w) for w in watched]
    r = runner.invoke(app, [str(a) for a in args])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and lines[-1].startswith("error:"), r.output
    assert sum(ln.startswith("error:") for ln in lines) == 1 and "Traceback" not in r.output
    assert needle in lines[-1], lines[-1]
    assert [_snapshot(w) for w in watched] == before, "files changed or left behind"
    return lines[-1]


# ------------------------------------------------------------------------ calibrate
@pytest.mark.parametrize("session", ["few_nan", "few_inf"])
def test_calibrate_emg_only_masks_a_few_nonfinite_rows(session: str, data, tmp_path) -> None:
    out = tmp_path / "don"
    r = runner.invoke(app, ["calibrate", "-m", str(data["ckpt"]), str(data[session]),
                            "--emg-only", "-o", str(out)])
    assert r.exit_code == 0, r.output
    ckpt = load_checkpoint(out / "best.pt")
    assert np.isfinite(ckpt.emg_mean).all() and np.isfinite(ckpt.emg_std).all()
    # the masked statistics equal those of the clean recording without those rows
    with Session(data["clean"]) as s:
        _, emg = s.emg()
    keep = np.ones(len(emg), bool)
    keep[100:105] = False if session == "few_nan" else True
    keep[900:903] = False if session == "few_inf" else True
    np.testing.assert_allclose(ckpt.emg_mean, emg[keep].astype(np.float64).mean(0), atol=1e-3)


def test_calibrate_refuses_a_mostly_broken_recording(data, tmp_path) -> None:
    line = _one_line(["calibrate", "-m", data["ckpt"], data["many_nan"], "--emg-only",
                      "-o", tmp_path / "don"], "NaN or inf", tmp_path, data["root"])
    assert "2000 of 4000" in line and "doctor" in line


# ---------------------------------------------------------------------------- train
def test_train_masks_nonfinite_emg_frames(data, tmp_path) -> None:
    from dexemg_cli.train.config import config_from_dict
    from dexemg_cli.train.loop import load_dataset

    cfg = config_from_dict({})
    ds = load_dataset([data["few_nan"]], cfg, None)
    s = ds.sessions[0]
    assert np.isfinite(np.asarray(s.emg_uV)).all()
    p = len(s.emg_uV) // s.frames
    assert not s.mask[100 // p: 105 // p + 1].any()  # the frames that held the NaN rows
    for model in ("ridge", "mean"):
        r = runner.invoke(app, ["train", str(data["few_nan"]), "--model", model,
                                "--out", str(tmp_path / model)])
        assert r.exit_code == 0, r.output
        ckpt = load_checkpoint(tmp_path / model / "best.pt")  # load checks finiteness too
        assert np.isfinite(ckpt.emg_mean).all()


def test_train_refuses_a_mostly_broken_recording(data, tmp_path) -> None:
    _one_line(["train", data["many_nan"], "--model", "mean", "--out", tmp_path / "run"],
              "NaN or inf", tmp_path, data["root"])


# ---------------------------------------------------------------------- checkpoints
def test_a_checkpoint_with_nan_parameters_is_never_written(tmp_path) -> None:
    ckpt = load_checkpoint(write_checkpoint(tmp_path / "ok.pt"))
    ckpt.emg_mean[:] = np.nan
    with pytest.raises(DexemgError, match="refusing to write .*emg_mean.*NaN or inf"):
        save_checkpoint(ckpt, tmp_path / "bad.pt")
    ckpt = load_checkpoint(tmp_path / "ok.pt")
    with torch.no_grad():
        next(ckpt.module.parameters())[0] = float("inf")
    with pytest.raises(DexemgError, match="NaN or inf"):
        save_checkpoint(ckpt, tmp_path / "bad.pt")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ok.pt"]


@pytest.mark.parametrize("command", ["eval", "teleop", "calibrate"])
def test_a_checkpoint_with_nan_parameters_is_never_loaded(command: str, data,
                                                          tmp_path) -> None:
    ckpt = load_checkpoint(data["ckpt"])
    payload = checkpoint_payload(ckpt)
    payload["emg_mean"] = torch.full_like(payload["emg_mean"], float("nan"))
    bad = tmp_path / "nan.pt"
    torch.save(payload, bad)  # as a foreign or damaged writer would
    args = {"eval": ["eval", data["clean"], "--model", bad, "-o", tmp_path / "report"],
            "teleop": ["teleop", "--model", bad, "--emg", f"replay:{data['clean']}",
                       "--no-panel"],
            "calibrate": ["calibrate", "-m", bad, data["clean"], "--emg-only",
                          "-o", tmp_path / "don"]}[command]
    line = _one_line(args, "emg_mean", tmp_path, data["root"])
    assert "cannot be used" in line and "NaN or inf" in line


# --------------------------------------------------------------------------- reports
def test_report_states_the_frames_it_scored(data, tmp_path) -> None:
    out = tmp_path / "report"
    r = runner.invoke(app, ["eval", str(data["few_nan"]), "--model", str(data["ckpt"]),
                            "--allow-unsegmented", "-o", str(out)])
    assert r.exit_code == 0, r.output
    import json

    frames = json.loads((out / "metrics.json").read_text())["models"][0]["frames"]
    assert frames["nonfinite_emg"] >= 1 and frames["nonfinite_prediction"] == 0
    assert frames["scored"] == frames["labelled"] - frames["nonfinite_emg"]
    md = (out / "report.md").read_text()
    assert f"scored {frames['scored']} of {frames['labelled']} labelled frames" in md
    assert "NaN/inf EMG" in md and "scored" in (out / "report.html").read_text()


def test_scoring_leaves_out_a_few_nonfinite_predictions_and_refuses_many() -> None:
    m, j = 1000, 3
    label_ok = np.ones(m, bool)
    label_ok[:100] = False
    pred = np.zeros((m, j))
    emg_ok = np.ones(m, bool)
    allowed = int(MAX_NONFINITE_PREDICTION_SHARE * 900)
    pred[100:100 + allowed, 0] = np.nan
    valid, counts = scored_frames(label_ok, pred, emg_ok, "model on session")
    assert counts == FrameCounts(labelled=900, scored=900 - allowed,
                                 nonfinite_prediction=allowed, nonfinite_emg=0)
    assert not valid[:100 + allowed].any() and valid[100 + allowed:].all()
    pred[:, 1] = np.inf  # every frame: the example of a model with NaN normalisation
    with pytest.raises(DexemgError, match="900 of 900 labelled frames have NaN or inf"):
        scored_frames(label_ok, pred, emg_ok, "model on session")

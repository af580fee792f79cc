"""`dexemg eval` end to end on sessions and checkpoints written here; every bad input → exit 2."""

from __future__ import annotations

import dataclasses
import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.evaluate import runner
from dexemg_cli.hands import wave22
from dexemg_cli.model import Checkpoint, ModelConfig, save_checkpoint
from dexemg_cli.model.checkpoint import build_module
from dexemg_cli.model.hand import wave22_fingerprint
from dexemg_cli.session import Session, SessionWriter

T0_NS = 1_700_000_000_000_000_000
SECONDS = 12.0
NAMES = wave22.joint_names("right")
LOWER, UPPER = wave22.joint_limits("right")

cli = CliRunner()


def label_trajectory(t_s: np.ndarray) -> np.ndarray:
    """(n, 22) smooth joint targets inside the limits."""
    phase = np.linspace(0, 5, 22)
    return LOWER + (UPPER - LOWER) * (0.5 + 0.35 * np.sin(2 * np.pi * 0.4 * t_s[:, None] + phase))


def write_session(path: Path, channels: int = 8, labels: bool = True, segments: bool = True,
                  held_from_s: float | None = None,
                  collision_s: tuple[float, float] | None = None, effort: bool = False) -> Path:
    rng = np.random.default_rng(1)
    with SessionWriter(path, {"session_id": path.stem, "subject_id": "u7", "hand_side": "right",
                              "source": "test", "emg_sample_rate_hz": 500.0,
                              "emg_channel_count": channels, "emg_units": "uV"}) as w:
        # EMG amplitude follows the flexion of one joint per channel, so a decoder can learn
        emg_t_s = np.arange(int(SECONDS * 500)) / 500.0
        q = label_trajectory(emg_t_s)
        flex = (q - LOWER) / (UPPER - LOWER)
        cols = [0, 2, 5, 7, 9, 11, 13, 18, 20, 16][:channels]
        gain = 10.0 + 60.0 * flex[:, cols]
        emg = (rng.normal(0, 1, gain.shape) * gain).astype(np.float32)
        for i in range(int(SECONDS * 50)):
            w.write_emg(T0_NS + i * 20_000_000, emg[i * 10:(i + 1) * 10], 500.0)
        if labels:
            t_s = np.arange(int(SECONDS * 100)) / 100.0
            held = np.zeros(t_s.size, bool)
            if held_from_s is not None:
                held[t_s >= held_from_s] = True
            collide = np.zeros(t_s.size, bool)
            if collision_s is not None:
                collide[(t_s >= collision_s[0]) & (t_s < collision_s[1])] = True
            w.write_joint_targets_batch(T0_NS + (t_s * 1e9).astype(np.int64), NAMES,
                                        label_trajectory(t_s), np.zeros(t_s.size),
                                        collide, held)
        if effort:  # the mean flexion under the electrodes: what the EMG amplitude carries
            lab = (label_trajectory(t_s) - LOWER) / (UPPER - LOWER)
            w.write_grip_effort_batch(T0_NS + (t_s * 1e9).astype(np.int64),
                                      np.clip(lab[:, cols].mean(axis=1), 0.0, 1.0))
        if segments:
            s = 10**9
            w.write_segment(T0_NS + 1 * s, T0_NS + 2 * s, "grasp", "sphere", 0, "reach")
            w.write_segment(T0_NS + 2 * s, T0_NS + 4 * s, "grasp", "sphere", 0, "grasp")
            w.write_segment(T0_NS + 4 * s, T0_NS + 5 * s, "grasp", "sphere", 0, "release")
            w.write_segment(T0_NS + 6 * s, T0_NS + 10 * s, "rotate")
            w.write_segment(T0_NS + 10 * s, T0_NS + 12 * s, "rest")
    return path


def write_checkpoints(folder: Path) -> tuple[Path, Path, np.ndarray]:
    cfg = ModelConfig()
    rest = (LOWER + UPPER) / 2
    mean_pose = rest + 0.05
    hand = {"hand": wave22_fingerprint("right")}  # as `train` records it
    net = save_checkpoint(
        Checkpoint("emg2pose", cfg, NAMES, np.zeros(8), np.full(8, 40.0), rest,
                   module=build_module(cfg, rest), info=hand), folder / "net.pt")
    mean = save_checkpoint(
        Checkpoint("mean", cfg, NAMES, np.zeros(8), np.full(8, 40.0), rest,
                   baseline={"mean_pose_rad": mean_pose}, info=hand), folder / "mean.pt")
    return net, mean, mean_pose


def train_tiny(session: Path, folder: Path) -> tuple[Path, Path]:
    """A one-epoch tiny EMG2Pose and a ridge baseline, trained by the training code."""
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    cfg = dataclasses.replace(TrainConfig(), model=ModelConfig(lstm_hidden=16, lstm_layers=1,
                                                               mlp_hidden=16))
    net = train([session], folder / "run_net", cfg, kind="emg2pose", device="cpu", epochs=1)
    ridge = train([session], folder / "run_ridge", cfg, kind="ridge", device="cpu")
    return net.best_path, ridge.best_path


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("eval")
    untrained, mean, _ = write_checkpoints(d)
    session = write_session(d / "labelled.mcap")
    net, ridge = train_tiny(session, d)
    return {"dir": d, "session": session, "net": net, "ridge": ridge, "mean": mean,
            "untrained": untrained}


class _Html(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.srcs: list[str] = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs)["src"])


def test_report_for_a_session_with_baseline(data):
    out = data["dir"] / "report"
    r = cli.invoke(app, ["eval", "--model", str(data["net"]), "--baseline", str(data["ridge"]),
                         "--baseline", str(data["mean"]), str(data["session"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "grasp MAE" in r.output and "in-hand rotation MAE" in r.output
    assert "active-frame MAE" in r.output and "all-frame MAE (incl. rest)" in r.output
    assert "active-frame MAE ≥ 30 % below ridge" in r.output
    for name in ("report.md", "report.html", "metrics.json", "trajectories_grasp.png",
                 "trajectories_rotate.png", "emg_grasp.png", "emg_rotate.png",
                 "per_joint_error.png", "error_by_task.png", "error_over_time.png"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert [m["name"] for m in metrics["models"]] == ["emg2pose", "ridge", "mean"]
    m = metrics["models"][0]["metrics"]
    assert set(m["per_task"]) == {"grasp", "rotate", "rest"}
    # active frames: the grasp trial (1–5 s) and the rotation (6–10 s), 400 frames at 50 Hz
    assert m["active"]["frames"] == 400
    grasp, rotate = m["per_task"]["grasp"], m["per_task"]["rotate"]
    assert m["active"]["mae_rad"] == pytest.approx(
        (grasp["mae_rad"] * grasp["frames"] + rotate["mae_rad"] * rotate["frames"]) / 400)
    assert set(m["per_phase"]) == {"reach", "grasp", "release"}
    assert m["distance"]["fingertip_mm"] > 0  # wave22 forward kinematics ran
    assert len(m["per_joint_rad"]) == 22
    parser = _Html()
    parser.feed((out / "report.html").read_text())
    assert len(parser.srcs) == len(metrics["figures"]) == 7
    assert all(s.startswith("data:image/png;base64,") for s in parser.srcs)
    # refuses to overwrite the report
    r = cli.invoke(app, ["eval", "--model", str(data["net"]), str(data["session"]), "-o", str(out)])
    assert r.exit_code == 2 and "already holds a report" in r.output


def test_mean_baseline_mae_matches_a_hand_computation(data):
    mean_pose = (LOWER + UPPER) / 2 + 0.05  # as write_checkpoints stores it
    ev = runner.evaluate([data["mean"]], [data["session"]], distances=False)
    m = ev.results.models[0].metrics
    t_ns = ev.runs[0].frames[0].t_ns
    t_s = (t_ns - T0_NS) / 1e9
    inside = t_s <= (int(SECONDS * 100) - 1) / 100.0
    # labels are a smooth function sampled at 100 Hz; the 50 Hz frames interpolate them
    label_t = np.arange(int(SECONDS * 100)) / 100.0
    grid = label_trajectory(label_t)
    interp = np.stack([np.interp(t_s[inside], label_t, grid[:, j]) for j in range(22)], axis=1)
    expected = np.abs(interp - mean_pose).mean()
    assert m["mae_rad"] == pytest.approx(expected, rel=1e-9)
    assert m["frames"] == inside.sum()
    assert np.isnan(m["lag"]["lag_ms"])  # a constant prediction has no lag
    assert m["smoothness"]["pred_velocity_rad_s"] == 0.0


def test_stream_mode_json_and_compare(data):
    a = data["dir"] / "rep_window"
    b = data["dir"] / "rep_stream"
    for mode, out in (("window", a), ("stream", b)):
        r = cli.invoke(app, ["eval", "-m", str(data["net"]), str(data["session"]), "-o", str(out),
                             "--mode", mode, "--json"])
        assert r.exit_code == 0, r.output
        payload = json.loads(r.stdout)
        assert payload["mode"] == mode
        assert payload["models"][0]["metrics"]["drift"]["bin_s"] == 60.0
    r = cli.invoke(app, ["eval", "--compare", str(a), str(b)])
    assert r.exit_code == 0, r.output
    assert "metrics.mae_rad" in r.output
    r = cli.invoke(app, ["eval", "--compare", str(a), str(b), "--json"])
    diffs = json.loads(r.stdout)["emg2pose"]
    assert any(d["metric"] == "metrics.per_task.grasp.mae_rad" for d in diffs)
    r = cli.invoke(app, ["eval", "--compare", str(a)])
    assert r.exit_code == 2 and "exactly two report folders" in r.output


def test_write_predictions_copies_the_session(data):
    out = data["dir"] / "with_pred.mcap"
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]),
                         "--write-predictions", str(out)])
    assert r.exit_code == 0, r.output
    s = Session(out)
    pred = s.joint_positions("/model/prediction")
    assert pred.names == NAMES
    assert len(pred.t_ns) == int(SECONDS * 50)
    assert s.joint_targets().positions_rad.shape == (int(SECONDS * 100), 22)
    assert s.metadata["prediction"]["kind"] == "mean"
    s.close()
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]),
                         "--write-predictions", str(out)])
    assert r.exit_code == 2 and "already exists" in r.output


def test_held_and_colliding_labels_are_masked(data):
    path = write_session(data["dir"] / "held.mcap", held_from_s=6.0, collision_s=(1.0, 2.0))
    ev = runner.evaluate([data["mean"]], [path], distances=False)
    f = ev.runs[0].frames[0]
    t_s = (f.t_ns - T0_NS) / 1e9
    assert not f.valid[t_s > 6.0].any()
    assert not f.valid[(t_s > 0.99) & (t_s < 2.0)].any()
    assert f.valid[(t_s > 2.01) & (t_s < 5.9)].all() and f.valid[t_s < 0.98].all()
    assert ev.results.models[0].metrics["per_task"]["rotate"]["frames"] == 0


@pytest.mark.parametrize(
    ("kwargs", "extra", "message"),
    [
        ({"channels": 4}, [], "expects 8 EMG channels"),
        ({"labels": False}, [], "has no labels"),
        ({"segments": False}, [], "no /task/segment"),
    ],
)
def test_bad_sessions_are_clear_errors(data, kwargs, extra, message):
    name = "_".join(f"{k}{v}" for k, v in kwargs.items())
    path = write_session(data["dir"] / f"bad_{name}.mcap", **kwargs)
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(path), *extra])
    assert r.exit_code == 2, r.output
    assert message in r.output
    assert "Traceback" not in r.output


def test_unsegmented_session_is_accepted_when_asked(data):
    path = write_session(data["dir"] / "noseg.mcap", segments=False)
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(path), "--allow-unsegmented"])
    assert r.exit_code == 0, r.output


def test_bad_arguments(data, tmp_path):
    cases = [
        (["eval", str(data["session"])], "pass --model"),
        (["eval", "-m", str(data["mean"])], "at least one SESSION"),
        (["eval", "-m", str(tmp_path / "none.pt"), str(data["session"])], "does not exist"),
        (["eval", "-m", str(data["session"]), str(data["session"])], "not a readable checkpoint"),
        (["eval", "-m", str(data["mean"]), str(tmp_path / "none.mcap")], "no such file"),
        (["eval", "-m", str(data["mean"]), str(data["session"]), "--mode", "batch"],
         "unknown --mode"),
        (["eval", "-m", str(data["mean"]), str(data["session"]), "--write-predictions",
          str(tmp_path / "x.txt")], "ending in .mcap"),
        (["eval", "--compare", str(tmp_path), str(tmp_path)], "not found"),
    ]
    for args, message in cases:
        r = cli.invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        assert message in r.output, (args, r.output)


def test_ridge_beats_the_mean_pose_when_emg_encodes_the_pose(data):
    """End-to-end alignment check: a decoder fitted on this EMG must beat a constant."""
    ev = runner.evaluate([data["ridge"], data["mean"], data["untrained"]], [data["session"]],
                         distances=False)
    mae = {m.name: m.metrics["mae_rad"] for m in ev.results.models}
    assert mae["ridge"] < 0.8 * mae["mean"], mae


def test_two_sessions_pool_and_write_predictions_into_a_folder(data, tmp_path):
    second = write_session(tmp_path / "second.mcap")
    r = cli.invoke(app, ["-q", "eval", "-m", str(data["mean"]), str(data["session"]), str(second),
                         "--write-predictions", str(tmp_path)])
    assert r.exit_code == 0, r.output
    assert r.output.startswith("mean: active-frame MAE ") and "grasp" in r.output  # --quiet
    for stem in ("labelled", "second"):
        s = Session(tmp_path / f"{stem}.pred.mcap")
        assert len(s.joint_positions("/model/prediction").t_ns) == int(SECONDS * 50)
        s.close()
    ev = runner.evaluate([data["mean"]], [data["session"], second], distances=False)
    one = runner.evaluate([data["mean"]], [data["session"]], distances=False)
    m2, m1 = ev.results.models[0], one.results.models[0]
    assert m2.metrics["frames"] == 2 * m1.metrics["frames"]
    assert m2.metrics["mae_rad"] == pytest.approx(m1.metrics["mae_rad"])  # same data twice
    assert len(m2.per_session) == 2
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]), str(second),
                         "--write-predictions", str(tmp_path / "nope.mcap")])
    assert r.exit_code == 2 and "existing folder" in r.output


SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "sample_session.mcap"


def test_report_for_the_sample_session(tmp_path):
    """The shipped sample: retarget it, fit the ridge baseline, and write the full report."""
    from dexemg_cli.retarget.pipeline import retarget_session
    from dexemg_cli.train.config import TrainConfig
    from dexemg_cli.train.loop import train

    labelled = tmp_path / "sample.labelled.mcap"
    retarget_session(SAMPLE, labelled)
    ridge = train([labelled], tmp_path / "ridge", TrainConfig(), kind="ridge", device="cpu")
    mean = train([labelled], tmp_path / "mean", TrainConfig(), kind="mean", device="cpu")
    out = tmp_path / "report"
    r = cli.invoke(app, ["eval", "-m", str(ridge.best_path), "--baseline", str(mean.best_path),
                         str(labelled), "-o", str(out)])
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    m = metrics["models"][0]["metrics"]
    assert {"grasp", "rotate", "free"} <= set(m["per_task"])
    assert m["per_task"]["grasp"]["frames"] > 0 and m["per_task"]["rotate"]["frames"] > 0
    assert m["per_category"] and m["per_phase"]
    assert {"trajectories_grasp", "trajectories_rotate", "emg_grasp", "emg_rotate"} <= set(
        metrics["figures"])
    parser = _Html()
    parser.feed((out / "report.html").read_text())
    assert len(parser.srcs) == len(metrics["figures"])


def _tree(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_failing_last_plot_leaves_no_report(data, tmp_path, monkeypatch):
    """The report folder is all or nothing: a plot that raises after metrics, PNGs and the
    others were drawn leaves no folder, no temporary and no lock; with --force over an earlier
    report, that report stays whole."""
    from dexemg_cli.evaluate import plots

    def broken(*args, **kwargs):
        raise RuntimeError("plot failed")

    monkeypatch.setattr(plots, "plot_error_over_time", broken)  # the last figure drawn
    out = tmp_path / "report"
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]), "-o", str(out)])
    assert r.exit_code != 0 and isinstance(r.exception, RuntimeError), r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == []
    monkeypatch.undo()
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    before = _tree(out)
    monkeypatch.setattr(plots, "plot_error_over_time", broken)
    r = cli.invoke(app, ["eval", "-m", str(data["net"]), str(data["session"]), "-o", str(out),
                         "--force"])
    assert isinstance(r.exception, RuntimeError), r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    assert _tree(out) == before


def test_force_under_a_file_size_limit_keeps_the_old_report(data, tmp_path):
    """A full disk (a real RLIMIT_FSIZE) while --force writes a new report: one error line,
    exit 2, and the earlier report is left exactly as it was."""
    import os
    import resource
    import signal
    import subprocess
    import sys

    out = tmp_path / "report"
    r = cli.invoke(app, ["eval", "-m", str(data["mean"]), str(data["session"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    before = _tree(out)

    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    src = Path(__file__).resolve().parents[1] / "src"
    result = subprocess.run(
        [sys.executable, "-m", "dexemg_cli", "eval", "-m", str(data["net"]), str(data["session"]),
         "-o", str(out), "--force"], env={**os.environ, "PYTHONPATH": str(src), "NO_COLOR": "1",
                                          "COLUMNS": "400"},
        capture_output=True, text=True, timeout=240, preexec_fn=limit)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "File too large" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]
    assert _tree(out) == before


def test_eval_reports_effort_or_says_why_not(data, tmp_path):
    session = write_session(tmp_path / "effort.mcap", effort=True)
    net, ridge = train_tiny(session, tmp_path)
    out = tmp_path / "report"
    r = cli.invoke(app, ["eval", "--model", str(net), "--baseline", str(ridge), "--baseline",
                         str(data["mean"]), str(session), "-o", str(out)])
    assert r.exit_code == 0, r.output
    metrics = json.loads((out / "metrics.json").read_text())
    net_e, ridge_e, mean_e = (m["effort"] for m in metrics["models"])
    for e in (net_e, ridge_e):
        assert e["available"] and 0 <= e["mae"] < 0.5 and e["frames"] > 500
        assert set(e["per_task"]) == {"grasp", "rotate", "free"}
        assert e["per_task"]["grasp"]["frames"] == 200 and e["per_task"]["free"]["frames"] == 0
    assert ridge_e["pearson_r"] > 0.8  # the label is a function of the EMG amplitude
    assert not mean_e["available"] and "no effort output" in mean_e["reason"]
    assert "effort" in metrics["figures"] and (out / "effort.png").is_file()
    md = (out / "report.md").read_text()
    assert "## Grip effort" in md and "grasp: Pearson r" in md and "no effort output" in md
    assert "Grip effort" in (out / "report.html").read_text()
    # a session without the label: the report says so instead of failing
    out2 = tmp_path / "report2"
    r = cli.invoke(app, ["eval", "--model", str(net), str(data["session"]), "-o", str(out2)])
    assert r.exit_code == 0, r.output
    e = json.loads((out2 / "metrics.json").read_text())["models"][0]["effort"]
    assert not e["available"] and "no grip-effort label" in e["reason"]
    assert "effort" not in json.loads((out2 / "metrics.json").read_text())["figures"]


# metrics.json's layout, key for key and in order: readers (the report comparison, scripts,
# benchmarks) depend on it, so a change to it must be deliberate.
METRICS_JSON_KEYS = ["format", "created_utc", "software_version", "mode", "label_topic",
                     "frame_rate_hz", "load_s", "sessions", "models", "figures"]
SESSION_KEYS = ["path", "session_id", "subject_id", "duration_s", "emg_rate_hz",
                "emg_channels", "label_topic", "label_frames", "valid_frames", "segments"]
MODEL_KEYS = ["name", "checkpoint", "kind", "frames", "joint_names", "metrics", "effort",
              "per_session", "training", "speed"]
FRAMES_KEYS = ["labelled", "scored", "nonfinite_prediction", "nonfinite_emg"]
PER_SESSION_KEYS = ["path", "session_id", "active_mae_rad", "active_frames", "mae_rad",
                    "mae_deg", "frames", "per_task_mae_rad"]
TRAINING_KEYS = ["split_mode", "val_fraction", "sessions", "subjects", "train_frames",
                 "val_frames", "epoch"]
SPEED_KEYS = ["inference_s", "eval_s", "data_s", "x_realtime", "inference_x_realtime"]


def test_metrics_json_layout_is_pinned_and_written_by_to_json(data, tmp_path):
    ev = runner.evaluate([data["net"], data["ridge"], data["mean"]], [data["session"]],
                         distances=False)
    runner.write_report(ev, tmp_path / "report")
    text = (tmp_path / "report" / "metrics.json").read_text()
    assert text == ev.results.to_json()  # the one writer
    doc = json.loads(text)
    assert list(doc) == METRICS_JSON_KEYS
    assert [list(s) for s in doc["sessions"]] == [SESSION_KEYS]
    net, ridge, mean = doc["models"]
    for m in (net, ridge, mean):
        assert list(m) == MODEL_KEYS and list(m["frames"]) == FRAMES_KEYS
        assert [list(p) for p in m["per_session"]] == [PER_SESSION_KEYS]
        assert list(m["speed"]) == SPEED_KEYS
        assert m["speed"]["x_realtime"] == pytest.approx(
            m["speed"]["data_s"] / m["speed"]["eval_s"])
    # the ridge baseline adds its penalty; the others have none
    assert list(net["training"]) == list(mean["training"]) == TRAINING_KEYS
    assert list(ridge["training"]) == [*TRAINING_KEYS, "ridge_alpha", "ridge_alpha_folds"]
    assert net["training"]["split_mode"] and net["training"]["epoch"] == 1
    assert mean["training"]["split_mode"] is None  # written by hand, no provenance
    # the typed results carry the same numbers
    typed = ev.results.models[0]
    assert typed.frames.scored == net["frames"]["scored"]
    assert typed.per_session[0].active_mae_rad == pytest.approx(
        net["per_session"][0]["active_mae_rad"])
    assert ev.results.figures is not None and set(ev.results.figures) == set(doc["figures"])

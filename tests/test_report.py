"""Report files: JSON without NaN, Markdown and a self-contained HTML that embeds every figure."""

from __future__ import annotations

import base64
import copy
import json
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.evaluate import metrics as M
from dexemg_cli.evaluate import plots, report
from dexemg_cli.evaluate.results import (
    EvalResults,
    FrameCounts,
    ModelResult,
    SessionScore,
    SessionSummary,
    Speed,
    TrainingProvenance,
)
from dexemg_cli.session import Segment

NAMES = ("right_thumb_CMC_FE", "right_thumb_IP", "right_index_MCP_FE", "right_index_PIP")


def _frames(offset: float) -> M.EvalFrames:
    n = 500  # 10 s at 50 Hz
    t_s = np.arange(n) / 50.0
    label = np.stack([np.sin(t_s + k) for k in range(4)], axis=1)
    segs = (Segment(0, 4 * 10**9, "grasp", "sphere", 0, "reach"),
            Segment(4 * 10**9, 6 * 10**9, "grasp", "sphere", 0, "lift"),
            Segment(6 * 10**9, 10 * 10**9, "rotate"))
    return M.EvalFrames((t_s * 1e9).astype(np.int64), label + offset, label, np.ones(n, bool),
                        np.zeros(n, np.int32), NAMES, 50.0, (segs,))


def _model(name: str, kind: str, metrics: dict, mae_rad: float = 0.1) -> ModelResult:
    """A model's results with the given metric tree; the rest small and fixed."""
    return ModelResult(
        name=name, checkpoint=f"{name}.pt", kind=kind, frames=FrameCounts(500, 500, 0, 0),
        joint_names=NAMES, metrics=metrics, effort={"available": False, "reason": "none"},
        per_session=(SessionScore("a.mcap", "a", mae_rad, 500, mae_rad, np.degrees(mae_rad),
                                  500, {}),),
        training=TrainingProvenance(), speed=Speed(0.01, 0.01, 10.0))


def _eval_results(models: list[ModelResult]) -> EvalResults:
    return EvalResults(
        format=report.REPORT_FORMAT, created_utc="2026-01-01T00:00:00+00:00",
        software_version="0", mode="window", label_topic="/robot/x", frame_rate_hz=50.0,
        load_s=0.0, sessions=(SessionSummary("a.mcap", "a", "u0", 10.0, 500.0, 8, "/robot/x",
                                             500, 500, 3),),
        models=tuple(models))


def _results(tmp_path: Path) -> tuple[EvalResults, dict[str, Path]]:
    models = []
    figures_input = {}
    for name, offset in (("emg2pose", 0.05), ("mean", 0.2)):
        f = _frames(offset)
        models.append(_model(name, name, M.compute_metrics(f), offset))
        figures_input[name] = f
    results = _eval_results(models)
    f = figures_input["emg2pose"]
    span = plots.task_spans(f.segments[0], "grasp")[0]
    assert span.phases == ((0, 4 * 10**9, "reach"), (4 * 10**9, 6 * 10**9, "lift"))
    figs = {
        "trajectories_grasp": plots.plot_trajectories(
            tmp_path / "traj.png", f.t_ns, f.label_rad,
            {"emg2pose": f.pred_rad, "mean": figures_input["mean"].pred_rad}, NAMES, span, "g"),
        "emg_grasp": plots.plot_emg(tmp_path / "emg.png", f.t_ns,
                                    np.random.default_rng(0).normal(size=(500, 8)), span, "e"),
        "per_joint_error": plots.plot_per_joint_error(
            tmp_path / "joints.png", {m.name: m.metrics["per_joint_rad"] for m in models},
            NAMES),
        "error_by_task": plots.plot_error_by_task(
            tmp_path / "tasks.png",
            {m.name: {k: v["mae_rad"] for k, v in m.metrics["per_task"].items()}
             for m in models}, {}),
        "error_over_time": plots.plot_error_over_time(
            tmp_path / "time.png", f.t_ns / 1e9, {"emg2pose": M.error_over_time(f)}),
    }
    return results, figs


class _Images(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str]] = []
        self.tables = 0

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs))
        if tag == "table":
            self.tables += 1


def test_html_is_self_contained_and_embeds_every_figure(tmp_path):
    results, figs = _results(tmp_path)
    path = report.write_html(results, figs, tmp_path / "report.html")
    parser = _Images()
    parser.feed(path.read_text(encoding="utf-8"))
    assert len(parser.images) == len(figs)
    assert {img["alt"] for img in parser.images} == set(figs)
    for img in parser.images:
        assert img["src"].startswith("data:image/png;base64,")
        png = base64.b64decode(img["src"].split(",", 1)[1])
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert parser.tables >= 4  # summary, tasks, fingers, sessions, …
    assert "emg2pose" in path.read_text()


def test_markdown_references_existing_figures_and_headline_numbers(tmp_path):
    results, figs = _results(tmp_path)
    text = report.write_markdown(results, figs, tmp_path / "report.md").read_text()
    for fig in figs.values():
        assert f"]({fig.name})" in text and fig.exists()
    # grasp MAE of the constant 0.05 rad offset, four decimals, in the summary table
    assert "| grasp MAE | rad | 0.0500 | 0.2000 |" in text
    assert "## By object category" in text and "sphere" in text


def test_metrics_json_has_no_nan_and_round_trips(tmp_path):
    results, _ = _results(tmp_path)
    results.models[0].metrics["distance"] = {"fingertip_mm": float("nan")}  # type: ignore
    path = report.write_metrics_json(results, tmp_path / "metrics.json")
    text = path.read_text()
    assert "NaN" not in text
    data = json.loads(text)
    assert data["models"][0]["metrics"]["distance"]["fingertip_mm"] is None
    assert report.load_report(tmp_path)["models"][1]["name"] == "mean"


def test_compare_reports_per_metric():
    a = {"format": report.REPORT_FORMAT, "models": [
        {"name": "emg2pose", "metrics": {"mae_rad": 0.2, "per_task": {"grasp": {"mae_rad": 0.1}},
                                         "lag": {"lag_ms": None}},
         "speed": {"x_realtime": 100.0}}]}
    b = copy.deepcopy(a)
    b["models"][0]["metrics"]["mae_rad"] = 0.15
    b["models"][0]["metrics"]["per_task"]["grasp"]["mae_rad"] = 0.1
    ((name, diffs),) = report.compare_reports(a, b)
    assert name == "emg2pose"
    by = {d.metric: d for d in diffs}
    assert by["metrics.mae_rad"].delta == pytest.approx(-0.05)
    assert by["metrics.mae_rad"].relative == pytest.approx(-0.25)
    assert by["metrics.per_task.grasp.mae_rad"].delta == 0.0
    assert by["metrics.lag.lag_ms"].delta is None
    assert by["speed.x_realtime"].a == 100.0


def test_load_report_errors(tmp_path):
    with pytest.raises(DexemgError, match="not found"):
        report.load_report(tmp_path)
    (tmp_path / "metrics.json").write_text("{not json")
    with pytest.raises(DexemgError, match="not a valid metrics.json"):
        report.load_report(tmp_path)
    (tmp_path / "metrics.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DexemgError, match="not a dexemg evaluation report"):
        report.load_report(tmp_path)


def test_representative_joints_prefers_thumb_cmc_and_index_mcp():
    names = ("right_index_PIP", "right_index_MCP_FE", "right_thumb_CMC_FE", "right_ring_DIP")
    assert plots.representative_joints(names, 3) == [2, 1, 0]
    human = ("THUMB_CMC_FE", "THUMB_CMC_AA", "INDEX_MCP_AA", "INDEX_MCP_FE", "INDEX_PIP_FE")
    assert plots.representative_joints(human, 3) == [0, 3, 4]


def test_target_rows_against_spec_and_ridge():
    def model(kind, active, grasp, rotate, all_frames):
        return _model(kind, kind, {
            "mae_rad": all_frames, "active": {"mae_rad": active},
            "per_task": {"grasp": {"mae_rad": grasp}, "rotate": {"mae_rad": rotate}}})

    models = [model("emg2pose", 0.10, 0.08, 0.16, 0.01), model("ridge", 0.2, 0.1, 0.2, 0.2)]
    results = _eval_results(models)
    rows = {r[0]: r[1:] for r in report.target_rows(results)}
    assert rows["grasp MAE ≤ 0.09 rad"] == ("0.0800", "yes")
    assert rows["in-hand rotation MAE ≤ 0.15 rad"] == ("0.1600", "no")
    # every "below ridge" row is on active frames; the all-frame figure (95 % here) is not one
    assert rows["active-frame MAE ≥ 30 % below ridge"] == ("50.0 %", "yes")
    assert rows["grasp MAE ≥ 30 % below ridge"] == ("20.0 %", "no")
    assert not any("pooled" in k or "all-frame" in k for k in rows)
    assert len(report.target_rows(_eval_results(models[:1]))) == 2

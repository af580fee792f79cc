"""Evaluation reports: metrics.json, report.md, a self-contained report.html, and comparisons.

The typed results (`results.EvalResults`, built by `runner.evaluate`) are the single source:
every file here renders them, and `compare_reports` reads two metrics.json files back, so a
report can be diffed against any earlier one without re-running a model. The tables walk a
model's metric tree by path (`HEADLINE`), over the same plain data metrics.json holds.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from dexemg_cli.errors import DexemgError
from dexemg_cli.evaluate.results import (
    EvalResults,
    FrameCounts,
    TrainingProvenance,
    json_safe,
)
from dexemg_cli.model.features import ridge_penalty_note

__all__ = ["REPORT_FORMAT", "json_safe"]  # json_safe re-exported for older callers

REPORT_FORMAT = "dexemg-eval/1"

# (label, path into a model's entry, unit, digits) for the headline tables.
# Headline figures pool the active frames (grasp, rotate, free); all-frame figures include rest,
# where decoding the rest pose is trivially right, and are labelled so.
HEADLINE = (
    ("active-frame MAE", ("metrics", "active", "mae_rad"), "rad", 4),
    ("active-frame MAE", ("metrics", "active", "mae_deg"), "deg", 2),
    ("grasp MAE", ("metrics", "per_task", "grasp", "mae_rad"), "rad", 4),
    ("in-hand rotation MAE", ("metrics", "per_task", "rotate", "mae_rad"), "rad", 4),
    ("free motion MAE", ("metrics", "per_task", "free", "mae_rad"), "rad", 4),
    ("rest MAE", ("metrics", "per_task", "rest", "mae_rad"), "rad", 4),
    ("all-frame MAE (incl. rest)", ("metrics", "mae_rad"), "rad", 4),
    ("all-frame MAE (incl. rest)", ("metrics", "mae_deg"), "deg", 2),
    ("fingertip distance (all frames)", ("metrics", "distance", "fingertip_mm"), "mm", 1),
    ("keypoint distance (all frames)", ("metrics", "distance", "keypoint_mm"), "mm", 1),
    ("landmark distance (emg2pose, all frames)", ("metrics", "distance", "landmark_mm"), "mm", 1),
    ("grasp discrimination (mean over category pairs)",
     ("metrics", "grasp_discrimination", "mean_share"), "× target separation", 2),
    ("grip effort MAE", ("effort", "mae"), "share of max grip", 3),
    ("grip effort correlation", ("effort", "pearson_r"), "Pearson r", 2),
    ("lag", ("metrics", "lag", "lag_ms"), "ms", 0),
    ("velocity pred/label", ("metrics", "smoothness", "velocity_ratio"), "×", 2),
    ("jerk pred/label", ("metrics", "smoothness", "jerk_ratio"), "×", 2),
    ("drift", ("metrics", "drift", "slope_rad_per_min"), "rad/min", 4),
    ("eval speed", ("speed", "x_realtime"), "× real time", 0),
)


def lookup(entry: dict, path: Iterable[str]):
    """entry[path[0]][path[1]]…, or None where any key is missing."""
    node = entry
    for key in path:
        if not isinstance(node, dict) or key not in node:
            return None
        node = node[key]
    return node


def fmt(value, digits: int = 4) -> str:
    """A number for a table cell; a dash for missing values."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    return f"{value:.{digits}f}"


def _entries(results: EvalResults) -> list[dict]:
    """Each model's results as plain data, for the tables that walk them by path."""
    return [m.to_dict() for m in results.models]


def headline_rows(results: EvalResults) -> list[tuple[str, str, list[str]]]:
    """(metric, unit, one cell per model) for the summary table."""
    rows = []
    entries = _entries(results)
    for label, path, unit, digits in HEADLINE:
        cells = [fmt(lookup(m, path), digits) for m in entries]
        if all(c == "–" for c in cells):
            continue
        rows.append((label, unit, cells))
    return rows


TARGETS = (("grasp MAE ≤ 0.09 rad", ("metrics", "per_task", "grasp", "mae_rad"), 0.09),
                ("in-hand rotation MAE ≤ 0.15 rad", ("metrics", "per_task", "rotate", "mae_rad"),
                 0.15))
BELOW_RIDGE = 0.30


def target_rows(results: EvalResults) -> list[tuple[str, str, str]]:
    """(target, value, met) of the accuracy targets for the main model.

    The "below ridge" rows need a ridge baseline among the models; they compare active-frame,
    grasp, rotation and free-motion MAE (all active frames): 1 − model / ridge ≥ 30 %.
    """
    main, *others = _entries(results)
    rows = []
    path: tuple[str, ...]
    for label, path, limit in TARGETS:
        v = lookup(main, path)
        if v is not None and math.isfinite(v):
            rows.append((label, fmt(v, 4), "yes" if v <= limit else "no"))
    ridge = next((m for m in others if m["kind"] == "ridge"), None)
    if ridge is not None:
        for label, path in (("active-frame", ("metrics", "active", "mae_rad")),
                            ("grasp", ("metrics", "per_task", "grasp", "mae_rad")),
                            ("rotation", ("metrics", "per_task", "rotate", "mae_rad")),
                            ("free motion", ("metrics", "per_task", "free", "mae_rad"))):
            a, b = lookup(main, path), lookup(ridge, path)
            if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
                continue
            below = 1.0 - a / b
            rows.append((f"{label} MAE ≥ 30 % below ridge", f"{100 * below:.1f} %",
                         "yes" if below >= BELOW_RIDGE else "no"))
    return rows


def breakdown_rows(results: EvalResults, key: str) -> list[tuple[str, list[str]]]:
    """Rows of one breakdown (per_finger_rad, per_group_rad, per_joint_rad, per_task, …)."""
    names: list[str] = []
    for m in results.models:
        for name in (m.metrics.get(key) or {}):
            if name not in names:
                names.append(name)
    rows = []
    for name in names:
        cells = []
        for m in results.models:
            v = (m.metrics.get(key) or {}).get(name)
            if isinstance(v, dict):
                v = v.get("mae_rad")
            cells.append(fmt(v, 4))
        rows.append((name, cells))
    return rows


# ----------------------------------------------------------------------------- writing


def write_metrics_json(results: EvalResults, path: Path) -> Path:
    path.write_text(results.to_json())
    return path


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _sections(results: EvalResults) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, header, rows) of every table, shared by the Markdown and HTML renderers."""
    models = [m.name for m in results.models]
    out = [("Summary", ["metric", "unit", *models],
            [[a, u, *c] for a, u, c in headline_rows(results)])]
    targets = target_rows(results)
    if targets:
        out.append((f"Targets (active frames), {models[0]}", ["target", "value", "met"],
                    [list(t) for t in targets]))
    for key, title in (("per_task", "By task (MAE, rad)"),
                       ("per_category", "By object category (MAE, rad)"),
                       ("per_phase", "By grasp phase (MAE, rad)"),
                       ("per_finger_rad", "By finger (MAE, rad)"),
                       ("per_group_rad", "By joint group (MAE, rad)"),
                       ("per_joint_rad", "By joint (MAE, rad)")):
        rows = breakdown_rows(results, key)
        if rows:
            out.append((title, ["subset", *models], [[n, *c] for n, c in rows]))
    out.append(("Grip effort (share of the maximal grip)", ["metric", *models],
                effort_rows(results)))
    sess_rows = []
    for s in results.sessions:
        row = [s.session_id or Path(s.path).name, str(s.subject_id), fmt(s.duration_s, 1),
               str(s.valid_frames)]
        for m in results.models:
            score = {p.path: p for p in m.per_session}.get(s.path)
            row.append(fmt(None if score is None else score.active_mae_rad, 4))
        sess_rows.append(row)
    out.append(("Sessions (active-frame MAE, rad)",
                ["session", "subject", "duration (s)", "valid frames", *models], sess_rows))
    return out


def effort_rows(results: EvalResults) -> list[list[str]]:
    """The effort table: MAE and Pearson r overall and per active task for each model, and
    for a model or data without effort, a note saying why instead of numbers."""
    entries = [dict(m.effort) for m in results.models]
    rows = []
    for title, path in (("MAE", ("mae",)), ("Pearson r", ("pearson_r",)),
                        ("frames", ("frames",))):
        rows.append([f"all: {title}", *[fmt(lookup(e, path)) if e.get("available") else "n/a"
                                        for e in entries]])
    for task in ("grasp", "rotate", "free"):
        for title, key in (("MAE", "mae"), ("Pearson r", "pearson_r")):
            rows.append([f"{task}: {title}", *[
                fmt(lookup(e, ("per_task", task, key))) if e.get("available") else "n/a"
                for e in entries]])
    if not all(e.get("available") for e in entries):
        rows.append(["note", *[("" if e.get("available") else str(e.get("reason", "")))
                               for e in entries]])
    return rows


def _intro_lines(results: EvalResults) -> list[str]:
    lines = [
        f"Mode: **{results.mode}** · sessions: {len(results.sessions)} · "
        f"labels: `{results.label_topic}` · frames evaluated at "
        f"{fmt(results.frame_rate_hz, 1)} Hz",
    ]
    for m in results.models:
        lines.append(f"- **{m.name}** ({m.kind}): `{m.checkpoint}`"
                     + training_note(m.training) + scored_note(m.frames))
    lines.append("")
    lines.append("Definitions: docs/metrics.md (pooled L1 over valid samples; distances via the "
                 "robot's forward kinematics).")
    return lines


def scored_note(frames: FrameCounts | None) -> str:
    """'; scored N of M labelled frames (…)': what the metrics are computed on."""
    if frames is None:
        return ""
    left = [f"{n} with {what}" for n, what in
            ((frames.nonfinite_prediction, "NaN/inf predictions"),
             (frames.nonfinite_emg, "NaN/inf EMG")) if n]
    return (f"; scored {frames.scored} of {frames.labelled} labelled frames"
            + (f" (left out: {', '.join(left)})" if left else ""))


def training_note(training: TrainingProvenance | None) -> str:
    """' — trained on …' from a model's recorded provenance ('' when it has none)."""
    if training is None or not training.split_mode:
        return ""
    sessions = training.sessions or {}
    parts = [f"{len(sessions.get('train') or [])} training session(s)"]
    if training.subjects:
        parts.append(f"{len(training.subjects)} subject(s)")
    mode = training.split_mode
    parts.append({"time": f"validation: last {fmt(100 * (training.val_fraction or 0), 0)}"
                          " % of every session",
                  "session": f"validation: whole session(s) {', '.join(sessions.get('val') or [])}",
                  "manifest": "validation: manifest split",
                  "none": "no validation split"}.get(mode, f"split {mode}"))
    if training.train_frames:
        parts.append(f"{training.train_frames} labelled training frames")
    if training.ridge is not None and training.ridge.alpha is not None:
        parts.append(ridge_penalty_note(training.ridge.alpha, training.ridge.folds))
    return " — " + ", ".join(parts)


def write_markdown(results: EvalResults, figures: dict[str, Path], path: Path) -> Path:
    parts = ["# DexEMG evaluation report", "", *_intro_lines(results), ""]
    for title, header, rows in _sections(results):
        parts += [f"## {title}", "", _md_table(header, rows), ""]
    if figures:
        parts.append("## Figures")
        parts.append("")
        for name, fig in figures.items():
            parts += [f"### {name.replace('_', ' ')}", "", f"![{name}]({fig.name})", ""]
    path.write_text("\n".join(parts))
    return path


_CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right;font-size:13px}
th{background:#f0f3f7} td:first-child,th:first-child{text-align:left}
img{max-width:100%;border:1px solid #ddd;margin:0.3em 0 1em}
code{background:#f4f4f4;padding:0 3px}
"""


def write_html(results: EvalResults, figures: dict[str, Path], path: Path) -> Path:
    """One HTML file with every figure embedded as base64 PNG (opens anywhere, offline)."""
    esc = html.escape
    body = ["<h1>DexEMG evaluation report</h1>"]
    m0 = _intro_lines(results)
    body.append(f"<p>{esc(m0[0]).replace('**', '')}</p><ul>")
    for m in results.models:
        body.append(f"<li><b>{esc(m.name)}</b> ({esc(m.kind)}): "
                    f"<code>{esc(str(m.checkpoint))}</code>"
                    f"{esc(training_note(m.training))}"
                    f"{esc(scored_note(m.frames))}</li>")
    body.append("</ul><p>Definitions: docs/metrics.md.</p>")
    for title, header, rows in _sections(results):
        body.append(f"<h2>{esc(title)}</h2><table><tr>"
                    + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>")
        for r in rows:
            body.append("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>")
        body.append("</table>")
    if figures:
        body.append("<h2>Figures</h2>")
        for name, fig in figures.items():
            data = base64.b64encode(fig.read_bytes()).decode("ascii")
            body.append(f"<h3>{esc(name.replace('_', ' '))}</h3>"
                        f'<img alt="{esc(name)}" src="data:image/png;base64,{data}">')
    doc = ("<!DOCTYPE html><html><head><meta charset=\"utf-8\">"
           f"<title>DexEMG evaluation</title><style>{_CSS}</style></head><body>"
           + "\n".join(body) + "</body></html>\n")
    path.write_text(doc, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- comparing


@dataclass(frozen=True)
class Difference:
    """One metric in two reports: values, B − A, and the relative change (B − A) / |A|."""

    metric: str
    a: float | None
    b: float | None
    delta: float | None
    relative: float | None


def load_report(report_dir: str | Path) -> dict:
    """metrics.json of a report folder (or the file itself)."""
    p = Path(report_dir)
    if p.is_dir():
        p = p / "metrics.json"
    if not p.is_file():
        raise DexemgError(f"{p} not found; pass a folder written by `dexemg eval -o`")
    try:
        data = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DexemgError(f"{p} is not a valid metrics.json: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != REPORT_FORMAT:
        raise DexemgError(f"{p} is not a dexemg evaluation report ({REPORT_FORMAT})")
    return data


def flatten_scalars(node, prefix: str = "") -> dict[str, float]:
    """Every numeric leaf as `a.b.c` → value (lists and strings skipped)."""
    out: dict[str, float] = {}
    if isinstance(node, dict):
        for k, v in node.items():
            out.update(flatten_scalars(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        out[prefix] = float(node)
    elif node is None:
        out[prefix] = math.nan
    return out


def compare_reports(report_a: dict, report_b: dict) -> list[tuple[str, list[Difference]]]:
    """Per model (matched by name, else first with first): every shared metric, A vs B."""
    names_a = [m["name"] for m in report_a["models"]]
    names_b = [m["name"] for m in report_b["models"]]
    pairs = [(n, names_a.index(n), names_b.index(n)) for n in names_a if n in names_b]
    if not pairs:
        pairs = [(f"{names_a[0]} vs {names_b[0]}", 0, 0)]
    out = []
    for name, ia, ib in pairs:
        fa = flatten_scalars({k: report_a["models"][ia].get(k) for k in ("metrics", "speed")})
        fb = flatten_scalars({k: report_b["models"][ib].get(k) for k in ("metrics", "speed")})
        diffs = []
        for key in [k for k in fa if k in fb] + [k for k in fb if k not in fa]:
            a = fa.get(key, math.nan)
            b = fb.get(key, math.nan)
            a_v = a if math.isfinite(a) else None
            b_v = b if math.isfinite(b) else None
            delta = b - a if a_v is not None and b_v is not None else None
            rel = delta / abs(a) if delta is not None and a != 0 else None
            diffs.append(Difference(key, a_v, b_v, delta, rel))
        out.append((name, diffs))
    return out

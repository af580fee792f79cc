"""The benchmark table in the published layout: JSON, Markdown and a PNG figure.

Rows: condition (trained objects, unseen objects, novel scenes), one row per controller so
oracle and EMG sit side by side; columns: SR and DR per category (and the crush rate of a
category with fragile objects), then overall.
"""

from __future__ import annotations

import json
from pathlib import Path

from dexemg_cli.io_utils import atomic_outputs, make_output_dir, removed_on_failure
from dexemg_cli.sim.bench import BenchResult
from dexemg_cli.sim.objects import OBJECTS
from dexemg_cli.sim.stats import interval_text

CONDITION_LABELS = {
    "trained": "Trained objects",
    "unseen": "Unseen objects",
    "novel": "Novel scenes",
}


def rows(result: BenchResult) -> list[dict]:
    """One dict per (condition, controller): label plus (SR, DR) per category and overall."""
    table = result.table()
    out = []
    for cond in result.config.conditions:
        for ctrl in result.controllers():
            cells = table[ctrl][cond]
            out.append({
                "condition": cond,
                "controller": ctrl,
                "cells": {k: (c.success_rate, c.drop_rate, c.trials, c.successes)
                          for k, c in cells.items()},
            })
    return out


def markdown(result: BenchResult) -> str:
    """The table as GitHub Markdown: SR with its 95 % interval and DR per cell; a cell marked
    † differs from the oracle's, ‡ from the glove's (Fisher's exact test, p < 0.05); then the
    overall comparisons with their p-values."""
    table = result.table()
    cats = list(result.config.categories) + ["overall"]
    crushable = {o.category for o in OBJECTS if o.crush_force_n is not None}
    marks: dict[tuple[str, str, str], str] = {}  # (control, condition, category) → marks
    for c in result.comparisons():
        if c.differs:
            marks.setdefault((c.a, c.condition, c.category), "")
            marks[(c.a, c.condition, c.category)] += "†" if c.b == "oracle" else "‡"
    head = "| condition | control | " + " | ".join(
        f"{c} SR | {c} DR" + (f" | {c} crush" if c in crushable else "") for c in cats) + " |"
    rule = "|---|---|" + "".join("---:|---:|" + ("---:|" if c in crushable else "")
                                 for c in cats)
    lines = [head, rule]
    for cond in result.config.conditions:
        for ctrl in result.controllers():
            cells = []
            for cat in cats:
                cell = table[ctrl][cond][cat]
                mark = marks.get((ctrl, cond, cat), "")
                cells.append(f"{interval_text(cell.successes, cell.trials)}{mark} | "
                             f"{cell.drop_rate:.0%}" + (
                                 f" | {interval_text(cell.crushes, cell.trials)}"
                                 if cat in crushable else ""))
            lines.append(f"| {CONDITION_LABELS[cond]} | {ctrl} | {' | '.join(cells)} |")
    lines.append("")
    lines.append(
        f"{result.config.trials} trials per category and condition; SR = placed in the "
        "target / trials, with its 95 % Wilson interval in brackets; DR = dropped after a "
        "grasp / grasped trials"
        + ("; crush = crushed / trials" if crushable & set(cats) else "")
        + ". † differs from the oracle, ‡ from the glove (Fisher's exact "
        "test, two-sided, p < 0.05). "
        f"Simulation speed {result.speed_x_realtime():.1f}x real time."
    )
    overall = [c for c in result.comparisons() if c.category == "overall"]
    if overall:
        lines += ["", "| condition | row | against | SR | SR | p (Fisher) | differ |",
                  "|---|---|---|---:|---:|---:|---|"]
        for c in overall:
            lines.append(f"| {CONDITION_LABELS[c.condition]} | {c.a} | {c.b} | "
                         f"{c.successes_a}/{c.trials_a} | {c.successes_b}/{c.trials_b} | "
                         f"{c.p_value:.3g} | {'yes' if c.differs else 'no'} |")
    return "\n".join(lines) + "\n"


# One colour per control, distinct up to eight rows (a colour-blind-safe set): the loop tables
# have six (oracle, error replay, glove, and three EMG controls), and a repeated colour would
# make two rows read as one.
CONTROL_COLOURS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00",
                   "#7F7F7F", "#F0E442")


def plot(result: BenchResult, path: Path) -> None:
    """Grouped bars per category, one column per condition: SR on top, DR below.

    A bare `Figure` on the Agg canvas, as the other report figures: no pyplot state."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    table = result.table()
    conds = list(result.config.conditions)
    cats = list(result.config.categories) + ["overall"]
    ctrls = result.controllers()
    fig = Figure(figsize=(4.2 * len(conds), 5.2))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, len(conds), sharey=True, sharex=True, squeeze=False)
    width = 0.8 / max(1, len(ctrls))
    colours: list = list(CONTROL_COLOURS)
    if len(ctrls) > len(colours):  # more rows than the set: twenty distinct colours
        from matplotlib import colormaps

        colours = [colormaps["tab20"](i) for i in range(20)]
    x = np.arange(len(cats))
    for col, cond in enumerate(conds):
        for row, (metric, label) in enumerate((("success_rate", "SR (%)"),
                                               ("drop_rate", "DR (%)"))):
            ax = axes[row][col]
            for i, ctrl in enumerate(ctrls):
                cells = [table[ctrl][cond][c] for c in cats]
                values = np.array([getattr(c, metric) * 100 for c in cells])
                offset = (i - (len(ctrls) - 1) / 2) * width
                err = None
                if metric == "success_rate":  # the 95 % Wilson interval as the error bar
                    ci = np.array([c.sr_ci95 for c in cells]).T * 100
                    err = np.clip([values - ci[0], ci[1] - values], 0, None)
                ax.bar(x + offset, values, width, color=colours[i % len(colours)], label=ctrl,
                       yerr=err, error_kw={"elinewidth": 0.7, "capsize": 1.5})
            ax.set_ylim(0, 105)
            ax.grid(axis="y", alpha=0.3)
            if row == 0:
                ax.set_title(CONDITION_LABELS[cond])
            if col == 0:
                ax.set_ylabel(label)
            ax.set_xticks(x, cats, rotation=30, ha="right")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=min(len(ctrls), 8),
               frameon=False)  # below the panels: inside one it hides bars
    per_cell = {ctrl: table[ctrl][conds[0]][cats[0]].trials for ctrl in ctrls}
    counts = sorted(set(per_cell.values()), reverse=True)
    groups = [f"{n} ({', '.join(c for c in ctrls if per_cell[c] == n)})" for n in counts]
    trials = (f"{counts[0]} trials per cell" if len(counts) == 1
              else "trials per cell: " + ", ".join(groups))
    fig.suptitle(f"Grasp-and-place, {trials} (SR bars: 95 % Wilson interval)", fontsize=10)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    fig.savefig(path, dpi=120, format="png")


def write_reports(result: BenchResult, out_dir: Path, force: bool = False,
                  extra: dict | None = None) -> dict[str, Path]:
    """bench.json, bench.md and bench.png in `out_dir` (never overwritten without force)."""
    paths = {"json": out_dir / "bench.json", "markdown": out_dir / "bench.md",
             "png": out_dir / "bench.png"}
    payload = result.to_json()
    if extra:
        payload.update(extra)
    with removed_on_failure(out_dir):
        make_output_dir(out_dir)
        with atomic_outputs(list(paths.values()), force) as (json_tmp, md_tmp, png_tmp):
            json_tmp.write_text(json.dumps(payload, indent=2) + "\n")
            md_tmp.write_text(markdown(result))
            plot(result, png_tmp)
    return paths

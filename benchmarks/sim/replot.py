"""Redraw the PNG of stored grasp tables with today's plot, and two tables side by side.

Why: the figure of a `sim_bench.py` run is drawn when it runs, so tables run by different
versions are drawn differently; to show an old and a new table side by side they are drawn
again, from their stored trials, by one plot (`sim.bench_report.plot`). Nothing is simulated.

    cd benchmarks/results/sim && ../../../.venv/bin/python ../../sim/replot.py \
        sim_bench.retrained_wrap.json sim_bench.retrained_pinky.json -o sim_bench.wrap_vs_pinky.png

Each input's PNG is redrawn beside it (`<name>.png`); with `-o`, the inputs are also stacked
top to bottom in one image, each under its file name.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402


def stored_result(path: Path):
    """A BenchResult rebuilt from a sim_bench JSON's config and trials (loop details aside)."""
    from dexemg_cli.sim.bench import BenchResult
    from dexemg_cli.sim.bench_types import BenchConfig, TrialResult

    doc = json.loads(path.read_text())
    config_fields = {f.name for f in dataclasses.fields(BenchConfig)}
    cfg = {k: tuple(v) if isinstance(v, list) else v
           for k, v in doc["config"].items() if k in config_fields}
    trial_fields = {f.name for f in dataclasses.fields(TrialResult)}
    trials = [TrialResult(**{k: v for k, v in t.items() if k in trial_fields})
              for t in doc["trials"]]
    return BenchResult(BenchConfig(**cfg), trials)


def stack(images: list[Path], titles: list[str], out: Path) -> None:
    """The images one above the other, each under its title, in one PNG."""
    import matplotlib.image as mpimg
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arrays = [mpimg.imread(str(p)) for p in images]
    width = max(a.shape[1] for a in arrays)
    heights = [a.shape[0] for a in arrays]
    fig = Figure(figsize=(width / 120, (sum(heights) + 40 * len(arrays)) / 120))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(arrays), 1, squeeze=False,
                        gridspec_kw={"height_ratios": heights})
    for ax, a, title in zip(axes[:, 0], arrays, titles, strict=True):
        ax.imshow(a)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    common.write_png(out, fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tables", type=Path, nargs="+", help="sim_bench JSON files")
    ap.add_argument("-o", "--output", type=Path, default=None,
                    help="also stack them in this PNG")
    args = ap.parse_args()
    from dexemg_cli.sim.bench_report import plot

    pngs = []
    for path in args.tables:
        png = path.with_suffix(".png")
        plot(stored_result(path), png)
        pngs.append(png)
        print(f"redrew {common.project_path(png)}")
    if args.output is not None:
        stack(pngs, [common.project_path(p) for p in args.tables], args.output)
        print(f"wrote {common.project_path(args.output)}")


if __name__ == "__main__":
    main()

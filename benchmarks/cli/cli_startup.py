"""CLI start-up benchmark: `dexemg --help`, `dexemg info FILE` and `dexemg doctor FILE` against the
bare cost of `python -c "import typer, rich"`, all measured in this run on this machine.

Each command runs N times as a fresh process, all commands round-robin; the table shows the
best and median wall time, the least CPU time (user + system), the peak resident memory of the
best run, and the ratios of the best wall time and of the CPU time to the baseline's (CPU time
is the steadier figure on a shared machine). The `dexemg` rows run the console script's module
(`python -m dexemg_cli`) with the package's bytecode compiled, as an installed package has it.
References bound what a typer CLI can reach: a one-command typer app printing `--help`
(typer's rich help formatter), the same app parsing one `Path` argument (typer coerces every
non-flag parameter through pydantic), `info FILE` forced through typer instead of the
launcher's fast path, and importing only the libraries any session read needs (the floor of
`info` and `doctor` on this machine). The target is each `dexemg` command
within 2x the `import typer, rich` baseline.

    .venv/bin/python benchmarks/cli/cli_startup.py               # 15 runs each
    .venv/bin/python benchmarks/cli/cli_startup.py --runs 5 --src OLD_CHECKOUT/src --variant before
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402
from benchmarks.common import project_path  # noqa: E402

ROOT = common.ROOT
TARGET_RATIO = 2.0

_TYPER_APP = """
import sys
from pathlib import Path
import typer
app = typer.Typer(rich_markup_mode="rich")
@app.command()
def show(file: Path = typer.Argument(..., help="A file.")) -> None:
    "Print the file's size."
    print(file.stat().st_size)
@app.command()
def other() -> None:
    "A second command, so typer builds a group."
app()
"""


# What reading any session needs before the first byte: numpy (arrays), protobuf (the topics'
# schemas), the MCAP reader with zstd, and rich's console (the output); OpenBLAS held to one
# thread, as the launcher does for info and doctor.
_READ_LIBRARIES = ("import os; os.environ['OPENBLAS_NUM_THREADS'] = '1'; import numpy, zstandard, "
                   "mcap.reader, google.protobuf.descriptor_pb2, rich.console, rich.table")


def _run_once(argv: list[str], env: dict[str, str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MiB) of one fresh process, from its own rusage."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall_s = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.stderr:
        proc.stderr.close()
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}: {err.strip()}")
    return wall_s, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def measure(cases: dict[str, list[str]], env: dict[str, str], runs: int) -> dict[str, dict]:
    """Best and median of `runs` fresh processes per case, taken round-robin so that a burst of
    load on a shared machine hits every case alike (one unmeasured warm-up each for the file
    cache)."""
    for argv in cases.values():
        _run_once(argv, env)
    samples: dict[str, list[tuple[float, float, float]]] = {name: [] for name in cases}
    for _ in range(runs):
        for name, argv in cases.items():
            samples[name].append(_run_once(argv, env))
    out = {}
    for name, runs_of in samples.items():
        best = min(runs_of)
        out[name] = {
            "wall_best_s": best[0],
            "wall_median_s": statistics.median(s[0] for s in runs_of),
            "cpu_s": min(s[1] for s in runs_of),
            "max_rss_mib": best[2],
        }
    return out


def _session_file(tmp: Path, env: dict[str, str]) -> Path:
    """A small synthetic session recorded by the CLI itself (the file `info`/`doctor` read)."""
    path = tmp / "s.mcap"
    subprocess.run([sys.executable, "-m", "dexemg_cli.cli", "-q", "record", "--source", "synthetic",
                    "--duration", "10s", "-o", str(path)],
                   env=env, check=True, capture_output=True)
    return path


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "3 runs per command")
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--src", type=Path, default=ROOT / "src",
                    help="Source tree to measure (e.g. an older checkout's src/ with "
                         "--variant before).")
    args = common.parse(ap, {"runs": 3})
    out = common.results_path(__file__, variant=common.default_variant(args))
    env = dict(os.environ, PYTHONPATH=str(args.src.resolve()))
    # Measure what an installed package costs: pip compiles a wheel's bytecode at install time
    # and an editable install writes __pycache__ on first import, so the warm-up run may write
    # it here too (a shell that sets PYTHONDONTWRITEBYTECODE would otherwise recompile every
    # module of the package on every start).
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        session = _session_file(tmp, env)
        app = tmp / "typer_app.py"
        app.write_text(_TYPER_APP)
        # The `dexemg` console script's module (`python -m dexemg_cli`); older trees had none.
        entry = "dexemg_cli" if (args.src / "dexemg_cli" / "__main__.py").exists() else \
            "dexemg_cli.cli"
        cases = {
            "baseline: import typer, rich": [py, "-c", "import typer, rich"],
            "reference: typer app --help": [py, str(app), "--help"],
            "reference: typer app show FILE": [py, str(app), "show", str(session)],
            "reference: info FILE via typer": [py, "-m", "dexemg_cli.cli", "info", str(session)],
            "reference: import session-read libraries": [py, "-c", _READ_LIBRARIES],
            "dexemg --help": [py, "-m", entry, "--help"],
            "dexemg info FILE": [py, "-m", entry, "info", str(session)],
            "dexemg doctor FILE": [py, "-m", entry, "doctor", str(session)],
        }
        results = measure(cases, env, args.runs)
    base = results["baseline: import typer, rich"]["wall_best_s"]
    base_cpu = results["baseline: import typer, rich"]["cpu_s"]
    print(f"{'command':42s} {'best s':>8s} {'median s':>9s} {'CPU s':>7s} {'RSS MiB':>8s} "
          f"{'x base':>7s} {'x CPU':>6s}")
    for name, r in results.items():
        r["ratio_to_baseline"] = r["wall_best_s"] / base
        r["cpu_ratio_to_baseline"] = r["cpu_s"] / base_cpu
        print(f"{name:42s} {r['wall_best_s']:8.3f} {r['wall_median_s']:9.3f} {r['cpu_s']:7.3f} "
              f"{r['max_rss_mib']:8.1f} {r['ratio_to_baseline']:7.2f} "
              f"{r['cpu_ratio_to_baseline']:6.2f}")
    met = {name: r["ratio_to_baseline"] <= TARGET_RATIO
           for name, r in results.items() if name.startswith("dexemg")}
    print("within 2x baseline: " + ", ".join(f"{k}: {'yes' if v else 'no'}"
                                             for k, v in met.items()))
    common.write_results(out, {
        "runs": args.runs,
        "src": project_path(args.src),
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "target_ratio": TARGET_RATIO,
        "results": results,
        "within_target": met,
    }, started)



if __name__ == "__main__":
    main()

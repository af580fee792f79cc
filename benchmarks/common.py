"""What every benchmark script shares, in one place: where its results go, how they are written
(atomically, with no machine's absolute paths), the provenance block that says which code on
which machine under what load produced them, the `--quick` / `--variant` flags, and the timing
helpers. A figure without its commit, command line and machine cannot be compared with another.

    run = common.start()                      # first thing in main(): clock, load, command line
    common.write_results(common.results_path(__file__, variant=args.variant), doc, run)
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dexemg_cli.sim.emg_draw import EmgUser

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
RESULTS = BENCHMARKS / "results"
# Distribution names of the libraries whose version moves the figures.
LIBRARIES = {"torch": "torch", "mujoco": "mujoco", "pinocchio": "pin", "coal": "coal",
             "osqp": "osqp", "numpy": "numpy"}
VARIANT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
NOT_RECORDED = {"recorded": False, "note": "written before provenance was recorded"}


def project_path(path: str | Path) -> str:
    """`path` relative to the project root when it lies inside it, else its file name."""
    resolved = Path(path).resolve()
    return str(resolved.relative_to(ROOT)) if resolved.is_relative_to(ROOT) else resolved.name


def area_of(script: str | Path) -> str:
    """The area folder of a script under benchmarks/ ('' for a script at the top)."""
    rel = Path(script).resolve().parent.relative_to(BENCHMARKS)
    return rel.as_posix() if rel.parts else ""


def results_path(script: str | Path, name: str | None = None, variant: str | None = None,
                 suffix: str = ".json") -> Path:
    """benchmarks/results/<area>/<name>[.<variant>]<suffix>: the area mirrors the script's folder,
    `name` defaults to the script's stem, and a variant is a dotted suffix, never a renamed copy."""
    stem = name or Path(script).stem
    if variant:
        if not VARIANT.match(variant):
            raise SystemExit(f"--variant {variant!r}: use letters, digits, '_', '-' or '.'")
        stem = f"{stem}.{variant}"
    return RESULTS / area_of(script) / f"{stem}{suffix}"


def _command_arg(arg: str) -> str:
    """One command-line argument with any absolute path made project-relative."""
    key, eq, value = arg.partition("=")
    if eq and value.startswith("/"):
        return f"{key}={project_path(value)}"
    return project_path(arg) if arg.startswith("/") else arg


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                             timeout=20, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def commit() -> dict:
    """HEAD's hash and whether the tree had uncommitted changes (results files aside)."""
    head = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--", ".", ":!benchmarks/results")
    return {"commit": head, "dirty": bool(status) if status is not None else None}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        return round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        return None


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine() -> dict:
    """CPU, cores, memory, OS, Python and the versions of the libraries behind the figures."""
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "memory_gib": _memory_gib(),
            "os": platform.platform(), "python": platform.python_version(),
            "libraries": {name: _version(dist) for name, dist in LIBRARIES.items()}}


def load_average() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


@dataclass(frozen=True)
class Run:
    """What is known at a benchmark's start: its command line, clock and load."""

    command: tuple[str, ...]
    started_utc: str
    t0_s: float
    load_start: list[float] | None


def start(argv: list[str] | None = None) -> Run:
    """Note the command line, the start time and the load before the benchmark runs."""
    argv = sys.argv if argv is None else argv
    return Run(command=tuple(_command_arg(a) for a in argv),
               started_utc=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
               t0_s=time.perf_counter(), load_start=load_average())


def provenance(run: Run) -> dict:
    """The provenance block of a results file written now, at the end of `run`."""
    return {"recorded": True, **commit(), "command": list(run.command), "machine": machine(),
            "load_average_start": run.load_start, "load_average_end": load_average(),
            "started_utc": run.started_utc,
            "duration_s": round(time.perf_counter() - run.t0_s, 2)}


ABSOLUTE = re.compile(r"^(/(work|tmp|home|root|Users|mnt|var|opt|srv)/|[A-Za-z]:\\)")


def absolute_paths(value: object) -> list[str]:
    """Every string in a JSON value that names an absolute path of some machine."""
    if isinstance(value, str):
        return [value] if ABSOLUTE.match(value) else []
    if isinstance(value, dict):
        return [s for k, v in value.items() for s in absolute_paths(k) + absolute_paths(v)]
    if isinstance(value, list):
        return [s for v in value for s in absolute_paths(v)]
    return []


def relative_paths(value: object) -> object:
    """`value` with every absolute path string made project-relative (`project_path`), so that
    an input given as /home/…/model.pt cannot cost a long run its results at the end."""
    if isinstance(value, os.PathLike):
        value = os.fspath(value)
    if isinstance(value, str):
        return project_path(value) if ABSOLUTE.match(value) else value
    if isinstance(value, dict):
        return {relative_paths(k): relative_paths(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [relative_paths(v) for v in value]
    return value


def _as_json(value: object) -> object:
    """What JSON cannot hold as it is: a numpy float as a float, anything else (an enum, a
    numpy integer) as its text."""
    item = getattr(value, "item", None)  # numpy scalars
    if item is not None and isinstance(item(), float):
        return item()
    return str(value)


def write_results(path: str | Path, doc: dict, run: Run, indent: int = 2,
                  ensure_ascii: bool = True) -> Path:
    """Write `doc` with its provenance block to `path` atomically (a temp file, then a rename).
    Absolute paths (strings or path objects) are recorded relative to the project: results
    travel between machines. Numpy floats are written as numbers, other values JSON has no
    type for (enums, numpy integers) as their text.
    `indent` and `ensure_ascii` keep each script's earlier JSON layout."""
    from dexemg_cli.io_utils import write_text_atomic

    doc = relative_paths(doc)  # type: ignore[assignment]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps({**doc, "provenance": provenance(run)}, indent=indent,
                      ensure_ascii=ensure_ascii, default=_as_json) + "\n"
    write_text_atomic(path, text, force=True)
    print(f"wrote {project_path(path)}", file=sys.stderr)
    return path


def write_text(path: str | Path, text: str) -> Path:
    """A companion file (a Markdown table) next to the results, written atomically."""
    from dexemg_cli.io_utils import write_text_atomic

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text_atomic(path, text, force=True)


def write_png(path: str | Path, fig, dpi: int = 120) -> Path:
    """A matplotlib figure as a PNG beside the results, written atomically (a temp file in
    the same folder, then a rename)."""
    import tempfile

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".png", delete=False) as tmp:
        fig.savefig(tmp.name, dpi=dpi, format="png")
    return Path(tmp.name).replace(path)


def write_report(script: str | Path, doc: dict, run: Run, markdown: str) -> Path:
    """A benchmark's results JSON (default name, `write_results`) and its Markdown table beside
    it (.md), the table also printed."""
    out = write_results(results_path(script), doc, run)
    write_text(out.with_suffix(".md"), markdown)
    print(markdown)
    return out


def parser(doc: str | None, quick: str) -> argparse.ArgumentParser:
    """An argument parser with the two flags every benchmark takes. `quick` says what --quick
    shrinks (it must finish in a minute or two on two shared cores)."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    ap.add_argument("--quick", action="store_true", help=f"a short run: {quick}")
    ap.add_argument("--variant", default=None, metavar="NAME",
                    help="write results/<area>/<name>.NAME.json instead of the default file")
    return ap


def parse(ap: argparse.ArgumentParser, quick: dict | None = None,
          argv: list[str] | None = None) -> argparse.Namespace:
    """Parse, then with --quick replace each option in `quick` the user left at its default."""
    args = ap.parse_args(argv)
    if args.quick:
        for key, value in (quick or {}).items():
            if getattr(args, key) == ap.get_default(key):
                setattr(args, key, value)
    return args


def emg_user(ap: argparse.ArgumentParser, text: str | None) -> EmgUser:
    """An --emg-user USER[:SESSION] value as the loop rows' `EmgUser` (None: the benchmark
    preset's held-out user 3, session 0); a bad value is the parser's one-line error."""
    from dexemg_cli.errors import DexemgError
    from dexemg_cli.sim.emg_draw import EmgUser

    try:
        return EmgUser() if text is None else EmgUser.parse(text)
    except DexemgError as err:
        ap.error(str(err))


def default_variant(args: argparse.Namespace) -> str | None:
    """The results variant: the one asked for, else 'quick' for a --quick run, so that a short
    run never overwrites the full figures."""
    return args.variant or ("quick" if args.quick else None)


def times_s(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall times of `repeats` calls of `fn`, in seconds."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def median_s(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of `repeats` calls of `fn`, in seconds."""
    return statistics.median(times_s(fn, repeats))


def best_s(fn: Callable[[], object], repeats: int) -> float:
    """Best (least disturbed) wall time of `repeats` calls of `fn`, in seconds."""
    return min(times_s(fn, repeats))


def _label_one(paths: tuple[str, str]) -> str:
    from dexemg_cli.retarget.pipeline import retarget_session

    retarget_session(paths[0], paths[1], force=True)
    return paths[1]


def label_sessions(entries: list[dict], folder: Path, workers: int) -> float:
    """Add /robot/joint_targets to every session (the `dexemg retarget` library), in `workers`
    processes; sets each entry's "labelled" path and returns the seconds it took. The training
    benchmarks share it so that they score the same labels."""
    from concurrent.futures import ProcessPoolExecutor

    t0 = time.perf_counter()
    jobs = [(e["path"], str(folder / f"{Path(e['path']).stem}.labelled.mcap")) for e in entries]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for e, out in zip(entries, pool.map(_label_one, jobs), strict=True):
            e["labelled"] = out
    return time.perf_counter() - t0

"""Full disks and racing writers across every command that writes: how many end cleanly.

Each writing command runs in a child process under a file-size limit (`RLIMIT_FSIZE`: the
kernel refuses the write that passes it, as a full disk does) at several limits, so the
refusal lands at different points of the output; then pairs of processes write one output at
once. An outcome is clean when the command either succeeded whole or failed with exit 2 and
one `error:` line giving the reason, left nothing behind (a recording: only its own
`.partial`) and changed no input. Writes benchmarks/results/cli/output_faults.json.

    .venv/bin/python benchmarks/cli/output_faults.py                   # this checkout
    .venv/bin/python benchmarks/cli/output_faults.py --src OTHER/src --label COMMIT  # other code

The figures before this rule: `git archive 28431ca src | tar -x -C /tmp/base`, then
`--src /tmp/base/src --label 28431ca --variant before`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
sys.path.insert(0, str(ROOT / "src"))

from tests import test_disk_full as disk  # noqa: E402  (the cases and the limited runner)

LIMITS_BYTES = (4096, 262_144)
RACES = {  # output kind → arguments, with {out} for the shared output
    "file (teleop export)": ["teleop", "export", "{ckpt}", "--ticks", "20", "--keep-slower",
                             "-o", "{out}/m.ts"],
    "folder (eval -o)": ["eval", "{labelled}", "--model", "{ckpt}", "--allow-unsegmented",
                         "-o", "{out}/report"],
    "folder (train --force)": ["train", "{labelled}", "--model", "mean", "--force",
                               "--out", "{out}/run"],
    "MCAP (retarget -o)": ["retarget", "{raw}", "-o", "{out}/r.mcap"],
    "MCAP log (teleop --log)": ["teleop", "--model", "{ckpt}", "--emg", "replay:{raw}",
                                "--no-panel", "--log", "{out}/log.mcap"],
}


def classify(result: subprocess.CompletedProcess, out: Path, may_leave: set[str],
             inputs_same: bool) -> str:
    """clean-error, success, or what went wrong."""
    left = {str(p.relative_to(out)) for p in out.rglob("*")}
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:")]
    if not inputs_same:
        return "input changed"
    if result.returncode == 0:
        return "success"
    if result.returncode != 2:
        return f"crash (exit {result.returncode})"
    if "Traceback" in result.stderr:
        return "traceback"
    if len(errors) != 1 or lines[-1] != errors[0]:
        return "not one line"
    if "None" in errors[0] or disk.TOO_LARGE not in errors[0]:
        return "no reason given"
    if not left <= may_leave:
        return "left files behind"
    return "clean error"


def disk_full_matrix(inputs: dict[str, Path], work: Path, env_src: str,
                     limits: tuple[int, ...] = LIMITS_BYTES, cases: int | None = None
                     ) -> list[dict]:
    rows = []
    for limit in limits:
        disk.LIMIT_BYTES = limit
        for command, (template, may_leave) in list(disk.CASES.items())[:cases]:
            out = Path(tempfile.mkdtemp(dir=work))
            names = {k: str(v) for k, v in inputs.items()} | {"out": str(out)}
            before = disk.snapshot(inputs["root"])
            t0 = time.perf_counter()
            disk.SRC = Path(env_src)
            result = disk.run_limited([a.format(**names) for a in template], out)
            outcome = classify(result, out, may_leave, disk.snapshot(inputs["root"]) == before)
            if "rendering unavailable" in result.stderr:
                outcome = "skipped (no offscreen OpenGL)"
            rows.append({"command": command, "limit_bytes": limit, "outcome": outcome,
                         "wall_s": round(time.perf_counter() - t0, 1)})
            print(f"{limit:>8} B  {command:28s} {outcome}", flush=True)
    return rows


def race_matrix(inputs: dict[str, Path], work: Path, env_src: str,
                races: int | None = None) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": env_src, "NO_COLOR": "1", "COLUMNS": "400"}
    rows = []
    for kind, template in list(RACES.items())[:races]:
        out = Path(tempfile.mkdtemp(dir=work))
        names = {k: str(v) for k, v in inputs.items()} | {"out": str(out)}
        args = [sys.executable, "-m", "dexemg_cli", *(a.format(**names) for a in template)]
        procs = [subprocess.Popen(args, cwd=out, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True) for _ in range(2)]
        results = []
        for p in procs:
            _, err = p.communicate(timeout=300)
            results.append((p.returncode, err))
        codes = sorted(rc for rc, _ in results)
        winners = codes.count(0)
        leftovers = sorted(p.name for p in out.iterdir() if p.name.startswith("."))
        forced = "--force" in template
        clean = (winners == 1 or (forced and winners >= 1)) and not leftovers and \
            all(rc == 0 or (rc == 2 and err.count("error:") == 1 and "Traceback" not in err)
                for rc, err in results)
        outcome = "clean" if clean else (
            f"{winners} succeeded" + (f", left {leftovers}" if leftovers else ""))
        rows.append({"output": kind, "exit_codes": codes, "outcome": outcome})
        print(f"race  {kind:28s} exits {codes}: {outcome}", flush=True)
    return rows


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "the first 4 commands at one limit (4096 B), the first race")
    ap.add_argument("--src", default=str(ROOT / "src"),
                    help="the package source the commands run from (default: this checkout)")
    ap.add_argument("--label", default="this checkout",
                    help="what --src is, for the results (e.g. a commit)")
    ap.add_argument("--out", type=Path, default=None,
                    help="results file (default benchmarks/results/.../output_faults.json)")
    args = common.parse(ap)
    limits, cases, races = ((LIMITS_BYTES[0],), 4, 1) if args.quick else (LIMITS_BYTES, None,
                                                                           None)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = work / "inputs"
        root.mkdir()
        from dexemg_cli.hands import wave22
        from tests._emg_sessions import make_session
        from tests.conftest import write_small_session
        from tests.teleop_support import write_checkpoint
        from tests.test_importer import write_emg2pose_file

        inputs = {
            "raw": write_small_session(root / "raw.mcap", seconds=1.0),
            "labelled": make_session(root / "lab.mcap", seed=0, duration_s=6.0,
                                     joint_names=tuple(wave22.joint_names("right"))),
            "ckpt": write_checkpoint(root / "model.pt"),
            "hdf5": write_emg2pose_file(root / "rec.hdf5", seconds=0.5, fail=slice(0, 0)),
            "root": root,
        }
        disk_rows = disk_full_matrix(inputs, work, args.src, limits, cases)
        race_rows = race_matrix(inputs, work, args.src, races)
    ran = [r for r in disk_rows if not r["outcome"].startswith("skipped")]
    summary = {
        "disk_full_runs": len(ran),
        "disk_full_clean": sum(r["outcome"] in ("clean error", "success") for r in ran),
        "disk_full_clean_errors": sum(r["outcome"] == "clean error" for r in ran),
        "races": len(race_rows),
        "races_clean": sum(r["outcome"] == "clean" for r in race_rows),
    }
    payload = {"source": args.label,
               "limits_bytes": list(limits), "summary": summary,
               "disk_full": disk_rows, "races": race_rows}
    common.write_results(args.out or common.results_path(
        __file__, variant=common.default_variant(args)), payload, started)

    print(json.dumps(summary))


if __name__ == "__main__":
    main()

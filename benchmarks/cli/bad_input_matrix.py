"""Bad inputs across every command: each must end in one `error:` line, exit 2, nothing left.

Each case runs `python -m dexemg_cli ARGS` in a child process, in a fresh folder holding a
copy of small real inputs generated here (a session, a retargeted session, a checkpoint, a
checkpoint for another hand, a teleop log, EMG with non-finite rows, an emg2pose file, a URDF,
and broken files: empty, random bytes, truncated). A case passes when the command exits 2,
prints exactly one non-empty line on stderr starting with `error:`, no `Traceback`, leaves no
new file or folder anywhere in its folder and changes no input (SHA-256 before and after).
Writes benchmarks/results/cli/bad_input_matrix.json and prints a summary by command.

    nice -n 10 .venv/bin/python benchmarks/cli/bad_input_matrix.py            # every case
    nice -n 10 .venv/bin/python benchmarks/cli/bad_input_matrix.py --only train  # one command
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT
sys.path.insert(0, str(ROOT / "src"))

TIMEOUT_S = 90.0


@dataclass(frozen=True)
class Case:
    """One bad invocation: `argv` with {name} placeholders for the inputs in the case folder."""

    command: str
    argv: tuple[str, ...]
    why: str


def C(command: str, argv: str, why: str) -> Case:  # noqa: N802 - a table-row constructor
    return Case(command, tuple(argv.split()), why)


CASES: tuple[Case, ...] = (
    # record
    C("record", "record --duration abc -o x.mcap", "non-numeric duration"),
    C("record", "record --duration 0s -o x.mcap", "zero duration"),
    C("record", "record --duration 1s --protocol grasp,juggle -o x.mcap", "unknown task"),
    C("record", "record --duration 1s --hand middle -o x.mcap", "unknown hand side"),
    C("record", "record --duration 1s -o {session}", "existing output without --force"),
    C("record", "record --duration 1s -o missing/x.mcap", "missing output parent"),
    C("record", "record --duration 1s --physiology v9 -o x.mcap", "unknown physiology"),
    C("record", "record --source telepathy --duration 1s -o x.mcap", "unknown source"),
    C("record", "record --preset nope -o out", "unknown preset"),
    C("record", "record --duration 1s --user -1 -o x.mcap", "negative user"),
    C("record", "record --duration 1s --cues missing.toml -o x.mcap", "--cues on a synthetic run"),
    C("record", "record --emg lsl:type=EMG --cues missing.toml -o x.mcap", "missing cues file"),
    C("record", "record --duration 1s --seed 99999999999999999999 -o x.mcap", "huge seed"),
    C("record", "record --preset benchmark --duration 1s -o bench", "--duration with --preset"),
    C("record", "record --preset benchmark --seed 3 --user 2 -o bench",
      "--seed and --user with --preset"),
    # retarget
    C("retarget", "retarget missing.mcap -o x.mcap", "missing session"),
    C("retarget", "retarget {ckpt} -o x.mcap", "checkpoint given as a session"),
    C("retarget", "retarget {random} -o x.mcap", "random bytes"),
    C("retarget", "retarget {empty} -o x.mcap", "empty file"),
    C("retarget", "retarget {trunc} -o x.mcap", "truncated session"),
    C("retarget", "retarget {session} --robot nohand -o x.mcap", "unknown robot"),
    C("retarget", "retarget {session} --config nope -o x.mcap", "unknown config"),
    C("retarget", "retarget {session} --solver nosolver -o x.mcap", "unknown solver"),
    C("retarget", "retarget {session} -o {session} --force", "output is the input"),
    C("retarget", "retarget {session} -o missing/x.mcap", "missing output parent"),
    C("retarget", "retarget {adir} -o x.mcap", "folder as the session"),
    C("retarget", "retarget {session} --robot {random} -o x.mcap", "robot URDF is random bytes"),
    C("retarget", "retarget {session} --config {random} -o x.mcap", "config is random bytes"),
    # train
    C("train", "train missing.mcap --model mean --out run", "missing session"),
    C("train", "train {retargeted} --model transformer --out run", "unknown model"),
    C("train", "train {retargeted} --model mean --out run --time-budget forever",
      "non-numeric time budget"),
    C("train", "train {retargeted} --out run --device tpu", "unknown device"),
    C("train", "train {ckpt} --model mean --out run", "checkpoint given as a session"),
    C("train", "train {retargeted} --model mean --out missing/run", "missing output parent"),
    C("train", "train {random} --model mean --out run", "random bytes"),
    C("train", "train {retargeted} --model mean --out run --config {random}",
      "config is random bytes"),
    C("train", "train --model mean --out run", "no data"),
    C("train", "train {retargeted} --resume --out run", "resume a run that does not exist"),
    C("train", "train {session} --model mean --out run", "session without joint targets"),
    C("train", "train {nan_retargeted} --model ridge --out run", "EMG NaN on half the rows"),
    C("train", "train {inf_retargeted} --model ridge --out run", "EMG inf on half the rows"),
    C("train", "train {retargeted} --model mean --out run --epochs 1000000000", "huge epochs"),
    # eval
    C("eval", "eval {retargeted} --model missing.pt -o rep", "missing checkpoint"),
    C("eval", "eval {retargeted} --model {random} -o rep", "random bytes as checkpoint"),
    C("eval", "eval {retargeted} --model {session} -o rep", "session as checkpoint"),
    C("eval", "eval {ckpt} --model {ckpt} -o rep", "checkpoint as session"),
    C("eval", "eval {retargeted} --model {ckpt} --mode sideways -o rep", "unknown mode"),
    C("eval", "eval {retargeted} --model {other_ckpt} -o rep", "model for another hand"),
    C("eval", "eval {session} --model {ckpt} -o rep", "session without joint targets"),
    C("eval", "eval {nan_retargeted} --model {ckpt} -o rep", "EMG NaN on half the rows"),
    C("eval", "eval {retargeted} --model {ckpt} -o {adir}", "existing report without --force"),
    C("eval", "eval {retargeted} --model {ckpt} --urdf {random} -o rep", "URDF is random bytes"),
    C("eval", "eval {retargeted} --model {ckpt} --baseline {random} -o rep",
      "baseline is random bytes"),
    C("eval", "eval --compare {adir} {adir}", "compare folders without metrics"),
    C("eval", "eval {retargeted} --model {ckpt} --urdf {empty} -o rep", "URDF is empty"),
    C("eval", "eval {retargeted} --model {ckpt} -o missing/rep", "missing output parent"),
    C("eval", "eval {retargeted} --model {ckpt} --write-predictions missing/p.mcap -o rep",
      "missing predictions parent"),
    # info
    C("info", "info missing.mcap", "missing file"),
    C("info", "info {random}", "random bytes"),
    C("info", "info {empty}", "empty file"),
    C("info", "info {ckpt}", "checkpoint as a session"),
    C("info", "info {trunc}", "truncated session"),
    # doctor
    C("doctor", "doctor missing.mcap", "missing file"),
    C("doctor", "doctor {adir}", "folder as file"),
    C("doctor", "doctor --recover {session} -o {retargeted}", "existing output without --force"),
    C("doctor", "doctor --recover {session} -o missing/x.mcap", "missing output parent"),
    C("doctor", "doctor --recover {empty} -o x.mcap", "recover an empty file"),
    C("doctor", "doctor --recover {session} -o {session} --force", "output is the input"),
    # calibrate
    C("calibrate", "calibrate {retargeted} --model missing.pt --out cal", "missing checkpoint"),
    C("calibrate", "calibrate {retargeted} --model {random} --out cal", "random checkpoint"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --lr nan", "nan lr"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --lr -1", "negative lr"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --limit abc",
      "non-numeric limit"),
    C("calibrate", "calibrate {nan_session} --model {ckpt} --out cal --emg-only",
      "EMG NaN on half the rows"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --no-rotation",
      "--no-rotation without --emg-only"),
    C("calibrate", "calibrate {session} --model {ckpt} --out cal --emg-only --limit 1s",
      "--limit with --emg-only"),
    C("calibrate", "calibrate {retargeted} --model {other_ckpt} --out cal",
      "model for another hand"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --device quantum",
      "unknown device"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out missing/cal",
      "missing output parent"),
    C("calibrate", "calibrate {retargeted} --model {ckpt} --out cal --epochs 1000000000",
      "huge epochs"),
    # teleop
    C("teleop", "teleop --model missing.pt --emg replay:{session} --no-panel", "missing model"),
    C("teleop", "teleop --model {ckpt} --emg replay:missing.mcap --no-panel", "missing replay"),
    C("teleop", "teleop --model {ckpt} --emg carrier-pigeon --no-panel", "unknown EMG source"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --mode sideways --no-panel",
      "unknown mode"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --robot moon --no-panel",
      "unknown robot output"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --hand nohand --no-panel",
      "unknown hand"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --duration abc --no-panel",
      "non-numeric duration"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --view-port -1 --no-panel",
      "negative port"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --rate inf --no-panel", "inf rate"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --log {retargeted} --no-panel",
      "existing log without --force"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --log missing/x.mcap --no-panel",
      "missing log parent"),
    C("teleop", "teleop --model {other_ckpt} --emg replay:{session} --no-panel",
      "model for another hand"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --config {random} --no-panel",
      "config is random bytes"),
    C("teleop", "teleop --model {ckpt} --emg synthetic:user=abc --duration 1s --no-panel",
      "non-numeric synthetic user"),
    C("teleop", "teleop --model {session} --emg replay:{session} --no-panel",
      "session as model"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --hand {random} --no-panel",
      "hand URDF is random bytes"),
    C("teleop", "teleop --model {ckpt} --emg replay:{session} --threads -1 --no-panel",
      "negative threads"),
    # teleop export
    C("teleop export", "teleop export missing.pt", "missing checkpoint"),
    C("teleop export", "teleop export {random}", "random bytes"),
    C("teleop export", "teleop export {ckpt} --ticks nan", "non-numeric ticks"),
    C("teleop export", "teleop export {ckpt} -o missing/x.ts", "missing output parent"),
    C("teleop export", "teleop export {ckpt} -o {session}", "existing output without --force"),
    # sim bench
    C("sim bench", "sim bench --trials 1 --categories plasma", "unknown category"),
    C("sim bench", "sim bench --trials 1 --conditions alien", "unknown condition"),
    C("sim bench", "sim bench --trials 1 --task juggling", "unknown task"),
    C("sim bench", "sim bench --trials 1 --hand nohand", "unknown hand"),
    C("sim bench", "sim bench --trials 1 --model {random}", "random bytes as model"),
    C("sim bench", "sim bench --trials 1 --jobs 1000", "too many jobs"),
    C("sim bench", "sim bench --trials 1 -o missing/bench", "missing output parent"),
    C("sim bench", "sim bench --trials 1 --loop", "--loop without --model"),
    C("sim bench", "sim bench --trials 1 --episodes eps", "--episodes without --loop"),
    C("sim bench", "sim bench --trials 1 --model {ckpt} --emg-session {random}",
      "EMG session is random bytes"),
    C("sim bench", "sim bench --trials 1 --model {other_ckpt}", "model for another hand"),
    # sim render
    C("sim render", "sim render -o x.png --category plasma", "unknown category"),
    C("sim render", "sim render -o x.png --object nope", "unknown object"),
    C("sim render", "sim render -o x.png --condition alien", "unknown condition"),
    C("sim render", "sim render -o x.png --camera fisheye", "unknown camera"),
    C("sim render", "sim render -o x.png --width 641", "odd width"),
    C("sim render", "sim render -o x.gif --fps inf", "inf fps"),
    C("sim render", "sim render -o x.bmp", "unknown output kind"),
    C("sim render", "sim render -o missing/x.png", "missing output parent"),
    C("sim render", "sim render -o {png}", "existing output without --force"),
    C("sim render", "sim render -o x.gif --loop", "--loop without --model"),
    C("sim render", "sim render -o x.png --still s.png", "--still without --loop"),
    # sim view (argument errors only: a valid call serves a page)
    C("sim view", "sim view --port -1 --duration 1s", "negative port"),
    C("sim view", "sim view --category plasma --duration 1s", "unknown category"),
    C("sim view", "sim view --duration abc", "non-numeric duration"),
    C("sim view", "sim view --hand nohand --duration 1s", "unknown hand"),
    # sim show
    C("sim show", "sim show bogus", "unexpected argument"),
    # export ros2
    C("export ros2", "export ros2 missing.mcap -o x.mcap", "missing source"),
    C("export ros2", "export ros2 {random} -o x.mcap", "random bytes"),
    C("export ros2", "export ros2 {ckpt} -o x.mcap", "checkpoint as source"),
    C("export ros2", "export ros2 {log} -o {session}", "existing output without --force"),
    C("export ros2", "export ros2 {log} -o missing/x.mcap", "missing output parent"),
    C("export ros2", "export ros2 {log} -o {log} --force", "output is the input"),
    # export lerobot
    C("export lerobot", "export lerobot missing.mcap -o ds", "missing episode"),
    C("export lerobot", "export lerobot {random} -o ds", "random bytes"),
    C("export lerobot", "export lerobot {log} -o ds --fps 0", "zero fps"),
    C("export lerobot", "export lerobot {log} -o ds --camera-size 17", "odd camera size"),
    C("export lerobot", "export lerobot {log} -o ds --camera fisheye --video", "unknown camera"),
    C("export lerobot", "export lerobot {log} -o {adir}", "existing output without --force"),
    C("export lerobot", "export lerobot {session} -o ds", "session that is no teleop log"),
    # hand show / export / import
    C("hand show", "hand show nohand", "unknown hand"),
    C("hand show", "hand show wave22 --side middle", "unknown side"),
    C("hand show", "hand show {random}", "random bytes as hand"),
    C("hand export", "hand export wave22 --urdf missing/x.urdf", "missing output parent"),
    C("hand export", "hand export wave22 --urdf {urdf}", "existing output without --force"),
    C("hand export", "hand export nohand --urdf x.urdf", "unknown hand"),
    C("hand export", "hand export wave22 --side middle --urdf x.urdf", "unknown side"),
    C("hand export", "hand export wave22", "nothing to write"),
    C("hand export", "hand export wave22 --mjcf missing/x.xml", "missing MJCF parent"),
    C("hand import", "hand import missing.urdf -o hand", "missing URDF"),
    C("hand import", "hand import {random} -o hand", "random bytes"),
    C("hand import", "hand import {empty} -o hand", "empty file"),
    C("hand import", "hand import {urdf} -o hand --samples -1", "negative samples"),
    C("hand import", "hand import {urdf} -o hand --wrist-rpy nan 0 0", "nan wrist rpy"),
    C("hand import", "hand import {urdf} -o hand --mesh-scale 0", "zero mesh scale"),
    C("hand import", "hand import {urdf} -o hand --max-vertices 3", "too few vertices"),
    C("hand import", "hand import {urdf} -o hand --proxy sphere", "unknown proxy"),
    C("hand import", "hand import {urdf} -o {adir}", "existing output without --force"),
    C("hand import", "hand import {urdf} -o missing/hand", "missing output parent"),
    # model convert
    C("model convert", "model convert missing.pt -o y.pt", "missing checkpoint"),
    C("model convert", "model convert {random} -o y.pt", "random bytes"),
    C("model convert", "model convert {session} -o y.pt", "session as checkpoint"),
    C("model convert", "model convert {ckpt} --hand nohand -o y.pt", "unknown hand"),
    C("model convert", "model convert {ckpt} --hand {random} -o y.pt", "hand is random bytes"),
    C("model convert", "model convert {ckpt} -o {session}", "existing output without --force"),
    C("model convert", "model convert {ckpt} -o missing/y.pt", "missing output parent"),
    # import emg2pose
    C("import emg2pose", "import emg2pose missing.hdf5 -o imp", "missing input"),
    C("import emg2pose", "import emg2pose {random} -o imp", "random bytes"),
    C("import emg2pose", "import emg2pose {hdf5} -o imp --time-source sundial",
      "unknown time source"),
    C("import emg2pose", "import emg2pose {hdf5} -o imp --metadata {random}",
      "metadata is random bytes"),
    C("import emg2pose", "import emg2pose {hdf5} -o {session}", "output is a file"),
    C("import emg2pose", "import emg2pose {hdf5} -o imp --label-rate-hz inf", "inf label rate"),
    C("import emg2pose", "import emg2pose {ckpt} -o imp", "checkpoint as input"),
)


# ----------------------------------------------------------------------------- inputs
def _cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "COLUMNS": "200"}
    return subprocess.run([sys.executable, "-m", "dexemg_cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def make_inputs(folder: Path, derived: bool = True) -> dict[str, str]:
    """Small real inputs (and broken ones) in `folder`; returns placeholder -> file name.
    Without `derived`, only the files written in-process (no retargeted session, teleop log,
    URDF or non-finite copies, which take child runs)."""
    import numpy as np

    from dexemg_cli.hands.fingerprint import make_fingerprint
    from dexemg_cli.model import save_checkpoint
    from dexemg_cli.model.checkpoint import load_checkpoint
    from tests.conftest import write_small_session
    from tests.teleop_support import write_checkpoint
    from tests.test_importer import write_emg2pose_file
    from tests.test_nonfinite import with_nonfinite_emg

    folder.mkdir(parents=True, exist_ok=True)
    session = write_small_session(folder / "session.mcap", seconds=1.0)
    write_checkpoint(folder / "model.pt")
    ckpt = load_checkpoint(folder / "model.pt")
    fp = ckpt.info.hand  # another hand: same joint names, every axis reversed
    assert fp is not None
    joints = {n: {**j, "axis": [-x for x in j["axis"]]} for n, j in fp["joints"].items()}
    hand = make_fingerprint("otherhand", fp["side"], joints)
    ckpt = dataclasses.replace(ckpt, info=dataclasses.replace(ckpt.info, hand=hand))
    save_checkpoint(ckpt, folder / "other_model.pt")
    write_emg2pose_file(folder / "rec.hdf5", seconds=0.5, fail=slice(0, 0))
    (folder / "random.bin").write_bytes(np.random.default_rng(0).bytes(4096))
    (folder / "empty.mcap").write_bytes(b"")
    (folder / "exists.png").write_bytes(b"an existing image\n")
    raw = session.read_bytes()
    (folder / "trunc.mcap").write_bytes(raw[: len(raw) // 2])
    (folder / "adir").mkdir()
    (folder / "adir" / "keep.txt").write_text("an existing output\n")
    names = {"session": "session.mcap", "ckpt": "model.pt", "other_ckpt": "other_model.pt",
             "hdf5": "rec.hdf5", "random": "random.bin", "empty": "empty.mcap",
             "trunc": "trunc.mcap", "adir": "adir", "png": "exists.png"}
    if not derived:
        return names
    for name, cmd in {
        "retargeted.mcap": ["retarget", "session.mcap", "-o", "retargeted.mcap"],
        "log.mcap": ["teleop", "--model", "model.pt", "--emg", "replay:session.mcap",
                     "--log", "log.mcap", "--no-panel"],
        "hand.urdf": ["hand", "export", "wave22", "--urdf", "hand.urdf"],
    }.items():
        done = _cli(cmd, folder)
        if done.returncode != 0:
            raise SystemExit(f"making {name} failed: {done.stderr.strip()[-400:]}")
    # EMG that is NaN on every other row (or inf), written as another program might.
    with_nonfinite_emg(session, folder / "nan_session.mcap", np.arange(0, 500, 2))
    with_nonfinite_emg(folder / "retargeted.mcap", folder / "nan_retargeted.mcap",
                       np.arange(0, 500, 2))
    with_nonfinite_emg(folder / "retargeted.mcap", folder / "inf_retargeted.mcap",
                       np.arange(0, 500, 2), np.inf)
    return {**names, "retargeted": "retargeted.mcap", "log": "log.mcap", "urdf": "hand.urdf",
            "nan_retargeted": "nan_retargeted.mcap", "nan_session": "nan_session.mcap",
            "inf_retargeted": "inf_retargeted.mcap"}


# ----------------------------------------------------------------------------- checking
def snapshot(folder: Path) -> dict[str, str]:
    """Every path under `folder` with its SHA-256 ('dir' for folders)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


def judge(rc: int | None, stderr: str, before: dict[str, str],
          after: dict[str, str]) -> tuple[str, list[str]]:
    """(the error line, the reasons the case fails; empty when it passes)."""
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    reasons = []
    if rc is None:
        reasons.append("timed out")
    elif rc != 2:
        reasons.append(f"exit {rc}")
    if "Traceback" in stderr:
        reasons.append("traceback")
    if len(lines) != 1:
        reasons.append(f"{len(lines)} stderr lines")
    elif not lines[0].startswith("error:"):
        reasons.append("line does not start with 'error:'")
    new = sorted(set(after) - set(before))
    if new:
        reasons.append("left behind: " + ", ".join(new[:5]))
    changed = sorted(k for k in before if k in after and after[k] != before[k])
    gone = sorted(set(before) - set(after))
    if changed or gone:
        reasons.append("input changed: " + ", ".join((changed + gone)[:5]))
    line = lines[-1] if lines else ""
    return line, reasons


def run_case(case: Case, inputs: Path, names: dict[str, str], work: Path) -> dict:
    """Run one case in a fresh copy of the inputs; the result row for the JSON."""
    folder = work / "case"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(inputs, folder)
    argv = [a.format(**names) for a in case.argv]
    before = snapshot(folder)
    t0 = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "COLUMNS": "200"}
    env.pop("DEXEMG_VERBOSE", None)
    try:
        done = subprocess.run([sys.executable, "-m", "dexemg_cli", *argv], cwd=folder, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S)
        rc, stderr = done.returncode, done.stderr
    except subprocess.TimeoutExpired as exc:
        rc, stderr = None, (exc.stderr or b"").decode(errors="replace") \
            if isinstance(exc.stderr, bytes) else (exc.stderr or "")
    wall_s = time.perf_counter() - t0
    line, reasons = judge(rc, stderr, before, snapshot(folder))
    line = line.replace(str(folder.resolve()) + "/", "").replace(str(folder) + "/", "")
    return {"command": case.command, "why": case.why, "argv": argv, "rc": rc,
            "error": line, "pass": not reasons, "reasons": reasons,
            "wall_s": round(wall_s, 2)}


def summary(rows: list[dict]) -> dict[str, dict[str, int]]:
    total, passed = Counter(r["command"] for r in rows), Counter(
        r["command"] for r in rows if r["pass"])
    return {c: {"cases": total[c], "pass": passed[c]} for c in total}


def main() -> None:
    started = common.start()
    parser = common.parser(__doc__, "the cases of two commands (info, hand show)")
    parser.add_argument("--only", help="run only the cases of this command (e.g. 'sim render'); "
                                       "writes nothing unless --variant names a file")
    parser.add_argument("--out", type=Path, default=None,
                        help="results file (default benchmarks/results/.../bad_input_matrix.json)")
    args = common.parse(parser)
    quick = ("info", "hand show") if args.quick else None
    cases = [c for c in CASES if args.only in (None, c.command)
             and (quick is None or c.command in quick)]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="badinputs-") as tmp:
        inputs = Path(tmp) / "inputs"
        names = make_inputs(inputs)
        setup_s = time.perf_counter() - t0
        rows = []
        for i, case in enumerate(cases):
            row = run_case(case, inputs, names, Path(tmp))
            rows.append(row)
            mark = "ok  " if row["pass"] else "FAIL"
            print(f"[{i + 1:3d}/{len(cases)}] {mark} {case.command:16s} {case.why}"
                  + ("" if row["pass"] else f"  -> {'; '.join(row['reasons'])}"), flush=True)
    by_command = summary(rows)
    n_pass = sum(r["pass"] for r in rows)
    result = {"cases": len(rows), "pass": n_pass, "fail": len(rows) - n_pass,
              "commands": len(by_command), "by_command": by_command,
              "setup_s": round(setup_s, 1), "wall_s": round(time.perf_counter() - t0, 1),
              "python": sys.version.split()[0], "cpu_count": os.cpu_count(), "rows": rows}
    variant = common.default_variant(args)
    if args.only is None or variant:
        common.write_results(args.out or common.results_path(__file__, variant=variant), result,
                             started, indent=1)

    print(f"\n{'command':18s} {'cases':>5s} {'pass':>5s}")
    for command, c in by_command.items():
        print(f"{command:18s} {c['cases']:5d} {c['pass']:5d}")
    print(f"{'all':18s} {len(rows):5d} {n_pass:5d}   ({result['wall_s']} s)")


if __name__ == "__main__":
    main()

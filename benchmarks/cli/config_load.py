"""What the typed TOML loader costs: start-up (imports) and per-file validation time.

Start-up figures are fresh interpreters (median of --runs), each against the baseline
`python -c "import typer, rich"` measured in the same run: the loader alone, each config
module alone (its package's __init__ included: that cost is the package's, not the loader's),
and the loader's first validation of a teleop file (imports pydantic and builds the validator,
once per process). Per-file figures are in-process, after the first load.

    .venv/bin/python benchmarks/cli/config_load.py [--runs 15]

Prints a table and writes benchmarks/results/cli/config_load.json.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

ROOT = common.ROOT

STARTUP = {
    "python -c pass": "pass",
    "baseline: import typer, rich": "import typer, rich",
    "loader (dexemg_cli.toml_config)": "import dexemg_cli.toml_config",
    "loader + first validation": ("from dexemg_cli.teleop.config import load_config\n"
                                  "load_config(None, loop__rate_hz=25.0)"),
    "dexemg_cli.teleop.config": "import dexemg_cli.teleop.config",
    "dexemg_cli.retarget.config": "import dexemg_cli.retarget.config",
    "dexemg_cli.devices.recorder (cues)": "import dexemg_cli.devices.recorder",
    "dexemg_cli.synth.config": "import dexemg_cli.synth.config",
    "dexemg_cli.train.config": "import dexemg_cli.train.config",
}

TELEOP_TOML = """
[loop]
rate_hz = 100
mode = "window"
[safety]
max_velocity_rad_s = 2.5
velocity_overrides_rad_s = { right_index_PIP = 1.0 }
[wrist]
home_xyz_m = [0.1, 0.2, 0.3]
"""
TRAIN_TOML = """
[model]
preset = "emg2pose"
[optim]
epochs = 50
lr = 3e-3
[augment]
noise_std = 0.1
"""


def _fresh_s(code: str, runs: int) -> float:
    """Median wall time of a fresh interpreter running `code` (s)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return common.median_s(
        lambda: subprocess.run([sys.executable, "-c", code], check=True, env=env), runs)


def _per_load_us(fn, repeats: int = 200) -> float:
    fn()  # the first call builds the validator
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats * 1e6


def main() -> None:
    started = common.start()
    ap = common.parser(__doc__, "3 fresh interpreters per figure")
    ap.add_argument("--runs", type=int, default=15)
    args = common.parse(ap, {"runs": 3})

    startup = {name: _fresh_s(code, args.runs) for name, code in STARTUP.items()}
    base = startup["baseline: import typer, rich"]

    sys.path.insert(0, str(ROOT / "src"))
    from dexemg_cli.devices.recorder import load_cues
    from dexemg_cli.retarget.config import load_config as load_retarget
    from dexemg_cli.synth.config import load_synth_config
    from dexemg_cli.teleop.config import load_config as load_teleop
    from dexemg_cli.train.config import load_train_config

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "teleop.toml").write_text(TELEOP_TOML)
        (d / "train.toml").write_text(TRAIN_TOML)
        (d / "synth.toml").write_text('[synthetic]\nuser = 3\nprotocol = ["grasp", "free"]\n')
        (d / "cues.toml").write_text("".join(
            f'[[cue]]\nprompt = "cue {i}"\nlabel = "grasp"\ntrial = {i}\n' for i in range(20)))
        per_load = {
            "teleop file": _per_load_us(lambda: load_teleop(d / "teleop.toml")),
            "train file (emg2pose preset)": _per_load_us(
                lambda: load_train_config(d / "train.toml")),
            "retarget (shipped wave22-manus-25)": _per_load_us(
                lambda: load_retarget("wave22-manus-25")),
            "synthetic file": _per_load_us(lambda: load_synth_config(d / "synth.toml")),
            "cue file (20 cues)": _per_load_us(lambda: load_cues(d / "cues.toml")),
        }

    print(f"{'start-up (fresh interpreter, median)':40s} {'s':>8s} {'× baseline':>11s}")
    for name, s in startup.items():
        print(f"{name:40s} {s:8.3f} {s / base:11.2f}")
    print(f"\n{'validate again (in process)':40s} {'µs':>8s}")
    for name, us in per_load.items():
        print(f"{name:40s} {us:8.0f}")
    common.write_results(common.results_path(__file__, variant=common.default_variant(args)), {
        "python": platform.python_version(), "machine": platform.machine(),
        "runs": args.runs,
        "startup_s": startup,
        "startup_ratio_to_baseline": {k: v / base for k, v in startup.items()},
        "per_load_us": per_load,
    }, started)



if __name__ == "__main__":
    main()

"""`teleop export`: traced window mode equals eager, is picked up by the loop, guarded by hash."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.model import load_checkpoint
from dexemg_cli.session import Session
from dexemg_cli.teleop.config import load_config
from dexemg_cli.teleop.export import export_checkpoint, export_path, load_window_export
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import small_config, write_checkpoint, write_session

# A 200-sample window: the export traces the window's whole recurrence, so half the window
# is about half the tracing and timing (what export does is the same at any window).
CONFIG = small_config(window_samples=200)


def _window_predictions(ckpt_path, session, log):
    cfg = load_config(loop__mode="window", safety__collision_check=False)
    opts = TeleopOptions(model=ckpt_path, emg=f"replay:{session}", config=cfg, log=log)
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    loop.run(duration_s=2.0)
    s = Session(log)
    return s.metadata["teleop"]["torchscript_window"], s.joint_positions("/model/prediction")


def test_export_is_used_by_window_mode_and_matches_eager(tmp_path):
    ckpt = write_checkpoint(tmp_path / "m.pt", config=CONFIG)
    session = write_session(tmp_path / "s.mcap", duration_s=2.5, wrist=False)
    used, eager = _window_predictions(ckpt, session, tmp_path / "eager.mcap")
    assert not used
    result = export_checkpoint(ckpt, ticks=20, keep_slower=True)
    assert result.path == export_path(ckpt) and result.path.exists()
    assert set(result.timings_ms) == {"eager (window)", "TorchScript (window)"}
    used, traced = _window_predictions(ckpt, session, tmp_path / "traced.mcap")
    assert used
    np.testing.assert_allclose(traced.positions_rad, eager.positions_rad, atol=1e-5)
    with pytest.raises(DexemgError, match="already exists"):
        export_checkpoint(ckpt, ticks=20)


def test_export_cli_reports_timings_and_bad_inputs(tmp_path):
    ckpt = write_checkpoint(tmp_path / "m.pt", config=CONFIG)
    runner = CliRunner()
    result = runner.invoke(app, ["teleop", "export", str(ckpt), "--ticks", "20", "--keep-slower"])
    assert result.exit_code == 0, result.output
    assert "TorchScript (window)" in result.output and export_path(ckpt).exists()
    # An export only ever applies to the checkpoint it came from.
    other = write_checkpoint(tmp_path / "other.pt", seed=5, config=CONFIG)
    export_path(ckpt).rename(export_path(other))
    with pytest.raises(DexemgError, match="different checkpoint"):
        load_window_export(other, load_checkpoint(other))
    missing = runner.invoke(app, ["teleop", "export", str(tmp_path / "none.pt")])
    assert missing.exit_code == 2 and "does not exist" in missing.output
    few = runner.invoke(app, ["teleop", "export", str(ckpt), "--ticks", "3"])
    assert few.exit_code == 2 and "--ticks must be in [20, 100000]" in few.output

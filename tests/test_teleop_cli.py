"""`dexemg teleop` through the real CLI: a short real-time replay, and every bad input → exit 2."""

from __future__ import annotations

import importlib.util

import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.durations import parse_duration_s as parse_duration
from dexemg_cli.errors import DexemgError
from dexemg_cli.session import Session
from tests.teleop_support import write_checkpoint, write_session

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    return {"session": write_session(d / "s.mcap", duration_s=1.0),
            "ckpt": write_checkpoint(d / "m.pt"), "dir": d}


def test_teleop_replays_a_session_in_real_time_and_logs(files):
    log = files["dir"] / "run.mcap"
    result = runner.invoke(app, [
        "teleop", "--model", str(files["ckpt"]), "--emg", f"replay:{files['session']}",
        "--robot", "none", "--log", str(log), "--duration", "0.6s", "--no-panel",
    ])
    assert result.exit_code == 0, result.output
    assert "teleop summary" in result.output
    s = Session(log)
    n = len(s.joint_positions("/teleop/command").t_ns)
    assert 25 <= n <= 31  # 0.6 s at 50 Hz, in real time
    again = runner.invoke(app, [
        "teleop", "--model", str(files["ckpt"]), "--emg", f"replay:{files['session']}",
        "--log", str(log), "--duration", "0.1s", "--no-panel",
    ])
    assert again.exit_code == 2 and "already exists" in again.output


def test_teleop_sim_output_from_the_cli(files):
    result = runner.invoke(app, [
        "teleop", "--sim", "--model", str(files["ckpt"]), "--emg", f"replay:{files['session']}",
        "--wrist", f"replay:{files['session']}", "--calibrate-wrist", "--duration", "0.4s",
        "--no-panel",
    ])
    assert result.exit_code == 0, result.output
    assert "ok" in result.output


@pytest.mark.skipif(importlib.util.find_spec("viser") is None, reason="needs the view extra")
def test_teleop_sim_with_view_is_wired_by_the_command_layer(files):
    """The simulator's output, opened by the command layer, mirrored on a viser page."""
    result = runner.invoke(app, [
        "teleop", "--sim", "--view", "--view-port", "0", "--model", str(files["ckpt"]),
        "--emg", f"replay:{files['session']}", "--duration", "0.3s", "--no-panel",
    ])
    assert result.exit_code == 0, result.output
    assert "viewer at http://localhost:" in result.output


@pytest.mark.parametrize("args, message", [
    ([], "needs --model"),
    (["--emg", "bogus:1"], "unknown source"),
    (["--emg", "replay:/nonexistent/x.mcap"], "does not exist"),
    (["--robot", "ros"], "unknown --robot"),
    (["--sim", "--robot", "lsl"], "conflicts"),
    (["--duration", "soon"], "bad duration"),
    (["--mode", "batch"], "loop.mode"),
    (["--rate", "-5"], "--rate must be in [1, 1000] Hz"),
])
def test_teleop_bad_inputs_exit_2_with_one_line(files, args, message):
    base = ["teleop"]
    if args:
        base += ["--model", str(files["ckpt"])]
        if "--emg" not in args:
            base += ["--emg", f"replay:{files['session']}"]
    result = runner.invoke(app, base + args + ["--no-panel"])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output


def test_teleop_bad_checkpoint_and_config(files, tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00garbage")
    result = runner.invoke(app, ["teleop", "--model", str(junk), "--emg",
                                 f"replay:{files['session']}", "--no-panel"])
    assert result.exit_code == 2 and "checkpoint" in result.output
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[safety]\nmax_speed = 3\n")
    result = runner.invoke(app, ["teleop", "--model", str(files["ckpt"]), "--emg",
                                 f"replay:{files['session']}", "--config", str(cfg), "--no-panel"])
    assert result.exit_code == 2 and "unknown key safety.max_speed" in result.output


def test_parse_duration():
    assert parse_duration("10s") == 10.0
    assert parse_duration("500ms") == 0.5
    assert parse_duration("5m") == 300.0
    assert parse_duration("2") == 2.0
    assert parse_duration(None) is None
    with pytest.raises(DexemgError):
        parse_duration("0s")


def test_sigterm_ends_a_run_cleanly_without_log(tmp_path):
    """SIGTERM stops teleop like q / Ctrl-C (summary printed, exit 0), with no --log given."""
    import signal
    import subprocess
    import sys
    import time

    session = write_session(tmp_path / "long.mcap", duration_s=60.0, wrist=False)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    # The slow imports first, then a line to say so, then the command itself, which says
    # (through the on_loop hook the command layer passes) when its loop is built.
    child = ("import sys, torch, dexemg_cli.cli as cli, dexemg_cli.teleop.runner as runner\n"
             "real = runner.run_teleop\n"
             "def run_teleop(*args, on_loop, **kwargs):\n"
             "    def built(loop):\n"
             "        on_loop(loop)\n"
             "        print('loop built', flush=True)\n"
             "    return real(*args, on_loop=built, **kwargs)\n"
             "runner.run_teleop = run_teleop\n"
             "print('ready', flush=True)\n"
             f"sys.argv = ['dexemg', 'teleop', '--model', {str(ckpt)!r}, '--emg', "
             f"{'replay:' + str(session)!r}, '--no-panel']\n"
             "cli.main()\n")
    proc = subprocess.Popen([sys.executable, "-c", child], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        assert proc.stdout.readline().strip() == "loop built", proc.communicate()
        time.sleep(1.0)  # some ticks of the running loop
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "teleop summary" in out

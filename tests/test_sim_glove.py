"""The glove row: the operator's glove, retargeted, through the real teleop loop, no EMG."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.clock import SimulatedClock
from dexemg_cli.hands.human import HumanHand
from dexemg_cli.sim import bench
from dexemg_cli.sim.glove import CHANNELS, GLOVE_RATE_HZ, GloveSource, RetargetPredictor
from dexemg_cli.sim.intent import make_retargeter, operator_hand
from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
from dexemg_cli.sim.loop_trial import run_loop_trial
from dexemg_cli.sim.reaction import ReactionConfig, ReactiveOperator
from dexemg_cli.sim.script import hand_kinematics, plan_trial

runner = CliRunner()


def _operator(category: str = "cylinder") -> ReactiveOperator:
    setup = bench.trial_setup(bench.BenchConfig(), "trained", category, 0)
    scene = bench.build_trial_scene(setup)
    script = bench.script_for(setup, scene)
    kin = hand_kinematics(scene.hand)

    def replan(xy, yaw, start):
        return plan_trial(setup.obj, xy, yaw, setup.target_xy_m, scene.joint_names, "right",
                          tuple(start), kin)

    return ReactiveOperator(script, setup.obj, scene.joint_names, operator_hand("right"),
                            replan, ReactionConfig(), lead_in_s=1.0)


def test_the_glove_streams_the_operators_intended_hand() -> None:
    operator = _operator()
    hand = operator.hand
    clock = SimulatedClock()
    glove = GloveSource(operator, hand, clock)
    glove.start()
    clock.sleep_until_ns(clock.now_ns() + 2_600_000_000)  # into the grasp (trial time 1.6 s)
    chunk = glove.read(0.0)[0]
    n = int(np.floor(2.6 * GLOVE_RATE_HZ + 1e-9)) + 1
    assert chunk.values.shape == (n, CHANNELS) and chunk.rate_hz == GLOVE_RATE_HZ
    t_s = np.arange(n) / GLOVE_RATE_HZ
    expected = hand.forward_kinematics(operator.evaluate(t_s)["q"]).reshape(n, CHANNELS)
    assert np.allclose(chunk.values, expected, atol=1e-6)
    assert glove.read(0.0) == []  # nothing new until the clock moves
    assert np.ptp(chunk.values, axis=0).max() > 0.01  # the fingers are closing


def test_the_predictor_is_the_retargeter_frame_by_frame() -> None:
    hand = HumanHand.for_user(3)
    keypoints = hand.forward_kinematics(np.linspace(0.0, 0.6, 5)[:, None] * np.ones((5, 20)))
    predictor = RetargetPredictor(make_retargeter("right", hand))
    reference = make_retargeter("right", hand)
    frames = predictor.push(keypoints.reshape(5, CHANNELS).astype(np.float32))
    expected = np.array([reference.step(k.astype(np.float32).astype(np.float64),
                                        dt_s=1 / GLOVE_RATE_HZ).q_rad for k in keypoints])
    assert np.allclose(frames, expected, atol=1e-9)


def test_a_glove_trial_runs_through_the_teleop_loop() -> None:
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    r = run_loop_trial(setup, control_spec(LoopBench(), GLOVE), GLOVE)
    assert r.result.controller == GLOVE and r.result.success
    assert r.teleop.ticks > 200 and r.teleop.missed_ticks == 0
    assert r.commands.nonfinite == 0 and r.commands.max_limit_excess_rad <= 1e-9
    # the retargeted glove is not the plan: the hold error is the glove-level gap
    assert r.hold_error_rad > 0.01


def test_the_glove_row_raises_no_emg_signal_warnings(caplog: pytest.LogCaptureFixture) -> None:
    """The loop's input stream carries keypoints there, not EMG: the EMG rate and flat/stuck
    channel checks stay off (they warned about 75 'stuck' keypoint channels per trial)."""
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "sphere", 0)
    with caplog.at_level(logging.WARNING):
        run_loop_trial(setup, control_spec(LoopBench(), GLOVE), GLOVE)
    assert not [r for r in caplog.records if "EMG" in r.getMessage()]


def test_cli_glove_row_is_on_by_default(tmp_path: Path) -> None:
    out = tmp_path / "b"
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--conditions", "trained",
                            "--categories", "cylinder", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads((out / "bench.json").read_text())
    assert set(report["table"]) == {"oracle", "glove"}
    r = runner.invoke(app, ["sim", "bench", "-n", "1", "--conditions", "trained",
                            "--categories", "cylinder", "--no-glove", "--json"])
    assert r.exit_code == 0 and '"glove"' not in r.output


def test_the_glove_row_runs_the_retargeter_it_is_given(tmp_path: Path) -> None:
    """`LoopBench.retarget_config` (sim bench --glove-config) replaces the glove row's
    retargeter: the shipped config without its grasp terms holds the pinch differently."""
    from importlib import resources

    text = (resources.files("dexemg_cli.retarget.configs") / "wave22-manus-25.toml").read_text()
    assert "[grasp]\nenabled = true" in text
    no_pairs = tmp_path / "no_pairs.toml"
    no_pairs.write_text(text.replace("[grasp]\nenabled = true", "[grasp]\nenabled = false"))
    setup = bench.trial_setup(bench.BenchConfig(), "trained", "tiny", 0)
    shipped = run_loop_trial(setup, control_spec(LoopBench(), GLOVE), GLOVE)
    other = run_loop_trial(setup, control_spec(LoopBench(retarget_config=str(no_pairs)), GLOVE),
                           GLOVE)
    assert abs(other.hold_error_rad - shipped.hold_error_rad) > 1e-3


def test_cli_glove_config_is_checked_before_the_trials(tmp_path: Path) -> None:
    base = ["sim", "bench", "-n", "1", "--conditions", "trained", "--categories", "cylinder"]
    r = runner.invoke(app, [*base, "--glove-config", str(tmp_path / "missing.toml")])
    assert r.exit_code != 0 and "retarget config" in r.output
    assert "Traceback" not in r.output
    r = runner.invoke(app, [*base, "--glove-config", "wave22-manus-25", "--no-glove"])
    assert r.exit_code != 0 and "--glove-config needs the glove row" in r.output
    out = tmp_path / "b"
    r = runner.invoke(app, [*base, "--glove-config", "wave22-manus-25", "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads((out / "bench.json").read_text())
    assert report["loop"]["glove_retarget_config"] == "wave22-manus-25"  # recorded with the row

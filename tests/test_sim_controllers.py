"""The benchmark's `Controller` contract: a controller written only against it runs end to end."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.bench import BenchConfig
from dexemg_cli.sim.bench_run import check_bench, run_bench
from dexemg_cli.sim.controllers import Controller
from dexemg_cli.sim.scripted import Oracle, ScriptedController


class OpenHand(ScriptedController):
    """Never closes: the fingers stay at the open posture of each trial's script."""

    def __init__(self) -> None:
        self.asked: list[tuple[str, int]] = []

    def fingers_for(self, category: str, trial: int):
        self.asked.append((category, trial))
        return lambda script, t_s: np.asarray(script.open_rad)

    def describe(self) -> dict:
        return {"kind": "open hand"}


def test_a_new_controller_satisfies_the_protocol() -> None:
    assert isinstance(OpenHand(), Controller) and isinstance(Oracle(), Controller)


def test_a_controller_written_against_the_protocol_runs_beside_the_oracle(tmp_path: Path):
    config = BenchConfig(trials=2, conditions=("trained",), categories=("sphere",))
    open_hand = OpenHand()
    run = run_bench("grasp", config, {"oracle": Oracle(), "open": open_hand}, tmp_path / "out")
    assert open_hand.asked == [("sphere", 0), ("sphere", 1)]  # one source per trial
    table = run.grasp.table()
    assert table["open"]["trained"]["sphere"].trials == 2
    assert table["open"]["trained"]["overall"].successes == 0  # an open hand lifts nothing
    assert table["oracle"]["trained"]["overall"].successes >= 1
    assert run.payload["open"] == {"kind": "open hand"} and "oracle" not in run.payload
    written = {p.name for p in run.written}
    assert written == {"bench.json", "bench.md", "bench.png"}
    saved = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert saved["open"] == {"kind": "open hand"}
    with pytest.raises(DexemgError, match="already exists"):
        check_bench("grasp", tmp_path / "out", force=False)


def test_unknown_task_is_refused_before_any_trial() -> None:
    with pytest.raises(DexemgError, match="unknown task 'juggling'"):
        check_bench("juggling", None, force=False)


def test_long_horizon_tasks_take_the_same_controllers(tmp_path: Path) -> None:
    open_hand = OpenHand()
    run = run_bench("packaging", BenchConfig(trials=1), {"oracle": Oracle(), "open": open_hand},
                    tmp_path)
    assert open_hand.asked and run.grasp is None
    assert run.payload["table"]["oracle"]["grasp"] == 1
    assert run.payload["table"]["open"]["grasp"] == 0
    assert run.written == (tmp_path / "packaging.json",)
    assert json.loads(run.written[0].read_text())["open"] == {"kind": "open hand"}


def test_a_loop_control_is_a_controller_and_runs_beside_the_oracle(tmp_path: Path) -> None:
    from dexemg_cli.sim.loop_control import LoopControl, loop_controllers
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench

    glove = loop_controllers(LoopBench(), (GLOVE,))
    assert isinstance(glove[GLOVE], Controller) and isinstance(glove[GLOVE], LoopControl)
    config = BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    run = run_bench("grasp", config, {"oracle": Oracle(), **glove}, tmp_path / "out")
    assert run.grasp is not None
    assert [t.controller for t in run.grasp.trials] == ["oracle", GLOVE]
    loop = run.payload["loop"]
    assert loop["controls"] == [GLOVE] and loop["model"] is None
    assert [t["controller"] for t in loop["trials"]] == [GLOVE]
    assert GLOVE not in run.payload  # the loop rows are reported together, under "loop"


def test_a_loop_control_refuses_what_it_cannot_run() -> None:
    from dexemg_cli.sim.bench import trial_setup
    from dexemg_cli.sim.loop_control import LoopControl
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench

    with pytest.raises(DexemgError, match="unknown loop control 'emg-sideways'"):
        LoopControl(LoopBench(), "emg-sideways")
    with pytest.raises(DexemgError, match="need a checkpoint"):
        LoopControl(LoopBench(), "emg-closed")
    glove = LoopControl(LoopBench(), GLOVE)
    with pytest.raises(DexemgError, match="no teleop-loop run of task 'juggling'"):
        glove.task_trial(GLOVE, "juggling", 0, 0)
    config = BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    with pytest.raises(DexemgError, match="runs as the row 'glove', not 'mine'"):
        glove.grasp_trial("mine", trial_setup(config, "trained", "sphere", 0), config)


SAMPLE_MODEL = Path(__file__).resolve().parents[1] / "sample_data" / "emg2pose-synthetic.pt"


@pytest.mark.skipif(not SAMPLE_MODEL.exists(), reason="sample model not shipped")
@pytest.mark.parametrize("control, reacts, effort", [
    ("emg-open", False, False), ("emg-closed", True, False), ("emg-closed+effort", True, True),
])
def test_a_direct_loop_call_means_what_the_tables_mean(monkeypatch, control, reacts, effort):
    """`run_loop_trial`, `run_loop_packaging`, `run_loop_wiping` called with a raw LoopBench
    apply the control's meaning themselves (`control_spec`), as the tables do: the loop they
    drive reacts and maps the effort exactly when the control says so."""
    from dexemg_cli.sim import loop_tasks, loop_trial
    from dexemg_cli.sim.bench import trial_setup
    from dexemg_cli.sim.loop_spec import LoopBench
    from dexemg_cli.teleop.config import TeleopConfig

    seen = []

    class Stop(Exception):
        pass

    def drive(scene, operator, spec, *args, **kwargs):
        seen.append((spec.reaction.enabled, spec.teleop_config.effort.enabled,
                     operator.config.enabled))
        raise Stop

    monkeypatch.setattr(loop_trial, "drive", drive)
    monkeypatch.setattr(loop_tasks, "drive", drive)
    base = TeleopConfig()
    on = replace(base, effort=replace(base.effort, enabled=True))
    raw = LoopBench(model=SAMPLE_MODEL, teleop_config=on)  # effort mapped
    config = BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    for call in (lambda: loop_trial.run_loop_trial(trial_setup(config, "trained", "sphere", 0),
                                                   raw, control),
                 lambda: loop_tasks.run_loop_packaging(0, raw, control),
                 lambda: loop_tasks.run_loop_wiping(0, raw, control)):
        with pytest.raises(Stop):
            call()
    assert seen == [(reacts, effort, reacts)] * 3


def test_worker_processes_run_the_same_trials() -> None:
    """`jobs` worker processes (spawned) give the table the same trials, in the same order, as
    one process: every trial is deterministic on its own clock."""
    from dexemg_cli.sim.bench import run_benchmark

    config = BenchConfig(trials=2, conditions=("trained",), categories=("sphere",))
    oracle = {"oracle": Oracle()}
    one, two = run_benchmark(config, oracle), run_benchmark(config, oracle, jobs=2)
    assert [replace(t, wall_time_s=0.0) for t in one.trials] == [
        replace(t, wall_time_s=0.0) for t in two.trials]
    assert [t.trial for t in two.trials] == [0, 1]


def test_a_scripted_controller_must_say_how_the_fingers_move():
    class NoFingers(ScriptedController):
        pass

    with pytest.raises(TypeError, match="fingers_for"):
        NoFingers()

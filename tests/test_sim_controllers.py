"""The benchmark's `Controller` contract: a controller written only against it runs end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.bench import BenchConfig
from dexemg_cli.sim.bench_run import check_bench, run_bench
from dexemg_cli.sim.controllers import Controller, Oracle, ScriptedController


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

"""The glove row on the long-horizon tasks: the operator's glove, retargeted and streamed through
the real teleop loop (no EMG, no checkpoint), judged by the tasks' own judges."""

from __future__ import annotations

import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, loop_controls


def test_packaging_runs_with_the_glove_through_the_teleop_loop():
    from dexemg_cli.sim.loop_tasks import run_loop_packaging

    trial = run_loop_packaging(1, LoopBench(), GLOVE)  # trial 1: the can, as the EMG test's
    result, teleop = trial.result, trial.teleop.as_dict()
    assert result.controller == GLOVE and result.object_name == "can_66mm"
    # the retargeted glove grasp carries the can into the box and the open hand pushes it
    assert result.grasp and result.execution and result.one_shot
    assert trial.picks[0].grasped and not trial.picks[0].dropped
    assert teleop["ticks"] >= 50 * (result.sim_time_s - 0.05) * 0.98
    assert teleop["predictions_rejected"] == 0
    assert trial.commands.nonfinite == 0 and trial.commands.max_limit_excess_rad == 0.0


def test_the_loop_task_table_takes_the_glove_row_without_a_checkpoint():
    from dexemg_cli.sim.loop_control import run_loop_task

    with pytest.raises(DexemgError, match="no loop rows to run"):
        run_loop_task("packaging", 1, LoopBench(), glove=False)
    with pytest.raises(DexemgError, match="no teleop-loop run of task 'juggling'"):
        run_loop_task("juggling", 1, LoopBench(), glove=True)
    # the rows every task takes: the glove, then the EMG rows only with a checkpoint
    assert loop_controls(LoopBench(), glove=True) == (GLOVE,)
    assert loop_controls(LoopBench(), glove=False) == ()

"""One judge per task: every driver (the scripted oracle, error replay, the teleop loop) takes
its verdicts from `sim.judges` / the task judges in `sim.tasks`, and none judges on its own."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.sim import bench, judges, tasks
from dexemg_cli.sim.judges import GraspJudge, GraspPlaceJudge
from dexemg_cli.sim.loop_spec import GLOVE, LoopBench
from dexemg_cli.sim.loop_trial import run_loop_trial

SIM = Path(__file__).resolve().parents[1] / "src" / "dexemg_cli" / "sim"
# The names a verdict is made of: thresholds, predicates and the judges' own state.
JUDGING = {"GRASPED_HEIGHT_M", "SLIP_DISTANCE_M", "PUSH_GOAL_M", "WIPE_COVERAGE_THRESHOLD",
           "WIPE_LET_GO_S", "WIPE_MIN_CLOSURE", "TARGET_RADIUS_M", "ON_TABLE_TOLERANCE_M",
           "in_box", "hand_closure", "footprint_cells", "PlacementJudge", "CrushJudge",
           "trial_outcome"}


def _names(node: ast.AST) -> set[str]:
    """Every name and attribute a piece of code refers to (imports are not references)."""
    out = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Name):
            out.add(n.id)
        elif isinstance(n, ast.Attribute):
            out.add(n.attr)
    return out


def _function(path: Path, name: str) -> ast.AST:
    tree = ast.parse(path.read_text())
    return next(n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == name)


LOOP_MODULES = ("loop_trial.py", "loop_output.py", "loop_tasks.py", "loop_control.py",
                "loop_tables.py", "loop_spec.py", "loop_results.py")


@pytest.mark.parametrize("path", LOOP_MODULES)
def test_the_loop_has_no_judging_code_of_its_own(path: str) -> None:
    used = _names(ast.parse((SIM / path).read_text())) & JUDGING
    assert used == set(), f"{path} judges on its own with {sorted(used)}"


def test_every_loop_module_is_checked() -> None:
    """A new loop module (`sim/loop_*.py`) joins the check above."""
    assert {p.name for p in SIM.glob("loop_*.py")} == set(LOOP_MODULES)


@pytest.mark.parametrize("path, function", [
    ("bench.py", "run_trial"), ("tasks.py", "run_packaging"), ("tasks.py", "run_wiping"),
])
def test_the_scripted_drivers_have_no_judging_code_either(path: str, function: str) -> None:
    used = _names(_function(SIM / path, function)) & JUDGING
    assert used == set(), f"{path}:{function} judges on its own with {sorted(used)}"


def test_judging_code_written_into_the_loop_is_seen() -> None:
    """The structural test above is not vacuous: judging code written into a driver is seen."""
    source = (SIM / "loop_trial.py").read_text() + "\nX = SLIP_DISTANCE_M\n"
    assert _names(ast.parse(source)) & JUDGING == {"SLIP_DISTANCE_M"}


def _setup():
    return bench.trial_setup(bench.BenchConfig(trials=1, conditions=("trained",),
                                               categories=("sphere",)), "trained", "sphere", 0)


def test_every_grasp_driver_follows_the_one_grasp_rule(monkeypatch) -> None:
    """Raise the grasp threshold in the judge alone: the oracle's trial, the glove's trial
    through the teleop loop and the oracle's packaging pick all become misses, though the
    object did rise well above the usual 4 cm in the hand (the physics is unchanged)."""
    setup = _setup()
    monkeypatch.setattr(judges, "GRASPED_HEIGHT_M", 10.0)  # nothing is ever lifted 10 m
    oracle = bench.run_trial(setup)
    assert oracle.outcome == "miss" and oracle.max_lift_m > 0.05
    # the operator still sees the object rise (its perception is not the judge), so the loop
    # trial runs as it would; only its verdict follows the judge
    glove = run_loop_trial(setup, LoopBench(), GLOVE)
    assert glove.result.outcome == "miss" and not glove.one_shot_grasped
    assert glove.result.max_lift_m > 0.05 and glove.attempts_used == 1
    assert not tasks.run_packaging(0).grasp


def test_a_grasp_is_judged_at_the_end_of_its_lift_and_a_drop_only_while_carried() -> None:
    judge = GraspJudge(lift_end_s=1.0, release_s=2.0)
    held = np.zeros(3)
    judge.observe(0.5, np.array([0.0, 0.0, 0.80]), held)  # the rest height: first seen
    judge.observe(1.0, np.array([0.0, 0.0, 0.85]), held)  # 5 cm up at the lift's end
    assert judge.judged and judge.grasped
    judge.observe(1.5, np.array([0.0, 0.0, 0.85]), held + [0.05, 0, 0], carried=False)
    assert not judge.dropped  # given up: no longer judged
    judge.observe(1.6, np.array([0.0, 0.0, 0.85]), held + [0.05, 0, 0])
    assert judge.dropped
    late = GraspJudge(lift_end_s=1.0, release_s=2.0, rest_z_m=0.80)
    late.observe(1.0, np.array([0.0, 0.0, 0.83]), held)
    late.observe(1.5, np.array([0.0, 0.0, 0.83]), held + [0.1, 0, 0])
    assert not late.grasped and not late.dropped  # a miss cannot be dropped


def test_the_verdict_judges_the_last_attempt_and_counts_the_first_as_one_shot() -> None:
    judge = GraspPlaceJudge((0.0, 0.2), rest_z_m=0.80, crush_force_n=None)
    miss, hit = judge.attempt(_script(), 0.0, 0.80), judge.attempt(_script(), 5.0, 0.80)
    miss.grasped, hit.grasped = False, True
    for t in np.arange(0.0, 1.0, 0.01):  # the object settled in the target, hand away
        judge.observe(float(t), None, np.array([0.0, 0.2, 0.80]), lambda: False)
    verdict = judge.verdict(np.array([0.0, 0.2, 0.80]))
    assert verdict.success and verdict.outcome == "success" and verdict.attempts == 2
    assert not verdict.one_shot_success and not verdict.one_shot_grasped
    assert judge.crush.peak_n == 0.0  # no crush threshold: nothing measured


def _script():
    """A minimal trial script: the phase table a grasp judge reads."""
    from types import SimpleNamespace

    return SimpleNamespace(phase_names=("reach", "lift", "transport", "release"),
                           phase_starts_s=(0.0, 1.0, 2.0, 3.0), duration_s=4.0)

"""Fragile and heavy objects in real MuJoCo: an egg is crushed by a squeeze far beyond contact
and survives the oracle's normal grip; a heavy ball slips from the default retargeted grip and
holds with 0.1 rad more closure; every driver judges crush with the same judge."""

from __future__ import annotations

import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim import bench
from dexemg_cli.sim.hand import sim_hand
from dexemg_cli.sim.objects import (
    CATEGORIES,
    FORCE_CATEGORIES,
    FRAGILE_CRUSH_N,
    PUBLISHED_CATEGORIES,
    objects_for,
)
from dexemg_cli.sim.script import grasp_plan

CONFIG = bench.BenchConfig(trials=1, categories=FORCE_CATEGORIES)
WAVE22 = sim_hand("wave22", "right")


def _trial(category: str, fingers) -> bench.TrialResult:
    return bench.run_trial(bench.trial_setup(CONFIG, "trained", category, 0), fingers)


def test_force_categories_extend_the_published_five_without_moving_their_seeds():
    assert CATEGORIES[:5] == PUBLISHED_CATEGORIES
    assert bench.BenchConfig().categories == PUBLISHED_CATEGORIES
    for cat in FORCE_CATEGORIES:
        assert objects_for(cat, "trained") and len(objects_for(cat, "unseen")) == 2
    assert all(o.crush_force_n == FRAGILE_CRUSH_N for o in objects_for("fragile", "unseen"))
    assert all(o.crush_force_n is None for o in objects_for("heavy", "trained"))
    assert grasp_plan("fragile").name == grasp_plan("sphere").name
    with pytest.raises(DexemgError, match="unknown object category"):
        bench.BenchConfig(categories=("glass",))


def test_an_egg_is_crushed_by_a_squeeze_far_beyond_contact():
    result = _trial("fragile", bench.over_closed_fingers(0.3))
    assert result.crushed and result.outcome == "crushed" and not result.success
    assert result.peak_grip_n > 1.2 * FRAGILE_CRUSH_N


def test_an_egg_survives_the_normal_grip():
    result = _trial("fragile", bench.over_closed_fingers(0.0))
    assert not result.crushed and result.success
    assert 0.0 < result.peak_grip_n < FRAGILE_CRUSH_N


def test_a_heavy_ball_slips_from_the_default_grip_and_holds_with_more_closure():
    # the 58 mm paperweight (unseen, trial 1): the retargeter's wrapping fingers hold the
    # trained 65 mm ball of trial 0 without more closure
    setup = bench.trial_setup(CONFIG, "unseen", "heavy", 1)
    loose = bench.run_trial(setup, bench.over_closed_fingers(0.0, retarget_onto=WAVE22))
    assert not loose.success and loose.outcome in ("drop", "miss")
    firm = bench.run_trial(setup, bench.over_closed_fingers(0.1, retarget_onto=WAVE22))
    assert firm.success and not firm.crushed


def test_the_loop_judges_crush_with_the_oracle_judge():
    """The glove row (the teleop loop) measures the same grip force on the egg."""
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
    from dexemg_cli.sim.loop_trial import run_loop_trial

    setup = bench.trial_setup(CONFIG, "trained", "fragile", 0)
    spec = control_spec(LoopBench(), GLOVE)
    result = run_loop_trial(setup, spec, GLOVE).result
    assert result.peak_grip_n > 0.0  # the loop fed the crush judge the grip force
    assert result.crushed == (result.outcome == "crushed")
    assert not (result.crushed and result.success)

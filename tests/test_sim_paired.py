"""The trial-by-trial comparison of two stored loop runs (`benchmarks/sim/sim_paired.py`): trials
pair by row and identity, the counts and the sign test come from the pairs only, and each
results layout it reads gives up its loop trials."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.sim.sim_paired import compare, loop_trials  # noqa: E402


def _trial(ctl: str, condition: str, trial: int, outcome: str, **extra) -> dict:
    return {"controller": ctl, "condition": condition, "category": "cylinder", "trial": trial,
            "object_name": "jar_76mm" if trial % 2 else "can_66mm",
            "success": outcome == "success", "outcome": outcome, **extra}


def test_pairs_count_changes_and_the_sign_test():
    before = [_trial("emg-closed", "trained", k, "misplaced" if k < 3 else "success")
              for k in range(6)] + [_trial("emg-closed", "unseen", 0, "success")]
    after = [_trial("emg-closed", "trained", k, "success" if k != 5 else "drop")
             for k in range(6)] + [_trial("emg-closed", "unseen", 0, "success"),
                                  _trial("emg-closed", "unseen", 9, "success")]  # unpaired
    row = compare(before, after)["emg-closed"]
    assert row["trials"] == 7  # the unpaired trial is left out
    assert row["before"] == {"trained": 3, "unseen": 1}
    assert row["after"] == {"trained": 5, "unseen": 1}
    assert (row["gained"], row["lost"]) == (3, 1)
    assert row["sign_test_p"] == pytest.approx(0.625)  # 2 · P(X ≤ 1), X ~ Bin(4, 0.5)
    assert row["transitions"] == {"misplaced → success": 3, "success → drop": 1}
    assert row["objects_moved"] == {"can_66mm": 2}  # the jar: one placed, one lost
    assert "crushed_before" not in row


def test_fragile_rows_report_crushes_and_tasks_pair_by_task():
    before = [_trial("glove", "trained", 0, "crushed", category="fragile", crushed=True)]
    after = [_trial("glove", "trained", 0, "success", category="fragile", crushed=False)]
    row = compare(before, after)["glove"]
    assert (row["crushed_before"], row["crushed_after"]) == (1, 0)
    task = [{"controller": "emg-closed", "task": "packaging", "trial": 0, "with_retry": False,
             "one_shot": False, "object_name": "sponge"}]
    done = [dict(task[0], with_retry=True, one_shot=True)]
    row = compare(task, done)["emg-closed"]
    assert row["before"] == {"packaging": 0} and row["after"] == {"packaging": 1}
    assert row["transitions"] == {"failed → success": 1}


@pytest.mark.parametrize("doc", [
    {"loop": {"trials": [1]}}, {"wave22": {"loop_trials": [1]}},
    {"rows": {"loop_trials": [1]}}, {"trials": [1]}])
def test_every_results_layout_gives_its_loop_trials(doc):
    assert loop_trials(doc) == [1]


def test_a_file_without_loop_trials_is_refused():
    with pytest.raises(SystemExit, match="no loop trials"):
        loop_trials({"table": {}})

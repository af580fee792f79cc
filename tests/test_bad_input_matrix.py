"""The bad-input matrix's checker, tested: its verdicts on made-up outcomes, and a subset of
its cases (one per command family) run for real. The full matrix is
benchmarks/cli/bad_input_matrix.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from benchmarks.cli.bad_input_matrix import CASES, judge, make_inputs, run_case

SUBSET = (
    ("record", "unknown task"), ("retarget", "checkpoint given as a session"),
    ("train", "random bytes"), ("eval", "checkpoint as session"),
    ("info", "truncated session"), ("doctor", "output is the input"),
    ("calibrate", "--limit with --emg-only"), ("teleop", "model for another hand"),
    ("teleop export", "existing output without --force"), ("sim render", "odd width"),
    ("sim view", "negative port"), ("export ros2", "random bytes"),
    ("hand import", "random bytes"), ("model convert", "unknown hand"),
    ("import emg2pose", "inf label rate"),
)
BEFORE = {"session.mcap": "aa", "adir": "dir"}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    folder = tmp_path_factory.mktemp("matrix") / "inputs"
    return folder, make_inputs(folder, derived=False)


def test_a_clean_refusal_passes() -> None:
    line, reasons = judge(2, "error: x.mcap already exists; pass --force\n", BEFORE, BEFORE)
    assert line.startswith("error:") and reasons == []


@pytest.mark.parametrize(("rc", "stderr", "after", "reason"), [
    (0, "", BEFORE, "exit 0"),
    (None, "", BEFORE, "timed out"),
    (1, "Traceback (most recent call last):\nValueError: x\n", BEFORE, "traceback"),
    (2, "error: cannot read URDF\nError: XML_ERROR_PARSING_TEXT\n", BEFORE, "2 stderr lines"),
    (2, "usage: something went wrong\n", BEFORE, "does not start with 'error:'"),
    (2, "error: no\n", {**BEFORE, "out.mcap.partial": "bb"}, "left behind: out.mcap.partial"),
    (2, "error: no\n", {**BEFORE, "session.mcap": "cc"}, "input changed: session.mcap"),
    (2, "error: no\n", {"adir": "dir"}, "input changed: session.mcap"),
])
def test_each_fault_fails_the_case(rc, stderr: str, after: dict[str, str], reason: str) -> None:
    _, reasons = judge(rc, stderr, BEFORE, after)
    assert any(reason in r for r in reasons), reasons


def test_the_subset_names_cases_of_the_matrix() -> None:
    table = {(c.command, c.why) for c in CASES}
    assert set(SUBSET) <= table
    assert len(CASES) >= 80 and len({c.command for c in CASES}) >= 20


@pytest.mark.parametrize(("command", "why"), SUBSET, ids=[f"{c}: {w}" for c, w in SUBSET])
def test_matrix_case(command: str, why: str, inputs: tuple[Path, dict[str, str]],
                     tmp_path: Path) -> None:
    folder, names = inputs
    case = next(c for c in CASES if (c.command, c.why) == (command, why))
    row = run_case(case, folder, names, tmp_path)
    assert row["pass"], row

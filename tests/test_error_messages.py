"""Messages for damaged files and wrong paths say what is wrong: never an empty `(Name: )`,
never `no such file` for something that exists."""

from __future__ import annotations

from mcap.exceptions import EndOfFile
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import describe
from tests.conftest import write_small_session

runner = CliRunner()


def test_describe_never_leaves_an_empty_detail() -> None:
    assert describe(EndOfFile()) == "the file ends in the middle of a record"
    assert describe(ValueError("bad")) == "ValueError: bad"
    assert describe(KeyError()) == "KeyError"


def test_a_folder_is_called_a_folder(tmp_path) -> None:
    for command in (["doctor"], ["doctor", "--recover"], ["info"]):
        res = runner.invoke(app, [*command, str(tmp_path)])
        assert res.exit_code == 2, res.output
        assert "is a folder, not a session file" in res.output and "Traceback" not in res.output


def test_truncated_files_say_so(tmp_path) -> None:
    whole = write_small_session(tmp_path / "whole.mcap")
    data = whole.read_bytes()
    for keep in (8, 300, len(data) // 2):
        cut = tmp_path / f"cut{keep}.mcap"
        cut.write_bytes(data[:keep])
        info = runner.invoke(app, ["info", str(cut)])
        assert info.exit_code == 2 and "ends before its footer" in info.output, info.output
        doctor = runner.invoke(app, ["doctor", str(cut)])
        assert doctor.exit_code != 0 and ": )" not in doctor.output, doctor.output
        assert "truncated" in doctor.output or "ends in the middle" in doctor.output

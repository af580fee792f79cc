"""The typed TOML loader: every config kind × every class of bad value, via the loader and via
the real CLI commands that read the file (exit 2, one line naming file, key, type and range)."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import typing
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.devices.recorder import CueFile, load_cues
from dexemg_cli.errors import DexemgError
from dexemg_cli.retarget.config import RetargetFile, builtin_config_names
from dexemg_cli.retarget.config import load_config as load_retarget
from dexemg_cli.synth.config import SynthConfig, load_synth_config
from dexemg_cli.teleop.config import TeleopConfig
from dexemg_cli.teleop.config import load_config as load_teleop
from dexemg_cli.toml_config import _split, describe, has_range, load, numeric_fields
from dexemg_cli.train.config import TrainConfig, load_train_config
from tests.conftest import write_small_session

runner = CliRunner()

_PAIRS = '\n[[pairs]]\nhuman = "index_tip"\nrobot = "{side}_index_fingertip"\n'
_CUE = '\n[[cue]]\nprompt = "Rest"\nlabel = "rest"\n'

# kind → (text appended to every case unless the case replaces it, loader)
KINDS = {
    "retarget": (_PAIRS, load_retarget),
    "train": ("", load_train_config),
    "teleop": ("", load_teleop),
    "synth": ("", load_synth_config),
    "cues": (_CUE, load_cues),
}

# (kind, class of mistake, TOML text, what the one-line error must contain, keep the base?)
CASES = [
    ("retarget", "truthy string", 'collision.enabled = "no"',
     'collision.enabled = "no": expected true or false', True),
    ("retarget", "float as int", "solver.max_iterations = 2.5",
     "solver.max_iterations = 2.5: expected an integer in [1, 10000]", True),
    ("retarget", "word as number", 'smoothing.alpha = "high"',
     'smoothing.alpha = "high": expected a number in (0, 1]', True),
    ("retarget", "scalar as table", "collision = 3.0", "collision = 3.0: expected a table", True),
    ("retarget", "unknown key", "solver.iterations = 3",
     "unknown key solver.iterations; valid keys here: max_iterations,", True),
    ("retarget", "out of range", "collision.samples = 1000000000",
     "collision.samples = 1000000000: expected an integer in [1, 1000000]", True),
    ("retarget", "list of scalars", "pairs = [1, 2]", "pairs[0] = 1: expected a table", False),
    ("train", "truthy string", 'data.cache = "no"', 'data.cache = "no": expected true or false',
     True),
    ("train", "float as int", "optim.epochs = 2.5",
     "optim.epochs = 2.5: expected an integer in [1, 100000]", True),
    ("train", "word as number", 'optim.epochs = "many"',
     'optim.epochs = "many": expected an integer in [1, 100000]', True),
    ("train", "scalar as table", "optim = 3.0", "optim = 3.0: expected a table", True),
    ("train", "unknown key", "optim.epochz = 3",
     "unknown key optim.epochz; valid keys here: epochs,", True),
    ("train", "out of range", "model.window_samples = 1000000000",
     "model.window_samples = 1000000000: expected an integer in [1, 200000]", True),
    ("train", "float as int", "model.channels = 1e8",
     "model.channels = 100000000.0: expected an integer in [1, 256]", True),
    ("train", "list of scalars", "model.convs = [1, 2]",
     "model.convs[0] = 1: expected a table", True),
    ("train", "union member out of range", "ridge.alpha = -1",
     'ridge.alpha = -1: expected a number in [0, 1e12] or one of "auto"', True),
    ("teleop", "truthy string", 'safety.collision_check = "no"',
     'safety.collision_check = "no": expected true or false', True),
    ("teleop", "float as int", "loop.threads = 2.5",
     "loop.threads = 2.5: expected an integer in [0, 256]", True),
    ("teleop", "word as number", 'loop.threads = "two"',
     'loop.threads = "two": expected an integer in [0, 256]', True),
    ("teleop", "word as number", 'loop.smoothing = "high"',
     'loop.smoothing = "high": expected a number in [0, 100]', True),
    ("teleop", "scalar as table", "safety.velocity_overrides_rad_s = 3.0",
     "safety.velocity_overrides_rad_s = 3.0: expected a table of name = a number in (0, 1e6]",
     True),
    ("teleop", "unknown key", "loop.speed = 1",
     "unknown key loop.speed; valid keys here: rate_hz,", True),
    ("teleop", "out of range", "signal.window_samples = 1e9",
     "signal.window_samples = 1000000000.0: expected an integer in [32, 65536]", True),
    ("teleop", "list of scalars", "wrist.home_xyz_m = [1, 2]",
     "wrist.home_xyz_m[2] is missing: expected a number in [-10, 10]", True),
    ("synth", "float as int", "user = 2.5", "user = 2.5: expected an integer in [0, 1000000]",
     True),
    ("synth", "word as number", 'duration_s = "long"',
     'duration_s = "long": expected a number in (0, 86400]', True),
    ("synth", "unknown key", "colour = 1", "unknown key colour; valid keys here: user,", True),
    ("synth", "out of range", "emg_channel_count = 1000",
     "emg_channel_count = 1000: expected an integer in [1, 64]", True),
    ("synth", "list of scalars", "protocol = [1, 2]",
     'protocol[0] = 1: expected one of "grasp", "objects", "rotate", "free", "rest"',
     True),
    ("cues", "float as int", '[[cue]]\nprompt = "Grasp"\nlabel = "grasp"\ntrial = 2.5',
     "cue[0].trial = 2.5: expected an integer in [0, 1000000]", False),
    ("cues", "word as number", '[[cue]]\nprompt = "Grasp"\nlabel = "grasp"\ntrial = "two"',
     'cue[0].trial = "two": expected an integer in [0, 1000000]', False),
    ("cues", "unknown key", '[[cue]]\nprompt = "Grasp"\nlabel = "grasp"\ncolour = 1',
     "unknown key cue[0].colour; valid keys here: prompt, label,", False),
    ("cues", "out of range", '[[cue]]\nprompt = "Grasp"\nlabel = "grasp"\ntrial = -1',
     "cue[0].trial = -1: expected an integer in [0, 1000000]", False),
    ("cues", "list of scalars", "cue = [1, 2]", "cue[0] = 1: expected a table", False),
    ("cues", "scalar as table", "cue = 3", "cue = 3: expected a non-empty list of tables", False),
]
IDS = [f"{kind}-{what}-{i}" for i, (kind, what, *_rest) in enumerate(CASES)]


def _write(tmp_path: Path, kind: str, text: str, keep_base: bool) -> Path:
    path = tmp_path / f"{kind}.toml"
    path.write_text(text + "\n" + (KINDS[kind][0] if keep_base else ""))
    return path


@pytest.mark.parametrize(("kind", "what", "text", "expected", "keep_base"), CASES, ids=IDS)
def test_loader_rejects_each_bad_value_with_one_line(tmp_path, kind, what, text, expected,
                                                     keep_base):
    path = _write(tmp_path, kind, text, keep_base)
    with pytest.raises(DexemgError) as info:
        KINDS[kind][1](path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    assert expected in message


def test_a_value_every_union_member_refuses_is_one_mistake(tmp_path):
    path = tmp_path / "train.toml"
    path.write_text('[ridge]\nalpha = "often"\n')
    with pytest.raises(DexemgError) as info:
        load_train_config(path)
    assert str(info.value).endswith('ridge.alpha = "often": expected a number in [0, 1e12] '
                                    'or one of "auto"')
    path.write_text('[ridge]\nalpha = "often"\nlags = 0\n')
    with pytest.raises(DexemgError, match=r"\(and 1 more error\)$"):
        load_train_config(path)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_the_base_documents_load(tmp_path, kind):
    """The cases above fail because of their one bad value, not because of the base."""
    KINDS[kind][1](_write(tmp_path, kind, "", True))


def _cli_args(kind: str, path: Path, work: Path, files: dict[str, Path]) -> list[str]:
    if kind == "retarget":
        return ["retarget", str(files["session"]), "-o", str(work / "out.mcap"),
                "--config", str(path)]
    if kind == "train":
        return ["train", str(files["session"]), "--out", str(work / "run"), "--config", str(path)]
    if kind == "teleop":
        return ["teleop", "--model", str(files["ckpt"]), "--emg", f"replay:{files['session']}",
                "--robot", "none", "--duration", "0.2s", "--no-panel", "--config", str(path)]
    assert kind == "cues"
    return ["record", "--emg", "lsl:type=EMG", "--duration", "1s", "--cues", str(path),
            "-o", str(work / "live.mcap")]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from tests.teleop_support import write_checkpoint

    d = tmp_path_factory.mktemp("loader-cli")
    return {"session": write_small_session(d / "s.mcap"), "ckpt": write_checkpoint(d / "m.pt")}


CLI_CASES = [c for c in CASES if c[0] != "synth"]  # no command reads a synthetic config file


@pytest.mark.parametrize(("kind", "what", "text", "expected", "keep_base"), CLI_CASES,
                         ids=[i for i, c in zip(IDS, CASES, strict=True) if c[0] != "synth"])
def test_cli_rejects_each_bad_value_exit_2_one_line(tmp_path, files, kind, what, text,
                                                    expected, keep_base):
    path = _write(tmp_path, kind, text, keep_base)
    work = tmp_path / "work"
    work.mkdir()
    before = {p: p.read_bytes() for p in (path, files["session"])}
    result = runner.invoke(app, _cli_args(kind, path, work, files))
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ") and str(path) in lines[0] and expected in lines[0]
    assert "Traceback" not in result.output
    assert {p: p.read_bytes() for p in before} == before  # inputs untouched
    assert list(work.iterdir()) == []  # nothing written, not even a .partial


def test_command_line_values_are_checked_like_the_file(tmp_path):
    with pytest.raises(DexemgError, match=r"command line: loop.rate_hz = 1000000000.0: "
                                          r"expected a number in \[1, 1000\]"):
        load_teleop(None, loop__rate_hz=1e9)
    with pytest.raises(DexemgError, match=r"command line: loop.smoothing = nan"):
        load_teleop(None, loop__smoothing=float("nan"))
    with pytest.raises(DexemgError, match=r"command line: optim.epochs = 0: expected an integer"):
        TrainConfig().with_overrides(epochs=0)
    with pytest.raises(DexemgError, match=r"command line: duration_s = 1000000000.0: expected a n"):
        load_synth_config(None, duration_s=1e9)


def test_dates_and_non_finite_numbers_are_rejected(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text("[loop]\nrate_hz = 1979-05-27\n")
    with pytest.raises(DexemgError, match="loop.rate_hz = 1979-05-27: no setting takes a date"):
        load_teleop(path)
    path.write_text("[loop]\nrate_hz = inf\n")
    with pytest.raises(DexemgError, match=r"loop.rate_hz = inf: expected a number in \[1, 1000\]"):
        load_teleop(path)


def test_several_mistakes_report_the_first_and_count_the_rest(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text('[loop]\nrate_hz = 0\nthreads = -1\n[safety]\ncollision_check = "no"\n')
    with pytest.raises(DexemgError, match=r"loop.rate_hz = 0: .*\(and 2 more errors\)$"):
        load_teleop(path)


ROOTS = {"retarget": RetargetFile, "train": TrainConfig, "teleop": TeleopConfig,
         "synth": SynthConfig, "cues": CueFile}


@pytest.mark.parametrize("kind", sorted(ROOTS))
def test_every_numeric_field_states_its_allowed_range(kind):
    fields = numeric_fields(ROOTS[kind])
    assert fields
    unbounded = [name for name, annotation in fields if not has_range(annotation)]
    assert unbounded == [], f"give these fields an Interval(...): {unbounded}"


@pytest.mark.parametrize("root", [TrainConfig, TeleopConfig, SynthConfig])
def test_defaults_pass_their_own_validation(root):
    default = root()
    assert load(root, dataclasses.asdict(default), "defaults") == default


def test_shipped_retarget_configs_pass_the_loader():
    for name in builtin_config_names():
        assert load_retarget(name).pairs


def test_descriptions_read_as_words():
    from typing import Annotated, Literal

    from annotated_types import Interval

    assert describe(Annotated[int, Interval(ge=1, le=10)]) == "an integer in [1, 10]"
    assert describe(Annotated[float, Interval(gt=0.0)]) == "a number > 0"
    assert describe(tuple[str, ...]) == "a list of strings"
    assert describe(Literal["a", "b"]) == 'one of "a", "b"'
    assert describe(bool) == "true or false"
    # every branch, singular and plural, as written before `describe` was split in two
    assert describe(Literal["a", "b"], plural=True) == 'values from "a", "b"'
    assert describe(tuple[float, float, float]) == "a list of 3 numbers"
    assert describe(tuple[int, str]) == "a list of 2 values (an integer, a string)"
    assert describe(dict[str, float]) == "a table of name = a number"
    assert describe(int | None) == "an integer"
    assert describe(tuple[Annotated[float, Interval(ge=0.0)], ...], plural=True) == (
        "a list of numbers ≥ 0")
    assert describe(TrainConfig) == "a table" and describe(TrainConfig, plural=True) == "tables"


def test_loading_a_config_imports_no_heavy_library():
    """CLI start-up: the config modules and the loader pull in neither torch, pinocchio nor
    mujoco, and pydantic only once a file is actually validated."""
    code = (
        "import sys\n"
        "import dexemg_cli.toml_config, dexemg_cli.teleop.config, dexemg_cli.retarget.config\n"
        "import dexemg_cli.synth.config, dexemg_cli.devices.recorder\n"
        "assert 'pydantic' not in sys.modules, 'pydantic imported at module level'\n"
        "from dexemg_cli.teleop.config import load_config\n"
        "load_config(None, loop__rate_hz=25.0)\n"
        "from dexemg_cli.retarget.config import load_config as r\n"
        "r('wave22-manus-25')\n"
        "heavy = {'torch', 'pinocchio', 'mujoco', 'coal', 'matplotlib'} & set(sys.modules)\n"
        "assert not heavy, heavy\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={**os.environ,
                                 "PYTHONPATH": str(Path(__file__).parents[1] / "src")})
    assert result.returncode == 0, result.stderr


def test_the_configuration_reference_is_generated_from_the_code():
    root = Path(__file__).parents[1]
    result = subprocess.run([sys.executable, str(root / "scripts" / "config_reference.py"),
                             "--check"], capture_output=True, text=True,
                            env={**os.environ, "PYTHONPATH": str(root / "src")})
    assert result.returncode == 0, result.stderr


def _leaves(root: type) -> list[tuple[str, str, object]]:
    """(table, key, annotation) of every scalar-ish key of a two-level config."""
    out = []
    for table in dataclasses.fields(root):
        sub = typing.get_type_hints(root)[table.name]
        for name, annotation in typing.get_type_hints(sub, include_extras=True).items():
            if not dataclasses.is_dataclass(_split(annotation)[0]) and name not in ("convs",
                                                                                    "tds"):
                out.append((table.name, name, annotation))
    return out


def _within(value: object, annotation: object) -> bool:
    """Whether an accepted value keeps to the bounds its annotation states."""
    tp, metadata = _split(annotation)
    if tp is bool:
        return isinstance(value, bool)
    if tp in (int, float):
        ok = isinstance(value, tp if tp is int else (int, float)) and not isinstance(value, bool)
        for m in metadata:
            for name, test in (("ge", lambda a, b: a >= b), ("gt", lambda a, b: a > b),
                               ("le", lambda a, b: a <= b), ("lt", lambda a, b: a < b)):
                bound = getattr(m, name, None)
                ok = ok and (bound is None or test(value, bound))
        return ok
    return True


VALUES = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                   st.lists(st.integers(-5, 5), max_size=4),
                   st.dictionaries(st.text(max_size=4), st.floats(-10, 10), max_size=2))


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_value_anywhere_is_either_refused_in_one_line_or_within_range(data):
    root = data.draw(st.sampled_from([TeleopConfig, TrainConfig]))
    table, key, annotation = data.draw(st.sampled_from(_leaves(root)))
    value = data.draw(VALUES)
    try:
        config = load(root, {table: {key: value}}, "fuzz.toml")
    except DexemgError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.toml: ")
        return
    assert _within(getattr(getattr(config, table), key), annotation)

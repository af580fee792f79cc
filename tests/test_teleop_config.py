"""Teleop configuration: defaults, TOML loading, overrides and validation messages."""

from __future__ import annotations

import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.teleop.config import TeleopConfig, load_config


def test_defaults_match_the_documented_rules():
    cfg = TeleopConfig()
    assert cfg.loop.rate_hz == 50.0 and cfg.loop.mode == "stream"
    assert cfg.watchdog.hold_after_s == 0.1 and cfg.watchdog.rest_after_s == 1.0
    assert cfg.safety.collision_check


def test_toml_then_overrides(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(
        "[loop]\nrate_hz = 100\nmode = 'window'\n"
        "[safety]\nmax_velocity_rad_s = 2.5\nvelocity_overrides_rad_s = { right_index_PIP = 1.0 }\n"
        "[wrist]\nhome_xyz_m = [0.1, 0.2, 0.3]\n"
    )
    cfg = load_config(path, loop__rate_hz=25.0, loop__mode=None)
    assert cfg.loop.rate_hz == 25.0  # the command line wins
    assert cfg.loop.mode == "window"  # None = not given on the command line
    assert cfg.safety.max_velocity_rad_s == 2.5
    assert cfg.safety.velocity_overrides_rad_s == {"right_index_PIP": 1.0}
    assert cfg.wrist.home_xyz_m == (0.1, 0.2, 0.3)


@pytest.mark.parametrize("text, message", [
    ("[loop]\nrate_hz = 0\n", r"loop.rate_hz = 0: expected a number in \[1, 1000\]"),
    ("[loop]\nspeed = 1\n", "unknown key loop.speed; valid keys here: rate_hz"),
    ("[robot]\nx = 1\n", "unknown key robot; valid keys here: loop, safety"),
    ("[watchdog]\nhold_after_s = 2.0\n", "rest_after_s = 1 must exceed hold_after_s = 2"),
    ("[wrist]\nhome_xyzw = [0, 0, 0, 0.5]\n", "unit quaternion"),
    ("[wrist]\nhome_xyzw = [0, 0, 0, 2]\n", r"home_xyzw\[3\] = 2: expected a number in \[-1, 1\]"),
    ("[loop\n", "not valid TOML"),
])
def test_bad_configs_are_clear_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(DexemgError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_config(path)


def test_missing_file():
    with pytest.raises(DexemgError, match="does not exist"):
        load_config("/nonexistent/teleop.toml")

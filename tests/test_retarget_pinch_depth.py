"""The pinch's bounded depth ([grasp] pinch_squeeze_m): off by default (a pinch pair in contact
is sent to contact_m); on, it is sent to its human distance less the depth."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.retarget.config import RetargetConfig, builtin_config_names, load_config
from dexemg_cli.retarget.solver import Retargeter
from tests.test_retarget_terms import DT_S, OBJECT_M, _pinch_stream, _retarget_safely, _tip_gap_m

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "benchmarks" / "sim" / "configs"


@pytest.fixture(scope="module")
def config() -> RetargetConfig:
    return load_config("wave22-manus-25")


def _depth(cfg: RetargetConfig, depth_m: float) -> RetargetConfig:
    return replace(cfg, grasp=replace(cfg.grasp, pinch_squeeze_m=depth_m))


def _targets(rt: Retargeter, index_m: float) -> np.ndarray:
    """Keypoint targets with the index tip `index_m` from the thumb's, the other fingers far."""
    term = rt.grasp
    assert term is not None
    t = rt.robot.frame_positions(rt.robot.neutral(), rt.frames)
    t[term.rows[1]] = t[term.rows[0]] + np.array([0.0, 0.0, index_m])
    t[term.rows[2:]] = t[term.rows[0]] + np.array([0.0, 0.1, 0.0])
    return t


def test_no_shipped_config_bounds_the_pinch(config: RetargetConfig) -> None:
    for name in builtin_config_names():
        cfg = load_config(name)
        assert cfg.grasp.pinch_squeeze_m == 0.0, name
        term = Retargeter(cfg).grasp
        assert term is not None and term.pinch_squeeze_m == 0.0


def test_off_a_pinch_pair_is_sent_to_contact_as_before(config: RetargetConfig) -> None:
    """Off, a pair in contact (entered, and inside the hysteresis band) targets exactly
    contact_m along the human direction."""
    rt = Retargeter(config)
    term = rt.grasp
    assert term is not None
    g = config.grasp
    for distance in (0.02, (g.project_dist_m + g.escape_dist_m) / 2):
        t = _targets(rt, distance)
        term.set_targets(t)
        assert term.in_contact[0]
        v = t[term.rows[1]] - t[term.rows[0]]
        expected = g.contact_m * (v / np.sqrt(v @ v))  # the unbounded pinch's formula
        assert np.array_equal(term._target_v[0], expected)


@pytest.mark.parametrize("depth_m", [0.005, 0.01, 0.015])
def test_on_a_pinch_pair_is_sent_its_depth_beyond_the_human(config: RetargetConfig,
                                                            depth_m: float) -> None:
    """The target length is this frame's human distance less the depth, never below
    contact_m: on entering contact, inside the hysteresis band, and closer than the depth."""
    g = config.grasp
    rt = Retargeter(_depth(config, depth_m))
    term = rt.grasp
    assert term is not None
    sequence = (0.025, 0.04, g.escape_dist_m - 0.001, 0.012, 0.004)  # all in contact
    for distance in sequence:
        t = _targets(rt, distance)
        term.set_targets(t)
        assert term.in_contact[0] and not term.in_contact[1:].any(), distance
        v = t[term.rows[1]] - t[term.rows[0]]
        assert float(np.linalg.norm(term._target_v[0])) == pytest.approx(
            max(distance - depth_m, g.contact_m), abs=1e-12), distance
        np.testing.assert_allclose(np.cross(term._target_v[0], v), 0.0, atol=1e-15)
        assert 0 in term._active
    term.set_targets(_targets(rt, g.escape_dist_m + 0.001))  # released: nothing to add
    assert not term.in_contact.any() and len(term._active) == 0


def test_a_bounded_pinch_still_closes_on_a_small_object(config: RetargetConfig) -> None:
    """A retargeted human pinch on a 20 mm object: with a bounded depth the robot pinch still
    closes beyond the object's surface, less deep than the unbounded pinch, deeper the larger
    the depth; no emitted frame is in self-collision."""
    stream = _pinch_stream()
    gaps, human = {}, 0.0
    for depth in (0.0, 0.005, 0.01, 0.015):
        rt, frames = _retarget_safely(_depth(config, depth), stream)  # never in collision
        term = rt.grasp
        assert term is not None and term.in_contact[0]
        targets = rt.targets_from_keypoints(stream[-1])
        human = float(np.linalg.norm(targets[term.rows[1]] - targets[term.rows[0]]))
        gaps[depth] = _tip_gap_m(rt, frames[-1].q_rad)
    assert human > OBJECT_M  # the scaled human pinch, at the robot's size
    assert gaps[0.005] < OBJECT_M - 0.002  # the bounded pinch squeezes the object
    assert gaps[0.0] < gaps[0.015] < gaps[0.01] < gaps[0.005]
    assert gaps[0.005] > human - 0.005 - 0.003  # not closed far beyond its target


def test_the_pinch_depth_configs_differ_from_the_shipped_one_in_the_depth_alone(
        config: RetargetConfig) -> None:
    for mm in (5, 10, 15):
        bench = load_config(CONFIGS / f"wave22-manus-25.pinch_{mm}mm.toml")
        assert bench.grasp.pinch_squeeze_m == pytest.approx(mm / 1000)
        assert replace(_depth(bench, 0.0), source=config.source) == config


def _with(tmp_path: Path, line: str) -> Path:
    path = tmp_path / "pinch.toml"
    text = (CONFIGS / "wave22-manus-25.pinch_10mm.toml").read_text()
    path.write_text(text.replace("pinch_squeeze_m = 0.01", line))
    return path


@pytest.mark.parametrize("line", ["pinch_squeeze_m = 0.5", "pinch_squeeze_m = -0.001",
                                  'pinch_squeeze_m = "deep"'])
def test_a_bad_pinch_depth_is_refused(tmp_path: Path, line: str) -> None:
    with pytest.raises(DexemgError, match="pinch_squeeze_m"):
        load_config(_with(tmp_path, line))


def test_a_bounded_pinch_stream_releases_when_the_hand_opens(config: RetargetConfig) -> None:
    """Opening past escape_dist_m releases the bounded pinch as it does the unbounded one."""
    rt = Retargeter(_depth(config, 0.01))
    term = rt.grasp
    assert term is not None
    rt.solve_targets(_targets(rt, 0.02), DT_S)
    assert term.in_contact[0]
    rt.solve_targets(_targets(rt, config.grasp.escape_dist_m + 0.005), DT_S)
    assert not term.in_contact.any()

"""The wrap's options: a squeeze per finger ([grasp] wrap_squeeze_by_finger_m: wave22's pinky
40 mm in the shipped configs, every other finger and imported hands the common 20 mm) and the
squeeze ramp (wrap_squeeze_ramp, an experiment, off everywhere)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.retarget.config import (
    GraspConfig,
    RetargetConfig,
    builtin_config_names,
    load_config,
)
from dexemg_cli.retarget.solver import Retargeter
from tests.test_retarget_terms import OBJECT_M, _retarget_safely, _tip_gap_m, _wrap_stream

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "benchmarks" / "sim" / "configs"
BENCH_CONFIG = CONFIGS / "wave22-manus-25.wrap_ramp.toml"
PINKY_CONFIG = CONFIGS / "wave22-manus-25.pinky_squeeze.toml"
UNIFORM_CONFIG = CONFIGS / "wave22-manus-25.uniform_squeeze.toml"


@pytest.fixture(scope="module")
def config() -> RetargetConfig:
    return load_config("wave22-manus-25")


def _ramp(cfg: RetargetConfig, on: bool = True) -> RetargetConfig:
    return replace(cfg, grasp=replace(cfg.grasp, wrap_squeeze_ramp=on))


def test_wave22_ships_the_pinky_squeeze_and_no_ramp() -> None:
    for name in builtin_config_names():
        cfg = load_config(name)
        assert cfg.grasp.wrap_squeeze_ramp is False, name
        assert cfg.grasp.wrap_squeeze_by_finger_m == {"pinky_tip": 0.04}, name
        term = Retargeter(cfg).grasp
        assert term is not None
        assert term.squeeze_m.tolist() == [cfg.grasp.wrap_squeeze_m] * 3 + [0.04]


def test_a_config_that_names_no_finger_squeezes_every_finger_alike() -> None:
    """What an imported hand's config gets unless it names a finger."""
    g = GraspConfig()
    assert g.wrap_squeeze_by_finger_m == {} and g.wrap_squeeze_ramp is False
    term = Retargeter(load_config(UNIFORM_CONFIG)).grasp
    assert term is not None and term.squeeze_m.tolist() == [0.02] * 4


@pytest.mark.parametrize(("path", "squeeze_m"), [
    (PINKY_CONFIG, 0.04), (CONFIGS / "wave22-manus-25.pinky_squeeze_30mm.toml", 0.03),
    (CONFIGS / "wave22-manus-25.pinky_squeeze_50mm.toml", 0.05)])
def test_the_pinky_benchmark_configs_differ_from_the_uniform_one_in_the_pinky_alone(
        config: RetargetConfig, path: Path, squeeze_m: float) -> None:
    pinky = load_config(path)
    uniform = load_config(UNIFORM_CONFIG)
    assert pinky.grasp.wrap_squeeze_by_finger_m == {"pinky_tip": squeeze_m}
    plain = replace(pinky, grasp=replace(pinky.grasp, wrap_squeeze_by_finger_m={}))
    assert replace(plain, source=uniform.source) == uniform
    term = Retargeter(pinky).grasp
    assert term is not None and term.squeeze_m.tolist() == [0.02, 0.02, 0.02, squeeze_m]
    if squeeze_m == 0.04:  # the shipped default since the pinky got its own squeeze
        assert replace(pinky, source=config.source) == config


def _with(tmp_path: Path, line: str) -> Path:
    path = tmp_path / "grasp.toml"
    path.write_text(UNIFORM_CONFIG.read_text().replace("[grasp]\n", f"[grasp]\n{line}\n"))
    return path


def test_a_squeeze_for_a_finger_the_pair_terms_do_not_have_is_refused(tmp_path: Path) -> None:
    cfg = load_config(_with(tmp_path, "wrap_squeeze_by_finger_m = { pinkie_tip = 0.04 }"))
    with pytest.raises(DexemgError, match="pinkie_tip.*index_tip, middle_tip, ring_tip, "
                       "pinky_tip"):
        Retargeter(cfg)
    with pytest.raises(DexemgError, match="wrap_squeeze_by_finger_m"):
        load_config(_with(tmp_path, "wrap_squeeze_by_finger_m = { pinky_tip = 0.5 }"))


def test_each_finger_wraps_by_its_own_squeeze(config: RetargetConfig) -> None:
    g = config.grasp
    cfg = replace(config, grasp=replace(g, wrap_dist_m=0.1, wrap_squeeze_by_finger_m={
        "middle_tip": 0.0, "pinky_tip": 0.04}))
    term = Retargeter(cfg).grasp
    assert term is not None
    term.set_targets(term_targets(cfg, (0.01, 0.04, 0.06, 0.08)))
    # the middle finger, given 0, does not wrap; the ring keeps the common squeeze
    assert term.wrapping.tolist() == [False, False, True, True]
    assert 1 not in term._active
    assert float(np.linalg.norm(term._target_v[2])) == pytest.approx(0.06 - g.wrap_squeeze_m)
    assert float(np.linalg.norm(term._target_v[3])) == pytest.approx(0.08 - 0.04)


def test_the_ramp_benchmark_config_is_the_uniform_one_with_the_ramp_on() -> None:
    bench = load_config(BENCH_CONFIG)
    uniform = load_config(UNIFORM_CONFIG)
    assert bench.grasp.wrap_squeeze_ramp is True
    assert replace(_ramp(bench, False), source=uniform.source) == uniform


def test_a_config_file_turns_the_ramp_on_and_a_bad_value_is_refused(tmp_path: Path) -> None:
    assert load_config(_with(tmp_path, "wrap_squeeze_ramp = true")).grasp.wrap_squeeze_ramp
    with pytest.raises(DexemgError, match="wrap_squeeze_ramp"):
        load_config(_with(tmp_path, 'wrap_squeeze_ramp = "yes"'))


def test_the_squeeze_grows_from_project_to_wrap_distance(config: RetargetConfig) -> None:
    g = config.grasp
    distances_m = (0.01, 0.04, 0.06, 0.09)  # index pinches; middle and ring wrap; pinky free
    lengths = {}
    for on in (False, True):
        term = Retargeter(_ramp(config, on)).grasp
        assert term is not None
        t = term_targets(config, distances_m)
        term.set_targets(t)
        assert term.wrapping.tolist() == [False, True, True, False]
        lengths[on] = [float(np.linalg.norm(term._target_v[i])) for i in (1, 2)]
    assert lengths[False] == pytest.approx([d - g.wrap_squeeze_m for d in distances_m[1:3]])
    span = g.wrap_dist_m - g.project_dist_m
    assert lengths[True] == pytest.approx(
        [d - g.wrap_squeeze_m * (d - g.project_dist_m) / span for d in distances_m[1:3]])


def term_targets(config: RetargetConfig, distances_m: tuple[float, ...]) -> np.ndarray:
    """Keypoint targets with each finger tip `distances_m` from the thumb's (index first)."""
    rt = Retargeter(config)
    term = rt.grasp
    assert term is not None
    t = rt.robot.frame_positions(rt.robot.neutral(), rt.frames)
    for row, distance in zip(term.rows[1:], distances_m, strict=True):
        t[row] = t[term.rows[0]] + np.array([0.0, 0.0, distance])
    return t


def test_a_ramped_wrap_closes_on_the_object_without_over_closing(config: RetargetConfig
                                                                 ) -> None:
    """A retargeted human five-finger grasp: with the ramp the pinch still closes through the
    object between thumb and index, and the wrapping fingers close beyond the human's, but
    less than the full squeeze drives them; no emitted frame is in self-collision."""
    stream = _wrap_stream()
    g = config.grasp
    gaps = {}
    for name, cfg in (("full", config), ("ramp", _ramp(config)),
                      ("pinch only", replace(config, grasp=replace(g, wrap_squeeze_m=0.0)))):
        rt, frames = _retarget_safely(cfg, stream)  # asserts: never in self-collision
        assert rt.grasp is not None and rt.grasp.in_contact[0]
        gaps[name] = {f: _tip_gap_m(rt, frames[-1].q_rad, f) for f in ("index", "middle", "ring")}
    assert gaps["ramp"]["index"] < OBJECT_M - 0.005  # the pinch squeezes the object
    for f in ("middle", "ring"):
        assert gaps["full"][f] < gaps["ramp"][f] < gaps["pinch only"][f] - 0.002, f


def test_a_larger_pinky_squeeze_closes_the_pinky_further_never_into_collision(
        config: RetargetConfig) -> None:
    """A retargeted human five-finger grasp whose pinky wraps: a 40 mm pinky squeeze closes the
    robot pinky further than the common 20 mm, not beyond its target, while the pinch still
    closes on the object; no emitted frame is in self-collision."""
    stream = _wrap_stream()
    g = replace(config.grasp, wrap_dist_m=0.1)  # the stream's pinky (beyond 70 mm) wraps too
    gaps, human = {}, 0.0
    for squeeze in (g.wrap_squeeze_m, 0.04):
        cfg = replace(config, grasp=replace(g, wrap_squeeze_by_finger_m={"pinky_tip": squeeze}))
        rt, frames = _retarget_safely(cfg, stream)  # asserts: never in self-collision
        term = rt.grasp
        assert term is not None and term.in_contact[0] and term.wrapping[3]
        targets = rt.targets_from_keypoints(stream[-1])
        human = float(np.linalg.norm(targets[term.rows[4]] - targets[term.rows[0]]))
        gaps[squeeze] = {f: _tip_gap_m(rt, frames[-1].q_rad, f) for f in ("index", "pinky")}
        assert gaps[squeeze]["index"] < OBJECT_M - 0.005  # the pinch squeezes the object
    assert gaps[0.04]["pinky"] < gaps[g.wrap_squeeze_m]["pinky"] - 0.005
    assert gaps[0.04]["pinky"] > human - 0.04 - 0.005  # not closed beyond its target


def test_the_glove_row_takes_another_retarget_config() -> None:
    from dexemg_cli.sim import bench
    from dexemg_cli.sim.loop_spec import GLOVE, LoopBench, control_spec
    from dexemg_cli.sim.loop_trial import run_loop_trial

    setup = bench.trial_setup(bench.BenchConfig(), "trained", "cylinder", 0)
    spec = control_spec(LoopBench(retarget_config="no-such-config.toml"), GLOVE)
    with pytest.raises(DexemgError, match="no-such-config.toml"):
        run_loop_trial(setup, spec, GLOVE)

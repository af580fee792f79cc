"""Physiology v2 of the synthetic operator: its measured properties, and v1 left unchanged.

Each test generates a few seconds (at most two minutes) of EMG and measures it the way a study
on people would (`dexemg_cli.synth.realism`).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest
from scipy import signal
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.session import Session
from dexemg_cli.synth import SynthConfig, SyntheticStream
from dexemg_cli.synth import motor_units as mu
from dexemg_cli.synth import realism as R
from dexemg_cli.synth.engine import SynthEngine
from dexemg_cli.synth.grasps import GraspObject, grip_forces_n
from dexemg_cli.synth.muscles import MUSCLE_NAMES, mean_flexion_rad

FS = 500.0


def _fingerprint(cfg: SynthConfig, n: int = 3000) -> str:
    engine, h = SynthEngine(cfg), hashlib.sha256()
    for _ in range(2):
        b = engine.next_block(n)
        for a in (b.emg_uV, b.keypoints_m, b.joint_angles_rad, b.wrist_position_m, b.activation):
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def test_v1_is_bit_identical_to_the_generator_before_v2():
    # fingerprints taken from the generator before physiology v2 existed
    assert _fingerprint(SynthConfig(user=1, session=2, physiology="v1")) == "40551aed3f315455"
    assert _fingerprint(SynthConfig(user=3, session=0, protocol=("grasp", "rotate"),
                                    physiology="v1")) == "b86952d31e45971b"


def test_v2_is_the_default_physiology():
    assert SynthConfig().physiology == "v2"
    assert _fingerprint(SynthConfig(user=1, session=2)) \
        == _fingerprint(SynthConfig(user=1, session=2, physiology="v2"))


def test_v2_repeats_per_seed_and_ignores_block_boundaries():
    cfg = SynthConfig(user=2, session=1, physiology="v2")
    whole = SynthEngine(cfg).next_block(3000).emg_uV
    engine = SynthEngine(cfg)
    pieces = np.concatenate([engine.next_block(k).emg_uV for k in (3, 997, 10, 1990)])
    assert np.array_equal(whole, pieces)
    live = SyntheticStream(cfg, start_ns=SynthEngine(cfg).start_ns)
    streamed = np.concatenate([live.read(0.02)["emg_uV"] for _ in range(100)])
    assert np.array_equal(whole[:len(streamed)], streamed)
    v1 = SynthEngine(dataclasses.replace(cfg, physiology="v1")).next_block(3000).emg_uV
    assert not np.array_equal(whole, v1)


def test_amplitude_grows_faster_than_force_in_large_muscles_only():
    kw = {"levels": (0.1, 0.3, 0.5, 0.8), "seconds": 1.5,
          "muscles": ("FDS_middle", "ECRB", "EDC_middle", "EPL")}
    v2 = R.amplitude_force_exponents(SynthConfig(user=0, physiology="v2"), **kw)
    large = min(v2["FDS_middle"], v2["ECRB"])
    small = max(v2["EDC_middle"], v2["EPL"])
    assert 1.2 <= large and max(v2["FDS_middle"], v2["ECRB"]) <= 2.0, v2  # curvilinear, up
    # to ~2 (Lawrence & De Luca: large muscles)
    assert 0.85 <= min(v2["EDC_middle"], v2["EPL"]) and small <= 1.25, v2  # near linear
    assert large > small + 0.1, v2
    v1 = R.amplitude_force_exponents(SynthConfig(user=0, physiology="v1"), **kw)
    assert all(abs(b - 1.0) < 0.08 for b in v1.values()), v1  # v1 is linear by construction


def test_weak_contractions_are_spiky_not_gaussian():
    layout = mu.build_layout(np.array([True]), np.array([15.0]),
                             np.random.default_rng(0), 0.15)

    def kurtosis(force: float) -> float:
        pools = mu.MotorUnitSpikes(layout, FS, seed=4)
        drive = mu.drive_for_force(np.full((4000, 1), force), layout)
        x = pools.block(0, drive, np.ones_like(drive))[200:, 0]
        return float(np.mean(x**4) / np.mean(x**2) ** 2)

    low, high = kurtosis(0.03), kurtosis(0.6)
    assert low > 4.0 and low > high, (low, high)


def test_motor_units_fire_at_physiological_rates():
    layout = mu.build_layout(np.array([False, True]), np.array([12.0, 20.0]),
                             np.random.default_rng(1), 0.15)
    assert len(layout.muscle) == mu.UNITS_SMALL + mu.UNITS_LARGE
    small = layout.threshold[layout.muscle == 0]
    assert small.max() == pytest.approx(0.5) and small.max() / small.min() == pytest.approx(30)
    assert layout.threshold[layout.muscle == 1].max() == pytest.approx(0.8)
    rates = mu.rates_hz(np.array([[1.0, 1.0], [0.2, 0.2]]), layout)
    assert rates[0].min() >= 25.0 - 1e-9 and rates[0].max() <= 35.0 + 1e-9
    on = rates[1][rates[1] > 0]
    assert on.min() >= 8.0 and on.max() <= 35.0
    pools = mu.MotorUnitSpikes(layout, FS, seed=2)
    force = np.tile([0.3, 0.3], (10_000, 1))
    drive = mu.drive_for_force(force, layout)
    pools.block(0, drive, np.ones_like(drive))
    steady = mu.rates_hz(drive[0], layout)
    fired = pools._k.astype(float)
    expected = steady * 20.0
    sel = expected > 100
    assert np.allclose(fired[sel], expected[sel], rtol=0.1)


def test_grasp_types_are_separable_within_a_session():
    w = R.hold_windows(SynthConfig(user=0, session=0, duration_s=120.0, protocol=("grasp",),
                                   physiology="v2"))
    assert len(np.unique(w.grasp)) >= 4
    assert R.within_session_accuracy(w) >= 0.8


def _clean(physiology: str) -> SynthEngine:
    return R._clean_engine(SynthConfig(user=1, session=0, physiology=physiology), False)


def _artefacts_only(physiology: str, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The EMG (n, 8) of a silent forearm whose only input is the wrist acceleration `acc`
    (n, 3) through 20 µV/(m/s²) motion artefacts, and that gain (8, 3)."""
    engine = _clean(physiology)
    emg = engine.emg
    emg.setup = dataclasses.replace(emg.setup, artefact_uV_per_mps2=np.full((8, 3), 20.0))
    n = len(acc)
    quiet = np.zeros((n, len(MUSCLE_NAMES)))
    if physiology == "v2":
        grid = emg.gain_grid(0, n)
        flex = mean_flexion_rad(np.repeat(engine.style.rest_pose_rad[None], len(grid), 0))
        x = emg.block_v2(0, quiet, acc, np.full(len(grid), 0.15), flex)
    else:
        x = emg.block(0, quiet, acc)
    return x.astype(float), emg.setup.artefact_uV_per_mps2


def test_motion_artefacts_enter_before_the_highpass():
    n = 5000
    t = np.arange(n) / FS
    acc = np.zeros((n, 3))
    acc[:, 0] = 8.0 * np.sin(2 * np.pi * 2.0 * t)  # 2 Hz wrist shaking, 8 m/s²
    acc[:, 2] = 5.0 * np.sin(2 * np.pi * 3.0 * t)

    def low_band_power(physiology: str) -> tuple[float, float]:
        x, gain = _artefacts_only(physiology, acc)
        f, p = signal.welch(x, fs=FS, nperseg=1024, axis=0)
        injected = acc @ gain.T
        f, q = signal.welch(injected, fs=FS, nperseg=1024, axis=0)
        band = f < 10.0
        return float(p[band].sum()), float(q[band].sum())

    v2_out, v2_in = low_band_power("v2")
    v1_out, v1_in = low_band_power("v1")
    assert v1_out > 0.5 * v1_in  # v1 adds them after the filter
    assert v2_out < 0.02 * v2_in  # the 4th-order 20 Hz high-pass removes ≥ 17 dB below 10 Hz


def test_a_dc_step_at_the_electrode_does_not_survive_the_highpass():
    """A sustained artefact that starts at once (the band pressed by a new load, a cable
    pulled: 100 µV of electrode offset) is a step; the amplifier's high-pass passes only its
    edge, so a few hundred ms later the output is back at its baseline (v1 keeps the step)."""
    n = 5000
    acc = np.zeros((n, 3))
    acc[n // 2:, 0] = 5.0  # from 5 s on, 5 m/s² × 20 µV/(m/s²) = 100 µV at the electrodes

    def step_uV(physiology: str) -> float:
        x, _ = _artefacts_only(physiology, acc)
        before = x[n // 2 - 1000:n // 2].mean(axis=0)
        after = x[n // 2 + 250:].mean(axis=0)  # from 0.5 s after the step
        return float(np.abs(after - before).max())

    assert step_uV("v1") > 80.0
    assert step_uV("v2") < 2.0


def test_crosstalk_follows_forearm_rotation_finger_posture_and_band_slip():
    emg = _clean("v2").emg
    m = len(MUSCLE_NAMES)
    flex0 = np.zeros((1, m))
    base = emg.gains_at(np.zeros(1), np.array([0.15]), flex0)[0]
    rolled = emg.gains_at(np.zeros(1), np.array([1.3]), flex0)[0]
    flexed = emg.gains_at(np.zeros(1), np.array([0.15]), np.full((1, m), 1.2))[0]
    later = emg.gains_at(np.array([3600.0]), np.array([0.15]), flex0)[0]
    for other in (rolled, flexed, later):
        change = np.abs(other - base).sum() / np.abs(base).sum()
        assert change > 0.02
    assert np.abs(rolled - base).sum() > np.abs(later - base).sum()  # rotation moves most


def test_grip_force_follows_the_object():
    rng = np.random.default_rng(0)

    def force(mass: float, friction: float, fragility: float = 0.0) -> float:
        draws = [grip_forces_n(GraspObject("cylinder", mass, friction, fragility), "power",
                               np.random.default_rng(rng.integers(1 << 30)))[0]
                 for _ in range(50)]
        return float(np.mean(draws))

    assert force(0.6, 0.6) > 2.5 * force(0.15, 0.6)  # heavier → harder
    assert force(0.4, 0.3) > 2.0 * force(0.4, 1.0)  # slippery → harder
    assert force(0.4, 0.6, fragility=0.8) < force(0.4, 0.6)  # fragile → gentler
    light = grip_forces_n(GraspObject("tiny", 0.005, 0.8, 0.0), "pinch", rng)
    assert light[0] < 1.0 and light[2:].sum() == 0.0  # a light pinch needs < 1 N, two digits


def test_object_forces_change_only_the_forces_of_the_program():
    v1 = SynthEngine(SynthConfig(user=0, protocol=("grasp",), physiology="v1")).motion
    v2 = SynthEngine(SynthConfig(user=0, protocol=("grasp",), physiology="v2")).motion
    t = np.linspace(0.0, 40.0, 2000)
    a, b = v1.evaluate(t), v2.evaluate(t)
    assert np.array_equal(a["q"], b["q"]) and np.array_equal(a["wrist_pos_m"], b["wrist_pos_m"])
    assert not np.allclose(a["force_n"], b["force_n"])
    held = [s.grasp for s in v2.segments if s.label == "grasp"]
    assert held and all(g in ("pinch", "lateral", "power", "spherical", "precision")
                        for g in held)


def test_record_chooses_the_physiology(tmp_path):
    runner = CliRunner()
    out = tmp_path / "s.mcap"
    res = runner.invoke(app, ["record", "--duration", "2s", "--physiology", "v2", "-o", str(out)])
    assert res.exit_code == 0, res.output
    with Session(out) as s:
        assert s.metadata["synthetic"]["config"]["physiology"] == "v2"
        assert "motor_units" in s.metadata["synthetic"]
    default = tmp_path / "d.mcap"
    res = runner.invoke(app, ["record", "--duration", "2s", "-o", str(default)])
    assert res.exit_code == 0, res.output
    with Session(default) as s:
        assert s.metadata["synthetic"]["config"]["physiology"] == "v2"
    old = tmp_path / "v1.mcap"
    res = runner.invoke(app, ["record", "--duration", "2s", "--physiology", "v1", "-o", str(old)])
    assert res.exit_code == 0, res.output
    with Session(old) as s:
        assert s.metadata["synthetic"]["config"]["physiology"] == "v1"
        assert "motor_units" not in s.metadata["synthetic"]
    res = runner.invoke(app, ["record", "--duration", "2s", "--physiology", "v9", "-o",
                              str(tmp_path / "t.mcap")])
    assert res.exit_code == 2 and "physiology" in res.output
    res = runner.invoke(app, ["record", "--preset", "benchmark", "--physiology", "v2", "-o",
                              str(tmp_path / "bench")])
    assert res.exit_code == 2 and "--physiology" in res.output

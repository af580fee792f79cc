"""Synthetic operator: config, determinism, motion programs, glove, files and live streams."""

import json

import numpy as np
import pytest

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_NAMES, HUMAN_JOINT_UPPER_RAD
from dexemg_cli.session import Session, SessionWriter
from dexemg_cli.synth import (
    GRASP_PHASES,
    OBJECT_CATEGORIES,
    SynthConfig,
    SyntheticStream,
    generate,
    load_synth_config,
    session_metadata,
)
from dexemg_cli.synth.engine import SynthEngine
from dexemg_cli.synth.numeric import min_jerk

FS = 500


def _block(cfg: SynthConfig, seconds: float):
    engine = SynthEngine(cfg)
    return engine, engine.next_block(int(seconds * FS))


# ---- configuration ----------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"protocol": ("grasp", "juggle")}, r'protocol\[1\] = "juggle": expected one of "grasp"'),
        ({"protocol": ()}, r"protocol = \[\]: expected a non-empty list of values from"),
        ({"duration_s": 0}, r"duration_s = 0: expected a number in \(0, 86400\]"),
        ({"user": -1}, r"user = -1: expected an integer in \[0, "),
        ({"hand_side": "middle"}, "hand_side"),
        ({"mains_hz": 55.0}, "mains_hz must be 50 or 60"),
        ({"glove_rate_hz": 1000.0}, "glove_rate_hz = 1000 must not exceed emg_rate_hz"),
        ({"electromechanical_delay_s": 0.5}, r"electromechanical_delay_s = 0.5: .* \[0, 0.2\]"),
        ({"seed": -3}, "seed = -3"),
        ({"user": 1.5}, r"user = 1.5: expected an integer"),
    ],
)
def test_bad_config_is_rejected_with_a_clear_message(kwargs, message):
    with pytest.raises(DexemgError, match=message):
        load_synth_config(None, **kwargs)


def test_config_from_toml_with_overrides(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[synthetic]\nuser = 4\nprotocol = ["rotate", "rest"]\nduration_s = 12.5\n')
    cfg = load_synth_config(path, session=2, seed=None)
    assert (cfg.user, cfg.session, cfg.protocol, cfg.duration_s) == (4, 2, ("rotate", "rest"), 12.5)
    assert cfg.effective_seed == 4002
    assert load_synth_config(None, protocol="grasp,free").protocol == ("grasp", "free")
    assert SynthConfig(protocol=["rest", "free"]).protocol == ("rest", "free")
    path.write_text("user = 1\ncolour = 'red'\n")
    with pytest.raises(DexemgError, match="s.toml: unknown key colour; valid keys here: user"):
        load_synth_config(path)
    path.write_text("user = [")
    with pytest.raises(DexemgError, match="not valid TOML"):
        load_synth_config(path)
    with pytest.raises(DexemgError, match="does not exist"):
        load_synth_config(tmp_path / "missing.toml")


# ---- determinism --------------------------------------------------------------------------
def test_same_seed_repeats_bit_for_bit_and_seeds_differ():
    cfg = SynthConfig(duration_s=4)
    _, a = _block(cfg, 4)
    _, b = _block(cfg, 4)
    for field in ("emg_uV", "keypoints_m", "wrist_position_m", "joint_angles_rad"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True)
    _, c = _block(SynthConfig(duration_s=4, seed=77), 4)
    assert not np.array_equal(a.emg_uV, c.emg_uV)
    assert np.mean(np.abs(a.emg_uV - c.emg_uV)) > 1.0


def test_output_does_not_depend_on_block_boundaries():
    cfg = SynthConfig(duration_s=6)
    _, whole = _block(cfg, 6)
    engine = SynthEngine(cfg)
    parts = [engine.next_block(n) for n in (777, 1000, 1223)]
    for field in ("emg_uV", "keypoints_m", "keypoints_t_ns", "wrist_orientation_xyzw"):
        joined = np.concatenate([getattr(p, field) for p in parts])
        assert np.array_equal(getattr(whole, field)[: len(joined)], joined, equal_nan=True)


def test_user_traits_persist_across_sessions_and_session_traits_change():
    a, b = SynthEngine(SynthConfig(user=3, session=0)), SynthEngine(SynthConfig(user=3, session=1))
    other = SynthEngine(SynthConfig(user=4, session=0))
    assert a.hand == b.hand and a.physiology.cocontraction == b.physiology.cocontraction
    assert a.hand != other.hand
    assert a.setup.armband_rotation_deg != b.setup.armband_rotation_deg
    assert 0.0 <= a.setup.armband_rotation_deg <= 45.0


# ---- motion ---------------------------------------------------------------------------------
def test_min_jerk_profile():
    s = np.linspace(0, 1, 1001)
    y = min_jerk(s)
    assert y[0] == 0 and y[-1] == pytest.approx(1.0)
    v = np.gradient(y, s)
    assert v[0] == pytest.approx(0, abs=1e-3) and v.max() == pytest.approx(1.875, rel=1e-3)


@pytest.fixture(scope="module")
def long_program():
    engine = SynthEngine(SynthConfig(duration_s=90, protocol=("grasp", "rotate", "free", "rest")))
    engine.motion.extend_until(90.0)
    return engine


def test_segments_tile_the_timeline_with_valid_labels(long_program):
    segs = long_program.motion.segments
    assert segs[0].start_s == 0.0 and segs[0].label == "rest"
    for a, b in zip(segs, segs[1:], strict=False):
        assert b.start_s == pytest.approx(a.end_s) and b.end_s > b.start_s
    assert {s.label for s in segs} == {"grasp", "rotate", "free", "rest"}
    grasp = [s for s in segs if s.label == "grasp"]
    assert {s.object_category for s in grasp} == set(OBJECT_CATEGORIES)
    for trial in {s.trial for s in grasp}:
        phases = [s.phase for s in grasp if s.trial == trial]
        assert tuple(phases) == GRASP_PHASES
    assert all(s.object_category for s in segs if s.label == "rotate")


def test_motion_respects_joint_limits_and_lifts_objects(long_program):
    t = np.arange(0, 90, 0.01)
    m = long_program.motion.evaluate(t)
    assert np.all(m["q"] >= HUMAN_JOINT_LOWER_RAD - 1e-12)
    assert np.all(m["q"] <= HUMAN_JOINT_UPPER_RAD + 1e-12)
    assert np.all(m["force_n"] >= 0)
    for seg in long_program.motion.segments:
        if seg.phase == "lift":
            z0 = long_program.motion.evaluate(np.array([seg.start_s]))["wrist_pos_m"][0, 2]
            z1 = long_program.motion.evaluate(np.array([seg.end_s]))["wrist_pos_m"][0, 2]
            assert z1 - z0 > 0.06
        if seg.phase in ("lift", "transport"):
            # the default (v2) grip follows the drawn object, so a 2 g bead may need < 1 N:
            # the thumb opposes at least one finger
            mid = long_program.motion.evaluate(np.array([(seg.start_s + seg.end_s) / 2]))
            force = mid["force_n"][0]
            assert force[0] > 0.05 and force[1:].max() > 0.05, (seg, force)


def test_v1_grip_holds_every_object_with_at_least_one_newton():
    engine = SynthEngine(SynthConfig(duration_s=60, protocol=("grasp",), physiology="v1"))
    engine.motion.extend_until(60.0)
    held = [s for s in engine.motion.segments if s.phase in ("lift", "transport")]
    assert held
    for seg in held:
        mid = engine.motion.evaluate(np.array([(seg.start_s + seg.end_s) / 2]))
        assert mid["force_n"].sum() > 1.0


def test_pinch_brings_thumb_and_index_tips_together():
    engine = SynthEngine(SynthConfig(protocol=("grasp",)))
    engine.motion.extend_until(40.0)
    hand = engine.hand
    for seg in engine.motion.segments:
        if seg.object_category == "tiny" and seg.phase == "lift":
            q = engine.motion.evaluate(np.array([(seg.start_s + seg.end_s) / 2]))["q"]
            p = hand.forward_kinematics(q)[0]
            assert np.linalg.norm(p[4] - p[9]) < 0.03  # thumb_tip ↔ index_tip
            return
    pytest.fail("no tiny-object trial in the program")


# ---- glove and tracker ------------------------------------------------------------------------
def test_glove_noise_and_dropped_frames():
    cfg = SynthConfig(duration_s=30, keypoint_noise_m=0.003, glove_drop_prob=0.02)
    engine, b = _block(cfg, 30)
    frame_idx = np.round((b.keypoints_t_ns - engine.start_ns) * cfg.glove_rate_hz / 1e9)
    expected = int(np.ceil(30 * cfg.glove_rate_hz))
    lost = 1 - len(frame_idx) / expected
    assert 0.005 < lost < 0.05
    clean_q = engine.motion.evaluate(frame_idx / cfg.glove_rate_hz - engine.delay_s)["q"]
    clean = engine.hand.forward_kinematics(clean_q)
    err = np.linalg.norm(b.keypoints_m[:, 1:] - clean[:, 1:], axis=-1)
    rms = np.sqrt(np.nanmean(err**2))
    assert 0.0015 < rms < 0.005
    assert np.all(b.keypoints_m[:, 0] == 0)  # relative to the glove's wrist node
    assert np.array_equal(np.isnan(b.keypoints_m[..., 0]), ~b.keypoints_valid)


def test_no_drops_when_disabled():
    cfg = SynthConfig(duration_s=5, glove_drop_prob=0.0)
    _, b = _block(cfg, 5)
    assert len(b.keypoints_t_ns) == 5 * cfg.glove_rate_hz
    assert np.all(np.diff(b.keypoints_t_ns) > 0)


def test_left_hand_mirrors_the_right():
    _, right = _block(SynthConfig(), 3)
    _, left = _block(SynthConfig(hand_side="left"), 3)
    np.testing.assert_allclose(left.keypoints_m[..., 0], -right.keypoints_m[..., 0], atol=1e-6)
    np.testing.assert_allclose(left.wrist_position_m[:, 1], -right.wrist_position_m[:, 1])
    np.testing.assert_array_equal(left.emg_uV, right.emg_uV)


def test_wrist_quaternions_are_unit_and_rates_match():
    _, b = _block(SynthConfig(), 5)
    np.testing.assert_allclose(np.linalg.norm(b.wrist_orientation_xyzw, axis=1), 1.0)
    assert len(b.wrist_t_ns) == 500
    assert np.all(np.diff(b.emg_t_ns) == 2_000_000)


# ---- files and streams ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session_file(tmp_path_factory):
    cfg = SynthConfig(duration_s=8.0, protocol=("free", "grasp"), user=2, session=1)
    path = tmp_path_factory.mktemp("synth") / "s.mcap"
    fractions = []
    with SessionWriter(path, metadata=session_metadata(cfg)) as writer:
        meta = generate(cfg, writer, fractions.append)
    return cfg, path, meta, fractions


def test_generate_writes_every_topic(session_file):
    cfg, path, meta, fractions = session_file
    s = Session(path)
    assert {"/emg/raw", "/glove/keypoints", "/glove/joint_angles", "/wrist/pose",
            "/task/segment"} <= set(s.topics)
    t, x = s.emg()
    assert x.shape == (8 * FS, 8) and s.emg_rate_hz == 500
    assert s.topics["/emg/raw"].message_count == 8 * FS / cfg.emg_chunk_samples
    kp = s.keypoints()
    assert kp.skeleton == "manus-25" and kp.positions_m.shape[1:] == (25, 3)
    ja = s.joint_angles()
    assert tuple(ja.names) == HUMAN_JOINT_NAMES and len(ja.t_ns) == len(kp.t_ns)
    segs = s.segments()
    assert segs[0].start_ns == s.metadata["start_ns"]
    assert all(seg.end_ns <= t[-1] + 2_000_000 for seg in segs)
    assert fractions[-1] == pytest.approx(1.0) and fractions == sorted(fractions)


def test_metadata_documents_the_generator(session_file):
    cfg, path, meta, _ = session_file
    md = Session(path).metadata
    assert md["source"] == "synthetic" and md["emg_units"] == "uV"
    assert md["emg_sample_rate_hz"] == 500 and md["emg_channel_count"] == 8
    assert md["synthetic"]["seed"] == 2001
    assert md["armband_rotation_deg"] == md["synthetic"]["session_setup"]["armband_rotation_deg"]
    assert len(md["synthetic"]["muscles"]) >= 12
    assert json.loads(json.dumps(md)) == md
    assert meta["session_id"] == md["session_id"]


def test_stream_matches_the_file(session_file):
    cfg, path, _, _ = session_file
    s = Session(path)
    stream = SyntheticStream(cfg, start_ns=s.metadata["start_ns"])
    reads = [stream.read(d) for d in (0.37, 1.0, 0.0, 2.63)]
    emg = np.concatenate([r["emg_uV"] for r in reads])
    t, x = s.emg()
    np.testing.assert_array_equal(emg, x[: len(emg)])
    kp_t = np.concatenate([r["keypoints_t_ns"] for r in reads])
    np.testing.assert_array_equal(kp_t, s.keypoints().t_ns[: len(kp_t)])
    assert sum(len(r["segments"]) for r in reads) >= 1
    assert reads[2]["emg_uV"].shape == (0, 8)
    with pytest.raises(DexemgError, match="duration"):
        stream.read(-1.0)


def test_generate_rejects_a_non_config():
    with pytest.raises(DexemgError, match="SynthConfig"):
        generate({"user": 1}, writer=None)


def test_same_config_writes_byte_identical_files(tmp_path):
    cfg = SynthConfig(duration_s=2.0, protocol=("free",))
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for path in paths:
        with SessionWriter(path, metadata=session_metadata(cfg), flush_interval_s=None) as writer:
            generate(cfg, writer)  # chunks end by size only: bytes independent of the speed
    assert paths[0].read_bytes() == paths[1].read_bytes()


class _Recorded:
    """A Motion of its own (not a MotionProgram): asks a program and records the times."""

    def __init__(self, program) -> None:
        self._program = program
        self.asked_s: list[np.ndarray] = []

    @property
    def segments(self):
        return self._program.segments

    def evaluate(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        self.asked_s.append(np.array(t_s))
        return self._program.evaluate(t_s)


@pytest.mark.parametrize("physiology", ["v1", "v2"])
def test_an_outside_motion_drives_the_engine(physiology):
    """The engine needs only `evaluate` and `segments` of what it follows."""
    cfg = SynthConfig(duration_s=3, physiology=physiology)
    own = SynthEngine(cfg, start_ns=0)
    motion = _Recorded(SynthEngine(cfg, start_ns=0).motion)
    outside = SynthEngine(cfg, start_ns=0, motion=motion)
    a, b = own.next_block(1500), outside.next_block(1500)
    for field in ("emg_uV", "keypoints_m", "joint_angles_rad", "wrist_position_m"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True)
    assert max(float(t.max()) for t in motion.asked_s) >= 1499 / FS  # the whole block
    assert own.segments(10**12) == outside.segments(10**12)

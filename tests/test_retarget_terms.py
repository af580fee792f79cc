"""Fingertip-pair (grasp) terms and temporal smoothness of the retarget solver."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES, HUMAN_REST_POSE_RAD, HumanHand
from dexemg_cli.hands.skeletons import get_skeleton
from dexemg_cli.retarget.config import RetargetConfig, load_config
from dexemg_cli.retarget.solver import Retargeter
from dexemg_cli.session import Session, SessionWriter
from tests.test_retarget_solver import _independent_collisions

DATA = Path(__file__).parent / "data"
DT_S = 1.0 / 90.0
SKELETON = get_skeleton("manus-25")
OBJECT_M = 0.020  # the object held between thumb and index


def _pose(**deg: float) -> np.ndarray:
    q = HUMAN_REST_POSE_RAD.copy()
    for name, value in deg.items():
        q[HUMAN_JOINT_NAMES.index(name)] = np.deg2rad(value)
    return q


def _pinch_stream(gap_m: float = OBJECT_M, curl: np.ndarray | None = None) -> np.ndarray:
    """Keypoints (120, 25, 3): rest → a thumb–index pinch whose fingertips are `gap_m` apart
    (an object of that size between them) over 40 frames, held 80. `curl`: a pose whose change
    from rest is added (the other fingers' flexion)."""
    hand = HumanHand.for_user(0)
    rest = HUMAN_REST_POSE_RAD
    pinch = _pose(THUMB_CMC_FE=35, THUMB_CMC_AA=45, THUMB_MCP_FE=25, THUMB_IP_FE=20,
                  INDEX_MCP_FE=45, INDEX_PIP_FE=55, INDEX_DIP_FE=25)
    if curl is not None:
        pinch = pinch + (curl - rest)
    thumb = SKELETON.indices(["thumb_distal", "thumb_tip"])
    index = SKELETON.index("index_tip")
    out = []
    for k in range(120):
        s = min(k / 40.0, 1.0)
        s = s * s * (3 - 2 * s)
        kp = hand.forward_kinematics(rest + s * (pinch - rest))
        d = kp[index] - kp[thumb[1]]
        gap = np.linalg.norm(d)
        # slide the thumb's last bone along the thumb → index line to the object's size
        kp[thumb] += s * (gap - gap_m) * d / gap
        out.append(kp)
    return np.array(out)


def _tip_gap_m(rt: Retargeter, q_rad: np.ndarray, finger: str = "index") -> float:
    p = rt.robot.frame_positions(q_rad, ["right_thumb_fingertip", f"right_{finger}_fingertip"])
    return float(np.linalg.norm(p[1] - p[0]))


def _without_grasp(cfg: RetargetConfig) -> RetargetConfig:
    return replace(cfg, grasp=replace(cfg.grasp, enabled=False))


def _retarget_safely(cfg: RetargetConfig, stream: np.ndarray):
    """Retarget the stream; every emitted frame out of collision (an independent check) and
    the settled end of the stream neither held nor failed. Returns (retargeter, frames)."""
    rt = Retargeter(cfg)
    rt.calibrate_scale(stream)
    colliding = _independent_collisions(rt)
    frames = [rt.step(kp, None, DT_S) for kp in stream]
    assert not any(colliding(f.q_rad) for f in frames)  # no emitted frame in collision
    assert not any(f.held or f.qp_failed for f in frames[-40:])
    return rt, frames


@pytest.fixture(scope="module")
def config() -> RetargetConfig:
    return load_config("wave22-manus-25")


def test_a_human_pinch_closes_the_robot_pinch_on_the_object(config: RetargetConfig) -> None:
    stream = _pinch_stream()
    human = np.linalg.norm(stream[-1, SKELETON.index("index_tip")]
                           - stream[-1, SKELETON.index("thumb_tip")])
    assert human == pytest.approx(OBJECT_M, abs=1e-6)
    gaps = {}
    for name, cfg in (("grasp", config), ("keypoints only", _without_grasp(config))):
        rt, frames = _retarget_safely(cfg, stream)
        gaps[name] = _tip_gap_m(rt, frames[-1].q_rad)
    # keypoints alone reproduce the (scaled) human gap: the object is touched, not squeezed
    assert gaps["keypoints only"] > OBJECT_M
    # the pair term closes the robot pinch through the object, down to self-contact
    assert gaps["grasp"] < OBJECT_M - 0.005
    assert gaps["grasp"] < gaps["keypoints only"] - 0.01


def test_pairs_enter_contact_below_project_and_leave_above_escape(config: RetargetConfig
                                                                  ) -> None:
    rt = Retargeter(config)
    term = rt.grasp
    assert term is not None
    g = config.grasp
    thumb, index = term.rows[0], term.rows[1]
    targets = rt.robot.frame_positions(rt.robot.neutral(), rt.frames)

    def frame(distance_m: float) -> np.ndarray:
        t = targets.copy()
        t[index] = t[thumb] + np.array([0.0, 0.0, distance_m])
        others = term.rows[2:]
        t[others] = t[thumb] + np.array([0.0, 0.1, 0.0])  # the other fingers far away
        return t

    p, e = g.project_dist_m, g.escape_dist_m
    sequence = [(e + 0.01, False), (p + 0.001, False), (p - 0.001, True), ((p + e) / 2, True),
                (e - 0.001, True), (e + 0.001, False), ((p + e) / 2, False), (p - 0.001, True)]
    for distance, expected in sequence:
        rt.solve_targets(frame(distance), DT_S)
        assert bool(term.in_contact[0]) is expected, distance
        assert not term.in_contact[1:].any()
    rt.reset()  # a new stream starts released
    assert not term.in_contact.any()
    # what the thresholds compare: the thumb-to-fingertip distances of the frame's targets
    distances = term.thumb_distances_m(frame(p - 0.001))
    assert distances[0] == pytest.approx(p - 0.001)
    np.testing.assert_allclose(distances[1:], 0.1)


def test_fingers_both_in_contact_keep_their_spacing(config: RetargetConfig) -> None:
    rt = Retargeter(config)
    term = rt.grasp
    assert term is not None and config.grasp.finger_pairs
    thumb, index, middle = term.rows[0], term.rows[1], term.rows[2]
    t = rt.robot.frame_positions(rt.robot.neutral(), rt.frames)
    t[index] = t[thumb] + np.array([0.0, 0.0, 0.01])
    t[middle] = t[thumb] + np.array([0.002, 0.0, 0.012])  # 2.8 mm from the index target
    term.set_targets(t)
    assert term.in_contact[:2].all()
    k = next(k for k in range(term.pair_count) if (term.a[k], term.b[k]) == (1, 2))
    assert k in term._active
    assert np.linalg.norm(term._target_v[k]) == pytest.approx(config.grasp.spacing_m)


def _wrap_stream(gap_m: float = OBJECT_M) -> np.ndarray:
    """Keypoints (120, 25, 3): the pinch of `_pinch_stream` with the other fingers half curled
    (a five-finger grasp whose middle and ring tips stay farther from the thumb than a pinch)."""
    return _pinch_stream(gap_m, curl=_pose(MIDDLE_MCP_FE=60, MIDDLE_PIP_FE=70, MIDDLE_DIP_FE=30,
                                            RING_MCP_FE=60, RING_PIP_FE=70, RING_DIP_FE=30,
                                            PINKY_MCP_FE=60, PINKY_PIP_FE=70, PINKY_DIP_FE=30))


def test_a_grasping_hand_closes_its_other_fingers_beyond_the_human(config: RetargetConfig
                                                                    ) -> None:
    stream = _wrap_stream()
    g = config.grasp
    gaps = {}
    for name, cfg in (("wrap", config),
                      ("pinch pairs only", replace(config, grasp=replace(g, wrap_squeeze_m=0.0)))):
        rt, frames = _retarget_safely(cfg, stream)
        term = rt.grasp
        assert term is not None and term.in_contact[0]  # the thumb–index pinch
        targets = rt.targets_from_keypoints(stream[-1])
        human = {f: float(np.linalg.norm(targets[term.rows[1 + i]] - targets[term.rows[0]]))
                 for i, f in enumerate(("index", "middle", "ring", "pinky"))}
        assert g.project_dist_m < human["middle"] < human["ring"] < g.wrap_dist_m < human["pinky"]
        gaps[name] = {f: _tip_gap_m(rt, frames[-1].q_rad, f) for f in human}
        if name == "wrap":
            assert term.wrapping.tolist() == [False, True, True, False]
        else:
            assert not term.wrapping.any()
    # the middle and ring fingers (within wrap_dist_m of the thumb) close well beyond the
    # human's (the pinky, farther, has no pair target; it follows the ring only through the
    # hand's coupled joints); the pinch still closes on the object
    for f in ("middle", "ring"):
        assert gaps["wrap"][f] < gaps["pinch pairs only"][f] - 0.01, f
    assert gaps["wrap"]["index"] < OBJECT_M - 0.005


def test_fingers_wrap_only_while_the_hand_grasps(config: RetargetConfig) -> None:
    rt = Retargeter(config)
    term = rt.grasp
    assert term is not None
    g = config.grasp
    thumb = term.rows[0]
    t = rt.robot.frame_positions(rt.robot.neutral(), rt.frames)

    def frame(index_m: float) -> np.ndarray:
        out = t.copy()
        for row, distance in zip(term.rows[1:], (index_m, 0.04, 0.06, 0.09), strict=True):
            out[row] = out[thumb] + np.array([0.0, 0.0, distance])
        return out

    term.set_targets(frame(g.escape_dist_m + 0.01))  # no pair in contact: nothing wraps
    assert not term.in_contact.any() and not term.wrapping.any()
    assert len(term._active) == 0
    term.set_targets(frame(0.01))  # a pinch: middle (40 mm) and ring (60 mm) wrap
    assert term.wrapping.tolist() == [False, True, True, False]
    for i, distance in ((1, 0.04), (2, 0.06)):
        assert i in term._active
        assert np.linalg.norm(term._target_v[i]) == pytest.approx(distance - g.wrap_squeeze_m)
    assert 3 not in term._active  # the pinky, 90 mm from the thumb, is left alone
    term.reset()
    assert not term.wrapping.any()


def test_grasp_terms_are_on_for_wave22_and_imported_hands(config: RetargetConfig) -> None:
    for name in ("wave22-manus-25", "wave22-mediapipe-21"):
        rt = Retargeter(load_config(name))
        assert rt.grasp is not None and len(rt.grasp.rows) == 5
    # a hand-written or imported config without a [grasp] table inherits the defaults
    quad = Retargeter(load_config(DATA / "quad16-manus-25.toml"))
    assert quad.grasp is not None
    assert [quad.frames[r] for r in quad.grasp.rows] == ["f0_tip", "f1_tip", "f2_tip", "f3_tip"]
    assert Retargeter(_without_grasp(config)).grasp is None


def test_an_imported_hand_gets_the_pair_terms_from_the_loader(tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    from dexemg_cli.hands.imported import import_hand

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    hand = tmp_path / "quad"
    import_hand(DATA / "quad16.urdf", hand, samples=200)
    for skeleton in ("manus-25", "mediapipe-21"):
        cfg = load_config(hand / f"retarget-{skeleton}.toml")
        assert not cfg.grasp_given  # the generated file has no [grasp] table
        rt = Retargeter(cfg)
        assert rt.grasp is not None and len(rt.grasp.rows) == 4  # thumb + three fingers
        assert all(rt.frames[r].endswith("_tip") for r in rt.grasp.rows)


def _noisy_glide(rt: Retargeter, n: int, noise_m: float, seed: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(noisy targets (n, K, 3), clean targets, joint path (n, J)): a slow motion between two
    collision-free poses of the robot's own FK, with glove-like noise on every target."""
    rng = np.random.default_rng(seed)
    lo, hi = rt.robot.lower_rad, rt.robot.upper_rad
    a, b = (lo + (hi - lo) * rng.uniform(0.3, 0.5, len(lo)) for _ in range(2))
    s = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, n))
    q = a + s[:, None] * (b - a)
    clean = np.array([rt.robot.frame_positions(qi, rt.frames) for qi in q])
    return clean + rng.normal(0.0, noise_m / np.sqrt(3), clean.shape), clean, q


def test_smoothness_bounds_the_per_frame_steps_of_a_noisy_stream(config: RetargetConfig
                                                                 ) -> None:
    cfg = replace(config, collision=replace(config.collision, enabled=False))
    rough = replace(cfg, solver=replace(cfg.solver, previous_frame_weight=0.5))
    steps, residual = {}, {}
    for name, c in (("smooth", cfg), ("rough", rough)):
        rt = Retargeter(c)
        noisy, clean, path = _noisy_glide(rt, 180, 0.003, seed=2)
        qs, res = [], []
        for t, tc in zip(noisy, clean, strict=True):
            r = rt.solve_targets(t, DT_S)
            qs.append(r.q_rad)
            p = rt.robot.frame_positions(r.q_rad, rt.frames)
            res.append(np.linalg.norm(p - tc, axis=1).mean())
        steps[name] = float(np.median(np.abs(np.diff(np.array(qs), axis=0)).max(axis=1)))
        residual[name] = float(np.median(res[20:]))
    own = float(np.median(np.abs(np.diff(path, axis=0)).max(axis=1)))
    assert steps["rough"] > 4 * own  # fitted exactly, the noise makes the joints chatter
    assert steps["smooth"] < steps["rough"] / 3
    # against the noise-free targets the smoothed solution is no worse
    assert residual["smooth"] < residual["rough"] + 5e-4


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "r.toml"
    path.write_text('[[pairs]]\nhuman = "thumb_tip"\nrobot = "{side}_thumb_fingertip"\n'
                    '[[pairs]]\nhuman = "index_tip"\nrobot = "{side}_index_fingertip"\n' + text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grasp]\nproject_dist_m = 0.05\nescape_dist_m = 0.04\n",
         r"escape_dist_m \(0.04\) must be larger than project_dist_m \(0.05\)"),
        ("[grasp]\nproject_dist_m = 0\n", r"project_dist_m = 0: expected a number in \(0, 0.2\]"),
        ("[grasp]\nweight = -1\n", r"grasp.weight = -1: expected a number in \(0, 1e\+?6\]"),
        ("[grasp]\nenabled = \"yes\"\n", "grasp.enabled"),
        ("[grasp]\nproject = 0.03\n", "unknown key grasp.project"),
        ('[grasp]\nfingers = ["index_tip", "thumb_tip"]\n', "not the thumb"),
        ('[grasp]\nfingers = ["index_tip", "index_tip"]\n', "each finger tip once"),
    ],
)
def test_bad_grasp_tables_are_one_line_errors(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(DexemgError, match=message) as err:
        load_config(_write(tmp_path, text))
    assert "\n" not in str(err.value)


def test_a_grasp_table_naming_keypoints_without_pairs_is_refused(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, '[grasp]\nfingers = ["middle_tip"]\n'))
    with pytest.raises(DexemgError, match=r"\[grasp\] keypoint\(s\) middle_tip are not") as err:
        Retargeter(cfg)
    assert "\n" not in str(err.value)
    # without a [grasp] table, a config whose pairs have no thumb simply gets no pair terms
    path = tmp_path / "nothumb.toml"
    path.write_text('[[pairs]]\nhuman = "index_tip"\nrobot = "{side}_index_fingertip"\n')
    assert Retargeter(load_config(path)).grasp is None


def test_the_cli_retargets_a_pinch_session_and_refuses_a_bad_grasp_table(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    stream = _pinch_stream().astype(np.float32)
    t = 1_700_000_000_000_000_000 + np.arange(len(stream), dtype=np.int64) * 11_111_111
    src = tmp_path / "pinch.mcap"
    with SessionWriter(src, {"session_id": "pinch", "hand_side": "right", "source": "test"}) as w:
        w.write_keypoints_batch(t, stream, np.ones(stream.shape[:2], bool), "manus-25")
    runner = CliRunner()
    bad = _write(tmp_path, "[grasp]\nproject_dist_m = 0.06\n")
    result = runner.invoke(app, ["retarget", str(src), "--config", str(bad)])
    assert result.exit_code == 2
    lines = [ln for ln in result.output.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and "escape_dist_m" in result.output, result.output
    out = tmp_path / "pinch.retargeted.mcap"
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out)])
    assert result.exit_code == 0, result.output
    with Session(out) as s:
        jt = s.joint_targets()
    rt = Retargeter(load_config("wave22-manus-25"))
    order = [jt.names.index(n) for n in rt.joint_names]
    q = jt.positions_rad[:, order]
    assert _tip_gap_m(rt, q[-1]) < OBJECT_M
    colliding = _independent_collisions(rt)
    assert not any(colliding(qi) for qi in q)

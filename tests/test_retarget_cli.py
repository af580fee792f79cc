"""`dexemg retarget`: a session round-trips through the CLI; bad input exits 2 with a message."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.hands import human, wave22
from dexemg_cli.hands.human import HumanHand
from dexemg_cli.hands.skeletons import manus25_to_mediapipe21
from dexemg_cli.session import Session, SessionWriter

runner = CliRunner()


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Collision-pair caches go to the test's own folder, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
DATA = Path(__file__).parent / "data"
T0_NS = 1_700_000_000_000_000_000


def _glove_session(path: Path, n: int = 120, side: str = "right", skeleton: str = "manus-25",
                   gap: tuple[int, int] = (40, 44)) -> Path:
    """A grasp-and-release stream from the human model, with a few frames of a lost fingertip."""
    s = 0.5 - 0.5 * np.cos(np.linspace(0, 2 * np.pi, n))
    angles = (human.HUMAN_REST_POSE_RAD[None] * (1 - s[:, None])
              + 0.7 * human.HUMAN_JOINT_UPPER_RAD[None] * s[:, None])
    kp = HumanHand(side=side).forward_kinematics(angles)
    if skeleton == "mediapipe-21":
        kp = manus25_to_mediapipe21(kp)
    valid = np.ones(kp.shape[:2], bool)
    valid[gap[0]:gap[1], -1] = False
    t = T0_NS + np.arange(n, dtype=np.int64) * 11_111_111
    with SessionWriter(path, {"session_id": "rt", "hand_side": side, "source": "test"}) as w:
        w.write_keypoints_batch(t, kp.astype(np.float32), valid, skeleton)
        w.write_segment(int(t[0]), int(t[-1]), "grasp", "cylinder", 1, "grasp")
    return path


def test_retarget_round_trip(tmp_path: Path) -> None:
    src = _glove_session(tmp_path / "s.mcap")
    out = tmp_path / "out.mcap"
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "residual" in result.output and "frames held (missing keypoints)" in result.output
    s = Session(out)
    jt = s.joint_targets()
    assert jt.names == wave22.joint_names("right")
    assert len(jt.t_ns) == 120
    np.testing.assert_array_equal(jt.t_ns, s.keypoints().t_ns)
    lo, hi = wave22.joint_limits("right")
    assert np.all(jt.positions_rad >= lo - 1e-12) and np.all(jt.positions_rad <= hi + 1e-12)
    assert jt.held[40:44].all() and not jt.held[:40].any()
    assert np.isnan(jt.residual_m[40:44]).all()
    ok = ~jt.held
    assert np.median(jt.residual_m[ok]) < 0.015  # human → robot shape mismatch, not failure
    assert len(s.segments()) == 1  # other topics are copied
    assert s.metadata["retarget"]["robot"] == "wave22"
    assert s.metadata["retarget"]["qp_solver"] == "osqp"
    assert s.metadata["retarget"]["frames"] == {
        "total": 120, "held": int(jt.held.sum()), "repaired": 0, "missing": 4, "collided": 0,
        "qp_failed": 0}
    assert s.metadata["session_id"] == "rt"
    # the pose really follows the grasp: flexed fingers at mid-stream
    pip = list(jt.names).index("right_index_PIP")
    assert jt.positions_rad[60, pip] > jt.positions_rad[0, pip] + 0.5


def test_left_hand_and_mediapipe_layout(tmp_path: Path) -> None:
    src = _glove_session(tmp_path / "l.mcap", n=40, side="left", skeleton="mediapipe-21",
                         gap=(0, 0))
    out = tmp_path / "l_out.mcap"
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out)])
    assert result.exit_code == 0, result.output
    jt = Session(out).joint_targets()
    assert jt.names == wave22.joint_names("left")
    assert np.median(jt.residual_m) < 0.015


def test_default_output_and_force(tmp_path: Path) -> None:
    src = _glove_session(tmp_path / "d.mcap", n=20, gap=(0, 0))
    assert runner.invoke(app, ["retarget", str(src)]).exit_code == 0
    out = tmp_path / "d.retargeted.mcap"
    assert out.exists()
    again = runner.invoke(app, ["retarget", str(src)])
    assert again.exit_code == 2 and "--force" in again.output
    assert runner.invoke(app, ["retarget", str(src), "--force"]).exit_code == 0
    # retargeting a retargeted session replaces the topic instead of duplicating it
    out2 = tmp_path / "d2.mcap"
    assert runner.invoke(app, ["retarget", str(out), "-o", str(out2)]).exit_code == 0
    assert Session(out2).topics["/robot/joint_targets"].message_count == 20


def test_foreign_hand_needs_only_a_config(tmp_path: Path) -> None:
    src = _glove_session(tmp_path / "q.mcap", n=60, gap=(0, 0))
    out = tmp_path / "q_out.mcap"
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out), "--config",
                                 str(DATA / "quad16-manus-25.toml")])
    assert result.exit_code == 0, result.output
    jt = Session(out).joint_targets()
    assert jt.names == tuple(f"j{f}_{k}" for f in range(4) for k in range(4))
    assert np.median(jt.residual_m) < 0.03
    flex = list(jt.names).index("j1_2")
    assert jt.positions_rad[30, flex] > jt.positions_rad[0, flex] + 0.3


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["retarget", "{tmp}/missing.mcap"], "missing.mcap"),
        (["retarget", "{src}", "-o", "{src}"], "must differ"),
        (["retarget", "{src}", "--config", "{tmp}/nope.toml"], "neither a shipped config"),
        (["retarget", "{src}", "--robot", "{tmp}/nope.urdf"], "neither a built-in hand"),
        (["retarget", "{src}", "--config", "wave22-mediapipe-21"], "skeleton 'manus-25'"),
        (["retarget", "{src}", "--robot", str(DATA / "quad16.urdf")], "no shipped retarget"),
        (["retarget", "{bare}"], "no /glove/keypoints"),
        (["retarget", "{src}", "--solver", "nope"], "'nope' is not available; installed: osqp"),
    ],
)
def test_bad_input_exits_2(tmp_path: Path, args: list[str], message: str) -> None:
    src = _glove_session(tmp_path / "b.mcap", n=10, gap=(0, 0))
    bare = tmp_path / "bare.mcap"
    with SessionWriter(bare, {"session_id": "bare"}) as w:
        w.write_segment(T0_NS, T0_NS + 1, "rest")
    args = [a.format(tmp=tmp_path, src=src, bare=bare) for a in args]
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())


def test_keypoint_count_must_match_the_skeleton(tmp_path: Path) -> None:
    path = tmp_path / "short.mcap"
    t = T0_NS + np.arange(5, dtype=np.int64) * 11_111_111
    with SessionWriter(path, {"session_id": "short", "hand_side": "right"}) as w:
        w.write_keypoints_batch(t, np.zeros((5, 21, 3), np.float32), np.ones((5, 21), bool),
                                "manus-25")
    result = runner.invoke(app, ["retarget", str(path), "-o", str(tmp_path / "o.mcap")])
    assert result.exit_code == 2
    assert "21 points per frame" in " ".join(result.output.split())


def test_failed_qps_are_held_and_counted_in_output_and_metadata(tmp_path: Path) -> None:
    """An iteration limit of 1 (a real OSQP run that stops early) fails every step QP."""
    src = _glove_session(tmp_path / "f.mcap", n=30, gap=(10, 12))
    cfg = tmp_path / "tight.toml"
    shipped = resources.files("dexemg_cli.retarget.configs") / "wave22-manus-25.toml"
    cfg.write_text(shipped.read_text().replace("[solver]\n", "[solver]\nosqp_max_iter = 1\n"))
    out = tmp_path / "f_out.mcap"
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out), "--config", str(cfg)])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "frames held (QP failed) 28" in text and "28 frames held because the osqp QP" in text
    jt = Session(out).joint_targets()
    assert jt.held.all()  # every frame at the last safe pose: the neutral one
    np.testing.assert_array_equal(jt.positions_rad, np.zeros_like(jt.positions_rad))
    counts = Session(out).metadata["retarget"]["frames"]
    assert counts["qp_failed"] == 28 and counts["missing"] == 2 and counts["held"] == 30


@pytest.mark.parametrize("solver", ["daqp", "proxqp"])
def test_solver_option_picks_a_qpsolvers_backend(tmp_path: Path, solver: str) -> None:
    pytest.importorskip(solver if solver != "proxqp" else "proxsuite")
    src = _glove_session(tmp_path / "p.mcap", n=40, gap=(0, 0))
    ref, out = tmp_path / "ref.mcap", tmp_path / "p_out.mcap"
    assert runner.invoke(app, ["retarget", str(src), "-o", str(ref)]).exit_code == 0
    result = runner.invoke(app, ["retarget", str(src), "-o", str(out), "--solver", solver])
    assert result.exit_code == 0, result.output
    assert f"QP solver {solver}" in " ".join(result.output.split())
    s = Session(out)
    assert s.metadata["retarget"]["qp_solver"] == solver
    np.testing.assert_allclose(s.joint_targets().positions_rad,
                               Session(ref).joint_targets().positions_rad, atol=0.02)

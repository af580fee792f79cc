"""`dexemg export ros2`: every message decoded by `rosbags` and by `mcap-ros2-support`
(neither written by this project) and compared with the source file's values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.export.ros2 import export_ros2
from tests.conftest import write_small_session
from tests.export_fixtures import write_sim_episode, write_teleop_log

pytest.importorskip("rosbags", reason="the export extra is not installed")
pytest.importorskip("mcap_ros2", reason="the export extra is not installed")

runner = CliRunner()


def _rosbags_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list[tuple[int, object]]] = {}
    with AnyReader([path]) as reader:  # types from the schemas embedded in the file
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def _mcap_ros2_messages(path: Path) -> dict[str, list[tuple[int, object]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append((message.log_time, decoded))
    return out


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _check_joints(msgs, t_ns, names, q) -> None:
    assert [t for t, _ in msgs] == t_ns.tolist()
    for (t, m), row in zip(msgs, q, strict=True):
        assert _ns(m.header.stamp) == t
        assert list(m.name) == list(names)
        np.testing.assert_array_equal(np.asarray(m.position), row)
        assert len(m.velocity) == 0 and len(m.effort) == 0


def _check_all(messages: dict, data: dict, measured: bool) -> None:
    expected = {"/joint_commands", "/model/joint_prediction", "/wrist/pose", "/tf", "/emg/raw"}
    assert set(messages) == expected | ({"/joint_states"} if measured else set())
    _check_joints(messages["/joint_commands"], data["t_ns"], data["names"], data["command"])
    _check_joints(messages["/model/joint_prediction"], data["t_ns"], data["names"],
                  data["prediction"])
    if measured:
        _check_joints(messages["/joint_states"], data["t_ns"], data["names"], data["measured"])
    poses = messages["/wrist/pose"]
    assert len(poses) == len(data["t_ns"])
    for (t, m), p, q in zip(poses, data["wrist_p"], data["wrist_q"], strict=True):
        assert m.header.frame_id == "world" and _ns(m.header.stamp) == t
        pp, oo = m.pose.position, m.pose.orientation
        np.testing.assert_array_equal([pp.x, pp.y, pp.z], p)
        np.testing.assert_array_equal([oo.x, oo.y, oo.z, oo.w], q)
    for (t, m), p, q in zip(messages["/tf"], data["wrist_p"], data["wrist_q"], strict=True):
        (tf,) = m.transforms
        assert tf.header.frame_id == "world" and tf.child_frame_id == "right_palm"
        assert _ns(tf.header.stamp) == t
        tr, rot = tf.transform.translation, tf.transform.rotation
        np.testing.assert_array_equal([tr.x, tr.y, tr.z], p)
        np.testing.assert_array_equal([rot.x, rot.y, rot.z, rot.w], q)
    emg = messages["/emg/raw"]
    k = data["packet"]
    assert len(emg) == len(data["emg"]) // k
    for i, (t, m) in enumerate(emg):
        rows, chans = m.layout.dim
        assert (rows.label, rows.size, chans.label, chans.size) == ("samples", k, "channels", 8)
        assert rows.stride == k * 8 and chans.stride == 8 and m.layout.data_offset == 0
        assert t == data["emg_t0_ns"] + round(i * k * 1e9 / 500)
        np.testing.assert_array_equal(np.asarray(m.data, np.float32).reshape(k, 8),
                                      data["emg"][i * k:(i + 1) * k])


def test_teleop_log_decodes_with_both_ros_libraries(tmp_path: Path) -> None:
    data = write_teleop_log(tmp_path / "log.mcap")
    result = export_ros2(tmp_path / "log.mcap", tmp_path / "bag.mcap")
    assert result.messages["/joint_commands"] == len(data["t_ns"])
    for read in (_rosbags_messages, _mcap_ros2_messages):
        _check_all(read(tmp_path / "bag.mcap"), data, measured=False)


def test_simulated_episode_has_measured_joint_states(tmp_path: Path) -> None:
    data = write_sim_episode(tmp_path / "ep.mcap")
    export_ros2(tmp_path / "ep.mcap", tmp_path / "bag.mcap")
    for read in (_rosbags_messages, _mcap_ros2_messages):
        _check_all(read(tmp_path / "bag.mcap"), data, measured=True)


def test_messages_are_in_time_order(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    export_ros2(tmp_path / "log.mcap", tmp_path / "bag.mcap")
    from mcap.reader import make_reader

    with open(tmp_path / "bag.mcap", "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_a_recording_without_robot_joints_is_refused(tmp_path: Path) -> None:
    write_small_session(tmp_path / "rec.mcap")
    result = runner.invoke(app, ["export", "ros2", str(tmp_path / "rec.mcap"),
                                 "-o", str(tmp_path / "bag.mcap")])
    assert result.exit_code == 2
    assert "no robot joints" in result.output and "dexemg retarget" in result.output
    assert not (tmp_path / "bag.mcap").exists()
    assert list(tmp_path.iterdir()) == [tmp_path / "rec.mcap"]


def test_cli_refuses_an_existing_output_without_force(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    out = tmp_path / "bag.mcap"
    out.write_bytes(b"keep me")
    args = ["export", "ros2", str(tmp_path / "log.mcap"), "-o", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and "--force" in result.output
    assert out.read_bytes() == b"keep me"
    result = runner.invoke(app, args + ["--force"])
    assert result.exit_code == 0, result.output
    assert "/joint_commands" in result.output
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag.mcap", "log.mcap"]


def test_cli_damaged_input_is_one_line_and_leaves_nothing(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    raw = (tmp_path / "log.mcap").read_bytes()
    (tmp_path / "bad.mcap").write_bytes(raw[: len(raw) // 2])
    result = runner.invoke(app, ["export", "ros2", str(tmp_path / "bad.mcap"),
                                 "-o", str(tmp_path / "bag.mcap")])
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1, result.output
    assert "doctor --recover" in result.output
    assert not (tmp_path / "bag.mcap").exists()
    assert not (tmp_path / "bag.mcap.partial").exists()


def test_cli_output_must_be_mcap(tmp_path: Path) -> None:
    write_teleop_log(tmp_path / "log.mcap")
    result = runner.invoke(app, ["export", "ros2", str(tmp_path / "log.mcap"),
                                 "-o", str(tmp_path / "bag.db3")])
    assert result.exit_code == 2 and ".mcap" in result.output


def test_batch_encoding_equals_rosbags_message_by_message(tmp_path: Path) -> None:
    """The fast path (rosbags encodes two messages, numpy the rest) is byte-identical to
    rosbags encoding every message, and is the path taken."""
    from dexemg_cli.export.ros2 import _batch, _Encoder, _typestore
    from dexemg_cli.export.source import load_source

    write_sim_episode(tmp_path / "ep.mcap")
    src = load_source(tmp_path / "ep.mcap")
    enc = _Encoder(_typestore())
    names = list(src.joint_names)
    calls = []

    def one(t: int, row: np.ndarray) -> bytes:
        calls.append(t)
        return enc.joint_state(t, names, row)

    q = src.measured.positions_rad
    fast = _batch(one, src.measured.t_ns, q, stamp_at=4, after=8)
    assert len(calls) == 2  # the template and the check of the second message, no more
    slow = [enc.joint_state(int(t), names, row) for t, row in zip(src.measured.t_ns, q,
                                                                  strict=True)]
    assert fast == slow
    pose = np.concatenate([src.wrist.position_m, src.wrist.orientation_xyzw], 1)
    assert _batch(lambda t, v: enc.tf(t, "right_palm", v[:3], v[3:]), src.wrist.t_ns, pose,
                  stamp_at=8) == [enc.tf(int(t), "right_palm", v[:3], v[3:])
                                  for t, v in zip(src.wrist.t_ns, pose, strict=True)]


def test_a_missing_extra_is_one_line(tmp_path: Path, monkeypatch) -> None:
    import sys

    write_teleop_log(tmp_path / "log.mcap")
    monkeypatch.setitem(sys.modules, "rosbags.typesys", None)  # as if not installed
    result = runner.invoke(app, ["export", "ros2", str(tmp_path / "log.mcap"),
                                 "-o", str(tmp_path / "bag.mcap")])
    assert result.exit_code == 2
    assert "export` extra" in result.output and "pip install" in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.mcap"]


def test_a_retargeted_recording_exports_its_labels_as_commands(tmp_path: Path) -> None:
    from dexemg_cli.hands.wave22 import joint_names
    from dexemg_cli.session import Session, SessionWriter

    write_small_session(tmp_path / "rec.mcap")
    names = joint_names("right")
    q = np.linspace(0, 0.5, 5)[:, None] * np.ones(len(names))[None]
    t = 1_700_000_000_000_000_000 + np.arange(5, dtype=np.int64) * 10_000_000
    with Session(tmp_path / "rec.mcap") as s, \
            SessionWriter(tmp_path / "lab.mcap", s.metadata, derived=True) as w:
        w.copy_from(s)
        w.write_joint_targets_batch(t, names, q, np.zeros(5), np.zeros(5, bool))
    export_ros2(tmp_path / "lab.mcap", tmp_path / "bag.mcap")
    for read in (_rosbags_messages, _mcap_ros2_messages):
        messages = read(tmp_path / "bag.mcap")
        assert "/joint_states" not in messages and "/model/joint_prediction" not in messages
        _check_joints(messages["/joint_commands"], t, names, q)
        assert len(messages["/wrist/pose"]) == 200 and len(messages["/emg/raw"]) == 100

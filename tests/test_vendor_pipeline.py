"""A vendor-style package as shipped (its own <mujoco> block, package:// millimetre meshes,
mimic joints, an MJCF of its own) through the whole chain: hand import → retarget → train
(tiny) → teleop --sim → sim bench (oracle, glove and EMG-in-the-loop rows), on the package's
MJCF with its calibrated dynamics, the couplings held everywhere."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.hands.imported import read_hand_file
from dexemg_cli.hands.robot import load_robot
from dexemg_cli.model.checkpoint import load_checkpoint
from dexemg_cli.session import Session
from dexemg_cli.sim.hand import sim_hand
from dexemg_cli.sim.scene import SceneConfig, build_scene
from tests.vendor_hand_support import write_vendor_package

runner = CliRunner()
# A narrow EMG2Pose (the chain, not the model, is under test): the bench's EMG row decodes six
# 38 s sessions with it, seconds less than with the default widths.
TINY_TRAIN_TOML = """[model]
lstm_hidden = 32
lstm_layers = 1
mlp_hidden = 32
[[model.convs]]
out_channels = 16
kernel = 10
stride = 5
[[model.convs]]
out_channels = 16
kernel = 4
stride = 2
[[model.tds]]
features = 16
channels = 4
conv_kernel = 4
conv_stride = 2
blocks = 1
block_kernel = 3
"""


def _ok(argv: list[str]) -> str:
    r = runner.invoke(app, argv)
    assert r.exit_code == 0, r.output
    return r.output


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))


def test_a_vendor_package_runs_the_whole_chain(tmp_path: Path, shared_bank_sessions) -> None:
    pkg = write_vendor_package(tmp_path / "vendor", mimic=True, sections=16)
    hand = tmp_path / "hand"
    _ok(["hand", "import", str(pkg.urdf), "-o", str(hand), "--samples", "100"])
    table = read_hand_file(hand)
    assert table.couplings and table.vendor_mjcf is not None
    assert table.vendor_mjcf.kinematics_match

    # the simulator takes the package's own MJCF: its calibrated joint dynamics, its mimic
    # equalities, and one servo per joint
    assert sim_hand(str(hand), "right").mjcf.resolve() == pkg.mjcf.resolve()
    model = build_scene(SceneConfig(hand=str(hand))).model
    robot = load_robot(hand)
    for name in robot.joint_names:
        j = model.joint("hand/" + name)
        assert model.dof_armature[j.dofadr[0]] > 0 and model.dof_frictionloss[j.dofadr[0]] > 0
        assert model.actuator("hand/" + name).trnid[0] == j.id
    assert model.neq >= len(table.couplings)

    raw, labelled = tmp_path / "s.mcap", tmp_path / "s.labelled.mcap"
    _ok(["record", "--source", "synthetic", "--duration", "20s", "-o", str(raw)])
    _ok(["retarget", str(raw), "-o", str(labelled), "--robot", str(hand)])
    labels = Session(labelled).joint_targets()
    q = np.asarray(labels.positions_rad)
    col = {n: i for i, n in enumerate(labels.names)}
    for c in table.couplings:
        np.testing.assert_allclose(q[:, col[c.joint]],
                                   c.multiplier * q[:, col[c.parent]] + c.offset, atol=1e-6)

    run, config = tmp_path / "run", tmp_path / "train.toml"
    config.write_text(TINY_TRAIN_TOML)
    _ok(["train", str(labelled), "--out", str(run), "--epochs", "1", "--config", str(config)])
    ckpt = run / "best.pt"
    assert load_checkpoint(ckpt).hand["digest"] == robot_digest(hand)

    log = tmp_path / "teleop.mcap"
    _ok(["teleop", "--sim", "--hand", str(hand), "--model", str(ckpt), "--emg",
         f"replay:{labelled}", "--duration", "0.6s", "--no-panel", "--log", str(log)])
    cmd = Session(log).joint_positions("/teleop/command")
    qc = np.asarray(cmd.positions_rad)
    ccol = {n: i for i, n in enumerate(cmd.names)}
    assert len(qc) > 10 and np.isfinite(qc).all()
    for c in table.couplings:
        np.testing.assert_allclose(qc[:, ccol[c.joint]],
                                   c.multiplier * qc[:, ccol[c.parent]] + c.offset, atol=1e-6)

    out = tmp_path / "bench"
    _ok(["sim", "bench", "-n", "1", "--conditions", "trained", "--categories", "cylinder",
         "--hand", str(hand), "--model", str(ckpt), "--loop", "-o", str(out)])
    report = json.loads((out / "bench.json").read_text())
    assert {"oracle", "glove"} <= set(report["table"])
    assert "emg-closed" in report["loop"]["controls"]
    for trial in report["loop"]["trials"]:
        assert trial["commands"]["nonfinite"] == 0
        assert trial["commands"]["max_limit_excess_rad"] <= 1e-9


def robot_digest(hand: Path) -> str:
    from dexemg_cli.hands.fingerprint import hand_fingerprint

    return hand_fingerprint(load_robot(hand))["digest"]


def test_a_vendor_mjcf_with_its_own_actuators_keeps_them(tmp_path: Path) -> None:
    """Servos are commanded by joint name: a vendor actuator on a joint is kept with its gains
    under the joint's name; only joints without one get the project's servo."""
    pkg = write_vendor_package(tmp_path / "vendor", sections=16)
    hand = tmp_path / "hand"
    _ok(["hand", "import", str(pkg.urdf), "-o", str(hand), "--samples", "100"])
    spec = mujoco.MjSpec.from_file(str(pkg.mjcf))
    joint = "right_index_PIP"
    (act,) = [a for a in spec.actuators if a.target == joint]
    assert act.name != joint  # the vendor names its actuators its own way
    act.gainprm[0], act.biasprm[1] = 3.25, -3.25
    pkg.mjcf.write_text(spec.to_xml())
    model = build_scene(SceneConfig(hand=str(hand))).model
    a = model.actuator("hand/" + joint)
    assert a.gainprm[0] == pytest.approx(3.25)
    assert model.nu >= 22

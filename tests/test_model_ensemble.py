"""Several checkpoints decoding together (`model.ensemble`, `teleop --ensemble`): every frame
and effort is the mean of the members' own (each with its normalisation and stream state),
mismatched members are refused with one line, and the loop and the simulator take them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.model import StreamingPredictor, WindowPredictor, load_checkpoint
from dexemg_cli.model.ensemble import EnsemblePredictor, check_members
from dexemg_cli.model.stacked import StackedStreamingPredictor
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from tests.teleop_support import emg_signal, small_config, write_checkpoint, write_session


@pytest.fixture(scope="module")
def ckpts(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("ensemble")
    effort = small_config(effort_head=True, effort_hidden=8)
    return {"a": write_checkpoint(d / "a.pt", seed=0), "b": write_checkpoint(d / "b.pt", seed=1),
            "c": write_checkpoint(d / "c.pt", seed=2),
            "effort_a": write_checkpoint(d / "ea.pt", seed=3, config=effort),
            "effort_b": write_checkpoint(d / "eb.pt", seed=4, config=effort),
            "wide": write_checkpoint(d / "w.pt", seed=5, config=small_config(channels=4)),
            "session": write_session(d / "s.mcap", duration_s=2.0), "dir": d}


@pytest.mark.parametrize("kind", [StreamingPredictor, WindowPredictor])
def test_every_frame_is_the_mean_of_the_members_own(ckpts, kind):
    members = [load_checkpoint(ckpts[k]) for k in ("a", "b", "c")]
    # the members differ (their normalisations too): the mean is not any one of them
    members[1] = dataclasses.replace(members[1], emg_mean=np.full(8, 5.0))
    emg = emg_signal(1.0, seed=7).astype(np.float32)
    alone = [kind(m) for m in members]
    together = EnsemblePredictor([kind(m) for m in members])
    for start in range(0, len(emg), 37):  # odd chunks: frames complete mid-chunk
        chunk = emg[start:start + 37]
        expected = np.mean([p.push(chunk) for p in alone], axis=0)
        np.testing.assert_allclose(together.push(chunk), expected, rtol=0, atol=1e-12)
    assert together.effort is None  # no member has an effort output
    together.reset()
    again = EnsemblePredictor([kind(m) for m in members])
    np.testing.assert_array_equal(together.push(emg[:200]), again.push(emg[:200]))


def test_the_effort_is_the_mean_of_the_members_efforts(ckpts):
    members = [load_checkpoint(ckpts[k]) for k in ("effort_a", "effort_b")]
    emg = emg_signal(1.0, seed=8).astype(np.float32)
    alone = [StreamingPredictor(m) for m in members]
    together = EnsemblePredictor([StreamingPredictor(m) for m in members])
    together.push(emg)
    for p in alone:
        p.push(emg)
    assert together.effort is not None and len(together.effort) > 0
    np.testing.assert_allclose(together.effort, np.mean([p.effort for p in alone], axis=0))


def test_members_that_decode_other_frames_are_refused(ckpts):
    a = load_checkpoint(ckpts["a"])
    with pytest.raises(DexemgError, match="member w.pt takes 4 EMG channels, not 8"):
        check_members([a, load_checkpoint(ckpts["wide"])], ["a.pt", "w.pt"])
    with pytest.raises(DexemgError, match="member e.pt has an effort output where the first"):
        check_members([a, load_checkpoint(ckpts["effort_a"])], ["a.pt", "e.pt"])
    other_joints = dataclasses.replace(a, joint_names=tuple(reversed(a.joint_names)))
    with pytest.raises(DexemgError, match="predicts other joints"):
        check_members([a, other_joints], ["a.pt", "r.pt"])
    check_members([a, load_checkpoint(ckpts["b"])], ["a.pt", "b.pt"])  # same recipe: fine


def test_the_teleop_loop_decodes_with_the_ensemble(ckpts):
    opts = TeleopOptions(model=ckpts["a"], emg=f"replay:{ckpts['session']}",
                         ensemble=(ckpts["b"], ckpts["c"]))
    loop = build_loop(opts, clock=SimulatedClock(), output=NoneOutput())
    assert isinstance(loop.predictor, StackedStreamingPredictor) and len(loop.predictor.ckpts) == 3
    summary = loop.run(duration_s=1.0).as_dict()
    assert summary["ticks"] > 40 and summary["predictions_rejected"] == 0
    with pytest.raises(DexemgError, match="ensemble member .*w.pt takes 4 EMG channels"):
        build_loop(dataclasses.replace(opts, ensemble=(ckpts["wide"],)),
                   clock=SimulatedClock(), output=NoneOutput())


def test_teleop_cli_refuses_a_mismatched_member_in_one_line(ckpts):
    from dexemg_cli.cli import app

    r = CliRunner().invoke(app, ["teleop", "--model", str(ckpts["a"]), "--ensemble",
                                 str(ckpts["wide"]), "--emg", f"replay:{ckpts['session']}",
                                 "--no-panel", "--duration", "1s"])
    assert r.exit_code == 2, r.output
    assert "ensemble member" in r.output and "Traceback" not in r.output


def test_the_simulators_loop_checks_every_member(ckpts):
    from dexemg_cli.sim.loop_spec import LoopBench, check_model

    check_model(LoopBench(model=ckpts["a"], ensemble=(ckpts["b"],)))
    with pytest.raises(DexemgError, match="ensemble member"):
        check_model(LoopBench(model=ckpts["a"], ensemble=(ckpts["effort_a"],)))

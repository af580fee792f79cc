"""One file for an ensemble (`dexemg model ensemble`, `checkpoint.save_ensemble`): its members
come back exactly, every consumer that decodes takes it as the members together (teleop, the
simulator's loop, eval, calibrate --emg-only, model convert), and a command that takes one
model refuses it in one line instead of silently using the first member."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.model import load_checkpoint, load_models, predict_session, save_ensemble
from dexemg_cli.model.checkpoint import Checkpoint, build_module, read_models, save_checkpoint
from dexemg_cli.model.stacked import StackedStreamingPredictor
from dexemg_cli.teleop.outputs import NoneOutput
from dexemg_cli.teleop.runner import TeleopOptions, build_loop
from dexemg_cli.train.calibrate import channel_stats_uV
from dexemg_cli.train.config import config_from_dict
from dexemg_cli.train.loop import fit_model_config, load_dataset
from tests._emg_sessions import JOINTS, TINY_MODEL, make_session
from tests.teleop_support import small_config, write_checkpoint, write_session

torch.set_num_threads(1)
runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("ensemble_file")
    out = {k: write_checkpoint(d / f"{k}.pt", seed=s) for s, k in enumerate("abc")}
    out["wide"] = write_checkpoint(d / "wide.pt", seed=5, config=small_config(channels=4))
    out["session"] = write_session(d / "s.mcap", duration_s=2.0)
    out["dir"] = d
    return out


def _pack(files, *names: str, out: str = "ens.pt") -> Path:
    r = runner.invoke(app, ["model", "ensemble", *(str(files[n]) for n in names),
                            "-o", str(files["dir"] / out), "--note", "draws a, b, c"])
    assert r.exit_code == 0, r.output
    return files["dir"] / out


def test_the_members_come_back_exactly_and_one_model_commands_refuse_the_file(files):
    path = _pack(files, "a", "b", "c")
    members = load_models(path)
    assert len(members) == 3
    for member, name in zip(members, "abc", strict=True):
        alone = load_checkpoint(files[name])
        assert member.joint_names == alone.joint_names and member.hand == alone.hand
        np.testing.assert_array_equal(member.emg_std, alone.emg_std)
        for key, value in alone.module.state_dict().items():
            torch.testing.assert_close(member.module.state_dict()[key], value, rtol=0, atol=0)
    assert read_models(path).info["note"] == "draws a, b, c"
    assert read_models(files["a"]).info is None and len(load_models(files["a"])) == 1
    with pytest.raises(DexemgError, match="is an ensemble of 3 models; this command takes one"):
        load_checkpoint(path)


def test_packing_refuses_mismatched_or_too_few_members_and_never_overwrites(files):
    r = runner.invoke(app, ["model", "ensemble", str(files["a"]), str(files["wide"]),
                            "-o", str(files["dir"] / "bad.pt")])
    assert r.exit_code == 2 and "wide.pt takes 4 EMG channels, not 8" in r.output
    assert not (files["dir"] / "bad.pt").exists()
    r = runner.invoke(app, ["model", "ensemble", str(files["a"]),
                            "-o", str(files["dir"] / "x.pt")])
    assert r.exit_code == 2 and "at least two" in r.output
    r = runner.invoke(app, ["model", "ensemble", str(files["a"]), str(files["b"]),
                            "-o", str(files["b"])])
    assert r.exit_code == 2 and "new file" in r.output
    path = _pack(files, "a", "b", out="ab.pt")
    before = path.read_bytes()
    r = runner.invoke(app, ["model", "ensemble", str(files["a"]), str(files["c"]),
                            "-o", str(path)])
    assert r.exit_code == 2 and "--force" in r.output and path.read_bytes() == before
    # an ensemble packed into a bigger one contributes each of its members
    files["ab"] = path
    assert len(load_models(_pack(files, "ab", "c", out="abc2.pt"))) == 3
    r = runner.invoke(app, ["teleop", "export", str(path)])  # a one-network command
    assert r.exit_code == 2 and "ensemble of 2 models; this command takes one" in r.output


def test_members_for_another_hand_are_refused(files):
    a = load_checkpoint(files["a"])
    other = dataclasses.replace(a, info=dataclasses.replace(a.info, hand={**a.hand,
                                                                         "digest": "0" * 16}))
    with pytest.raises(DexemgError, match="trained for another hand"):
        save_ensemble((a, other), files["dir"] / "hands.pt")


def test_teleop_streams_the_file_as_it_streams_the_same_draws_given_apart(files):
    path = _pack(files, "a", "b", "c", out="teleop.pt")
    emg = f"replay:{files['session']}"
    from_file = build_loop(TeleopOptions(model=path, emg=emg), clock=SimulatedClock(),
                           output=NoneOutput())
    apart = build_loop(TeleopOptions(model=files["a"], emg=emg,
                                     ensemble=(files["b"], files["c"])),
                       clock=SimulatedClock(), output=NoneOutput())
    for loop in (from_file, apart):
        assert isinstance(loop.predictor, StackedStreamingPredictor)
        assert len(loop.predictor.ckpts) == 3
    chunk = np.random.default_rng(3).normal(0, 30, (400, 8)).astype(np.float32)
    np.testing.assert_array_equal(from_file.predictor.push(chunk), apart.predictor.push(chunk))
    assert from_file.run(duration_s=1.0).as_dict()["predictions_rejected"] == 0


def test_the_simulators_loop_checks_the_files_members(files):
    from dexemg_cli.sim.loop_spec import LoopBench, check_model

    check_model(LoopBench(model=_pack(files, "a", "b", out="sim.pt"), ensemble=(files["c"],)))
    with pytest.raises(DexemgError, match="wide.pt takes 4 EMG channels"):
        check_model(LoopBench(model=files["dir"] / "sim.pt", ensemble=(files["wide"],)))


@pytest.fixture(scope="module")
def labelled(tmp_path_factory) -> dict[str, Path]:
    """Three tiny random EMG2Pose draws normalised on a labelled session, and two sessions."""
    d = tmp_path_factory.mktemp("ensemble_eval")
    for seed in range(2):
        make_session(d / f"s{seed}.mcap", seed, duration_s=12.0)
    cfg = config_from_dict({"model": TINY_MODEL})
    ds = load_dataset([d / "s0.mcap"], cfg, None)
    mcfg = fit_model_config(cfg, ds)
    mean, std = channel_stats_uV(np.asarray(ds.sessions[0].emg_uV))
    out: dict[str, Path] = {"dir": d}
    for seed in range(3):
        torch.manual_seed(seed)
        rest = np.full(len(JOINTS), 0.1 * seed)
        info = {"sessions": {"train": [f"t{seed}", "shared"], "val": ["v", f"t{(seed + 1) % 3}"],
                             "test": ["x"]}}
        ckpt = Checkpoint("emg2pose", mcfg, JOINTS, mean, std * (1 + 0.2 * seed), rest,
                          build_module(mcfg, rest), info=info)
        out[f"m{seed}"] = save_checkpoint(ckpt, d / f"m{seed}.pt")
    out["ens"] = save_ensemble(tuple(load_checkpoint(out[f"m{s}"]) for s in range(3)),
                               d / "ens.pt")
    return out


def test_eval_scores_the_mean_of_the_members_and_counts_every_members_training(labelled):
    from dexemg_cli.evaluate import runner as eval_runner

    data = eval_runner.load_session_data(labelled["dir"] / "s1.mcap", JOINTS)
    run = eval_runner.run_model(labelled["ens"], [data])
    members = [load_checkpoint(labelled[f"m{s}"]) for s in range(3)]
    expected = np.mean([predict_session(m, data.emg_uV, data.emg_rate_hz)[1] for m in members],
                       axis=0)
    np.testing.assert_allclose(run.pred_rad[0], expected, rtol=0, atol=1e-12)
    evaluation = eval_runner.evaluate([labelled["ens"], labelled["m0"]],
                                      [labelled["dir"] / "s1.mcap"], require_segments=False,
                                      distances=False)
    ensemble, single = evaluation.results.models
    assert ensemble.name == "emg2pose-ensemble3" and single.name == "emg2pose"
    # a session any member trained on is training data of the ensemble, never validation
    assert ensemble.training.sessions == {"train": ["shared", "t0", "t1", "t2"], "val": ["v"],
                                          "test": ["x"]}
    assert ensemble.metrics != single.metrics  # scored on the mean, not the first member


def test_calibrate_adapts_every_member_to_a_new_donning_and_refuses_fine_tuning(labelled):
    out = labelled["dir"] / "don"
    r = runner.invoke(app, ["calibrate", "-m", str(labelled["ens"]),
                            str(labelled["dir"] / "s1.mcap"), "--emg-only", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "3 members" in r.output
    adapted = load_models(out / "best.pt")
    assert len(adapted) == 3
    before = load_models(labelled["ens"])
    for new, old in zip(adapted, before, strict=True):
        assert not np.allclose(new.emg_std, old.emg_std)  # each re-fitted on the new EMG
    r = runner.invoke(app, ["calibrate", "-m", str(labelled["ens"]),
                            str(labelled["dir"] / "s1.mcap"), "-o", str(labelled["dir"] / "ft")])
    assert r.exit_code == 2 and "ensemble of 3 models; fine-tuning adapts one" in r.output
    assert not (labelled["dir"] / "ft").exists()


def test_model_convert_converts_every_member_of_a_legacy_ensemble(tmp_path):
    from tests.test_checkpoint_hand import _legacy

    old = (_legacy("emg2pose", seed=1), _legacy("emg2pose", seed=2))
    path = save_ensemble(old, tmp_path / "legacy.pt", note="two legacy draws")
    r = runner.invoke(app, ["model", "convert", str(path), "-o", str(tmp_path / "new.pt")])
    assert r.exit_code == 0, r.output
    new = load_models(tmp_path / "new.pt")
    assert len(new) == 2 and all(m.hand is not None and m.info.conversions for m in new)
    assert read_models(tmp_path / "new.pt").info["note"] == "two legacy draws"


def test_half_precision_storage_halves_the_weights_and_reads_back_as_float32(files):
    exact = _pack(files, "a", "b", out="exact.pt")
    r = runner.invoke(app, ["model", "ensemble", str(files["a"]), str(files["b"]), "--half",
                            "-o", str(files["dir"] / "half.pt")])
    assert r.exit_code == 0, r.output
    half = files["dir"] / "half.pt"
    assert read_models(half).info["weights_dtype"] == "float16"
    params = sum(p.numel() for p in load_checkpoint(files["a"]).module.parameters())
    assert exact.stat().st_size - half.stat().st_size > 2 * params * 0.9  # 2 bytes saved each
    for h, e in zip(load_models(half), load_models(exact), strict=True):
        for key, value in e.module.state_dict().items():
            got = h.module.state_dict()[key]
            assert got.dtype == value.dtype == torch.float32
            torch.testing.assert_close(got, value, rtol=1e-3, atol=1e-6)
        np.testing.assert_array_equal(h.emg_std, e.emg_std)  # only the weights are rounded


def test_model_show_describes_a_checkpoint_and_each_member_of_an_ensemble(files):
    import json

    path = _pack(files, "a", "b", "c", out="show.pt")
    r = runner.invoke(app, ["model", "show", str(path)])
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "ensemble of 3 models" in text and "note: draws a, b, c" in text
    assert "member 3" in text and "wave22" in text
    r = runner.invoke(app, ["model", "show", str(files["a"]), "--json"])
    assert r.exit_code == 0, r.output
    facts = json.loads(r.output)
    assert facts["ensemble"] is None and len(facts["models"]) == 1
    assert facts["models"][0]["joints"] == 22 and facts["models"][0]["kind"] == "emg2pose"
    r = runner.invoke(app, ["model", "show", str(files["dir"] / "none.pt")])
    assert r.exit_code == 2 and "does not exist" in r.output

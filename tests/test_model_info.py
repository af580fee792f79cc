"""Checkpoint info as typed data: every shipped file loads into the same fields it holds, a
file written now reads back field for field, and a damaged field is a one-line error."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from dexemg_cli.errors import DexemgError
from dexemg_cli.model import load_checkpoint, load_models, save_checkpoint
from dexemg_cli.model.info import (
    CheckpointInfo,
    Conversion,
    Donning,
    InitProvenance,
    SessionSplits,
    SplitRange,
    SplitSummary,
)

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"
CHECKPOINTS = sorted(SAMPLE.glob("*.pt"))


def _raw_infos(path: Path) -> list[dict]:
    """The info table of each model in the file (an ensemble: of each member)."""
    data = torch.load(path, map_location="cpu", weights_only=True)
    return [m["info"] for m in data["members"]] if data["kind"] == "ensemble" else [data["info"]]


@pytest.mark.parametrize("path", CHECKPOINTS, ids=[p.name for p in CHECKPOINTS])
def test_shipped_checkpoints_load_into_the_fields_they_hold(path: Path) -> None:
    for raw, ckpt in zip(_raw_infos(path), load_models(path), strict=True):
        _check_info(raw, ckpt.info)


def _check_info(raw: dict, info: CheckpointInfo) -> None:
    assert info.to_dict() == raw  # nothing lost, nothing added
    assert info.extra == {}  # every key of a shipped file is a known field
    assert info.package_version == raw["package_version"] and info.kind == raw["kind"]
    assert info.sessions is not None and list(info.sessions.train) == raw["sessions"]["train"]
    assert info.subjects == tuple(raw["subjects"])
    assert info.split is not None and info.split.mode == raw["split"]["mode"]
    assert info.split.labelled_frames("train") == sum(
        r["labelled_frames"] for r in raw["split"]["train"])
    assert info.epoch == raw["epoch"] and info.val_mae_rad == raw["val_mae_rad"]
    assert info.hand is not None and info.hand["digest"] == raw["hand"]["digest"]
    assert info.train_data_rules["mask_held"] is raw["train_config"]["data"]["mask_held"]


def _full_info() -> CheckpointInfo:
    split = SplitSummary("time", 0.2, (SplitRange("s0", "u0", "s0.mcap", 0, 400, 380),),
                         (SplitRange("s0", "u0", "s0.mcap", 400, 500, 90),), ())
    return CheckpointInfo(
        package_version="9.9", git_commit="abc", kind="ridge", created_utc="2026-01-01T00:00:00",
        train_config={"data": {"mask_held": False}}, sessions=SessionSplits(("s0",), ("s0",)),
        subjects=("u0",), split=split, epoch=1, limit_s=12.5,
        hand={"version": 1, "name": "h", "side": "right", "digest": "d" * 16, "joints": {}},
        init=InitProvenance(("u9",), SessionSplits(("a",), ("b",), ("c",)), "2025-01-01"),
        donning=Donning(1.25, 0.75),
        conversions=(Conversion(("j1",), "from 'x' (0)", "d" * 16, "9.9", "2026"),),
        val_mae_rad=None, extra={"note": "kept as read"})


def test_every_field_round_trips_through_a_checkpoint_file(tmp_path: Path) -> None:
    ckpt = load_checkpoint(SAMPLE / "ridge-synthetic.pt")
    info = _full_info()
    path = save_checkpoint(dataclasses.replace(ckpt, info=info), tmp_path / "m.pt")
    (raw,) = _raw_infos(path)
    assert raw["note"] == "kept as read" and raw["val_mae_rad"] is None  # written with an epoch
    assert raw["conversions"][0]["from"] == "from 'x' (0)"
    back = load_checkpoint(path).info
    assert back == info
    assert back.to_dict() == raw


def test_absent_fields_stay_absent() -> None:
    assert CheckpointInfo().to_dict() == {}
    assert CheckpointInfo.from_dict({"kind": "mean"}).to_dict() == {"kind": "mean"}
    assert CheckpointInfo.from_dict(None) == CheckpointInfo()


def test_a_table_given_to_checkpoint_is_read_as_info() -> None:
    ckpt = load_checkpoint(SAMPLE / "ridge-synthetic.pt")
    again = dataclasses.replace(ckpt, info=ckpt.info.to_dict())
    assert isinstance(again.info, CheckpointInfo) and again.info == ckpt.info


def _damaged(tmp_path: Path, change) -> Path:
    path = SAMPLE / "ridge-synthetic.pt"
    data = torch.load(path, map_location="cpu", weights_only=True)
    data["info"] = copy.deepcopy(data["info"])
    change(data["info"])
    out = tmp_path / "damaged.pt"
    torch.save(data, out)
    return out


@pytest.mark.parametrize(("change", "message"), [
    (lambda i: i.update(epoch="three"), r"info: epoch is str, expected a whole number"),
    (lambda i: i.update(epoch=True), r"info: epoch is bool, expected a whole number"),
    (lambda i: i.update(val_mae_rad="x"), r"val_mae_rad is str, expected a number"),
    (lambda i: i.update(subjects="u0"), r"subjects is str, expected a list of names"),
    (lambda i: i.update(sessions=["s0"]), r"sessions is list, expected a table"),
    (lambda i: i["sessions"].update(val=[1, 2]), r"sessions.val is list, expected a list of"),
    (lambda i: i["split"].pop("mode"), r"split: mode is missing"),
    (lambda i: i["split"]["train"][0].pop("session_id"), r"split.train: session_id is missing"),
    (lambda i: i["split"]["val"][0].update(labelled_frames=1.5),
     r"labelled_frames is float, expected a whole number"),
    (lambda i: i["hand"].pop("digest"), r"info: hand: digest is missing"),
    (lambda i: i["hand"].update(joints=[]), r"hand: joints is list, expected a table"),
    (lambda i: i.update(hand="wave22"), r"hand is str, expected a hand fingerprint"),
    (lambda i: i.update(donning={"rotation_channels": 1.0}), r"donning: correlation is missing"),
    (lambda i: i.update(conversions=[{"from": "x", "to_digest": "y"}]),
     r"conversions: negated_joints is missing"),
    (lambda i: i.update(train_config="toml"), r"train_config is str, expected a table"),
])
def test_a_damaged_info_field_is_one_clear_error(tmp_path: Path, change, message) -> None:
    path = _damaged(tmp_path, change)
    with pytest.raises(DexemgError, match=message) as exc:
        load_checkpoint(path)
    text = str(exc.value)
    assert "\n" not in text and str(path) in text and "re-train" in text


def test_a_damaged_checkpoint_is_refused_by_the_cli(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dexemg_cli.cli import app

    path = _damaged(tmp_path, lambda i: i.update(epoch="three"))
    r = CliRunner().invoke(app, ["eval", "-m", str(path), str(SAMPLE / "sample_session.mcap")])
    assert r.exit_code == 2, r.output
    assert "epoch is str" in r.output and "Traceback" not in r.output


def test_training_provenance_reads_the_typed_info() -> None:
    from dexemg_cli.evaluate.runner import label_rules, training_provenance

    ckpt = load_checkpoint(SAMPLE / "ridge-synthetic.pt")
    (raw,) = _raw_infos(SAMPLE / "ridge-synthetic.pt")
    t = training_provenance(ckpt)
    assert t.split_mode == raw["split"]["mode"] and t.sessions == raw["sessions"]
    assert t.train_frames == sum(r["labelled_frames"] for r in raw["split"]["train"])
    assert t.ridge is not None and np.asarray(t.ridge.alpha) == np.asarray(
        ckpt.baseline["alpha"])
    bare = dataclasses.replace(ckpt, kind="mean", info=CheckpointInfo())
    assert training_provenance(bare).to_dict() == {
        "split_mode": None, "val_fraction": None, "sessions": None, "subjects": None,
        "train_frames": None, "val_frames": None, "epoch": None}
    assert label_rules(bare) == (True, True, pytest.approx(0.1))

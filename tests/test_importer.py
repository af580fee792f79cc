"""`dexemg import emg2pose`: HDF5 files in the public layout become trainable sessions."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from dexemg_cli.cli import app
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES
from dexemg_cli.session import Session
from dexemg_cli.train.config import config_from_dict
from dexemg_cli.train.data import discover
from dexemg_cli.train.importer import import_emg2pose, resolve_timing
from dexemg_cli.train.loop import load_dataset

runner = CliRunner()
RATE = 2000.0


def write_emg2pose_file(path, seconds: float = 3.0, seed: int = 0, fail: slice = slice(2000, 2600),
                        side: str = "right"):
    """A small file in the emg2pose layout: 16 ch at 2 kHz, 20 angles, an IK-failure stretch."""
    rng = np.random.default_rng(seed)
    n = int(seconds * RATE)
    dtype = np.dtype([("time", "f8"), ("emg", "f4", (16,)), ("joint_angles", "f8", (20,))])
    data = np.zeros(n, dtype)
    data["time"] = 1_650_000_000.0 + np.arange(n) / RATE
    data["emg"] = rng.normal(0, 20, (n, 16))
    phase = np.linspace(0, 4 * np.pi, n)[:, None] + np.arange(20)[None] * 0.3
    data["joint_angles"] = 0.5 + 0.3 * np.sin(phase)
    data["joint_angles"][fail] = 0.0
    with h5py.File(path, "w") as f:
        g = f.create_group("emg2pose")
        g.create_dataset("timeseries", data=data)
        for key, value in {"session": "2022-04-07-abc", "stage": "FingerPinches1",
                           "user": "user_07", "side": side, "sample_rate": RATE,
                           "num_channels": 16, "start": data["time"][0],
                           "end": data["time"][-1]}.items():
            g.attrs[key] = value
    return path


def test_import_writes_a_session_with_masked_ik_failures(tmp_path) -> None:
    src = write_emg2pose_file(tmp_path / "rec.hdf5")
    result = import_emg2pose(src, tmp_path)
    out = result.path
    mtime = out.stat().st_mtime_ns
    assert result.time_source == "column" and not result.notes  # the column agrees
    s = Session(out)
    assert s.metadata["source"] == "emg2pose" and s.metadata["subject_id"] == "user_07"
    assert s.metadata["emg2pose"]["stage"] == "FingerPinches1"
    assert s.emg_channel_count == 16 and s.emg_rate_hz == pytest.approx(RATE)
    t, emg = s.emg()
    assert emg.shape == (6000, 16)
    with h5py.File(src) as f:
        np.testing.assert_allclose(emg, f["emg2pose/timeseries"]["emg"], rtol=1e-6)
    jt = s.joint_targets()
    assert jt.names == HUMAN_JOINT_NAMES and len(jt.t_ns) == 300  # decimated to 100 Hz
    fail_t = (jt.t_ns - t[0]) / 1e9
    in_fail = (fail_t >= 1.0) & (fail_t < 1.3)
    assert jt.held[in_fail].all() and not jt.held[~in_fail].any()
    assert s.joint_angles().positions_rad.shape == (270, 20)  # failures left out
    again = import_emg2pose(src, tmp_path)  # the same bytes and options: kept, not redone
    assert again.resumed and again.path == out and out.stat().st_mtime_ns == mtime
    with pytest.raises(DexemgError, match="already exists"):  # other options: refused
        import_emg2pose(src, tmp_path, label_rate_hz=50.0)

    cfg = config_from_dict({"model": {"preset": "emg2pose"}})
    ds = load_dataset([out], cfg, None)
    sess = ds.sessions[0]
    assert ds.channels == 16 and len(ds.joint_names) == 20 and sess.frames == 150
    frame_t = (np.arange(150) + 1) * 40 / RATE
    near_fail = (frame_t > 0.99) & (frame_t < 1.31)
    assert not sess.mask[near_fail].any() and sess.mask[~near_fail].mean() > 0.95


def test_import_cli_and_bad_files(tmp_path) -> None:
    src = write_emg2pose_file(tmp_path / "a.hdf5")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    res = runner.invoke(app, ["import", "emg2pose", str(src), "-o", str(out_dir)])
    assert res.exit_code == 0, res.output
    assert (out_dir / "a.mcap").is_file()
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"nope")
    res = runner.invoke(app, ["import", "emg2pose", str(junk), "-o", str(out_dir)])
    assert res.exit_code == 2 and "not a readable HDF5" in res.output
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=np.zeros(3))
    res = runner.invoke(app, ["import", "emg2pose", str(other), "-o", str(out_dir)])
    assert res.exit_code == 2 and "emg2pose/timeseries" in res.output
    res = runner.invoke(app, ["import", "emg2pose", str(src), "-o",
                              str(tmp_path / "none" / "out")])  # no missing parents created
    assert res.exit_code == 2 and "does not exist" in res.output
    res = runner.invoke(app, ["import", "emg2pose", str(tmp_path / "gone.hdf5"), "-o",
                              str(out_dir)])
    assert res.exit_code == 2 and "no such file or folder" in res.output
    empty = tmp_path / "empty"
    empty.mkdir()
    res = runner.invoke(app, ["import", "emg2pose", str(empty), "-o", str(out_dir)])
    assert res.exit_code == 2 and "is a folder with no .hdf5 files" in res.output
    with pytest.raises(DexemgError, match="is a folder; pass it to"):
        import_emg2pose(empty, out_dir)
    res = runner.invoke(app, ["import", "emg2pose", str(src), "-o", str(out_dir),
                              "--time-source", "guess"])
    assert res.exit_code == 2 and "unknown --time-source 'guess'" in res.output


def write_fixture_layout(path, seed: int = 0):
    """The layout of emg2pose's own test fixture: 100 samples whose `time` column counts
    seconds (0, 1, …, 99) while the `sample_rate` attribute says 2000 Hz."""
    rng = np.random.default_rng(seed)
    n = 100
    dtype = np.dtype([("time", "f8"), ("emg", "f4", (16,)), ("joint_angles", "f8", (20,))])
    data = np.zeros(n, dtype)
    data["time"] = np.arange(n, dtype=np.float64)
    data["emg"] = rng.normal(0, 1, (n, 16))
    data["joint_angles"] = rng.uniform(-1, 1, (n, 20))
    with h5py.File(path, "w") as f:
        g = f.create_group("emg2pose")
        g.create_dataset("timeseries", data=data)
        g.attrs["sample_rate"] = 2000
        g.attrs["num_channels"] = 16
        g.attrs["session"] = "test_session"
        g.attrs["side"] = "left"
    return path


def test_the_emg2pose_fixture_layout_imports_trusting_the_attribute(tmp_path) -> None:
    src = write_fixture_layout(tmp_path / "fixture.hdf5")
    result = import_emg2pose(src, tmp_path)
    assert result.time_source == "attribute" and result.emg_rate_hz == 2000.0
    assert len(result.notes) == 1 and "implies 1 Hz" in result.notes[0]
    assert "--time-source column" in result.notes[0]
    s = Session(result.path)
    t, emg = s.emg()
    assert emg.shape == (100, 16) and s.emg_rate_hz == 2000.0
    np.testing.assert_array_equal(np.diff(t), np.full(99, 500_000))  # 0.5 ms apart
    assert len(s.joint_targets().t_ns) == 5  # 50 ms at 100 Hz
    assert s.metadata["hand_side"] == "left" and s.metadata["import"]["time_source"] == "attribute"

    (tmp_path / "col").mkdir()
    column = import_emg2pose(src, tmp_path / "col", time_source="column", label_rate_hz=1.0)
    assert column.time_source == "column" and column.emg_rate_hz == pytest.approx(1.0)
    t_col, _ = Session(column.path).emg()
    np.testing.assert_array_equal(t_col, np.arange(100) * 1_000_000_000)

    res = runner.invoke(app, ["import", "emg2pose", str(src), "-o", str(tmp_path), "--force"])
    assert res.exit_code == 0, res.output
    assert "warning" in res.output and "trusting the attribute" in res.output


def test_time_source_choices_and_unusable_clocks() -> None:
    t = np.array([0.0, 0.0005, 0.001, 0.0015])
    assert resolve_timing({"sample_rate": 2000.0}, t).source == "column"
    assert resolve_timing({}, t).rate_hz == pytest.approx(2000.0)
    backwards = np.array([3.0, 2.0, 1.0, 0.0])
    auto = resolve_timing({"sample_rate": 2000}, backwards)
    assert auto.source == "attribute" and "does not increase" in auto.note
    np.testing.assert_array_equal(auto.t_ns, 3_000_000_000 + np.arange(4) * 500_000)
    with pytest.raises(DexemgError, match="no sample_rate attribute"):
        resolve_timing({}, backwards)
    with pytest.raises(DexemgError, match="--time-source attribute"):
        resolve_timing({"sample_rate": 2000}, backwards, "column")
    with pytest.raises(DexemgError, match="no usable sample_rate attribute"):
        resolve_timing({"sample_rate": "n/a"}, t, "attribute")


def test_left_and_right_files_of_one_recording_are_two_sessions(tmp_path) -> None:
    """Same recording, same stage, two hands: two session ids, so a validation split exists."""
    out = tmp_path / "out"
    out.mkdir()
    paths = [import_emg2pose(write_emg2pose_file(tmp_path / f"rec_{side}.hdf5", seed=k,
                                                 side=side), out).path
             for k, side in enumerate(("left", "right"))]
    ids = {Session(p).metadata["session_id"] for p in paths}
    assert ids == {"rec_left", "rec_right"}
    cfg = config_from_dict({"model": {"preset": "emg2pose"}, "data": {"val_fraction": 0.5}})
    ds = load_dataset(paths, cfg, None)
    assert len(ds.train) == 1 and len(ds.val) == 1


def test_metadata_csv_splits_become_a_manifest(tmp_path) -> None:
    data = tmp_path / "emg2pose_dataset_mini"
    data.mkdir()
    splits = {"a_left": "train", "a_right": "train", "b_left": "val", "c_right": "test"}
    for k, stem in enumerate(splits):
        write_emg2pose_file(data / f"{stem}.hdf5", seconds=1.0, seed=k,
                            side=stem.split("_")[1])
    write_emg2pose_file(data / "extra_left.hdf5", seconds=1.0, seed=9, side="left")
    header = "filename,user,session,stage,side,moving_hand,held_out_user,held_out_stage,split," \
             "generalization\n"
    lines = [f"{stem},user_07,rec,FingerPinches1,{stem.split('_')[1]},True,False,False,{split},"
             f"{'user' if split == 'test' else ''}\n" for stem, split in splits.items()]
    (data / "metadata.csv").write_text(header + "".join(lines))
    out = tmp_path / "sessions"
    out.mkdir()
    res = runner.invoke(app, ["import", "emg2pose", str(data), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "train 2, val 1, test 1" in res.output and "extra_left" in res.output
    manifest = json.loads((out / "manifest.json").read_text())
    by_path = {e["path"]: e for e in manifest["sessions"]}
    assert by_path["b_left.mcap"]["split"] == "val" and "split" not in by_path["extra_left.mcap"]
    assert by_path["c_right.mcap"]["generalization"] == "user"
    sources = discover([out])
    assert sorted(sources.splits.values()) == ["test", "train", "train", "val"]
    assert len(sources.paths) == 5

    # A second import (e.g. another folder) updates the manifest and keeps earlier entries.
    (data / "metadata.csv").write_text(header + "extra_left,user_07,rec,X,left,True,False,"
                                                "False,val,\n")
    res = runner.invoke(app, ["import", "emg2pose", str(data / "extra_left.hdf5"), "-o",
                              str(out), "--metadata", str(data / "metadata.csv"), "--force"])
    assert res.exit_code == 0, res.output
    by_path = {e["path"]: e for e in json.loads((out / "manifest.json").read_text())["sessions"]}
    assert by_path["extra_left.mcap"]["split"] == "val" and len(by_path) == 5

    bad = tmp_path / "bad.csv"
    bad.write_text("name,split\nx,train\n")
    res = runner.invoke(app, ["import", "emg2pose", str(data / "a_left.hdf5"), "-o", str(out),
                              "--metadata", str(bad), "--force"])
    assert res.exit_code == 2 and "no column filename" in res.output


def test_training_without_validation_data_says_so(tmp_path, caplog) -> None:
    from dexemg_cli.train.loop import train

    out = tmp_path / "out"
    out.mkdir()
    paths = [import_emg2pose(write_emg2pose_file(tmp_path / f"r_{side}.hdf5", seed=k, side=side),
                             out).path for k, side in enumerate(("left", "right"))]
    cfg = config_from_dict({"model": {"preset": "emg2pose"}, "data": {"val_fraction": 0.0}})
    with caplog.at_level("WARNING"):
        result = train(paths, tmp_path / "run", cfg, "mean")
    assert result.best_val_mae_rad is None
    assert "no validation data" in caplog.text
    caplog.clear()
    cfg = config_from_dict({"model": {"preset": "emg2pose"}, "data": {"val_fraction": 0.5}})
    with caplog.at_level("WARNING"):
        result = train(paths, tmp_path / "run2", cfg, "mean")
    assert result.best_val_mae_rad is not None and "no validation data" not in caplog.text



# ------------------------------------------------------------------ hostile files and runs
def _dtype():
    return np.dtype([("time", "f8"), ("emg", "f4", (16,)), ("joint_angles", "f8", (20,))])


def _import(*args) -> tuple[int, str]:
    res = runner.invoke(app, ["import", "emg2pose", *map(str, args)])
    return res.exit_code, " ".join(res.output.split())


def _write_layout(path, build) -> None:
    with h5py.File(path, "w") as f:
        build(f.create_group("emg2pose"))


@pytest.mark.parametrize(("build", "message"), [
    (lambda g: g.create_group("timeseries"), "emg2pose/timeseries is a group, not a dataset"),
    (lambda g: g.__setitem__("timeseries", h5py.ExternalLink("elsewhere.h5", "/ts")),
     "emg2pose/timeseries is an external link to elsewhere.h5"),
    (lambda g: g.__setitem__("timeseries", h5py.SoftLink("/nowhere")),
     "emg2pose/timeseries is a link to /nowhere, which is not in the file"),
    (lambda g: g.create_dataset("timeseries", shape=(10**10,), dtype=_dtype(), chunks=(64,)),
     "timeseries declares 10,000,000,000 samples"),
    (lambda g: g.create_dataset("timeseries", data=np.zeros((4, 3), _dtype())),
     "timeseries has shape (4, 3)"),
])
def test_hostile_layouts_are_one_line_errors(tmp_path, build, message) -> None:
    src = tmp_path / "bad.hdf5"
    _write_layout(src, build)
    out = tmp_path / "out"
    out.mkdir()
    code, text = _import(src, "-o", out)
    assert code == 2 and message in text, text
    assert "Traceback" not in text and list(out.iterdir()) == []


@pytest.mark.parametrize(("times", "message"), [
    (lambda n: 1e300 + np.arange(n), "outside what session timestamps hold"),
    (lambda n: 1e12 + np.arange(n) / RATE, "outside what session timestamps hold"),
    (lambda n: -5.0 + np.arange(n) / RATE, "sample times run from -5 to"),
])
def test_timestamps_that_overflow_are_refused(tmp_path, times, message) -> None:
    src = write_emg2pose_file(tmp_path / "t.hdf5", seconds=0.5)
    with h5py.File(src, "r+") as f:
        ts = f["emg2pose/timeseries"]
        data = ts[()]
        data["time"] = times(len(data))
        ts[...] = data
    code, text = _import(src, "-o", tmp_path)
    assert code == 2 and message in text, text
    assert not (tmp_path / "t.mcap").exists()


def test_a_wild_sample_rate_attribute_does_not_override_a_sound_time_column(tmp_path) -> None:
    src = write_emg2pose_file(tmp_path / "fast.hdf5", seconds=1.0)
    with h5py.File(src, "r+") as f:
        f["emg2pose"].attrs["sample_rate"] = 1e12
    result = import_emg2pose(src, tmp_path)
    assert result.time_source == "column" and result.emg_rate_hz == pytest.approx(RATE)
    (note,) = result.notes
    assert "1e+12 Hz, not a plausible sEMG rate," in note and "trusting the column" in note
    t, emg = Session(result.path).emg()
    assert emg.shape == (2000, 16) and np.median(np.diff(t)) == pytest.approx(5e5, abs=1)
    with pytest.raises(DexemgError, match="closer than 1 ns"):
        resolve_timing({"sample_rate": 1e12}, np.arange(4) / RATE, "attribute")
    with pytest.raises(DexemgError, match="neither the sample_rate attribute"):
        resolve_timing({"sample_rate": 1e12}, np.arange(4.0), "auto")


def test_one_file_name_in_two_folders_is_refused_before_writing(tmp_path) -> None:
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        write_emg2pose_file(tmp_path / folder / "rec.hdf5", seconds=0.5, seed=len(folder))
    out = tmp_path / "out"
    out.mkdir()
    code, text = _import(tmp_path / "a", tmp_path / "b", "-o", out, "--force")
    assert code == 2 and "would both become session rec.mcap" in text, text
    assert list(out.iterdir()) == []
    # one file reached twice (its folder and itself) is one input, not a clash
    code, text = _import(tmp_path / "a", tmp_path / "a" / "rec.hdf5", "-o", out)
    assert code == 0 and "imported 1 file(s)" in text, text


def _folder_with_metadata(folder, splits: dict[str, str]) -> None:
    folder.mkdir()
    for k, stem in enumerate(splits):
        write_emg2pose_file(folder / f"{stem}.hdf5", seconds=0.5, seed=k)
    (folder / "metadata.csv").write_text(
        "filename,split\n" + "".join(f"{stem},{split}\n" for stem, split in splits.items()))


def test_each_folders_metadata_applies_to_its_own_files(tmp_path) -> None:
    _folder_with_metadata(tmp_path / "first", {"u1_left": "train", "u1_right": "val"})
    _folder_with_metadata(tmp_path / "second", {"u2_left": "train", "u2_right": "test"})
    out = tmp_path / "out"
    out.mkdir()
    code, text = _import(tmp_path / "first", tmp_path / "second", "-o", out)
    assert code == 0 and "train 2, val 1, test 1" in text, text
    manifest = json.loads((out / "manifest.json").read_text())
    split = {e["path"]: e["split"] for e in manifest["sessions"]}
    assert split == {"u1_left.mcap": "train", "u1_right.mcap": "val",
                     "u2_left.mcap": "train", "u2_right.mcap": "test"}
    assert manifest["source"]["emg2pose_metadata"] == ["first/metadata.csv",
                                                       "second/metadata.csv"]
    assert sorted(discover([out]).splits.values()) == ["test", "train", "train", "val"]


def test_a_run_that_fails_part_way_keeps_its_manifest_and_the_rerun_resumes(tmp_path) -> None:
    data = tmp_path / "data"
    _folder_with_metadata(data, {"a": "train", "b": "val", "c": "test"})
    with h5py.File(data / "c.hdf5", "r+") as f:  # sound layout; its clock fails on reading
        ts = f["emg2pose/timeseries"]
        rows = ts[()]
        rows["time"] = 1e300
        ts[...] = rows
    out = tmp_path / "out"
    out.mkdir()
    code, text = _import(data, "-o", out)
    assert code == 2 and "c.hdf5" in text, text
    manifest = json.loads((out / "manifest.json").read_text())
    assert {e["path"]: e["split"] for e in manifest["sessions"]} == {"a.mcap": "train",
                                                                    "b.mcap": "val"}
    write_emg2pose_file(data / "c.hdf5", seconds=0.5, seed=2)  # fixed
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    code, text = _import(data, "-o", out)
    assert code == 0 and "imported 1 file(s)" in text and "2 already there" in text, text
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap") if p.name in before} \
        == before  # finished sessions were kept, not rewritten
    manifest = json.loads((out / "manifest.json").read_text())
    assert {e["path"]: e["split"] for e in manifest["sessions"]} == {
        "a.mcap": "train", "b.mcap": "val", "c.mcap": "test"}

"""Shipped benchmark results travel between machines and must say where they came from: every
results JSON has a provenance block (commit, command line, machine, load; or a note that it was
written before provenance was recorded) and names no machine's absolute paths
(`benchmarks.common.write_results` records them relative to the project)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks import common  # noqa: E402

FILES = sorted(common.RESULTS.rglob("*.json"))
RECORDED_KEYS = {"recorded", "commit", "dirty", "command", "machine", "load_average_start",
                 "load_average_end", "started_utc", "duration_s"}
MACHINE_KEYS = {"cpu", "cores", "memory_gib", "os", "python", "libraries"}


def _name(path: Path) -> str:
    return str(path.relative_to(common.RESULTS))


def test_there_are_results() -> None:
    assert len(FILES) > 20


def test_no_result_records_an_absolute_path() -> None:
    found = {_name(f): s for f in FILES for s in common.absolute_paths(json.loads(f.read_text()))}
    assert not found, found


@pytest.mark.parametrize("path", FILES, ids=_name)
def test_every_result_has_a_provenance_block(path: Path) -> None:
    block = json.loads(path.read_text()).get("provenance")
    assert isinstance(block, dict), "no provenance block"
    if block.get("recorded") is False:
        assert block == common.NOT_RECORDED
        return
    assert set(block) == RECORDED_KEYS
    assert set(block["machine"]) == MACHINE_KEYS
    assert block["command"][0].startswith("benchmarks/") and block["command"][0].endswith(".py")
    assert len(block["commit"]) == 40


def test_a_written_result_carries_provenance_and_no_absolute_path(tmp_path: Path) -> None:
    run = common.start(["/home/someone/dexemg/benchmarks/x.py", "--model=/tmp/m.pt", "--quick"])
    out = common.write_results(tmp_path / "x.json", {"model": "/tmp/run/best.pt",
                                                     "rows": [{"path": "/home/a/b.mcap"}]}, run)
    doc = json.loads(out.read_text())
    assert doc["model"] == "best.pt" and doc["rows"] == [{"path": "b.mcap"}]
    block = doc["provenance"]
    assert set(block) == RECORDED_KEYS and block["recorded"] is True
    assert block["command"] == ["x.py", "--model=m.pt", "--quick"]
    assert not common.absolute_paths(doc)
    assert not list(tmp_path.glob(".*")), "a temp file was left behind"


def test_variants_are_a_dotted_suffix_in_the_scripts_area() -> None:
    script = common.BENCHMARKS / "sim" / "sim_bench.py"
    assert common.results_path(script) == common.RESULTS / "sim" / "sim_bench.json"
    assert (common.results_path(script, "sim_wiping", "cross_user")
            == common.RESULTS / "sim" / "sim_wiping.cross_user.json")
    with pytest.raises(SystemExit):
        common.results_path(script, variant="../elsewhere")


def test_quick_replaces_only_what_was_left_at_its_default() -> None:
    ap = common.parser("doc", "small")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=5)
    args = common.parse(ap, {"minutes": 5.0, "repeats": 2}, ["--quick", "--repeats", "7"])
    assert (args.minutes, args.repeats) == (5.0, 7)
    assert common.default_variant(args) == "quick"
    args = common.parse(ap, {"minutes": 5.0}, ["--variant", "before"])
    assert args.minutes == 60.0 and common.default_variant(args) == "before"

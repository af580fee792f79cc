"""Shipped benchmark results name files relative to the project: no machine's absolute paths
(`benchmarks/provenance.project_path` is how the scripts record them)."""

from __future__ import annotations

import json
import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results"
ABSOLUTE = re.compile(r"^(/(work|tmp|home|root|Users|mnt|var)/|[A-Za-z]:\\)")


def _strings(value):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for k, v in value.items():
            yield k
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def test_no_result_records_an_absolute_path() -> None:
    found = {f.name: s for f in sorted(RESULTS.glob("*.json"))
             for s in _strings(json.loads(f.read_text())) if ABSOLUTE.match(s)}
    assert not found, found

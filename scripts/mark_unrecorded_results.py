"""Give every benchmark results file written before provenance was recorded a provenance block
that says so: {"recorded": false, "note": ...}. One-off (run once when provenance was
introduced); rerunning it changes nothing. The block is appended as text before the closing
brace, so no figure is re-serialised, and the file is checked to parse to the same document.

    .venv/bin/python scripts/mark_unrecorded_results.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the project root
from benchmarks.common import NOT_RECORDED, RESULTS  # noqa: E402


def marked(text: str) -> str:
    """`text` (a JSON object) with the not-recorded provenance block as its last key."""
    body = text.rstrip()
    lines = body.splitlines()
    block = json.dumps(NOT_RECORDED)
    if len(lines) == 1:
        new = body[:-1].rstrip() + f', "provenance": {block}}}'
    else:  # the indent of the top-level keys
        indent = next(len(line) - len(line.lstrip()) for line in lines[1:] if line.strip())
        new = body[:-1].rstrip() + f',\n{" " * indent}"provenance": {block}\n}}'
    return new + ("\n" if text.endswith("\n") else "")


def main() -> None:
    for path in sorted(RESULTS.rglob("*.json")):
        text = path.read_text()
        doc = json.loads(text)
        if "provenance" in doc:
            continue
        new = marked(text)
        after = json.loads(new)
        if after.pop("provenance") != NOT_RECORDED or after != doc:
            sys.exit(f"{path}: marking would change the figures; left as it was")
        path.write_text(new)
        print("marked", path.relative_to(RESULTS))


if __name__ == "__main__":
    main()

"""Durations on the command line (`--duration 5m`, `--time-budget 20m`): one grammar for all."""

from __future__ import annotations

import re
from typing import overload

from dexemg_cli.errors import DexemgError

_UNITS_S = {"ms": 1e-3, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}
_PART = re.compile(r"(\d+(?:\.\d*)?|\.\d+)\s*(ms|min|s|m|h)?")


@overload
def parse_duration_s(text: str) -> float: ...
@overload
def parse_duration_s(text: None) -> None: ...
@overload
def parse_duration_s(text: str | None) -> float | None: ...


def parse_duration_s(text: str | None) -> float | None:
    """`90s`, `500ms`, `5m`, `1h`, `1m30s` or a bare number of seconds → seconds (> 0).

    None (option not given) stays None.
    """
    if text is None:
        return None
    s = text.strip().lower()
    pos, total = 0, 0.0
    while pos < len(s):
        match = _PART.match(s, pos)
        if match is None:
            break
        total += float(match.group(1)) * _UNITS_S[match.group(2) or "s"]
        pos = match.end()
        while pos < len(s) and s[pos] == " ":
            pos += 1
    if not s or pos != len(s) or total <= 0:
        raise DexemgError(
            f"bad duration {text!r}; write it like 90s, 500ms, 5m, 1h or 1m30s (a positive length)"
        )
    return total

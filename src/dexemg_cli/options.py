"""Ranges of numeric command-line options, checked in one way with one kind of message.

Each option states its range in `--help`; a value outside it (or NaN/inf) is refused with one
line naming the option, the range and the value, before any work starts.
"""

from __future__ import annotations

import math

from dexemg_cli.errors import DexemgError


def _fmt(x: float) -> str:
    return f"{x:g}"


def check_range(option: str, value: float | None, lo: float, hi: float, unit: str = "",
                *, lo_open: bool = False) -> float | None:
    """`value` if finite and within [lo, hi] (or (lo, hi] with lo_open); None stays None."""
    if value is None:
        return None
    ok = isinstance(value, int | float) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        left = "(" if lo_open else "["
        suffix = f" {unit}" if unit else ""
        raise DexemgError(f"{option} must be in {left}{_fmt(lo)}, {_fmt(hi)}]{suffix}, "
                          f"got {value!r}")
    return value

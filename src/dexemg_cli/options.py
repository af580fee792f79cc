"""Ranges of numeric command-line options, checked in one way with one kind of message.

Each option states its range in `--help`; a value outside it (or NaN/inf) is refused with one
line naming the option, the range and the value, before any work starts.
"""

from __future__ import annotations

import math

from dexemg_cli.errors import DexemgError

SEED_MAX = 2**32 - 1  # numpy and torch seeds: one range for every --seed


def _fmt(x: float) -> str:
    """Whole numbers in full (a seed's 4294967295, not 4.29497e+09), others compactly."""
    if isinstance(x, int) or (math.isfinite(x) and float(x).is_integer() and abs(x) < 2**53):
        return str(int(x))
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

"""Small numeric helpers for the generator's hot path (the simulator's operator uses them too)."""

from __future__ import annotations

from typing import overload

import numpy as np


def mix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, k) @ (k, m) without BLAS.

    Why: tall-thin products like these run ~10× slower through a multi-threaded BLAS on a
    busy machine (thread start-up and contention) than through einsum's single-threaded loop.
    """
    return np.einsum("nk,km->nm", a, b)


@overload
def min_jerk(s: np.ndarray) -> np.ndarray: ...
@overload
def min_jerk(s: float) -> float: ...


def min_jerk(s: np.ndarray | float) -> np.ndarray | float:
    """Minimum-jerk blend 10s³ − 15s⁴ + 6s⁵ of a phase fraction s, clipped to [0, 1]
    (Flash & Hogan 1985)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))

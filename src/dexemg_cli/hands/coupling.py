"""Mimic joints as couplings: q[joint] = multiplier · q[parent] + offset, kept exactly.

Why couplings and not free joints: a mimic joint has no motor of its own on the real hand (a
tendon or linkage drives it from its parent), so a pose that breaks the relation is one the
hand cannot take. Every q vector of a coupled hand keeps the mimic joints in the file (sessions,
models and outputs stay joint-complete); `Coupler` turns any q into the nearest coupled one
inside the limits, and gives the reduced parametrisation q = S z (+ offsets) that the retarget
QP solves in (`retarget.coupling`).

A chain (a mimic of a mimic) resolves to its root joint; each root's range is narrowed so that
every joint it drives stays inside its own limits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError


@dataclass(frozen=True)
class Coupling:
    """A mimic joint: q[joint] = multiplier · q[parent] + offset (radians)."""

    joint: str
    parent: str
    multiplier: float
    offset: float


def _resolve(couplings: Sequence[Coupling], where: str) -> dict[str, tuple[str, float, float]]:
    """mimic joint → (root joint, multiplier, offset) with chains composed."""
    direct = {}
    for c in couplings:
        if c.joint in direct:
            raise DexemgError(f"{where}: joint {c.joint!r} mimics two joints")
        if not (math.isfinite(c.multiplier) and math.isfinite(c.offset)):
            raise DexemgError(f"{where}: coupling of {c.joint!r} has a non-finite multiplier or "
                              "offset")
        direct[c.joint] = (c.parent, float(c.multiplier), float(c.offset))
    out = {}
    for joint in direct:
        root, a, b, seen = joint, 1.0, 0.0, [joint]
        while root in direct:
            parent, m, o = direct[root]
            a, b = a * m, a * o + b  # q = a(m q_p + o) + b
            root = parent
            if root in seen:
                raise DexemgError(f"{where}: mimic joints form a cycle: {' → '.join(seen)}")
            seen.append(root)
        out[joint] = (root, a, b)
    return out


class Coupler:
    """Projection onto the couplings and the reduced parametrisation, for one joint order.

    names: the joint order of the q vectors it is given; lower/upper: (n,) the limits the
    projection must respect (a safety layer passes its margin-shrunk limits).
    """

    def __init__(self, couplings: Sequence[Coupling], names: Sequence[str],
                 lower_rad: np.ndarray, upper_rad: np.ndarray, where: str = "couplings") -> None:
        names = tuple(names)
        index = {n: i for i, n in enumerate(names)}
        resolved = _resolve(couplings, where)
        for joint, (root, _, _) in resolved.items():
            for n in (joint, root):
                if n not in index:
                    raise DexemgError(f"{where}: coupling names joint {n!r}, which is not a "
                                      "movable joint of the hand")
        self.couplings = tuple(couplings)
        self.mimic = np.array([index[j] for j in resolved], dtype=np.int64)
        self.root = np.array([index[r] for r, _, _ in resolved.values()], dtype=np.int64)
        self.multiplier = np.array([a for _, a, _ in resolved.values()], float)
        self.offset = np.array([b for _, _, b in resolved.values()], float)
        lo = np.asarray(lower_rad, float).copy()
        hi = np.asarray(upper_rad, float).copy()
        # each root's range, narrowed so its mimic joints stay in their limits
        for m, r, a, b in zip(self.mimic, self.root, self.multiplier, self.offset, strict=True):
            if a == 0.0:
                if not lo[m] <= b <= hi[m]:
                    raise DexemgError(f"{where}: {names[m]} is held at {b:.4f} rad, outside its "
                                      f"limits [{lo[m]:.4f}, {hi[m]:.4f}]")
                continue
            ends = sorted(((lower_rad[m] - b) / a, (upper_rad[m] - b) / a))
            lo[r], hi[r] = max(lo[r], ends[0]), min(hi[r], ends[1])
            if lo[r] > hi[r] + 1e-12:
                raise DexemgError(
                    f"{where}: {names[m]} = {a:.4g}·{names[r]} + {b:.4g} cannot stay inside "
                    f"both joints' limits; fix the <mimic> multiplier/offset or the limits")
        self.root_lower = lo[self.root]
        self.root_upper = np.maximum(hi[self.root], lo[self.root])
        self.names = names
        free = np.ones(len(names), bool)
        free[self.mimic] = False
        self.free = np.flatnonzero(free)

    @property
    def n_free(self) -> int:
        return len(self.free)

    def project(self, q: np.ndarray) -> np.ndarray:
        """In place, q (..., n): roots clipped to their coupled range, mimic joints set from
        them."""
        if len(self.mimic):
            r = np.clip(q[..., self.root], self.root_lower, self.root_upper)
            q[..., self.root] = r
            q[..., self.mimic] = self.multiplier * r + self.offset
        return q

    def violation_rad(self, q: np.ndarray) -> np.ndarray:
        """|q_mimic − (a·q_root + b)| per coupling, (..., n_mimic)."""
        q = np.asarray(q, float)
        return np.abs(q[..., self.mimic] - (self.multiplier * q[..., self.root] + self.offset))

    def basis(self, to_pin_index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(S (n, n_free), free) with Δq = S Δz: rows in `to_pin_index` order when given (row
        to_pin_index[i] for joint i, as pinocchio orders q), columns the free joints."""
        n = len(self.names)
        rows = np.arange(n) if to_pin_index is None else np.asarray(to_pin_index)
        S = np.zeros((n, self.n_free))
        col = {int(j): k for k, j in enumerate(self.free)}
        for j, k in col.items():
            S[rows[j], k] = 1.0
        for m, r, a in zip(self.mimic, self.root, self.multiplier, strict=True):
            S[rows[m], col[int(r)]] = a
        return S, self.free


def coupler(robot) -> Coupler:
    """The `Coupler` of a `Robot` in its joint order and limits (cached on the robot)."""
    c = robot.__dict__.get("_coupler")
    if c is None:
        c = Coupler(robot.couplings, robot.joint_names, robot.lower_rad, robot.upper_rad,
                    f"robot {robot.name!r}")
        robot.__dict__["_coupler"] = c
    return c


def check_couplings(couplings: Sequence[Coupling], names: Sequence[str], lower_rad: np.ndarray,
                    upper_rad: np.ndarray, where: str) -> None:
    """Raise a one-line DexemgError if the couplings name unknown joints, form a cycle or
    cannot hold inside the limits."""
    Coupler(couplings, names, lower_rad, upper_rad, where)

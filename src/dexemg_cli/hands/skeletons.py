"""Named glove keypoint layouts, so keypoints are always addressed by name, never by index.

`manus-25` is the Manus raw skeleton as 25 nodes (wrist + thumb 4 + four fingers × 5);
`mediapipe-21` is the MediaPipe Hands layout most retargeting peers use. Each node of manus-25
sits at the joint at the *base* of the bone it names: `index_proximal` is the index MCP joint,
`index_intermediate` the PIP, `index_distal` the DIP, `index_metacarpal` the base of the
metacarpal (CMC); `thumb_metacarpal` is the thumb CMC, `thumb_proximal` its MCP and
`thumb_distal` its IP joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError

# The one home of the finger names, in the order every layout, report and table uses.
NON_THUMB_FINGERS: tuple[str, ...] = ("index", "middle", "ring", "pinky")
FINGERS: tuple[str, ...] = ("thumb", *NON_THUMB_FINGERS)


@dataclass(frozen=True)
class Skeleton:
    """A keypoint layout: the ordered node names and each node's parent (None for the root)."""

    name: str
    keypoint_names: tuple[str, ...]
    parents: tuple[str | None, ...] = ()

    def __len__(self) -> int:
        return len(self.keypoint_names)

    def index(self, keypoint: str) -> int:
        """Position of a named keypoint; unknown names list the valid ones."""
        try:
            return self.keypoint_names.index(keypoint)
        except ValueError:
            valid = ", ".join(self.keypoint_names)
            raise DexemgError(
                f"skeleton {self.name!r} has no keypoint {keypoint!r}; valid keypoints: {valid}"
            ) from None

    def indices(self, keypoints: tuple[str, ...] | list[str]) -> np.ndarray:
        """Positions of several named keypoints, as an int array for fancy indexing."""
        return np.array([self.index(k) for k in keypoints], dtype=np.int64)

    def bones(self) -> tuple[tuple[str, str], ...]:
        """(parent, child) pairs, for drawing the skeleton."""
        return tuple(
            (p, c) for p, c in zip(self.parents, self.keypoint_names, strict=True) if p is not None
        )


def _manus25() -> Skeleton:
    names: list[str] = ["wrist"]
    parents: list[str | None] = [None]
    thumb = ["thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip"]
    names += thumb
    parents += ["wrist", *thumb[:-1]]
    for f in NON_THUMB_FINGERS:
        chain = [f"{f}_{b}" for b in ("metacarpal", "proximal", "intermediate", "distal", "tip")]
        names += chain
        parents += ["wrist", *chain[:-1]]
    return Skeleton("manus-25", tuple(names), tuple(parents))


def _mediapipe21() -> Skeleton:
    names: list[str] = ["wrist"]
    parents: list[str | None] = [None]
    thumb = ["thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip"]
    names += thumb
    parents += ["wrist", *thumb[:-1]]
    for f in NON_THUMB_FINGERS:
        base = "pinky" if f == "pinky" else f"{f}_finger"
        chain = [f"{base}_{j}" for j in ("mcp", "pip", "dip", "tip")]
        names += chain
        parents += ["wrist", *chain[:-1]]
    return Skeleton("mediapipe-21", tuple(names), tuple(parents))


SKELETONS: dict[str, Skeleton] = {s.name: s for s in (_manus25(), _mediapipe21())}

_MANUS_TO_MP_JOINT = (
    ("proximal", "mcp"), ("intermediate", "pip"), ("distal", "dip"), ("tip", "tip")
)

# manus-25 node → the mediapipe-21 landmark at the same anatomical place. The four finger
# `_metacarpal` (CMC) nodes have no MediaPipe counterpart and are dropped.
MANUS25_TO_MEDIAPIPE21: dict[str, str] = {
    "wrist": "wrist",
    "thumb_metacarpal": "thumb_cmc",
    "thumb_proximal": "thumb_mcp",
    "thumb_distal": "thumb_ip",
    "thumb_tip": "thumb_tip",
    **{
        f"{f}_{m}": f"{'pinky' if f == 'pinky' else f + '_finger'}_{p}"
        for f in NON_THUMB_FINGERS
        for m, p in _MANUS_TO_MP_JOINT
    },
}


def get_skeleton(name: str) -> Skeleton:
    """Look a layout up by name; unknown names list the valid ones."""
    try:
        return SKELETONS[name]
    except KeyError:
        valid = ", ".join(sorted(SKELETONS))
        raise DexemgError(f"unknown skeleton {name!r}; valid skeletons: {valid}") from None


def palm_center(positions_m: np.ndarray) -> np.ndarray:
    """Palm centre of manus-25 keypoints: mean of the wrist and the four finger MCP nodes.

    positions_m: (..., 25, 3) → (..., 3). The retargeting target for the robot's palm frame.
    """
    positions_m = np.asarray(positions_m)
    if positions_m.shape[-2:] != (25, 3):
        raise DexemgError(
            f"palm_center expects (..., 25, 3) manus-25 keypoints, got {positions_m.shape}"
        )
    idx = _PALM_IDX
    return positions_m[..., idx, :].mean(axis=-2)


_PALM_IDX = SKELETONS["manus-25"].indices(["wrist", *(f"{f}_proximal" for f in NON_THUMB_FINGERS)])
_M2MP_SRC = SKELETONS["manus-25"].indices(
    [k for k in SKELETONS["manus-25"].keypoint_names if k in MANUS25_TO_MEDIAPIPE21]
)
_M2MP_DST = SKELETONS["mediapipe-21"].indices(
    [MANUS25_TO_MEDIAPIPE21[k] for k in SKELETONS["manus-25"].keypoint_names
     if k in MANUS25_TO_MEDIAPIPE21]
)


def manus25_to_mediapipe21(positions_m: np.ndarray) -> np.ndarray:
    """Re-layout manus-25 keypoints (..., 25, 3) as mediapipe-21 (..., 21, 3) (drops CMC nodes)."""
    positions_m = np.asarray(positions_m)
    if positions_m.shape[-2] != 25:
        raise DexemgError(
            f"expected manus-25 keypoints (..., 25, D), got shape {positions_m.shape}"
        )
    out = np.empty((*positions_m.shape[:-2], 21, positions_m.shape[-1]), dtype=positions_m.dtype)
    out[..., _M2MP_DST, :] = positions_m[..., _M2MP_SRC, :]
    return out

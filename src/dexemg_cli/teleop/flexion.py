"""Which joints close a finger: one rule, by joint name, for the effort mapping and the latch.

Both teleop layers that act on a grasp (the grip-effort closure, `teleop.effort`, and the
grasp latch, `teleop.latch`) must act on the same joints, or the latch holds a joint the
effort never closes (or the other way round). The rule reads the joint's name only:

- its digit is the first `_`-separated token that names one (`thumb`/`th`, `index`/`ff`,
  `middle`/`mf`, `ring`/`rf`, `pinky`/`little`/`lf`; case ignored);
- it is a flexion joint when the name ends with one of `FLEXION_SUFFIXES` (case ignored): the
  CMC and MCP flexion (`_CMC_FE`, `_MCP_FE`), `_PIP`, `_DIP` and the thumb's `_IP`.

Everything else stays free: ad/abduction (`_AA`) moves the fingers sideways, and the pinky's
palm arch (wave22's `pinky_CMC`, 0–0.26 rad) cups the palm; neither opens nor closes a grasp.
A hand named otherwise has no flexion joints: the latch refuses to start and the effort
mapping adds nothing (both say so). Which way a joint flexes is the hand's joint range's
business (`teleop.effort.flexion_joints`), not the name's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dexemg_cli.hands.skeletons import FINGERS

FLEXION_SUFFIXES = ("_CMC_FE", "_MCP_FE", "_PIP", "_DIP", "_IP")
_TOKENS = {
    "thumb": ("thumb", "th"),
    "index": ("index", "ff"),
    "middle": ("middle", "mf"),
    "ring": ("ring", "rf"),
    "pinky": ("pinky", "little", "lf"),
}


def finger_of(joint_name: str) -> str | None:
    """The digit a joint belongs to by its name's `_`-separated tokens (None: none)."""
    tokens = joint_name.lower().replace("-", "_").split("_")
    for token in tokens:
        for digit in FINGERS:
            if token in _TOKENS[digit]:
                return digit
    return None


def is_flexion_joint(joint_name: str) -> bool:
    """Whether the joint opens and closes its finger (the module's rule)."""
    return (finger_of(joint_name) is not None
            and joint_name.upper().replace("-", "_").endswith(FLEXION_SUFFIXES))


def flexion_groups(joint_names: Sequence[str]) -> dict[str, np.ndarray]:
    """finger → indices (into `joint_names`, in that order) of its flexion joints; a finger
    without any is left out."""
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(joint_names):
        if is_flexion_joint(name):
            groups.setdefault(str(finger_of(name)), []).append(i)
    return {f: np.array(groups[f], np.intp) for f in FINGERS if f in groups}

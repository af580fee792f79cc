"""Which hand the simulator runs, and the few names it needs from it.

The simulator never names a hand's geometry: everything it needs comes from the hand's own
description. `sim_hand("wave22")` is the built-in hand; `sim_hand(HAND_DIR)` a folder written by
`dexemg hand import` (its `hand.toml`, the fingers and palm read off the kinematics by
`hands.anatomy`, and its retarget config for the manus-25 glove layout).

What a `SimHand` carries:
- `mjcf`: the MJCF the scene attaches (an imported hand's `[hand] mjcf`, which may name the
  vendor's own MJCF; the scene adds position servos when it has none);
- `joint_names`: the controlled joints in controller order (wave22's, or the folder's
  `joint_order`);
- `palm_body`: the link whose geometry is the palm (the grasp plans stand the object off its
  palmar surface); `palm_site`: a frame at the palm (the scene's `palm_position`);
- `fingertips`: finger name → fingertip frame (a site of the MJCF);
- `retarget_config`: the retargeter that maps the operator's glove onto this hand;
- `native_plans`: whether the oracle's grasp plans are written in this hand's joint space
  (wave22 only). Any other hand gets its plans from the operator's human intent, retargeted
  onto it by `retarget_config` (`sim.intent.retarget_plan`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from dexemg_cli.errors import DexemgError

BUILTIN = "wave22"
GLOVE_SKELETON = "manus-25"  # the operator's human hand streams this layout
FINGERS = ("thumb", "index", "middle", "ring", "pinky")


@dataclass(frozen=True)
class SimHand:
    """A hand the simulator can run (see the module docstring)."""

    name: str
    hand: str  # what `load_robot` and `teleop --hand` take: "wave22" or the folder path
    side: str
    mjcf: Path
    joint_names: tuple[str, ...]
    palm_body: str
    palm_site: str
    fingertips: tuple[tuple[str, str], ...]  # (finger, frame) pairs
    retarget_config: str
    native_plans: bool

    def fingertip(self, finger: str) -> str:
        """The fingertip frame of `finger` (thumb, index, middle, ring, pinky)."""
        for name, frame in self.fingertips:
            if name == finger:
                return frame
        raise DexemgError(f"hand {self.name} has no {finger} (fingers: "
                          f"{', '.join(n for n, _ in self.fingertips)})")


def sim_hand(hand: str | Path = BUILTIN, side: str = "right") -> SimHand:
    """The simulator's view of `hand`: wave22, or an imported hand folder (cached)."""
    text = str(hand)
    if text == BUILTIN:
        return _builtin(side)
    path = Path(text)
    from dexemg_cli.hands.robot import HAND_FILE

    if not (path.is_dir() and (path / HAND_FILE).is_file()):
        raise DexemgError(
            f"the simulator needs wave22 or an imported hand folder (with {HAND_FILE}); {text!r} "
            "is neither: run `dexemg hand import URDF -o HAND_DIR` first"
        )
    return _imported(str(path.resolve()), side)


@functools.lru_cache(maxsize=4)
def _builtin(side: str) -> SimHand:
    from dexemg_cli.hands import wave22

    s = f"{side}_"
    return SimHand(
        name=BUILTIN, hand=BUILTIN, side=side, mjcf=Path(wave22.mjcf_path(side)),
        joint_names=tuple(wave22.joint_names(side)), palm_body=f"{s}palm",
        palm_site=f"{s}palm_center",
        fingertips=tuple((f, f"{s}{f}_fingertip") for f in FINGERS),
        retarget_config=f"{BUILTIN}-{GLOVE_SKELETON}", native_plans=True,
    )


@functools.lru_cache(maxsize=4)
def _imported(hand_dir: str, side: str) -> SimHand:
    from dexemg_cli.hands.anatomy import detect
    from dexemg_cli.hands.imported import read_hand_file
    from dexemg_cli.hands.robot import load_robot

    path = Path(hand_dir)
    table = read_hand_file(path)
    if table.side != side:
        raise DexemgError(f"{path} is a {table.side} hand; the simulated trials use the {side} "
                          f"hand (pass --side {table.side} or import the {side} hand)")
    mjcf = path / table.mjcf
    if not mjcf.is_file():
        raise DexemgError(f"{path}: the MJCF {table.mjcf} named in hand.toml does not exist; "
                          "re-import the hand (`dexemg hand import ... --force`)")
    config = path / f"retarget-{GLOVE_SKELETON}.toml"
    if not config.is_file():
        raise DexemgError(f"{path} has no {config.name}: the simulated operator wears a "
                          f"{GLOVE_SKELETON} glove; re-import the hand to write it")
    robot = load_robot(str(path), side)
    anatomy = detect(robot)
    missing = [f for f in ("thumb", "index") if anatomy.finger(f) is None]
    if missing:
        raise DexemgError(f"{path}: no {' or '.join(missing)} chain found in the kinematics; "
                          "the grasp benchmark needs a thumb and an index finger")
    return SimHand(
        name=path.name, hand=str(path), side=side, mjcf=mjcf, joint_names=robot.joint_names,
        palm_body=anatomy.root, palm_site=anatomy.root,
        fingertips=tuple((f.name, f.tip) for f in anatomy.fingers),
        retarget_config=str(config), native_plans=False,
    )

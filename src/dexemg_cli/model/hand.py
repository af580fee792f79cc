"""Which hand a checkpoint is for, the check before it drives or is judged on a hand, and the
exact conversion where the two hands differ only in joints that turn the other way.

Why exact: joint angles enter an EMG2Pose in three places only (the rest pose θ₀, the previous
pose fed to the LSTM, the velocity the head outputs; θₜ = θₜ₋₁ + s·θ̇ₜ). With D the diagonal
of ±1 that negates the reversed joints, the model on the other hand is θ' = Dθ: negate those
entries of the rest pose, those columns of the LSTM's previous-pose input weights and those
rows (weight and bias) of the output layer. A ridge baseline negates those output
coefficients (weight columns and bias), a mean baseline those entries of its mean pose. The
converted model's predictions are the old ones with those joints negated, to rounding.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime as dt
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from dexemg_cli import __version__
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.fingerprint import (
    LEGACY_WAVE22,
    describe_difference,
    hand_fingerprint,
    is_fingerprint,
    legacy_wave22_fingerprint,
    reversed_joints,
)
from dexemg_cli.model.checkpoint import Checkpoint
from dexemg_cli.model.info import Conversion

CONVERT_HINT = "pass --convert to convert it exactly, or write a converted copy with " \
    "`dexemg model convert MODEL -o NEW.pt`"


def wave22_fingerprint(side: str) -> dict[str, Any]:
    """The built-in wave22 hand's fingerprint for one side (today's joint convention)."""
    return copy.deepcopy(_wave22_fingerprint(side))


@functools.cache
def _wave22_fingerprint(side: str) -> dict[str, Any]:
    from dexemg_cli.hands.robot import load_robot

    return hand_fingerprint(load_robot("wave22", side))


def robot_side(joint_names: tuple[str, ...]) -> str | None:
    """`right`/`left` when every joint carries that side prefix, else None (human joints)."""
    sides = {n.split("_", 1)[0] for n in joint_names}
    return sides.pop() if len(sides) == 1 and sides <= {"right", "left"} else None


def trained_hand(ckpt: Checkpoint) -> dict[str, Any] | None:
    """The checkpoint's hand: its fingerprint; for an older file with wave22's joint names,
    wave22 in its legacy convention; None when neither (no robot, or an unknown hand)."""
    if ckpt.hand is not None:
        return ckpt.hand
    side = robot_side(tuple(ckpt.joint_names))
    if side is None:
        return None
    current = wave22_fingerprint(side)
    if set(ckpt.joint_names) != set(current["joints"]):
        return None
    return legacy_wave22_fingerprint(current)


@dataclass(frozen=True)
class HandMatch:
    """A checkpoint ready for a hand: as given, or converted (`negated` joints)."""

    ckpt: Checkpoint
    negated: tuple[str, ...] = ()

    @property
    def note(self) -> str:
        if not self.negated:
            return ""
        hand = self.ckpt.hand
        assert hand is not None  # a converted checkpoint records the hand it was converted to
        return (f"converted the model to the joint convention of {hand['name']!r} "
                f"(negated {len(self.negated)} joints: {', '.join(self.negated)})")


def match_hand(ckpt: Checkpoint, target: dict[str, Any], what: str,
               convert: bool = False) -> HandMatch:
    """`ckpt` if it is for hand `target`; converted with `convert` where a known mapping
    exists; otherwise DexemgError in one line saying what differs and what to do."""
    trained = trained_hand(ckpt)
    if trained is None:
        # no fingerprint and not wave22: all that is known is the joint names
        if set(ckpt.joint_names) != set(target["joints"]):
            raise DexemgError(
                f"{what} was trained on another hand's labels ({len(ckpt.joint_names)} joints, "
                f"e.g. {sorted(ckpt.joint_names)[0]!r}) and does not fit {target['name']!r} "
                f"({len(target['joints'])} joints); retarget this hand's sessions and train on "
                "those labels")
        return HandMatch(ckpt)
    if trained["digest"] == target["digest"]:
        return HandMatch(ckpt if ckpt.hand is not None else _with_hand(ckpt, target))
    negate = reversed_joints(trained, target)
    if negate is None:
        raise DexemgError(
            f"{what} was trained on another hand's labels ({trained['name']!r}, fingerprint "
            f"{trained['digest']}) than {target['name']!r} ({target['digest']}): "
            f"{describe_difference(trained, target)}; retarget this hand's sessions and train "
            "on those labels")
    if not convert:
        if trained["name"] == LEGACY_WAVE22:
            raise DexemgError(
                f"{what} predates hand fingerprints: it is in wave22's legacy joint convention "
                f"(the {len(negate)} abduction joints turned the other way); {CONVERT_HINT}")
        raise DexemgError(
            f"{what} is for hand {trained['name']!r}, whose {len(negate)} joints turn the other "
            f"way than on {target['name']!r} (e.g. {negate[0]}); {CONVERT_HINT}")
    note = f"from {trained['name']!r} ({trained['digest']})"
    return HandMatch(negate_joints(ckpt, negate, target, note), negate)


def _with_hand(ckpt: Checkpoint, hand: dict[str, Any]) -> Checkpoint:
    return dataclasses.replace(ckpt, info=dataclasses.replace(ckpt.info, hand=hand))


def _negate_columns(a: Any, cols: list[int]) -> np.ndarray:
    out = np.array(a, dtype=np.float64, copy=True)
    out[..., cols] *= -1.0
    return out


def negate_joints(ckpt: Checkpoint, joints: tuple[str, ...], hand: dict[str, Any],
                  note: str) -> Checkpoint:
    """The same model with `joints` negated in every output, now carrying `hand`'s
    fingerprint and a record of the conversion in its provenance."""
    names = list(ckpt.joint_names)
    unknown = [j for j in joints if j not in names]
    if unknown:
        raise DexemgError(f"cannot convert: the model has no joint {unknown[0]!r}")
    cols = [names.index(j) for j in joints]
    rest = _negate_columns(ckpt.rest_pose_rad, cols)
    module, baseline = None, dict(ckpt.baseline)
    if ckpt.kind == "emg2pose":
        if ckpt.module is None:
            raise DexemgError("checkpoint of kind 'emg2pose' has no network weights")
        module = copy.deepcopy(ckpt.module)
        idx = torch.as_tensor(cols, dtype=torch.long)
        # An EMG2Pose; torch types its submodules and parameters as `Tensor | Module`.
        net: Any = module
        dec = net.decoder
        with torch.no_grad():
            out_layer = dec.head[-1]
            out_layer.weight[idx] *= -1.0
            out_layer.bias[idx] *= -1.0
            dec.lstm.weight_ih_l0[:, dec.in_frame + idx] *= -1.0
            net.rest_pose_rad[idx] *= -1.0
    elif ckpt.kind == "ridge":
        baseline["weights"] = _negate_columns(baseline["weights"], cols)
        baseline["bias"] = _negate_columns(baseline["bias"], cols)
    elif ckpt.kind == "mean":
        baseline["mean_pose_rad"] = _negate_columns(baseline["mean_pose_rad"], cols)
    record = Conversion(tuple(joints), note, hand["digest"], __version__,
                        dt.datetime.now(dt.UTC).isoformat(timespec="seconds"))
    info = dataclasses.replace(ckpt.info, hand=hand,
                               conversions=(*ckpt.info.conversions, record))
    return dataclasses.replace(ckpt, rest_pose_rad=rest, module=module, baseline=baseline,
                               info=info)


def labels_hand(metadata: dict[str, Any], joint_names: tuple[str, ...]) -> dict[str, Any] | None:
    """The hand a session's /robot/joint_targets belong to, from its metadata.

    The fingerprint `dexemg retarget` recorded; for a session retargeted to wave22 before
    fingerprints, wave22 in its legacy convention; for wave22 joint targets with no retarget
    record (a teleop log, a hand-made file), today's wave22; None for any other joints.
    """
    record = metadata.get("retarget") or {}
    if isinstance(record, dict) and is_fingerprint(record.get("hand")):
        return record["hand"]
    side = robot_side(tuple(joint_names))
    if side is None:
        return None
    current = wave22_fingerprint(side)
    if set(joint_names) != set(current["joints"]):
        return None
    if isinstance(record, dict) and record.get("robot") == "wave22":
        return legacy_wave22_fingerprint(current)
    return current


def check_labels_hand(hands: dict[str, dict[str, Any] | None]) -> dict[str, Any] | None:
    """The one hand all sessions (name → hand) are labelled for; one-line errors for legacy
    wave22 labels and for sessions of different hands."""
    known = {name: h for name, h in hands.items() if h is not None}
    for name, h in known.items():
        if h["name"] == LEGACY_WAVE22:
            raise DexemgError(
                f"{name} was retargeted to wave22 before its joint convention changed (the six "
                "abduction joints turned the other way); rerun `dexemg retarget` on its raw "
                "session, or negate those six joints")
    digests = {h["digest"] for h in known.values()}
    if len(digests) > 1:
        names = sorted(known)
        raise DexemgError(
            f"the sessions are labelled for {len(digests)} different hands (e.g. {names[0]} for "
            f"{known[names[0]]['name']!r}); train on one hand's labels at a time")
    return next(iter(known.values())) if known else None

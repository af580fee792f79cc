"""Differentiable forward kinematics of a spec'd robot hand, for the fingertip-distance loss.

A torch port of `dexemg_cli.hands.spec.forward_kinematics` for batches: body poses composed
parent-before-child with Rodrigues rotations per joint; only the frames asked for are returned.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor, nn

from dexemg_cli.errors import DexemgError
from dexemg_cli.hands.skeletons import FINGERS
from dexemg_cli.hands.spec import HandSpec


def _rodrigues(axis: Tensor, angle: Tensor) -> Tensor:
    """Rotation matrices `(N, 3, 3)` about the unit `axis (3,)` by `angle (N,)`."""
    x, y, z = axis
    k = torch.stack([torch.stack([0 * x, -z, y]), torch.stack([z, 0 * x, -x]),
                     torch.stack([-y, x, 0 * x])])
    eye = torch.eye(3, dtype=angle.dtype)
    s, c = torch.sin(angle)[:, None, None], torch.cos(angle)[:, None, None]
    return eye + s * k + (1 - c) * (k @ k)


class TorchHandFK(nn.Module):
    """Positions `(N, F, 3)` (m, hand base frame) of `frames` for joint angles `(N, J)` given in
    `joint_names` order."""

    def __init__(self, spec: HandSpec, joint_names: Sequence[str], frames: Sequence[str]) -> None:
        super().__init__()
        joints = spec.joints()
        missing = [n for n in joint_names if n not in joints]
        if missing:
            raise DexemgError(f"fingertip loss: joints {missing[:3]} are not in hand "
                              f"{spec.name!r}; it needs labels for that robot")
        known = set(spec.frame_names())
        absent = [f for f in frames if f not in known]
        if absent:
            raise DexemgError(f"fingertip loss: hand {spec.name!r} has no frame {absent[0]!r}")
        self.spec, self.frames = spec, tuple(frames)
        self.index = {n: i for i, n in enumerate(joint_names)}

    def forward(self, q: Tensor) -> Tensor:
        n, dt = q.shape[0], q.dtype
        poses: dict[str, tuple[Tensor, Tensor]] = {}
        found: dict[str, Tensor] = {}
        for b in self.spec.bodies:
            if b.parent is None:
                r_par = torch.eye(3, dtype=dt).expand(n, 3, 3)
                p_par = q.new_zeros(n, 3)
            else:
                r_par, p_par = poses[b.parent]
            rot = torch.as_tensor(np.asarray(b.rotation), dtype=dt)
            r = r_par @ rot
            p = p_par + r_par @ torch.as_tensor(b.position_m, dtype=dt)
            for j in b.joints:
                angle = q[:, self.index[j.name]] if j.name in self.index else q.new_zeros(n)
                r = r @ _rodrigues(torch.as_tensor(j.axis, dtype=dt), angle)
            poses[b.name] = (r, p)
            for f in b.frames:
                if f.name in self.frames:
                    found[f.name] = p + r @ torch.as_tensor(f.position_m, dtype=dt)
        return torch.stack([found[f] for f in self.frames], dim=1)


def fingertip_fk(joint_names: Sequence[str]) -> TorchHandFK:
    """FK of the wave22 hand (side from the joint-name prefix) for its five fingertips."""
    from dexemg_cli.hands import wave22

    side = "left" if joint_names and str(joint_names[0]).startswith("left_") else "right"
    return TorchHandFK(wave22.spec(side), joint_names,
                       [f"{side}_{f}_fingertip" for f in FINGERS])


def fingertip_distance(fk: TorchHandFK, pred: Tensor, labels: Tensor, mask: Tensor) -> Tensor:
    """Mean fingertip distance (m) over valid frames; pred/labels `(B, T, J)`, mask `(B, T)`."""
    sel = mask.reshape(-1)
    if not bool(sel.any()):
        return pred.sum() * 0.0
    j = pred.shape[-1]
    a = fk(pred.reshape(-1, j)[sel])
    b = fk(labels.reshape(-1, j)[sel])
    return (a - b).norm(dim=-1).mean()

"""Weight averaging: validate, keep and ship an exponential moving average of the weights.

Why: on a few training people the default recipe's validation curve is flat and noisy, so the
epoch a run keeps is picked among near-equal ones, and two draws of the recipe (another seed)
differ in closed-loop grasping as much as a change of recipe does. An average of the weights
along the optimiser's path (Polyak averaging; as an exponential moving average, the form SWA
and most large trainings use) sits nearer the middle of the region the path wanders in, at no
cost at inference: the checkpoint is one network like any other.

The time constant is in epochs (`[optim] ema_epochs`), so one setting means the same share of
the path on a small dataset and a large one; the per-step decay follows from the epoch's
optimiser steps. Training itself runs on the raw weights; only validation, early stopping and
the checkpoints see the average. `torch.optim.swa_utils` does the averaging.
"""

from __future__ import annotations

import math

import torch
from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn


def ema_decay(tau_epochs: float, steps_per_epoch: int) -> float:
    """Per-step decay whose time constant is `tau_epochs` epochs of `steps_per_epoch` steps."""
    if tau_epochs <= 0 or steps_per_epoch <= 0:
        raise ValueError("the averaging time constant and the steps per epoch must be positive")
    return math.exp(-1.0 / (tau_epochs * steps_per_epoch))


def weight_average(net: torch.nn.Module, tau_epochs: float,
                   steps_per_epoch: int) -> AveragedModel | None:
    """An EMA of `net`'s parameters (buffers copied, not averaged: they are constants such as
    the rest pose), or None when `tau_epochs` is 0 (off)."""
    if tau_epochs <= 0:
        return None
    decay = ema_decay(tau_epochs, steps_per_epoch)
    return AveragedModel(net, multi_avg_fn=get_ema_multi_avg_fn(decay), use_buffers=False)


def averaged_state(average: AveragedModel) -> dict[str, object]:
    """What a training state keeps of the average to resume it exactly."""
    return {"weights": {k: v.detach().cpu() for k, v in average.module.state_dict().items()},
            "n_averaged": int(average.n_averaged.item())}


def restore_average(average: AveragedModel, saved: dict) -> None:
    """Load `averaged_state`'s output back (KeyError / RuntimeError when it does not fit)."""
    average.module.load_state_dict(saved["weights"])
    average.n_averaged.fill_(int(saved["n_averaged"]))

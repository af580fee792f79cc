"""EMG2Pose: the network, its configuration, checkpoints and inference (no training code).

The re-exports resolve on first use, so importing `dexemg_cli.model.config` (plain dataclasses)
does not pull in torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dexemg_cli.lazy import lazy_exports

__all__ = [
    "PRESETS",
    "Checkpoint",
    "CheckpointInfo",
    "ConvSpec",
    "EMG2Pose",
    "ModelConfig",
    "StreamingPredictor",
    "TdsStageSpec",
    "WindowPredictor",
    "load_checkpoint",
    "load_models",
    "predict_session",
    "predict_session_effort",
    "save_checkpoint",
    "save_ensemble",
]

if TYPE_CHECKING:
    from dexemg_cli.model.checkpoint import (
        Checkpoint,
        load_checkpoint,
        load_models,
        save_checkpoint,
        save_ensemble,
    )
    from dexemg_cli.model.config import PRESETS, ConvSpec, ModelConfig, TdsStageSpec
    from dexemg_cli.model.inference import (
        StreamingPredictor,
        WindowPredictor,
        predict_session,
        predict_session_effort,
    )
    from dexemg_cli.model.info import CheckpointInfo
    from dexemg_cli.model.network import EMG2Pose

__getattr__, __dir__ = lazy_exports(__name__, {
    "Checkpoint": "checkpoint",
    "load_checkpoint": "checkpoint",
    "save_checkpoint": "checkpoint",
    "load_models": "checkpoint",
    "save_ensemble": "checkpoint",
    "CheckpointInfo": "info",
    "PRESETS": "config",
    "ConvSpec": "config",
    "ModelConfig": "config",
    "TdsStageSpec": "config",
    "StreamingPredictor": "inference",
    "WindowPredictor": "inference",
    "predict_session": "inference",
    "predict_session_effort": "inference",
    "EMG2Pose": "network",
})

"""The session file contract: one self-describing, indexed MCAP file per recording.

This package knows topics, schemas and units only; no kinematics, no devices. `SessionWriter`
loads on first use, so commands that only read (`info`, `doctor`) skip the MCAP writer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dexemg_cli.lazy import lazy_exports
from dexemg_cli.session.reader import (
    EffortLabels,
    EmgHeaders,
    JointPositions,
    JointTargets,
    KeypointFrames,
    Segment,
    Session,
    TopicStats,
    WristPoses,
)
from dexemg_cli.session.schemas import FORMAT_VERSION

if TYPE_CHECKING:
    from dexemg_cli.session.writer import SessionWriter

__all__ = [
    "FORMAT_VERSION",
    "EffortLabels",
    "EmgHeaders",
    "JointPositions",
    "JointTargets",
    "KeypointFrames",
    "Segment",
    "Session",
    "SessionWriter",
    "TopicStats",
    "WristPoses",
]

__getattr__, __dir__ = lazy_exports(__name__, {"SessionWriter": "writer"})

"""The timed grip-effort cue protocol of `dexemg record --cues effort`.

Rest, light, firm and maximal squeeze holds (5 s each, 5 s rest between, three rounds, a rest
at the end: 95 s), each cue ending by itself. The effort label of a hold is the cued share of
the subject's maximal voluntary grip: rest 0, light 0.3, firm 0.6, maximal 1.0, over the steady
part of the hold (from 1 s after the cue; `session.labels.CUE_SETTLE_S`). docs/recording.md
gives the rationale for labelling the instruction rather than the EMG.
"""

from __future__ import annotations

import numpy as np

from dexemg_cli.devices.recorder import Cue

EFFORT_LEVELS: tuple[tuple[str, float], ...] = (("light", 0.3), ("firm", 0.6), ("maximal", 1.0))
_PROMPTS = {
    "light": "Squeeze LIGHTLY (about a third of your strongest grip) and hold",
    "firm": "Squeeze FIRMLY (about two thirds of your strongest grip) and hold",
    "maximal": "Squeeze as HARD as you can and hold",
}
REST_PROMPT = "Relax the hand completely"


def effort_cue_name(level: float) -> str:
    """rest, light, firm or maximal: the cue nearest to a cued share of the maximum."""
    if level <= 0.0:
        return "rest"
    return min(EFFORT_LEVELS, key=lambda item: abs(item[1] - level))[0]


def effort_protocol(rounds: int = 3, hold_s: float = 5.0, rest_s: float = 5.0) -> list[Cue]:
    """The cue list: per round a rest and a hold at each level, then a closing rest."""
    cues: list[Cue] = []
    for r in range(rounds):
        for name, level in EFFORT_LEVELS:
            cues.append(Cue(REST_PROMPT, "rest", trial=r, duration_s=rest_s, effort=0.0))
            cues.append(Cue(f"{_PROMPTS[name]} ({hold_s:g} s)", "grasp", trial=r,
                            phase="grasp", duration_s=hold_s, effort=level))
    cues.append(Cue(REST_PROMPT, "rest", trial=rounds, duration_s=rest_s, effort=0.0))
    return cues


def label_grid_ns(start_ns: int, end_ns: int, rate_hz: float) -> np.ndarray:
    """Label ticks at `rate_hz` from `start_ns` up to `end_ns` (a cue's span)."""
    step = 1e9 / rate_hz
    n = max(int((end_ns - start_ns) / step), 0)
    return start_ns + np.round(np.arange(n) * step).astype(np.int64)


def protocol_duration_s(cues: list[Cue]) -> float:
    return float(sum(c.duration_s for c in cues))

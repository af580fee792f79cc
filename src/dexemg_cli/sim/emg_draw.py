"""Whose EMG a loop trial decodes: the user, the armband donning and each trial's own draw.

Below every loop module and the error replay (`sim.emg`), so that both draw a trial's EMG from
the same seed (`trial_seed`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EmgUser:
    """Whose arm the EMG comes from: default the benchmark preset's held-out user 3, session 0
    (a person and a donning the model was never trained on).

    Each trial draws its own donning (longitudinal shift, electrode gains) and noise (floor,
    mains, motion artefacts, pops, drift) from a seed of the session's seed and the trial's
    identity (`trial_seed`), so trials of one cell are independent draws while the same trial
    gets the same EMG every time, whichever control drives it. The person (anatomy,
    physiology) and the session's armband rotation stay those of `user` / `session`."""

    user: int = 3
    session: int = 0
    seed: int | None = None

    @classmethod
    def parse(cls, text: str) -> EmgUser:
        """`USER` or `USER:SESSION` (session 0 when left out), as `--emg-user` takes it;
        DexemgError in one line for anything else."""
        from dexemg_cli.errors import DexemgError

        parts = text.split(":")
        try:
            if len(parts) > 2:
                raise ValueError
            user, session = int(parts[0]), int(parts[1]) if len(parts) == 2 else 0
        except ValueError:
            raise DexemgError(f"--emg-user {text!r}: expected USER or USER:SESSION, e.g. 7:0") \
                from None
        if not (0 <= user <= 10_000 and 0 <= session <= 10_000):
            raise DexemgError(f"--emg-user {text!r}: user and session are 0 to 10000")
        return cls(user=user, session=session)

    def base_seed(self) -> int:
        return 1000 * self.user + self.session if self.seed is None else self.seed

    def synth_config(self, duration_s: float, trial: tuple[int, ...] | None = None):
        """The synthetic config of one trial (`trial`: its identity, see `trial_seed`); None:
        the session's own draw, the same for every trial."""
        from dexemg_cli.synth import BENCHMARK_PRESET, SynthConfig

        rotation = next((s.armband_rotation_deg for s in BENCHMARK_PRESET.sessions
                         if s.user == self.user and s.session == self.session), None)
        seed = self.seed if trial is None else trial_seed(self.base_seed(), trial)
        return SynthConfig(user=self.user, session=self.session, duration_s=duration_s,
                           armband_rotation_deg=rotation, seed=seed)


def trial_seed(base_seed: int, trial: tuple[int, ...]) -> int:
    """A 32-bit seed of the session's seed and a trial's identity (integers, e.g. condition,
    category and trial index): deterministic, and unrelated between neighbouring trials."""
    state = np.random.SeedSequence([int(base_seed), 0x7E1A1, *map(int, trial)])
    return int(state.generate_state(1, np.uint32)[0])


@dataclass(frozen=True)
class EmgDraw:
    """Whose EMG a loop trial decoded: the user, session, the trial's own seed and the
    session's armband rotation (deg)."""

    user: int
    session: int
    seed: int
    armband_rotation_deg: float | None

"""The traits physiology v2 adds: motor-unit pools, muscles sliding under the skin, drifts.

Drawn from their own random streams, so a v2 session has the same person, donning and motion
program as the v1 session of the same seed, and v1 draws nothing new.

- Pool size class by physiological cross-section: the long finger flexors and the wrist
  muscles are "large" (recruitment to ~80 % of drive), the finger extensors, the thumb
  muscles and palmaris longus "small" (~50 %).
- Forearm rotation: the radius turns about the ulna, carrying the radial muscle group with it,
  while skin and band follow only in part; muscles therefore turn under the electrodes by a
  fraction of the rotation — most on the radial side, least on the ulnar side (ultrasound of
  the rotating forearm shows muscle displacement of several millimetres).
- Finger flexion slides the flexor bellies proximally and the extensor bellies distally by up
  to ~10 mm over the full range; the band sees each belly through a longitudinal gain law.
- Within a session: the contact impedance falls as sweat builds up (gain +5–15 %, noise floor
  down, time constant 5–15 min), and the band slips by up to ±4° and ±3 mm (time constant
  5–20 min).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexemg_cli.synth.muscles import MUSCLES

LARGE_MUSCLES = ("FDS_index", "FDS_middle", "FDS_ring", "FDS_little", "FDP_index",
                 "FDP_middle", "FDP_ringpinky", "FCR", "FCU", "ECRL", "ECRB", "ECU")
# share of the forearm's rotation by which each muscle turns under the skin
_RADIAL = ("FPL", "EPL", "EPB", "APL", "ECRL", "ECRB", "FCR", "FDS_index")
_ULNAR = ("FCU", "ECU", "FDP_ringpinky", "FDS_little")


@dataclass(frozen=True)
class MotorTraits:
    """Per-user v2 traits (arrays per muscle, MUSCLES order)."""

    large: np.ndarray  # bool: recruitment ends at 80 % (else 50 %) of drive
    isi_cv: float  # inter-spike-interval coefficient of variation
    rotation_coupling: np.ndarray  # muscle turn under the skin per rad of forearm rotation
    slide_mm_per_rad: np.ndarray  # belly slide per rad of mean joint flexion (+ proximal)
    pool_seed: int

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class SessionDrift:
    """Per-session v2 traits: sweat and band slip within the session."""

    sweat_gain: float  # relative gain rise at full sweat
    sweat_tau_s: float
    slip_deg: float  # band rotation reached by slip
    slip_mm: float  # longitudinal slip (+ distal)
    slip_tau_s: float
    motion_lowfreq_uV_per_mps2: np.ndarray  # (channels,) skin-stretch baseline coupling

    def to_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                for k, v in self.__dict__.items()}


def sample_motor_traits(rng: np.random.Generator) -> MotorTraits:
    names = [m.name for m in MUSCLES]
    coupling = np.array([0.15 if n in _RADIAL else 0.05 if n in _ULNAR else 0.10 for n in names])
    slide = np.array([10.0 / 1.5 if m.group.endswith("flexor") and m.digit >= 0
                      else -10.0 / 1.5 if m.group.endswith("extensor") and m.digit >= 0
                      else 0.0 for m in MUSCLES])
    return MotorTraits(
        large=np.array([n in LARGE_MUSCLES for n in names]),
        isi_cv=float(rng.uniform(0.1, 0.2)),
        rotation_coupling=coupling * rng.uniform(0.7, 1.3, len(names)),
        slide_mm_per_rad=slide * rng.uniform(0.7, 1.3, len(names)),
        pool_seed=int(rng.integers(0, 2**31 - 1)),
    )


def sample_session_drift(rng: np.random.Generator, channels: int) -> SessionDrift:
    return SessionDrift(
        sweat_gain=float(rng.uniform(0.05, 0.15)),
        sweat_tau_s=float(rng.uniform(300.0, 900.0)),
        slip_deg=float(rng.uniform(-4.0, 4.0)),
        slip_mm=float(rng.uniform(-3.0, 3.0)),
        slip_tau_s=float(rng.uniform(300.0, 1200.0)),
        motion_lowfreq_uV_per_mps2=rng.normal(0.0, 1.0, channels) * rng.uniform(10.0, 30.0),
    )

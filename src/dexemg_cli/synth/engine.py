"""The synthetic operator end to end: motion → torques → muscles → EMG, glove and tracker.

`SynthEngine` produces consecutive blocks of a session. Timing: the motion program is the
operator's intent; the EMG at time t reflects the muscle excitation that moves the hand at
t + EMD (electromechanical delay), so the recorded kinematics are the program delayed by the
EMD — EMG leads movement and force, as in real recordings. Every random stream has its own
generator, so the output is identical for any way of cutting the session into blocks.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dexemg_cli import __version__
from dexemg_cli.hands.human import HUMAN_JOINT_NAMES, HUMAN_REST_POSE_RAD, HumanHand
from dexemg_cli.hands.skeletons import SKELETONS
from dexemg_cli.synth import muscles as mus
from dexemg_cli.synth.config import SynthConfig
from dexemg_cli.synth.effort import grip_effort, max_grip_force_n
from dexemg_cli.synth.motion import MotionProgram, MotionSegment, sample_style, wrist_quaternions
from dexemg_cli.synth.physiology import sample_session, sample_user
from dexemg_cli.synth.physiology_v2 import sample_motor_traits, sample_session_drift
from dexemg_cli.synth.surface_emg import ADC_BITS, ADC_FULL_SCALE_UV, HIGHPASS_HZ, EmgSynthesizer
from dexemg_cli.synth.surface_emg_v2 import EmgSynthesizerV2

GENERATOR_VERSION = 2
_K = SKELETONS["manus-25"]
_FINGER_NODES = [np.arange(5 + 5 * f, 10 + 5 * f) for f in range(4)]


@dataclass(frozen=True)
class SynthBlock:
    """One span of a session. Times are int64 ns on the host clock.

    emg_uV (n, C) float32; keypoints_m (k, 25, 3) float32 wrist frame (NaN where invalid);
    keypoints_valid (k, 25); joint_angles_rad (k, 20) as the glove reports them;
    wrist_position_m (w, 3), wrist_orientation_xyzw (w, 4) world frame. Ground truth on the
    EMG grid, for tests and analysis: torque_nm (n, 20) and force_n (n, 5) of the recorded
    motion; activation and excitation (n, M) of the muscles that this EMG sample reflects.
    Grip-effort label at every glove tick (dropped glove frames included: the label is not a
    glove measurement): effort_t_ns (k',), effort (k',) in [0, 1] of the user's maximal grip
    and grip_force_n (k',) the summed fingertip force, at the recorded (delayed) motion time.
    """

    emg_t_ns: np.ndarray
    emg_uV: np.ndarray
    keypoints_t_ns: np.ndarray
    keypoints_m: np.ndarray
    keypoints_valid: np.ndarray
    joint_angles_rad: np.ndarray
    wrist_t_ns: np.ndarray
    wrist_position_m: np.ndarray
    wrist_orientation_xyzw: np.ndarray
    torque_nm: np.ndarray
    force_n: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    effort_t_ns: np.ndarray
    effort: np.ndarray
    grip_force_n: np.ndarray


class Motion(Protocol):
    """What the engine follows (MotionProgram, or the simulator's reacting operator): the
    motion at EMG-grid times, keyed like MotionProgram.evaluate, and its annotations."""

    @property
    def segments(self) -> Sequence[MotionSegment]: ...

    def evaluate(self, t_s: np.ndarray) -> dict[str, np.ndarray]: ...


def _rng(*key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in key]))


class SynthEngine:
    """Stateful generator of one synthetic session (finite or endless)."""

    def __init__(self, config: SynthConfig, start_ns: int | None = None,
                 motion: Motion | None = None) -> None:
        """`motion`: an intent to follow instead of the protocol's program (anything with
        `evaluate(t_s)` and `segments`, like MotionProgram), e.g. the simulator's operator who
        reacts to the scene; the person (hand, physiology, donning, noise) is unchanged."""
        self.config = config
        self.start_ns = config.effective_start_ns if start_ns is None else int(start_ns)
        seed = config.effective_seed
        pop = config.population_seed
        user_rng = _rng(pop, 0x5EED, config.user)
        self.hand = HumanHand.for_user(config.user, config.hand_side, pop)
        self.physiology = sample_user(user_rng, config.electromechanical_delay_s)
        self.max_grip_n = max_grip_force_n(self.physiology)
        self.style = sample_style(user_rng, HUMAN_REST_POSE_RAD)
        self.setup = sample_session(_rng(seed, 1), config.emg_channel_count,
                                    config.armband_rotation_deg, config.keypoint_noise_m)
        self.v2 = config.physiology == "v2"
        # v2 draws its extra traits from streams of their own: the person, donning and motion
        # program are those of the v1 session with the same seed
        objects = _rng(seed, 7) if self.v2 else None
        program = MotionProgram(config.protocol, self.hand, self.style, _rng(seed, 2), objects)
        self.motion: Motion = program if motion is None else motion
        if self.v2:
            self.motor = sample_motor_traits(_rng(pop, 0x5EED, config.user, 2))
            self.drift = sample_session_drift(_rng(seed, 8), config.emg_channel_count)
            self.emg: EmgSynthesizer = EmgSynthesizerV2(
                self.physiology, self.setup, self.motor, self.drift, config.emg_channel_count,
                config.emg_rate_hz, config.mains_hz, _rng(seed, 3), seed)
        else:
            self.emg = EmgSynthesizer(self.physiology, self.setup, config.emg_channel_count,
                                      config.emg_rate_hz, config.mains_hz, _rng(seed, 3))
        self._kp_rng, self._angle_rng, self._drop_rng = _rng(seed, 4).spawn(3)
        self._wrist_pos_rng, self._wrist_rot_rng = _rng(seed, 5).spawn(2)
        rate = config.emg_rate_hz
        self.delay_samples = round(self.physiology.electromechanical_delay_s * rate)
        self.delay_s = self.delay_samples / rate
        self._i = 0  # next EMG sample
        self._k = 0  # next glove frame
        self._w = 0  # next wrist frame
        self._drop_left = 0
        self._segments_out = 0
        noise = self.setup.keypoint_noise_m / np.sqrt(3.0)  # per axis
        self._kp_offset = _rng(seed, 6).normal(0.0, 0.6 * noise, (25, 3))
        self._kp_offset[0] = 0.0  # the glove reports relative to its wrist node
        self._kp_white = 0.8 * noise

    # ---- time bases ---------------------------------------------------------------------
    def _times_ns(self, idx: np.ndarray, rate_hz: float) -> np.ndarray:
        return self.start_ns + np.round(idx * (1e9 / rate_hz)).astype(np.int64)

    @property
    def samples_done(self) -> int:
        return self._i

    # ---- one block --------------------------------------------------------------------
    def next_block(self, n: int) -> SynthBlock:
        """The next `n` EMG samples and every glove / wrist frame that falls in their span."""
        cfg = self.config
        rate = cfg.emg_rate_hz
        i0, i1 = self._i, self._i + n
        d = self.delay_samples
        grid = np.arange(i0 - d - 2, i1 + 2)
        m = self.motion.evaluate(grid / rate)
        q, force = m["q"], m["force_n"]
        qd = np.gradient(q, 1.0 / rate, axis=0)
        qdd = np.gradient(qd, 1.0 / rate, axis=0)
        torque = mus.joint_torques(q, qd, qdd, self.style.rest_pose_rad, force,
                                   self.physiology.stiffness_scale)
        rot_speed = np.linalg.norm(np.gradient(m["wrist_rotvec"], 1.0 / rate, axis=0), axis=1)
        phys = self.physiology
        if self.v2:
            act = mus.activations_v2(torque, force.sum(axis=1), rot_speed,
                                     m.get("grasp_weights"), phys.cocontraction, phys.tone,
                                     phys.strength)
        else:
            act = mus.activations(torque, force.sum(axis=1), rot_speed, phys.cocontraction,
                                  phys.tone, phys.strength)
        drive = slice(d + 2, d + 2 + n)  # motion time t + EMD for EMG sample t
        here = slice(2, 2 + n)  # motion time t: what the hand does at EMG sample t
        a = act[drive]
        u = mus.excitation(a, act[d + 1], 1.0 / rate, self.physiology.tau_act_s,
                           self.physiology.tau_deact_s)
        acc = np.gradient(np.gradient(m["wrist_pos_m"], 1.0 / rate, axis=0), 1.0 / rate, axis=0)
        if isinstance(self.emg, EmgSynthesizerV2):  # self.v2
            # the muscles sit where the hand is at the EMG sample's time (recorded motion),
            # updated on the synthesiser's 20 ms grid
            g = self.motion.evaluate((self.emg.gain_grid(i0, n) - d) / rate)
            emg = self.emg.block_v2(i0, u, acc[here], g["wrist_rotvec"][:, 0],
                                    mus.mean_flexion_rad(g["q"]))
        else:
            emg = self.emg.block(i0, u, acc[here])

        # glove frames and tracker poses in [i0, i1)
        k0, k1 = self._k, math.ceil(i1 * cfg.glove_rate_hz / rate - 1e-9)
        w0, w1 = self._w, math.ceil(i1 * cfg.wrist_rate_hz / rate - 1e-9)
        k_idx, w_idx = np.arange(k0, k1), np.arange(w0, w1)
        kin = self.motion.evaluate(np.concatenate([k_idx / cfg.glove_rate_hz,
                                                   w_idx / cfg.wrist_rate_hz]) - self.delay_s)
        nk = len(k_idx)
        keypoints, valid, angles, keep = self._glove(kin["q"][:nk])
        grip_n = kin["force_n"][:nk]
        nw = len(w_idx)
        wrist_pos = kin["wrist_pos_m"][nk:] + self._wrist_pos_rng.normal(0.0, 3e-4, (nw, 3))
        wrist_rot = kin["wrist_rotvec"][nk:] + self._wrist_rot_rng.normal(0.0, 0.0035, (nw, 3))
        if cfg.hand_side == "left":
            # the mirror image of the right-hand workspace in the world's y = 0 plane; a
            # rotation conjugated by that reflection has rotation vector (−x, y, −z). The
            # palm-down base orientation is invariant (the left wrist frame mirrors x).
            wrist_pos[:, 1] *= -1.0
            wrist_rot *= np.array([-1.0, 1.0, -1.0])
        self._i, self._k, self._w = i1, k1, w1
        return SynthBlock(
            emg_t_ns=self._times_ns(np.arange(i0, i1), rate),
            emg_uV=emg,
            keypoints_t_ns=self._times_ns(k_idx[keep], cfg.glove_rate_hz),
            keypoints_m=keypoints[keep],
            keypoints_valid=valid[keep],
            joint_angles_rad=angles[keep],
            wrist_t_ns=self._times_ns(w_idx, cfg.wrist_rate_hz),
            wrist_position_m=wrist_pos,
            wrist_orientation_xyzw=wrist_quaternions(wrist_rot),
            torque_nm=torque[here],
            force_n=force[here],
            activation=a,
            excitation=u,
            effort_t_ns=self._times_ns(k_idx, cfg.glove_rate_hz),
            effort=grip_effort(grip_n, self.max_grip_n),
            grip_force_n=grip_n.sum(axis=1),
        )

    def _glove(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """Keypoints with sensor noise, lost frames (bursts) and rare finger tracking loss."""
        n = len(q)
        p = self.hand.forward_kinematics(q)
        noise = self._kp_offset + self._kp_rng.normal(0.0, self._kp_white, p.shape)
        if self.config.hand_side == "left":
            noise[..., 0] *= -1.0  # a left session is the exact mirror image of the right
        p = p + noise
        p[:, 0] = 0.0
        angles = q + self._angle_rng.normal(0.0, 0.01, q.shape)
        draws = self._drop_rng.uniform(size=(n, 3))
        keep = np.ones(n, bool)
        mean_burst = 3.0
        carry = min(self._drop_left, n)
        keep[:carry] = False
        self._drop_left -= carry
        j = carry
        starts = np.flatnonzero(draws[:, 0] < self.config.glove_drop_prob / mean_burst)
        for s in starts[starts >= carry]:  # bursts are rare: loop over bursts, not frames
            if s < j:
                continue  # inside the previous burst
            extra = int(np.floor(np.log(draws[s, 1]) / np.log(1 - 1 / mean_burst)))
            end = s + 1 + extra
            keep[s:min(end, n)] = False
            self._drop_left = max(end - n, 0)
            j = end
        valid = np.ones((n, 25), bool)
        lost = np.nonzero(draws[:, 2] < 0.001)[0]
        for f in lost:
            nodes = _FINGER_NODES[int(draws[f, 2] * 4e3) % 4]
            valid[f, nodes] = False
            p[f, nodes] = np.nan
        return p.astype(np.float32), valid, angles, keep

    # ---- annotations --------------------------------------------------------------------
    def segments(self, until_ns: int, session_end_ns: int | None = None
                 ) -> list[tuple[int, int, MotionSegment]]:
        """Annotations (start_ns, end_ns, segment) starting before `until_ns`, each once.

        Shifted by the EMD into recorded time and clipped to the session end when given.
        """
        out = []
        segs = self.motion.segments
        while self._segments_out < len(segs):
            s = segs[self._segments_out]
            start = self.start_ns + round((s.start_s + self.delay_s) * 1e9)
            if start >= until_ns or (session_end_ns is not None and start >= session_end_ns):
                break
            end = self.start_ns + round((s.end_s + self.delay_s) * 1e9)
            if s.start_s == 0.0:
                start = self.start_ns  # the first rest starts with the recording
            if session_end_ns is not None:
                end = min(end, session_end_ns)
            out.append((start, end, s))
            self._segments_out += 1
        return out

    # ---- description --------------------------------------------------------------------
    def metadata(self) -> dict:
        """The session metadata record: contract keys plus every generator parameter."""
        cfg = self.config
        return {
            "session_id": f"synthetic-u{cfg.user:03d}-s{cfg.session:03d}-seed{cfg.effective_seed}",
            "subject_id": f"synthetic-{cfg.user:03d}",
            "hand_side": cfg.hand_side,
            "source": "synthetic",
            "emg_sample_rate_hz": cfg.emg_rate_hz,
            "emg_channel_count": cfg.emg_channel_count,
            "emg_units": "uV",
            "armband_rotation_deg": self.setup.armband_rotation_deg,
            "glove_rate_hz": cfg.glove_rate_hz,
            "wrist_rate_hz": cfg.wrist_rate_hz,
            "skeleton": "manus-25",
            "human_joint_names": list(HUMAN_JOINT_NAMES),
            "start_ns": self.start_ns,
            "devices": {
                "emg": {"model": "synthetic 8-channel armband (gForce-like)",
                        "resolution_bits": ADC_BITS, "full_scale_uV": ADC_FULL_SCALE_UV,
                        "highpass_hz": HIGHPASS_HZ, "serial": f"SYN-EMG-{cfg.user:03d}"},
                "glove": {"model": "synthetic glove (manus-25 skeleton)",
                          "serial": f"SYN-GLOVE-{cfg.user:03d}"},
                "wrist": {"model": "synthetic tracker", "serial": f"SYN-TRK-{cfg.user:03d}"},
            },
            "synthetic": {
                "generator_version": GENERATOR_VERSION,
                "seed": cfg.effective_seed,
                "config": cfg.to_dict(),
                "electromechanical_delay_s": self.delay_s,
                "max_grip_force_n": self.max_grip_n,
                "muscles": list(mus.MUSCLE_NAMES),
                "hand": self.hand.to_dict(),
                "style": self.style.to_dict(),
                "physiology": self.physiology.to_dict(),
                "session_setup": self.setup.to_dict(),
                "crosstalk_gains": self.emg.gains.tolist(),
                **({"motor_units": self.motor.to_dict(), "session_drift": self.drift.to_dict()}
                   if self.v2 else {}),
            },
            "software_version": __version__,
        }

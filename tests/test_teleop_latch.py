"""The grasp latch: engage after a sustained decoded closure, hold, release on a sustained
decoded opening, never from a brief spike; in the loop it stays inside the safety bounds."""

from __future__ import annotations

import numpy as np
import pytest

from dexemg_cli.clock import SimulatedClock
from dexemg_cli.errors import DexemgError
from dexemg_cli.hands import wave22
from dexemg_cli.teleop.config import LatchConfig, load_config
from dexemg_cli.teleop.flexion import flexion_groups
from dexemg_cli.teleop.latch import GraspLatch
from dexemg_cli.teleop.runner import TeleopOptions, build_loop, options_from_cli
from tests.teleop_support import write_checkpoint, write_session

NAMES = wave22.joint_names("right")
LOWER, UPPER = wave22.joint_limits("right")
CFG = LatchConfig(enabled=True, engage_flexion_rad=0.8, engage_s=0.3, release_margin_rad=0.3,
                  release_s=0.3, engage_overrides_rad={})
DT_S = 0.02


def _posture(flexion_rad: float, finger: str = "index") -> np.ndarray:
    """All joints 0 but `finger`'s flexion joints at `flexion_rad`."""
    q = np.zeros(len(NAMES))
    q[flexion_groups(NAMES)[finger]] = flexion_rad
    return q


def _run(latch: GraspLatch, values: list[float], t0_s: float = 0.0) -> list[np.ndarray]:
    return [latch.apply(_posture(v), t0_s + k * DT_S).copy() for k, v in enumerate(values)]


def test_flexion_groups_are_the_flexion_joints_of_each_finger():
    groups = {f: [NAMES[i] for i in idx] for f, idx in flexion_groups(NAMES).items()}
    assert set(groups) == {"thumb", "index", "middle", "ring", "pinky"}
    assert all(n.endswith(("_CMC_FE", "_MCP_FE", "_PIP", "_DIP", "_IP"))
               for names in groups.values() for n in names)
    assert not any(n.endswith("_AA") for names in groups.values() for n in names)
    assert len(groups["index"]) == 3 and len(groups["thumb"]) == 3


def test_engages_after_a_sustained_closure_holds_and_releases_on_a_sustained_opening():
    latch = GraspLatch(CFG, NAMES)
    idx = flexion_groups(NAMES)["index"]
    out = _run(latch, [1.0] * 14)  # 0.28 s closed: not yet
    assert not latch.latched.any() and np.allclose(out[-1][idx], 1.0)
    out = _run(latch, [1.0] * 3, t0_s=14 * DT_S)  # past 0.3 s: engaged at 1.0
    assert latch.engagements == 1 and latch.latched[latch.fingers.index("index")]
    # the decoder wanders and dips: the finger stays at its latched value
    t = 17 * DT_S
    out = _run(latch, [0.9, 0.75, 0.95, 0.8, 0.6, 0.9] * 4, t0_s=t)
    assert all(np.allclose(o[idx], 1.0) for o in out)
    # closing further is followed (a ratchet), opening again is not
    t += 24 * DT_S
    out = _run(latch, [1.2, 1.0, 0.95], t0_s=t)
    assert all(np.allclose(o[idx], 1.2) for o in out)
    # a brief opening (0.1 s below 1.2 - 0.3) does not release
    t += 3 * DT_S
    out = _run(latch, [0.5] * 5 + [0.95] * 5, t0_s=t)
    assert latch.releases == 0 and all(np.allclose(o[idx], 1.2) for o in out)
    # a sustained opening does: the decoded value comes through again
    t += 10 * DT_S
    out = _run(latch, [0.3] * 20, t0_s=t)
    assert latch.releases == 1 and not latch.latched.any()
    assert np.allclose(out[-1][idx], 0.3)
    first_free = next(k for k, o in enumerate(out) if np.allclose(o[idx], 0.3))
    assert 0.3 - 1e-9 <= first_free * DT_S <= 0.3 + DT_S + 1e-9


def test_a_brief_spike_never_engages():
    latch = GraspLatch(CFG, NAMES)
    # closure spikes of up to 0.28 s separated by one open tick, for 4 s
    values = ([1.5] * 14 + [0.2]) * 18
    out = _run(latch, values)
    assert latch.engagements == 0 and latch.latched_ticks == 0
    idx = flexion_groups(NAMES)["index"]
    assert all(np.allclose(o[idx], v) for o, v in zip(out, values, strict=True))


def test_other_joints_and_open_fingers_follow_the_decoder():
    latch = GraspLatch(CFG, NAMES)
    for k in range(20):
        q = _posture(1.0)
        q[NAMES.index("right_index_MCP_AA")] = 0.01 * k  # abduction: never latched
        out = latch.apply(q, k * DT_S)
    assert out[NAMES.index("right_index_MCP_AA")] == pytest.approx(0.19)
    middle = flexion_groups(NAMES)["middle"]
    assert np.allclose(out[middle], 0.0)  # an open finger is not latched


def test_a_finger_engages_at_its_own_threshold():
    cfg = LatchConfig(enabled=True, engage_flexion_rad=0.8, engage_overrides_rad={"index": 0.2})
    latch = GraspLatch(cfg, NAMES)
    _run(latch, [0.3] * 20)
    assert latch.latched[latch.fingers.index("index")] and latch.engagements == 1


def test_a_hand_without_flexion_joint_names_is_a_clear_error():
    with pytest.raises(DexemgError, match="no finger flexion joints"):
        GraspLatch(CFG, ("joint_a", "joint_b"))
    with pytest.raises(DexemgError, match="not a finger"):
        GraspLatch(LatchConfig(engage_overrides_rad={"toe": 0.1}), NAMES)


def test_latch_config_is_off_by_default_and_cli_flag_turns_it_on(tmp_path):
    assert load_config().latch.enabled is False
    toml = tmp_path / "t.toml"
    toml.write_text("[latch]\nenabled = true\nengage_s = 0.5\n")
    assert load_config(toml).latch.engage_s == 0.5
    with pytest.raises(DexemgError):
        toml.write_text("[latch]\nengage_s = -1\n")
        load_config(toml)
    opts = options_from_cli(tmp_path / "m.pt", "replay:x.mcap", latch=True)
    assert opts.config.latch.enabled is True


def test_teleop_with_the_latch_stays_inside_the_safety_bounds(tmp_path):
    """Latch engaged on a real model's stream (threshold low enough to engage): every command
    still within the joint limits and the velocity and acceleration bounds."""
    session = write_session(tmp_path / "s.mcap", duration_s=4.0)
    ckpt = write_checkpoint(tmp_path / "m.pt")
    cfg = load_config(safety__collision_check=False, safety__max_velocity_rad_s=3.0,
                      safety__max_acceleration_rad_s2=100.0, latch__enabled=True,
                      latch__engage_flexion_rad=0.0, latch__engage_s=0.1)
    sent: list[np.ndarray] = []

    class Out:
        def send(self, t_ns, joint_names, positions_rad, T_world_hand):
            sent.append(np.array(positions_rad))

        def close(self):
            pass

    loop = build_loop(TeleopOptions(model=ckpt, emg=f"replay:{session}", config=cfg),
                      clock=SimulatedClock(), output=Out())
    loop.run()
    assert loop.latch is not None and loop.latch.engagements > 0
    assert loop.latch.latched_ticks > 50
    q = np.array(sent)
    assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
    v = np.diff(q, axis=0) / 0.02
    assert np.abs(v).max() <= 3.0 + 1e-9
    assert np.abs(np.diff(v, axis=0)).max() <= 100.0 * 0.02 + 1e-9

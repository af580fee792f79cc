"""Finger intent: the human hand posture whose retargeting gives a planned robot grasp.

The simulated operator plans robot postures (open hand, closed grasp); EMG comes from a
*human* hand. The mapping inverts the retargeter's own objective: find the 20 human joint
angles whose manus-25 keypoints, through the retargeter's scale and wrist-to-base transform,
land on the robot frames the retargeter matches (fingertips, distal joints, palm) at the
planned robot posture. Bounded least squares within the human joint limits, weighted like the
retargeter's pairs. Running the real retargeter on the resulting keypoints then gives back
(approximately) the planned robot posture; `retarget_posture` does exactly that, so the
tolerance is measured, not assumed.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from dexemg_cli.hands.human import (
    HUMAN_JOINT_LOWER_RAD,
    HUMAN_JOINT_UPPER_RAD,
    HUMAN_REST_POSE_RAD,
    HumanHand,
)

RETARGET_CONFIG = "wave22-manus-25"
# The simulated operator: the benchmark's held-out user (`sim.emg_draw.EmgUser`), whose human
# hand the oracle's plans on other hands, the glove row and the EMG rows share.
OPERATOR_USER = 3


def operator_hand(side: str = "right", user: int = OPERATOR_USER,
                  population_seed: int = 0) -> HumanHand:
    """The simulated operator's human hand (the synthetic user's own hand)."""
    return HumanHand.for_user(user, side, population_seed)


def make_retargeter(side: str, hand: HumanHand, config: str = RETARGET_CONFIG):
    """A new retargeter of `config` (a shipped name or a TOML path) with its scale calibrated
    on `hand`, as `dexemg retarget` calibrates on a session's glove."""
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.solver import Retargeter

    retargeter = Retargeter(load_config(config), side=side)
    retargeter.calibrate_scale(hand.forward_kinematics(np.zeros((1, 20))))
    return retargeter


@functools.lru_cache(maxsize=8)
def _retargeter(side: str, hand_key: tuple, config: str = RETARGET_CONFIG):
    """A retargeter for this hand side with its scale calibrated on this person's hand."""
    from dexemg_cli.retarget.config import load_config
    from dexemg_cli.retarget.solver import Retargeter

    hand = HumanHand.from_dict(dict(hand_key))
    retargeter = Retargeter(load_config(config), side=side)
    rest = hand.forward_kinematics(np.zeros((1, 20)))
    retargeter.calibrate_scale(rest)
    return retargeter


def _key(hand: HumanHand) -> tuple:
    return tuple(sorted((k, _freeze(v)) for k, v in hand.to_dict().items()))


def _freeze(value):
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def retargeter_for(hand: HumanHand, config: str = RETARGET_CONFIG):
    """The (cached) retargeter of `config` calibrated on `hand` (default: the one the intent
    mapping inverts)."""
    return _retargeter(hand.side, _key(hand), config)


def human_posture(
    robot_q_rad: np.ndarray,
    joint_names: Sequence[str],
    hand: HumanHand,
    seed_rad: np.ndarray | None = None,
) -> np.ndarray:
    """Human joint angles (20,) whose keypoints retarget onto robot posture `robot_q_rad`.

    robot_q_rad (J,) in `joint_names` order (the scene's, side-prefixed). Cached per posture.
    """
    q = tuple(round(float(v), 6) for v in robot_q_rad)
    seed = None if seed_rad is None else tuple(round(float(v), 6) for v in seed_rad)
    return np.array(_human_posture(q, tuple(joint_names), _key(hand), hand.side, seed))


@functools.lru_cache(maxsize=256)
def _human_posture(robot_q: tuple, joint_names: tuple, hand_key: tuple, side: str,
                   seed: tuple | None) -> tuple:
    from scipy.optimize import least_squares

    hand = HumanHand.from_dict(dict(hand_key))
    retargeter = _retargeter(side, hand_key)
    robot = retargeter.robot
    q_robot = _robot_order(np.asarray(robot_q), joint_names, robot.joint_names)
    goal = robot.frame_positions(q_robot, retargeter.frames)  # (K, 3) robot base frame
    weights = np.sqrt(np.array([p.weight for p in retargeter.config.pairs]))[:, None]
    x0 = HUMAN_REST_POSE_RAD.copy() if seed is None else np.asarray(seed)
    lo, hi = HUMAN_JOINT_LOWER_RAD, HUMAN_JOINT_UPPER_RAD
    x0 = np.clip(x0, lo + 1e-6, hi - 1e-6)

    def residual(x: np.ndarray) -> np.ndarray:
        targets = retargeter.targets_from_keypoints(hand.forward_kinematics(x))
        # metres → cm-scale residual; a weak pull to the start keeps redundant angles natural
        return np.concatenate([((targets - goal) * weights).ravel() / 0.005,
                               0.05 * (x - x0)])

    solution = least_squares(residual, x0, bounds=(lo, hi), xtol=1e-7, max_nfev=400)
    return tuple(float(v) for v in solution.x)


def _robot_order(q: np.ndarray, names: Sequence[str], robot_names: Sequence[str]) -> np.ndarray:
    index = {n: i for i, n in enumerate(names)}
    return np.array([q[index[n]] for n in robot_names])


def retarget_posture(human_q_rad: np.ndarray, joint_names: Sequence[str], hand: HumanHand,
                     frames: int = 30, config: str = RETARGET_CONFIG,
                     settle_rad: float = 1e-5, max_frames: int = 600) -> np.ndarray:
    """The real retargeter's output (J,) in `joint_names` order for a held human posture.

    The retargeter is warm-started frame to frame (a few QP iterations each, as in a
    session) and its temporal smoothing term spreads a jump over several frames, so the
    posture is held for at least `frames` glove frames and until no joint moves more than
    `settle_rad` in a frame (at most `max_frames`): the steady state a held posture reaches.
    `config`: the retargeter (default wave22's; another hand's `SimHand.retarget_config`).
    """
    retargeter = retargeter_for(hand, config)
    keypoints = hand.forward_kinematics(np.asarray(human_q_rad, float))
    retargeter.reset()
    result = None
    previous = None
    for k in range(max_frames):
        result = retargeter.step(keypoints, dt_s=1 / 120)
        q = np.asarray(result.q_rad, float)
        if (k + 1 >= frames and previous is not None
                and float(np.max(np.abs(q - previous))) < settle_rad):
            break
        previous = q
    assert result is not None
    out = dict(zip(retargeter.joint_names, result.q_rad, strict=True))
    return np.array([out[n] for n in joint_names])


def retarget_plan(plan_open_rad: np.ndarray, plan_closed_rad: np.ndarray,
                  plan_joint_names: Sequence[str], target, hand: HumanHand,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """A grasp plan written in wave22's joints, on another hand: the operator's human intent
    for the open and closed postures (`human_posture`, the closed one seeded from the open
    one as the reacting operator does), each retargeted onto `target` (a `SimHand`) by its
    retargeter. Returns (open, closed), each (J,) in `target.joint_names` order."""
    open_h = human_posture(plan_open_rad, plan_joint_names, hand)
    closed_h = human_posture(plan_closed_rad, plan_joint_names, hand, seed_rad=open_h)
    names = target.joint_names
    return (retarget_posture(open_h, names, hand, config=target.retarget_config),
            retarget_posture(closed_h, names, hand, config=target.retarget_config))

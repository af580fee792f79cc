"""The placement judge: settled inside the target for the last window, one rule everywhere."""

from __future__ import annotations

import numpy as np

from dexemg_cli.sim.placement import PLACED_WINDOW_S, PlacementJudge
from dexemg_cli.sim.scene import TARGET_RADIUS_M

REST_Z_M = 0.78
TICK_S = 0.01


def _feed(judge: PlacementJudge, xy_m: np.ndarray, z_m: float = REST_Z_M,
          touching: bool = False) -> None:
    for k, xy in enumerate(xy_m):
        judge.observe(k * TICK_S, np.array([xy[0], xy[1], z_m]), touching)


def _roll(speed_m_s: float, seconds: float = 1.2) -> np.ndarray:
    t = np.arange(0.0, seconds, TICK_S)
    return np.stack([speed_m_s * t, np.zeros_like(t)], axis=1)


def test_a_sphere_rolling_slowly_inside_the_tray_is_placed():
    """4 cm/s, faster than the old 5 cm/s threshold allows at the end of some trials, but it
    stays inside the disc for the whole window."""
    judge = PlacementJudge((0.0, 0.0), REST_Z_M)
    _feed(judge, _roll(0.04))
    assert judge.placed()


def test_rolling_out_of_the_target_is_not_placed():
    judge = PlacementJudge((0.0, 0.0), REST_Z_M)
    xy = _roll(0.2)  # leaves the 7 cm disc after 0.35 s
    assert np.linalg.norm(xy[-1]) > TARGET_RADIUS_M
    _feed(judge, xy)
    assert not judge.placed()


def test_in_the_target_for_less_than_the_window_is_not_placed():
    judge = PlacementJudge((0.0, 0.0), REST_Z_M)
    far = np.full((60, 2), 0.2)
    near = np.zeros((int(PLACED_WINDOW_S / TICK_S) - 2, 2))
    _feed(judge, np.concatenate([far, near]))
    assert not judge.placed()
    judge.observe(1.0, np.array([0.0, 0.0, REST_Z_M]), False)  # the window now complete
    judge.observe(1.0 + PLACED_WINDOW_S, np.array([0.0, 0.0, REST_Z_M]), False)
    assert judge.placed()


def test_held_above_or_touched_by_the_hand_is_not_placed():
    held = PlacementJudge((0.0, 0.0), REST_Z_M)
    _feed(held, np.zeros((100, 2)), z_m=REST_Z_M + 0.03)
    touched = PlacementJudge((0.0, 0.0), REST_Z_M)
    _feed(touched, np.zeros((100, 2)), touching=True)
    assert not held.placed() and not touched.placed()
    assert not PlacementJudge((0.0, 0.0), REST_Z_M).placed()  # never observed


def test_crush_needs_the_force_held_above_the_threshold_for_the_window():
    from dexemg_cli.sim.placement import CRUSH_WINDOW_S, CrushJudge

    judge = CrushJudge(100.0)
    # a 40 ms spike at 100 Hz (5 ticks, 0.04 s above): not crushed
    for k in range(5):
        judge.observe(0.01 * k, 150.0)
    judge.observe(0.05, 90.0)
    assert not judge.crushed and judge.peak_n == 150.0
    # held above for the window: crushed, and it stays crushed
    ticks = int(round(CRUSH_WINDOW_S / 0.01)) + 1
    for k in range(ticks):
        judge.observe(0.1 + 0.01 * k, 120.0)
    assert judge.crushed
    judge.observe(0.5, 0.0)
    assert judge.crushed


def test_an_object_without_a_threshold_is_never_crushed():
    from dexemg_cli.sim.placement import CrushJudge

    judge = CrushJudge(None)
    for k in range(100):
        judge.observe(0.01 * k, 1e6)
    assert not judge.active and not judge.crushed and judge.peak_n == 0.0

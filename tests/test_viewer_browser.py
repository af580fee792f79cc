"""The viser pages in a real headless browser: each opens framed on the hand (and object), so
the hand fills a fair part of the first picture, with no zooming by the user."""

from __future__ import annotations

import importlib.util
import threading
import time

import numpy as np
import pytest

from tests.browser_support import CHROMIUM, Browser, changed_region

pytestmark = [
    pytest.mark.skipif(importlib.util.find_spec("viser") is None, reason="viser not installed"),
    pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install "
                                                "chromium)"),
]
TIMEOUT_S = 60.0  # a loaded machine renders WebGL in software slowly


def _settled(browser: Browser, timeout_s: float = TIMEOUT_S) -> np.ndarray:
    """A screenshot once the page has stopped changing: three in a row, half a second apart,
    alike (the page fades in over a second or more when WebGL is slow, so two shots half a
    second apart differ while it does)."""
    deadline = time.monotonic() + timeout_s
    shots = [browser.screenshot()]
    while time.monotonic() < deadline:
        time.sleep(0.5)
        shots = shots[-2:] + [browser.screenshot()]
        if len(shots) == 3 and all(changed_region(shots[0], s)[0] < 0.002 for s in shots[1:]):
            return shots[-1]
    raise AssertionError("the page never settled")


def _hand_share(browser: Browser, server, url: str, hand_nodes) -> tuple[float, float]:
    """Screenshot with and without the hand; (share of pixels, share of height) it covers."""
    browser.open(url)
    deadline = time.monotonic() + TIMEOUT_S
    while not server.get_clients() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert server.get_clients(), "the page never connected"
    time.sleep(1.0)  # the scene and camera messages arrive
    browser.hide_notifications()
    with_hand = _settled(browser)
    for node in hand_nodes:
        node.visible = False
    time.sleep(0.5)
    without = _settled(browser)
    for node in hand_nodes:
        node.visible = True
    return changed_region(with_hand, without)


@pytest.fixture(scope="module")
def browser():
    with Browser(800, 600) as b:
        yield b


def test_sim_view_opens_on_the_hand_and_the_object(browser, monkeypatch) -> None:
    from dexemg_cli import viewer
    from dexemg_cli.sim import trial_view as sim_view
    from dexemg_cli.sim.bench import BenchConfig

    views: list = []
    done = threading.Event()

    class Recorded(viewer.SceneView):
        """The real view, held at the frame the page opens on (the pictures need a still
        scene); ends the serving once they are taken."""

        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            views.append(self)

        def update(self, data, force: bool = False) -> bool:
            if done.is_set():
                raise sim_view._Finished  # what the --duration deadline raises
            return super().update(data, force) if force else False

    monkeypatch.setattr(viewer, "SceneView", Recorded)
    urls: list[str] = []
    config = BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    worker = threading.Thread(target=sim_view.serve_trials, kwargs=dict(
        config=config, condition="trained", category="sphere", port=0, duration_s=300.0,
        speed=0.05, on_ready=urls.append))  # slow: trial 0's world lasts the whole test
    worker.start()
    try:
        deadline = time.monotonic() + 30
        while not views and time.monotonic() < deadline:
            time.sleep(0.05)
        view = views[0]
        model = view.model
        hand = [n for b, n in view.body_nodes.items() if model.body(b).name.startswith("hand/")]
        share, height = _hand_share(browser, view.server, urls[0], hand)
    finally:
        done.set()
        worker.join()
    print(f"sim view: hand covers {share:.1%} of the pixels, {height:.0%} of the height")
    # The trial opens with the hand high above the object, both framed: the hand is about a
    # third of the picture high (unframed, the whole floor in view, it was 20 pixels of 600).
    assert share > 0.02 and height > 0.22


@pytest.mark.parametrize("robot", ["none", "sim"])
def test_teleop_view_opens_on_the_hand(browser, robot) -> None:
    from dexemg_cli.hands import wave22
    from dexemg_cli.teleop.outputs import open_output

    names = wave22.joint_names("right")
    if robot == "sim":  # the simulator provides its output; the command layer wires it in
        from dexemg_cli.commands.teleop import _robot_factory

        out = _robot_factory("sim", True, 0, [])(names, 50.0)
    else:
        out = open_output(robot, names, 50.0, view=True, view_port=0)
    try:
        lower, upper = wave22.joint_limits("right")
        out.send(0, names, (lower + upper) / 2, None)
        model = out.scene_view.model
        hand = [n for b, n in out.scene_view.body_nodes.items()
                if robot == "none" or model.body(b).name.startswith("hand/")]
        share, height = _hand_share(browser, out.server, out.url, hand)
    finally:
        out.close()
    print(f"teleop --robot {robot}: hand covers {share:.1%} of the pixels, {height:.0%} high")
    assert share > 0.04 and height > 0.35  # the hand alone is framed
    assert np.isfinite(out.scene_view.framing.radius_m)

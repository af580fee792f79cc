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
SETTLE_S = 4.0  # page load, websocket, scene, SwiftShader's first frames


def _hand_share(browser: Browser, url: str, hand_nodes) -> tuple[float, float]:
    """Screenshot with and without the hand; (share of pixels, share of height) it covers."""
    browser.open(url)
    time.sleep(SETTLE_S)
    with_hand = browser.screenshot()
    for node in hand_nodes:
        node.visible = False
    time.sleep(1.0)
    without = browser.screenshot()
    for node in hand_nodes:
        node.visible = True
    return changed_region(with_hand, without)


@pytest.fixture(scope="module")
def browser():
    with Browser(800, 600) as b:
        yield b


def test_sim_view_opens_on_the_hand_and_the_object(browser, monkeypatch) -> None:
    from dexemg_cli import viewer
    from dexemg_cli.sim.bench import BenchConfig
    from dexemg_cli.sim.view import serve_trials

    views: list = []

    class Recorded(viewer.SceneView):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            views.append(self)

    monkeypatch.setattr(viewer, "SceneView", Recorded)
    urls: list[str] = []
    config = BenchConfig(trials=1, conditions=("trained",), categories=("sphere",))
    # Slow motion: the hand barely moves between the two pictures.
    worker = threading.Thread(target=serve_trials, kwargs=dict(
        config=config, condition="trained", category="sphere", port=0, duration_s=12.0,
        speed=0.02, on_ready=urls.append))
    worker.start()
    try:
        deadline = time.monotonic() + 30
        while not views and time.monotonic() < deadline:
            time.sleep(0.05)
        view = views[0]
        model = view.model
        hand = [n for b, n in view.body_nodes.items() if model.body(b).name.startswith("hand/")]
        share, height = _hand_share(browser, urls[0], hand)
    finally:
        worker.join()
    print(f"sim view: hand covers {share:.1%} of the pixels, {height:.0%} of the height")
    assert share > 0.03 and height > 0.3


@pytest.mark.parametrize("robot", ["none", "sim"])
def test_teleop_view_opens_on_the_hand(browser, robot) -> None:
    from dexemg_cli.hands import wave22
    from dexemg_cli.teleop.outputs import open_output

    names = wave22.joint_names("right")
    out = open_output(robot, names, 50.0, view=True, view_port=0)
    try:
        lower, upper = wave22.joint_limits("right")
        out.send(0, names, (lower + upper) / 2, None)
        model = out.scene_view.model
        hand = [n for b, n in out.scene_view.body_nodes.items()
                if robot == "none" or model.body(b).name.startswith("hand/")]
        share, height = _hand_share(browser, out.url, hand)
    finally:
        out.close()
    print(f"teleop --robot {robot}: hand covers {share:.1%} of the pixels, {height:.0%} high")
    assert share > 0.03 and height > 0.3
    assert np.isfinite(out.scene_view.framing.radius_m)

"""`dexemg sim view`: scripted oracle grasp-and-place trials, in real time, on a viser page.

Why real time: the page is for watching what the benchmark does (the same `run_trial`, the same
scene), so the physics is paced to the wall clock instead of running as fast as possible.
Trials follow each other (trial k, k+1, ...) until the duration ends or the user stops.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dexemg_cli.errors import DexemgError
from dexemg_cli.sim.bench import CONTROL_PERIOD_S, run_trial, trial_setup
from dexemg_cli.sim.bench_types import BenchConfig, TrialResult


def scene_focus(scene) -> tuple[list[int], np.ndarray]:
    """What a view of a sim scene frames: the hand's bodies and the objects (body ids), and
    the vertices of soft objects (world points, m). The camera then follows these bodies."""
    model = scene.model
    ids = set(scene.hand_body_ids)
    for name in scene.object_body_names:
        body = model.body(name).id if _has_body(model, name) else -1
        if body > 0:
            ids.add(body)
    return sorted(ids), np.asarray(scene.data.flexvert_xpos, float).reshape(-1, 3)


def _has_body(model, name: str) -> bool:
    try:
        model.body(name)
    except KeyError:
        return False
    return True


class _Finished(Exception):
    """Raised from the tick hook to end a trial when the viewing time is up."""


@dataclass(frozen=True)
class ViewSummary:
    """What was shown: finished trials and how long the page was served."""

    url: str
    results: tuple[TrialResult, ...]
    served_s: float
    frames: int


def serve_trials(
    config: BenchConfig,
    condition: str,
    category: str,
    first_trial: int = 0,
    port: int = 8080,
    duration_s: float | None = None,
    on_ready: Callable[[str], None] | None = None,
    on_trial: Callable[[TrialResult], None] | None = None,
    speed: float = 1.0,
) -> ViewSummary:
    """Run oracle trials one after another, each scene served live, until `duration_s` (wall)."""
    from dexemg_cli.viewer import SceneView, open_server, server_url, stop_server

    if duration_s is not None and duration_s <= 0:
        raise DexemgError(f"--duration must be positive, got {duration_s}")
    if speed <= 0:
        raise DexemgError(f"--speed must be positive, got {speed}")
    setup = trial_setup(config, condition, category, first_trial)  # validates names first
    server = open_server(port)
    url = server_url(server)
    info = server.gui.add_markdown("starting…")
    results: list[TrialResult] = []
    start_s = time.monotonic()
    deadline_s = None if duration_s is None else start_s + duration_s
    state: dict = {"view": None, "model": None, "t0": 0.0, "frames": 0}

    def on_tick(scene, t_s: float) -> None:
        now = time.monotonic()
        if state["model"] is not scene.model:  # a new trial's world
            if state["view"] is not None:
                state["view"].remove()
            bodies, points = scene_focus(scene)  # each trial's world opens framed on it
            state["view"] = SceneView(server, scene.model, scene.data,
                                      root=f"/trial{len(results)}", focus_bodies=bodies,
                                      focus_points_m=points, follow_bodies=bodies)
            state["model"] = scene.model
            state["t0"] = now - t_s / speed
        target = state["t0"] + (t_s + CONTROL_PERIOD_S) / speed
        if target > now:
            time.sleep(target - now)
        if state["view"].update(scene.data):
            state["frames"] += 1
        if deadline_s is not None and time.monotonic() >= deadline_s:
            raise _Finished

    try:
        if on_ready is not None:
            on_ready(url)
        trial = first_trial
        while deadline_s is None or time.monotonic() < deadline_s:
            info.content = (f"**trial {trial}**: {setup.obj.name} ({setup.category}, "
                            f"{setup.condition})")
            try:
                result = run_trial(setup, side=config.side, hand=config.hand, on_tick=on_tick)
            except _Finished:
                break
            results.append(result)
            if on_trial is not None:
                on_trial(result)
            trial += 1
            setup = trial_setup(config, condition, category, trial)
    finally:
        served_s = time.monotonic() - start_s
        stop_server(server)
    return ViewSummary(url=url, results=tuple(results), served_s=served_s,
                       frames=state["frames"])

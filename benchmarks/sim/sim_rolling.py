"""How far a rolling object goes on the table, without and with rolling resistance.

Every object that rolls (`SimObject.rolls`: the spheres, the eggs, the cans) in two scenes
that differ only in `SceneConfig.rolling_resistance`, in two situations a trial produces:

- **pushed**: resting on the table, set rolling at 10 cm/s along +x (a sphere with the
  matching spin, the others sliding into it), as a finger or a re-grasp knocks it;
- **dropped**: let go 85 mm above the table with 5 cm/s sideways (the bead that rolls out
  of a pinch as the set-down begins, traced in the glove row).

Recorded over 3 s of simulated time: the path length on the table, how far it ends from where
it started to roll (or landed), and its speed at the end. The theory line for a pushed sphere:
a rolling coefficient mu (m) decelerates a solid sphere of radius R at 5/7 g mu / R, so it
stops after v^2 / (2 a).

    .venv/bin/python benchmarks/sim/sim_rolling.py

Writes benchmarks/results/sim/sim_rolling.json, .md and .png (travel against time, the world
before beside the world now), in about half a minute.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project root
from benchmarks import common  # noqa: E402

PUSH_SPEED_M_S = 0.10
DROP_HEIGHT_M = 0.085
DROP_SPEED_M_S = 0.05
DURATION_S = 3.0
SAMPLE_S = 0.02
WORLDS = {"before (no rolling resistance)": False, "now (rolling resistance)": True}


def roll(obj, situation: str, rolling: bool, duration_s: float = DURATION_S) -> dict:
    """One object in one situation in one world: travel against time (mm) and the end."""
    import mujoco

    from dexemg_cli.sim.scene import TABLE_TOP_Z_M, Placement, SceneConfig, build_scene

    scene = build_scene(SceneConfig(objects=(Placement(obj, (0.0, -0.1)),),
                                    rolling_resistance=rolling))
    free = scene.model.joint(f"{scene.object_body_names[0]}_free")
    qadr, dof = int(free.qposadr[0]), int(free.dofadr[0])
    scene.step(300)  # settle on the table
    radius_m = obj.half_height_m
    if situation == "pushed":
        scene.data.qvel[dof] = PUSH_SPEED_M_S
        scene.data.qvel[dof + 4] = PUSH_SPEED_M_S / radius_m if obj.shape == "sphere" else 0.0
    else:
        scene.data.qpos[qadr + 2] = TABLE_TOP_Z_M + radius_m + DROP_HEIGHT_M
        scene.data.qvel[dof:dof + 6] = 0.0
        scene.data.qvel[dof] = DROP_SPEED_M_S
        mujoco.mj_forward(scene.model, scene.data)
        while scene.object_position()[2] > TABLE_TOP_Z_M + radius_m + 0.002:
            scene.step(1)  # fall to the table: travel counts from the landing
    steps = int(round(SAMPLE_S / scene.model.opt.timestep))
    start = scene.object_position()[:2].copy()
    last = start.copy()
    path_mm, t_s, path = 0.0, [0.0], [0.0]
    for k in range(int(round(duration_s / SAMPLE_S))):
        scene.step(steps)
        now = scene.object_position()[:2].copy()
        path_mm += 1e3 * float(np.linalg.norm(now - last))
        last = now
        t_s.append(round((k + 1) * SAMPLE_S, 3))
        path.append(round(path_mm, 2))
    speed = 1e3 * float(np.linalg.norm(scene.data.qvel[dof:dof + 2]))
    return {"t_s": t_s, "path_mm": path, "end_path_mm": round(path_mm, 1),
            "end_distance_mm": round(1e3 * float(np.linalg.norm(last - start)), 1),
            "end_speed_mm_s": round(speed, 1)}


def theory_stop_mm(obj) -> float | None:
    """The pushed sphere's stopping distance a rolling coefficient predicts (None otherwise)."""
    from dexemg_cli.sim.objects import SURFACE_ROLLING_M

    if obj.shape != "sphere":
        return None
    decel = 5 / 7 * 9.81 * SURFACE_ROLLING_M / obj.size_m[0]
    return round(1e3 * PUSH_SPEED_M_S**2 / (2 * decel), 1)


def plot(results: dict, path: Path) -> None:
    """Travel against time per object: pushed and dropped, the world before beside now."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7))
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True, sharey="row")
    for col, world in enumerate(WORLDS):
        for row, situation in enumerate(("pushed", "dropped")):
            ax = axes[row, col]
            for name, rows in results.items():
                r = rows[situation][world]
                ax.plot(r["t_s"], r["path_mm"], label=name, lw=1.3)
            ax.set_title(f"{situation}, {world}", fontsize=10)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel("path on the table (mm)")
            if row == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    fig.suptitle(f"Rolling objects: pushed at {PUSH_SPEED_M_S * 100:.0f} cm/s, or dropped "
                 f"{DROP_HEIGHT_M * 1e3:.0f} mm with {DROP_SPEED_M_S * 100:.0f} cm/s sideways",
                 fontsize=11)
    fig.tight_layout()
    common.write_png(path, fig, dpi=110)


def main() -> None:
    from dexemg_cli.sim.objects import OBJECTS

    run = common.start()
    ap = common.parser(__doc__, "the trained ball and the bead, 1 s")
    args = common.parse(ap)
    objects = [o for o in OBJECTS if o.rolls]
    duration_s = DURATION_S
    if args.quick:
        objects = [o for o in objects if o.name in ("ball_65mm", "bead_22mm")]
        duration_s = 1.0
    results: dict = {}
    lines = ["| object | shape | situation | path before (mm) | path now (mm) | "
             "end speed before / now (mm/s) | theory stop (mm) |",
             "|---|---|---|---:|---:|---|---:|"]
    for obj in objects:
        results[obj.name] = {}
        for situation in ("pushed", "dropped"):
            rows = {world: roll(obj, situation, rolling, duration_s)
                    for world, rolling in WORLDS.items()}
            results[obj.name][situation] = rows
            before, now = (rows[w] for w in WORLDS)
            stop = theory_stop_mm(obj) if situation == "pushed" else None
            lines.append(f"| {obj.name} | {obj.shape} | {situation} | {before['end_path_mm']} | "
                         f"{now['end_path_mm']} | {before['end_speed_mm_s']} / "
                         f"{now['end_speed_mm_s']} | {'–' if stop is None else stop} |")
    markdown = (f"Path on the table over {duration_s:g} s (mm), and the speed left at the end "
                "(`benchmarks/sim/sim_rolling.py`):\n\n" + "\n".join(lines) + "\n")
    out = common.write_results(common.results_path(__file__, variant=common.default_variant(args)),
                               {"push_speed_m_s": PUSH_SPEED_M_S, "drop_height_m": DROP_HEIGHT_M,
                                "drop_speed_m_s": DROP_SPEED_M_S, "duration_s": duration_s,
                                "objects": {o.name: {"shape": o.shape,
                                                     "theory_stop_mm": theory_stop_mm(o)}
                                            for o in objects},
                                "results": results}, run)
    common.write_text(out.with_suffix(".md"), markdown)
    plot(results, out.with_suffix(".png"))
    print(markdown)


if __name__ == "__main__":
    main()

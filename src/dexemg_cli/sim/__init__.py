"""The simulated world: MuJoCo scene, object sets, grasp-and-place benchmark.

`scene.build_scene` assembles the world, `bench.run_benchmark` runs the published protocol,
`robot.SimRobot` is the teleop output, `render` writes offscreen images and videos.

MuJoCo fixes its OpenGL backend when it is first imported, so this package chooses one for
headless machines (no DISPLAY, MUJOCO_GL unset) before any of its modules import mujoco:
OSMesa where libOSMesa is installed (software, works everywhere), else EGL where libEGL is
(a GPU driver or Mesa's EGL).
"""

import ctypes.util
import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    if ctypes.util.find_library("OSMesa"):
        os.environ["MUJOCO_GL"] = "osmesa"
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif ctypes.util.find_library("EGL"):
        os.environ["MUJOCO_GL"] = "egl"
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

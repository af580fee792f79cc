"""Which GL backend renders offscreen here, for tests that render in a fresh process.

MuJoCo fixes its backend at first import, so rendering tests run the CLI in a child process.
That child must get a backend that works on this machine: the one the caller chose
(MUJOCO_GL), the windowed default when there is a display, EGL (GPU or Mesa), or OSMesa —
whichever first renders a frame. Tests skip, with the reason, only when none does.
"""

from __future__ import annotations

import functools
import os
import subprocess
import sys

_PROBE = ("import sys; from dexemg_cli.sim.render import rendering_unavailable_reason as r; "
          "why = r(); print(why or 'ok'); sys.exit(1 if why else 0)")


def _candidates() -> list[str | None]:
    chosen = os.environ.get("MUJOCO_GL")
    out: list[str | None] = [chosen] if chosen else []
    if os.environ.get("DISPLAY"):
        out.append(None)  # the windowed default
    return list(dict.fromkeys(out + ["egl", "osmesa"]))


@functools.lru_cache(maxsize=1)
def render_env() -> tuple[dict[str, str] | None, str]:
    """(environment for a child process that renders, or None; what was tried)."""
    base = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    tried = []
    for gl in _candidates():
        env = dict(base)
        if gl:
            env["MUJOCO_GL"] = gl
            if gl in ("egl", "osmesa"):
                env["PYOPENGL_PLATFORM"] = gl
        try:
            done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                                  text=True, timeout=60)
        except subprocess.TimeoutExpired:
            tried.append(f"{gl or 'default'}: timed out")
            continue
        if done.returncode == 0:
            return env, gl or "default"
        tried.append(f"{gl or 'default'}: {(done.stdout + done.stderr).strip()[-160:]}")
    return None, "; ".join(tried)


def render_env_or_skip() -> dict[str, str]:
    import pytest

    env, how = render_env()
    if env is None:
        pytest.skip(f"no GL backend renders offscreen here ({how}); install Debian's "
                    "libosmesa6 or libegl1 to test rendering")
    return env

"""A real headless Chromium for the browser-view tests, driven over the DevTools protocol.

Why not `chromium --screenshot`: that flag shoots once the page has loaded, before viser's
websocket has delivered the scene, and its virtual clock stalls the socket. Here the page is
opened, given real time to receive the scene, and captured as often as the test needs.
WebGL runs on SwiftShader (software), so no GPU or display is needed.
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import re
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np

CHROMIUM = next((p for p in (shutil.which(n) for n in ("chromium", "chromium-browser",
                                                          "google-chrome")) if p), None)


class Browser:
    """One headless Chromium page; `open(url)`, then `screenshot()` → (H, W, 3) uint8."""

    def __init__(self, width: int = 800, height: int = 600) -> None:
        from websockets.sync.client import connect

        if CHROMIUM is None:
            raise RuntimeError("no chromium on PATH (apt-get install chromium)")
        self._profile = tempfile.TemporaryDirectory(prefix="dexemg-chromium-",
                                                    ignore_cleanup_errors=True)
        self._proc = subprocess.Popen(
            [CHROMIUM, "--headless=new", "--no-sandbox", "--disable-gpu",
             "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--mute-audio",
             "--no-first-run", "--disable-extensions", "--remote-debugging-port=0",
             f"--user-data-dir={self._profile.name}", f"--window-size={width},{height}",
             "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        port = self._devtools_port(Path(self._profile.name) / "DevToolsActivePort")
        pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list",
                                                 timeout=10))
        page = next(p for p in pages if p.get("type") == "page")
        self._ws = connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
        self._ids = itertools.count(1)
        self._call("Emulation.setDeviceMetricsOverride",
                   {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    def _devtools_port(self, path: Path, timeout_s: float = 20.0) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise RuntimeError(f"chromium exited: {self._proc.stderr.read()[-2000:]}")
            if path.is_file() and re.match(r"\d+", path.read_text()):
                return int(path.read_text().split()[0])
            time.sleep(0.05)
        raise RuntimeError("chromium did not open its DevTools port")

    def _call(self, method: str, params: dict | None = None, timeout_s: float = 30.0) -> dict:
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + timeout_s
        while True:
            reply = json.loads(self._ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def open(self, url: str) -> None:
        self._call("Page.navigate", {"url": url})

    def evaluate(self, expression: str) -> dict:
        """Run JavaScript in the page; returns the DevTools result object."""
        return self._call("Runtime.evaluate", {"expression": expression})

    def hide_notifications(self) -> None:
        """Hide toasts (e.g. viser's "software WebGL" notice, shown only without a GPU), so a
        picture shows what a user with a GPU sees."""
        self.evaluate("const s = document.createElement('style');"
                      "s.textContent = '[class*=\"Notification\"] {display: none !important}';"
                      "document.head.appendChild(s);")

    def screenshot(self) -> np.ndarray:
        from matplotlib.image import imread

        data = base64.b64decode(self._call("Page.captureScreenshot", {"format": "png"})["data"])
        image = imread(io.BytesIO(data), format="png")
        return (np.asarray(image)[..., :3] * 255).round().astype(np.uint8)

    def close(self) -> None:
        try:
            self._ws.close()
        finally:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def changed_region(a: np.ndarray, b: np.ndarray, tolerance: int = 8) -> tuple[float, float]:
    """Where two screenshots differ: (fraction of the pixels, height of their bounding box as
    a fraction of the image height)."""
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2) > tolerance
    if not diff.any():
        return 0.0, 0.0
    rows = np.flatnonzero(diff.any(axis=1))
    return float(diff.mean()), float((rows[-1] - rows[0] + 1) / diff.shape[0])

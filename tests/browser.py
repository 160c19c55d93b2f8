"""Drive the viewer page in headless Chromium (Playwright): tests, benchmarks, screenshots.

Uses the system's Chromium (Debian's ``/usr/bin/chromium`` by default, or
``$QUADRIG_CHROMIUM``); Playwright never downloads a browser here. A probe script,
installed before the page loads, timestamps in the page itself every key press
and every batch of scene updates the viewer's websocket worker hands to the page,
and the animation frame after it. So latencies are measured where the user sees
them, not in Python.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["CHROMIUM_ARGS", "chromium_path", "open_page", "PageDriver", "project_to_canvas", "UpdateTiming"]

#: Flags for headless Chromium without a GPU, sandbox or network side traffic.
CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
)

# Installed with `add_init_script`. Times are epoch milliseconds (performance.timeOrigin
# + performance.now()), comparable between the page and its workers.
# - key presses and pointer presses (capture phase, before the page reacts), and the
#   first animation frame after each;
# - every message the page hands its websocket worker to send (`sends`);
# - the viser websocket worker is re-created from its own source with a prelude that
#   timestamps every websocket message as it arrives in the worker and tags the
#   decoded batch it posts to the page (`__wsRecv`);
# - every "message_batch" the page receives: arrival time, the scene nodes it
#   updates, and the end of the next animation frame.
_WORKER_PRELUDE = r"""
(() => {
  const recv = [];
  const NativeWS = self.WebSocket;
  class ProbedWebSocket extends NativeWS {
    set onmessage(h) { super.onmessage = (ev) => { recv.push(performance.timeOrigin + performance.now()); return h(ev); }; }
    get onmessage() { return super.onmessage; }
  }
  self.WebSocket = ProbedWebSocket;
  const post = self.postMessage.bind(self);
  self.postMessage = (data, transfer) => {
    if (data && data.type === "message_batch") data.__wsRecv = recv.shift();
    return post(data, transfer);
  };
})();
"""

_PROBE_JS = r"""
(() => {
  const now = () => performance.timeOrigin + performance.now();
  const rec = { keys: [], rafs: [], batches: [], sends: [] };
  window.__quadrigProbe = rec;
  // rafs[k]: the first animation frame callback after input k.
  const input = () => { rec.keys.push(now()); requestAnimationFrame(() => rec.rafs.push(now())); };
  window.addEventListener("keydown", input, true);
  window.addEventListener("pointerdown", input, true);
  const PRELUDE = __PRELUDE__;
  const NativeWorker = window.Worker;
  function source(url) {
    try {
      const x = new XMLHttpRequest();
      x.open("GET", url, false);
      x.send();
      return x.status === 200 || x.status === 0 ? x.responseText : null;
    } catch (e) { return null; }
  }
  function ProbedWorker(url, opts) {
    let w = null;
    const text = typeof url === "string" && url.startsWith("blob:") ? source(url) : null;
    if (text !== null && text.includes("WebSocket")) {
      const patched = URL.createObjectURL(new Blob([PRELUDE, text], { type: "text/javascript" }));
      w = new NativeWorker(patched, opts);
    } else {
      w = new NativeWorker(url, opts);
    }
    const post = w.postMessage.bind(w);
    w.postMessage = (data, transfer) => {
      if (data && data.type === "send") { rec.sends.push(now()); if (rec.sends.length > 20000) rec.sends.shift(); }
      return post(data, transfer);
    };
    w.addEventListener("message", (e) => {
      const d = e.data;
      if (!d || d.type !== "message_batch") return;
      const names = [];
      for (const m of d.messages) if (m.name) names.push(m.name);
      const entry = { t: now(), ws: d.__wsRecv ?? null, names: names, frame: null };
      rec.batches.push(entry);
      if (rec.batches.length > 20000) rec.batches.shift();
      requestAnimationFrame(() => { entry.frame = now(); });
    });
    return w;
  }
  ProbedWorker.prototype = NativeWorker.prototype;
  window.Worker = ProbedWorker;
})();
""".replace("__PRELUDE__", json.dumps(_WORKER_PRELUDE))


def chromium_path() -> Path | None:
    """The Chromium executable to use, or None when there is none."""
    env = os.environ.get("QUADRIG_CHROMIUM")
    for cand in ([env] if env else []) + ["/usr/bin/chromium", shutil.which("chromium") or ""]:
        if cand and Path(cand).is_file():
            return Path(cand)
    return None


def project_to_canvas(points, camera, width: float, height: float) -> np.ndarray:
    """Canvas pixel coordinates of world points, as a viser camera sees them.

    Parameters
    ----------
    points : (N, 3) array, world (scene) frame, scene units.
    camera : a viser ``CameraHandle`` (``client.camera``): ``position`` (3,), ``wxyz`` (4,),
        the camera-to-world rotation in OpenCV axes (x right, y down, z forward), and
        ``fov``, the vertical field of view in radians.
    width, height : float, the canvas size in CSS pixels.

    Returns
    -------
    (N, 2) float64, x right and y down from the canvas' top-left corner, pixels. Points
    behind the camera get NaN.
    """
    from scipy.spatial.transform import Rotation

    P = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    w, x, y, z = (float(v) for v in camera.wxyz)
    p_cam = Rotation.from_quat([x, y, z, w]).inv().apply(P - np.asarray(camera.position, dtype=np.float64))
    f = 0.5 * height / np.tan(0.5 * float(camera.fov))
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.c_[f * p_cam[:, 0] / p_cam[:, 2] + 0.5 * width, f * p_cam[:, 1] / p_cam[:, 2] + 0.5 * height]
    uv[p_cam[:, 2] <= 0] = np.nan
    return uv


@dataclass(frozen=True)
class UpdateTiming:
    """One slider change, timed in the page (milliseconds, page clock).

    Attributes
    ----------
    to_raf_ms : input → the page's first animation frame callback after it. A slider
        moved by the mouse (Mantine's ``useMove``) changes its value in that frame.
    to_send_ms : input → the page hands its first message to the websocket worker
        (the new slider value; viser sends it as soon as the value changes).
    to_socket_ms : input → the new bone transforms arrive in the page's websocket
        worker (NaN when the worker could not be probed).
    to_batch_ms : input → the decoded batch reaches the page's main thread.
    to_frame_ms : input → the first animation frame callback after that batch: the start
        of the frame in which viser applies the batch to the three.js objects, then draws.
    """

    to_raf_ms: float
    to_send_ms: float
    to_socket_ms: float
    to_batch_ms: float
    to_frame_ms: float


class PageDriver:
    """A loaded viewer page with helpers to find controls and read the probe."""

    def __init__(self, page) -> None:
        self.page = page
        #: Uncaught exceptions in the page and its console's errors and warnings,
        #: as "pageerror: ...", "console.error: ...", "console.warning: ...", "crash".
        self.problems: list[str] = []
        page.on("pageerror", self._on_page_error)
        page.on("console", self._on_console)
        page.on("crash", lambda *_: self.problems.append("crash"))

    def _on_page_error(self, error) -> None:
        stack = getattr(error, "stack", None) or ""
        self.problems.append(f"pageerror: {error}" + (f"\n{stack}" if stack else ""))

    def _on_console(self, msg) -> None:
        if msg.type in ("error", "warning"):
            self.problems.append(f"console.{msg.type}: {msg.text}")

    def wait_ready(self, timeout_ms: float = 60000) -> None:
        """Wait until the page is connected and the first scene is drawn."""
        self.page.wait_for_selector("text=Connected", timeout=timeout_ms)
        self.page.wait_for_function(
            "() => window.__quadrigProbe.batches.some(b => b.names.includes('/skeleton/joints'))",
            timeout=timeout_ms,
        )
        # viser fades the scene in; wait for two quiet seconds of frames after it.
        self.page.wait_for_timeout(2500)
        with contextlib.suppress(Exception):  # the software-WebGL notice, when shown
            note = self.page.locator(".mantine-Notification-root", has_text="Software WebGL")
            note.locator("button").first.click(timeout=1000)
            self.page.wait_for_timeout(800)

    def _slider(self, text: str):
        """The slider element whose label contains ``text`` (the label's ``for`` target)."""
        label = self.page.locator("label", has_text=text).first
        return self.page.locator(f'[id="{label.get_attribute("for")}"]')

    def slider_thumb(self, text: str):
        """The slider thumb whose label contains ``text``."""
        return self._slider(text).locator("[role=slider]")

    def slider_track(self, text: str):
        """The track of the slider whose label contains ``text``."""
        return self._slider(text).locator(".mantine-Slider-track")

    def slider_input(self, text: str):
        """The number box beside the slider whose label contains ``text``."""
        return self._slider(text).locator("xpath=..").locator("input:not([type=hidden])").first

    def probe(self) -> dict:
        return self.page.evaluate("window.__quadrigProbe")

    def batches_since(self, n: int, node: str) -> list[dict]:
        """Probe batches after the first ``n`` that update scene node ``node``."""
        return [b for b in self.probe()["batches"][n:] if node in b["names"]]

    def time_slider_steps(self, text: str, steps: int, key="ArrowRight", node: str = "/skeleton/joints",
                          pause_ms: float = 50.0, idle_ms: float = 0.0) -> list[UpdateTiming]:
        """Press ``key`` on a slider ``steps`` times and time each update in the page.

        ``key`` is one key name or a sequence of them, pressed in turn (``("Home",
        "End")`` alternates the slider's ends). Arrow keys also orbit viser's
        camera (which makes the page redraw); Home and End do not. Use
        `time_slider_clicks` to time changes the way a mouse makes them.
        """
        keys = (key,) if isinstance(key, str) else tuple(key)
        thumb = self.slider_thumb(text)
        thumb.focus()
        return [self._timed(lambda k=k: thumb.press(keys[k % len(keys)]), node, pause_ms, idle_ms)
                for k in range(steps)]

    def time_slider_clicks(self, text: str, fractions, node: str = "/skeleton/joints", pause_ms: float = 50.0,
                           idle_ms: float = 0.0) -> list[UpdateTiming]:
        """Click a slider's track at each fraction of its width (0 = left) and time each update."""
        box = self.slider_track(text).bounding_box()
        y = box["y"] + 0.5 * box["height"]
        return [self._timed(lambda f=f: self.page.mouse.click(box["x"] + f * box["width"], y), node, pause_ms, idle_ms)
                for f in fractions]

    def _timed(self, act, node: str, pause_ms: float, idle_ms: float) -> UpdateTiming:
        """Do ``act`` (one input event) and time the first batch updating ``node`` after it.

        Waits ``idle_ms`` first (viser keeps drawing for 250 ms after an update; a
        longer wait times a change made on a page at rest); ``pause_ms`` is the
        polling interval.
        """
        self.page.wait_for_timeout(idle_ms)
        rec = self.probe()
        n_keys, n_batches = len(rec["keys"]), len(rec["batches"])
        act()
        deadline = time.monotonic() + 10.0
        while True:
            self.page.wait_for_timeout(pause_ms)
            rec = self.probe()
            hits = [b for b in rec["batches"][n_batches:] if node in b["names"] and b["frame"] is not None]
            if hits or time.monotonic() > deadline:
                break
        if not hits:
            raise RuntimeError(f"no update of {node!r} reached the page within 10 s of the input")
        t0 = rec["keys"][n_keys]
        raf = rec["rafs"][n_keys] - t0 if len(rec["rafs"]) > n_keys else float("nan")
        ws = hits[0]["ws"]
        sends = [t for t in rec["sends"] if t >= t0]
        return UpdateTiming(raf, sends[0] - t0 if sends else float("nan"), float("nan") if ws is None else ws - t0,
                            hits[0]["t"] - t0, hits[0]["frame"] - t0)

    def canvas_box(self) -> dict:
        """The 3D canvas' bounding box in the page: ``x``, ``y``, ``width``, ``height`` (CSS pixels)."""
        return self.page.locator("canvas").first.bounding_box()

    def canvas_xy(self, points, camera) -> np.ndarray:
        """Page coordinates (N, 2) of world points (N, 3) on the 3D canvas (see `project_to_canvas`)."""
        box = self.canvas_box()
        return project_to_canvas(points, camera, box["width"], box["height"]) + [box["x"], box["y"]]

    def canvas_rgb(self) -> np.ndarray:
        """A screenshot of the 3D canvas as an (H, W, 3) uint8 array."""
        from io import BytesIO

        from PIL import Image

        png = self.page.locator("canvas").first.screenshot()
        return np.asarray(Image.open(BytesIO(png)).convert("RGB"))


@contextlib.contextmanager
def open_page(url: str, width: int = 960, height: int = 640, downloads: Path | None = None):
    """Open ``url`` in a fresh headless Chromium profile; yields a `PageDriver`.

    Raises
    ------
    FileNotFoundError when no Chromium executable is found.
    """
    from playwright.sync_api import sync_playwright

    exe = chromium_path()
    if exe is None:
        raise FileNotFoundError("no Chromium found (looked at $QUADRIG_CHROMIUM and /usr/bin/chromium)")
    with tempfile.TemporaryDirectory(prefix="quadrig-chromium-") as profile, sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(
            profile, executable_path=str(exe), args=list(CHROMIUM_ARGS), headless=True,
            viewport={"width": width, "height": height}, accept_downloads=True,
            downloads_path=str(downloads) if downloads else None,
        )
        try:
            page = ctx.new_page()
            page.add_init_script(_PROBE_JS)
            driver = PageDriver(page)  # listening before the page loads
            page.goto(url)
            driver.wait_ready()
            yield driver
        finally:
            ctx.close()
